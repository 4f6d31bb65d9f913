/* Tests of imu_csv_numbers / imu_csv_decimal against strtod (correctly rounded in glibc and in
 * every C library the CI uses) and hand-checked rows. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "imucore/csvnum.h"

static int failures = 0;

#define CHECK(cond)                                                                                \
  do {                                                                                             \
    if (!(cond)) {                                                                                 \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);                     \
      ++failures;                                                                                  \
    }                                                                                              \
  } while (0)

static int same_bits(double a, double b) { return memcmp(&a, &b, sizeof a) == 0; }

/* One decimal string parsed as one field against strtod. */
static int parses_as_strtod(const char *s) {
  double v = -1.0, *col[1] = {&v};
  imu_csv_columns out = {col, NULL, 1, 1, SIZE_MAX, NULL, NULL};
  imu_csv_result res;
  imu_status st = imu_csv_numbers(s, strlen(s), ',', &out, &res);
  if (st != IMU_OK || res.rows != 1) {
    fprintf(stderr, "not read: %s (status %d)\n", s, (int)st);
    return 0;
  }
  double want = strtod(s, NULL);
  if (!same_bits(v, want)) {
    fprintf(stderr, "%s: %.17g, strtod %.17g\n", s, v, want);
    return 0;
  }
  return 1;
}

/* Midpoints between doubles, ties to even, and values near them (the x87 check's cases). */
static void test_midpoints(void) {
  const char *cases[] = {
      "9007199254740993",   /* 2^53 + 1: a tie, to even (2^53) */
      "9007199254740995",   /* 2^53 + 3: a tie, to even (2^53 + 4) */
      "9007199254740993e1", /* the same tie scaled by 10 (not a tie any more) */
      "18014398509481986",  /* 2^54 + 2: a tie */
      "18014398509481985",  /* just below it */
      "18014398509481987",  /* just above it */
      "4503599627370496.5", /* 2^52 + 0.5: a tie between 2^52 and 2^52 + 1 */
      "4503599627370497.5", /* 2^52 + 1.5: to even, 2^52 + 2 */
      "0.1",
      "0.30000000000000004",
      "1.7976931348623157e27",
      "2.2250738585072014e-11",
      "10.135852728271484",
      "-51.428",
      "-0",
      "0.000",
      "123456789012345678e-27",
      "9999999999999999999",
      "9999999999999999999e27",
      "1e-27",
      "00012.50",
  };
  for (size_t i = 0; i < sizeof cases / sizeof cases[0]; ++i) {
    CHECK(parses_as_strtod(cases[i]));
  }
}

/* xorshift64*: the random decimals below. */
static uint64_t next_random(uint64_t *s) {
  *s ^= *s >> 12;
  *s ^= *s << 25;
  *s ^= *s >> 27;
  return *s * 2685821657736338717ull;
}

/* Random decimals of 1 to 19 digits with the point anywhere and exponents -8 .. 27, and the
 * shortest round-trip text of random doubles (what most loggers write). */
static void test_random(void) {
  uint64_t seed = 0x9e3779b97f4a7c15ull;
  char buf[64];
  int bad = 0;
  for (int i = 0; i < 300000 && bad < 5; ++i) {
    uint64_t r = next_random(&seed);
    int digits = 1 + (int)(r % 19);
    uint64_t w = next_random(&seed) % 10000000000000000000ull;
    int point = (int)((r >> 8) % (uint64_t)(digits + 1));
    int e = (int)((r >> 16) % 36) - 8; /* w * 10^e10 with e10 in -27 .. 27 */
    char d[32];
    snprintf(d, sizeof d, "%019llu", (unsigned long long)w);
    const char *m = d + (19 - digits);
    if (point == 0 || point == digits) {
      snprintf(buf, sizeof buf, "%s%.*se%d", (r >> 30) & 1 ? "-" : "", digits, m, e);
    } else {
      snprintf(buf, sizeof buf, "%.*s.%se%d", point, m, m + point, e);
    }
    if (!parses_as_strtod(buf)) {
      ++bad;
    }
    double x;
    uint64_t bits = next_random(&seed);
    memcpy(&x, &bits, sizeof x);
    if (x != x || x > 1e40 || x < -1e40 || (x < 1e-10 && x > -1e-10)) {
      continue;
    }
    snprintf(buf, sizeof buf, "%.17g", x);
    if (strchr(buf, 'e') == NULL && !parses_as_strtod(buf)) {
      ++bad;
    }
  }
  CHECK(bad == 0);
}

