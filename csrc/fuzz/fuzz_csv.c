/* libFuzzer harness for imu_csv_numbers: random text, field count, skipped fields and delimiter.
 * Invariants: the rows read fit the columns, the parse stops inside the text, and every value
 * of the rows read (all of them, or those before the stop) is strtod's of its field, bit for
 * bit; an integer field's int64 agrees with its double where every value was an integer. */
#include "fuzz_common.h"
#include "imucore/csvnum.h"

#define CSV_FIELDS 6
#define CSV_ROWS 64

/* The fields of the rows before stop split again here, each checked against strtod. */
static void check_values(const char *s, size_t stop, char delim, size_t n_fields,
                         double *const *col, const unsigned char *kind, size_t rows,
                         const int64_t *ints, int all_int) {
  size_t p = 0, row = 0;
  static char buf[8200]; /* -max_len=8192: a field of leading zeros may be that long */
  while (p < stop && row < rows) {
    if (s[p] == '\n' || (s[p] == '\r' && p + 1 < stop && s[p + 1] == '\n')) {
      p += s[p] == '\n' ? 1 : 2;
      continue;
    }
    for (size_t j = 0; j < n_fields; ++j) {
      size_t start = p;
      while (p < stop && s[p] != delim && s[p] != '\n' && s[p] != '\r') {
        ++p;
      }
      if (col[j] != NULL) {
        size_t len = p - start;
        FUZZ_CHECK(len < sizeof buf, "a field longer than the fuzzer's input");
        memcpy(buf, s + start, len);
        buf[len] = '\0';
        double want = strtod(buf, NULL);
        if (col[j][row] !=
            col[j][row]) { /* a null of a nullable field (no number ends in a letter) */
          FUZZ_CHECK(kind[j] == IMU_CSV_NULLABLE &&
                         !(len > 0 && buf[len - 1] >= '0' && buf[len - 1] <= '9'),
                     "a NaN where no null token was");
        } else {
          FUZZ_CHECK(memcmp(&want, &col[j][row], sizeof want) == 0, "a value is not strtod's");
        }
        if (j == 0 && all_int) {
          FUZZ_CHECK((double)ints[row] == want, "the int64 of an integer differs from its double");
        }
      }
      ++p; /* the delimiter or the line break's first byte */
    }
    if (p < stop && s[p - 1] == '\r') {
      ++p; /* CRLF */
    }
    ++row;
  }
  FUZZ_CHECK(row == rows, "rows read differ from the rows split again");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  fuzz_reader r = {data, size, 0};
  uint8_t shape = fuzz_u8(&r);
  size_t n_fields = 1 + shape % CSV_FIELDS;
  char delim = ",;\t"[(shape >> 3) % 3];
  uint8_t skip = fuzz_u8(&r);
  static double store[CSV_FIELDS][CSV_ROWS];
  static int64_t ints[CSV_ROWS];
  double *col[CSV_FIELDS];
  size_t read = 0;
  for (size_t j = 0; j < n_fields; ++j) {
    col[j] = j == 0 || !(skip >> j & 1u) ? store[j] : NULL; /* field 0 is always read */
    read += col[j] != NULL;
  }
  const char *text = (const char *)data + r.pos;
  size_t len = size - r.pos;
  unsigned char kind[CSV_FIELDS] = {0}; /* field 1 a number, a 0 / 1 flag or nullable */
  kind[1] = (unsigned char)((skip >> 6) % 3);
  imu_csv_columns out = {col, NULL, n_fields, CSV_ROWS, 0, ints, kind};
  imu_csv_result res;
  imu_status st = imu_csv_numbers(text, len, delim, &out, &res);
  FUZZ_CHECK(st == IMU_OK || st == IMU_ERR_VALUE || st == IMU_ERR_SIZE, "unexpected status");
  FUZZ_CHECK(res.rows <= CSV_ROWS && res.stop <= len && read >= 1, "rows or stop out of range");
  FUZZ_CHECK(st != IMU_OK || res.stop == len, "a complete parse that stopped early");
  check_values(text, res.stop, delim, n_fields, col, kind, res.rows, ints, res.all_int);
  return 0;
}