/* Rows: fields to columns, a skipped field, CRLF and empty lines, the int field. */
static void test_rows(void) {
  const char *text = "0,1.5,x,-2\r\n\n10,2.25,text here,3e2\n20,0.125,,4";
  double a[3], b[3], c[3];
  int64_t t[3];
  double *col[4] = {a, b, NULL, c};
  imu_csv_columns out = {col, NULL, 4, 3, 0, t, NULL};
  imu_csv_result res;
  CHECK(imu_csv_numbers(text, strlen(text), ',', &out, &res) == IMU_OK);
  CHECK(res.rows == 3 && res.all_int == 1 && res.stop == strlen(text));
  CHECK(t[0] == 0 && t[1] == 10 && t[2] == 20);
  CHECK(a[2] == 20.0 && b[1] == 2.25 && c[0] == -2.0 && c[1] == 300.0 && c[2] == 4.0);

  const char *floats = "0.5,1\n1,2\n";
  CHECK(imu_csv_numbers(floats, strlen(floats), ',', &out, &res) == IMU_ERR_VALUE);
  CHECK(res.rows == 0 && res.stop == 0); /* three fields too few */
  double *two[2] = {a, b};
  imu_csv_columns out2 = {two, NULL, 2, 3, 0, t, NULL};
  CHECK(imu_csv_numbers(floats, strlen(floats), ',', &out2, &res) == IMU_OK);
  CHECK(res.rows == 2 && res.all_int == 0 && a[0] == 0.5 && t[1] == 1);

  double pairs[3][2]; /* two fields into the columns of one (3, 2) row-major array */
  double *into[2] = {&pairs[0][0], &pairs[0][1]};
  size_t stride[2] = {2, 2};
  imu_csv_columns strided = {into, stride, 2, 3, SIZE_MAX, NULL, NULL};
  CHECK(imu_csv_numbers(floats, strlen(floats), ',', &strided, &res) == IMU_OK);
  CHECK(res.rows == 2 && pairs[0][0] == 0.5 && pairs[0][1] == 1.0 && pairs[1][0] == 1.0 &&
        pairs[1][1] == 2.0);
  size_t zero[2] = {2, 0};
  imu_csv_columns bad_stride = {into, zero, 2, 3, SIZE_MAX, NULL, NULL};
  CHECK(imu_csv_numbers(floats, strlen(floats), ',', &bad_stride, &res) == IMU_ERR_SIZE);

  const unsigned char flag[2] = {IMU_CSV_NUMBER, IMU_CSV_FLAG}; /* field 1 exactly 0 or 1 */
  imu_csv_columns flagged = {two, NULL, 2, 3, SIZE_MAX, NULL, flag};
  const char *moving = "0.5,1\n1,0\n";
  CHECK(imu_csv_numbers(moving, strlen(moving), ',', &flagged, &res) == IMU_OK);
  CHECK(res.rows == 2 && b[0] == 1.0 && b[1] == 0.0);
  const char *not_flags[] = {"1,2\n", "1,01\n", "1,1.0\n", "1,-0\n", "1,\n", "1,10\n"};
  for (size_t i = 0; i < sizeof not_flags / sizeof not_flags[0]; ++i) {
    CHECK(imu_csv_numbers(not_flags[i], strlen(not_flags[i]), ',', &flagged, &res) ==
          IMU_ERR_VALUE);
  }

  /* field 1 a number or a null token: NaN, 0x7ff8000000000000 */
  const unsigned char nullable[2] = {IMU_CSV_NUMBER, IMU_CSV_NULLABLE};
  imu_csv_columns gaps = {two, NULL, 2, 3, SIZE_MAX, NULL, nullable};
  const char *tokens[] = {"",   "nan", "NaN", "NAN",  "-nan", "-NaN",
                          "NA", "N/A", "n/a", "null", "NULL", "None"};
  const uint64_t quiet = 0x7ff8000000000000u;
  for (size_t i = 0; i < sizeof tokens / sizeof tokens[0]; ++i) {
    char row[32];
    snprintf(row, sizeof row, "1,2.5\n2,%s\n", tokens[i]);
    b[1] = 0.0;
    CHECK(imu_csv_numbers(row, strlen(row), ',', &gaps, &res) == IMU_OK && res.rows == 2);
    CHECK(b[0] == 2.5 && memcmp(&b[1], &quiet, sizeof quiet) == 0);
  }
  const char *not_null[] = {"1,nan5\n", "1,Nan\n", "1,none\n", "1, nan\n", "1,inf\n"};
  for (size_t i = 0; i < sizeof not_null / sizeof not_null[0]; ++i) {
    CHECK(imu_csv_numbers(not_null[i], strlen(not_null[i]), ',', &gaps, &res) == IMU_ERR_VALUE);
  }
  CHECK(imu_csv_numbers("1,\n", 3, ',', &out2, &res) == IMU_ERR_VALUE); /* a number field */
}

/* What stops the parse: the row's offset, and the rows before it kept. */
static void test_refusals(void) {
  const char *bad[] = {"1,nan\n",
                       "1, 2\n",
                       "1,\n",
                       "1,2,3\n",
                       "1,2\r3,4\n",
                       "1,+2\n",
                       "1,.5\n",
                       "1,5.\n",
                       "1,1e\n",
                       "1,1e400\n",
                       "1,12345678901234567890\n",
                       "1,0x10\n",
                       "1,\"2\"\n",
                       "1,1e-28\n",
                       "1,2\r"};
  double a[4], b[4];
  double *col[2] = {a, b};
  imu_csv_columns out = {col, NULL, 2, 4, SIZE_MAX, NULL, NULL};
  imu_csv_result res;
  for (size_t i = 0; i < sizeof bad / sizeof bad[0]; ++i) {
    char text[64];
    snprintf(text, sizeof text, "7,8\n%s", bad[i]);
    imu_status st = imu_csv_numbers(text, strlen(text), ',', &out, &res);
    if (st != IMU_ERR_VALUE || res.rows != 1 || res.stop != 4) {
      fprintf(stderr, "refusal %zu (%s): status %d rows %zu stop %zu\n", i, bad[i], (int)st,
              res.rows, res.stop);
      ++failures;
    }
  }
  const char *many = "1,2\n3,4\n5,6\n7,8\n9,10\n";
  CHECK(imu_csv_numbers(many, strlen(many), ',', &out, &res) == IMU_ERR_SIZE);
  CHECK(res.rows == 4);
  const char *big = "9223372036854775808,1\n-9223372036854775808,2\n";
  int64_t t[4];
  imu_csv_columns timed = {col, NULL, 2, 4, 0, t, NULL};
  CHECK(imu_csv_numbers(big, strlen(big), ',', &timed, &res) == IMU_OK);
  CHECK(res.all_int == 0 && a[0] == 9223372036854775808.0);
  const char *edge = "-9223372036854775808,1\n9223372036854775807,2\n";
  CHECK(imu_csv_numbers(edge, strlen(edge), ',', &timed, &res) == IMU_OK);
  CHECK(res.all_int == 1 && t[0] == INT64_MIN && t[1] == INT64_MAX);
  CHECK(imu_csv_numbers(edge, strlen(edge), ',', NULL, &res) == IMU_ERR_NULL);
}

/* imu_csv_census against a byte-at-a-time count, on random text with marks at every offset of
 * a 16-byte block, on runs of line feeds past a byte lane's 255, and on its refusals. */
static void test_census(void) {
  static char text[9000];
  const char *marks = " \t%/\"#\r";
  const size_t n_marks = strlen(marks);
  uint64_t state = 7;
  for (size_t i = 0; i < sizeof text; ++i) {
    text[i] = "0123456789,.-\n"[next_random(&state) % 14];
  }
  for (size_t len = 0; len < 40; ++len) { /* short texts: the tail path alone */
    size_t count;
    unsigned found;
    CHECK(imu_csv_census(text, len, '\n', marks, n_marks, &count, &found) == IMU_OK);
    size_t want = 0;
    for (size_t i = 0; i < len; ++i) {
      want += text[i] == '\n';
    }
    CHECK(count == want && found == 0u);
  }
  for (size_t k = 0; k < n_marks; ++k) {
    for (size_t at = 0; at < 48; ++at) {
      size_t pos = 4096 + at, count, want = 0;
      unsigned found;
      char saved = text[pos];
      text[pos] = marks[k];
      CHECK(imu_csv_census(text, sizeof text, '\n', marks, n_marks, &count, &found) == IMU_OK);
      for (size_t i = 0; i < sizeof text; ++i) {
        want += text[i] == '\n';
      }
      CHECK(count == want && found == 1u << k);
      text[pos] = saved;
    }
  }
  memset(text, '\n', sizeof text); /* every lane counts 255 blocks and more */
  size_t count;
  unsigned found;
  CHECK(imu_csv_census(text, sizeof text, '\n', marks, n_marks, &count, &found) == IMU_OK);
  CHECK(count == sizeof text && found == 0u);
  CHECK(imu_csv_census(NULL, 0, '\n', NULL, 0, &count, &found) == IMU_OK && count == 0);
  CHECK(imu_csv_census(NULL, 1, '\n', marks, n_marks, &count, &found) == IMU_ERR_NULL);
  CHECK(imu_csv_census(text, 1, '\n', "123456789", 9, &count, &found) == IMU_ERR_SIZE);
}

int main(void) {
  test_midpoints();
  test_random();
  test_rows();
  test_refusals();
  test_census();
  if (failures) {
    fprintf(stderr, "%d failure(s)\n", failures);
    return 1;
  }
  printf("test_csvnum: ok\n");
  return 0;
}
