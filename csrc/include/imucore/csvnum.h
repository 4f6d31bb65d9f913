/* Numeric CSV rows into caller-owned columns: the fast path of a log's text parse.
 *
 * A data row is n_fields fields separated by one delimiter byte and ended by LF or CRLF (the
 * last row may lack it); empty lines are skipped. A read field must be a decimal number in the
 * strict form  -?[0-9]+(\.[0-9]+)?([eE][-+]?[0-9]+)?  with at most 19 significant digits w and
 * a value w * 10^e10 with |e10| <= 27 (17 digits down to about 1e-11, more with fewer: what IMUs
 * and clocks write); a skipped field is any text without the delimiter, CR or LF. Anything
 * else (a NaN or empty field, spaces, a quote, another field count, a lone CR) stops the parse at
 * its row, so a caller can hand the text to a general CSV reader instead: nothing is guessed.
 *
 * Every number is the correctly rounded double (round half to even) of its decimal value, the
 * same bits as strtod or any correctly rounding parser: exact double arithmetic where the
 * mantissa and the power of ten are exact doubles (Clinger's fast path), else the x87's 64-bit
 * mantissa with its one rounding checked (a result on a midpoint between two doubles is decided
 * exactly), else exact 128-bit integer arithmetic. A compiler without a 128-bit integer leaves
 * the numbers the first two cannot decide unparsed (the parse stops there).
 */
#ifndef IMUCORE_CSVNUM_H
#define IMUCORE_CSVNUM_H

#include <stddef.h>
#include <stdint.h>

#include "imucore/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Where the fields of a row go: row i of field j is col[j][i * stride[j]] (stride NULL: every
 * stride 1; a stride of k writes one column of an (n, k) row-major array), col[j] NULL for a
 * field that is skipped; field int_field (SIZE_MAX: none) is also read as an integer into ints
 * (cap int64 entries), for a time column that may hold integer nanoseconds. kind[j] says what a
 * read field may hold: a number (IMU_CSV_NUMBER), exactly the one byte 0 or 1 (IMU_CSV_FLAG, a
 * movement flag, read as 0.0 or 1.0), or a number or one of the null tokens "", nan, NaN, NAN,
 * -nan, -NaN, NA, N/A, n/a, null, NULL, None (IMU_CSV_NULLABLE; a null is read as the quiet NaN
 * 0x7ff8000000000000, the value pyarrow's null becomes in numpy). */
enum { IMU_CSV_NUMBER = 0, IMU_CSV_FLAG = 1, IMU_CSV_NULLABLE = 2 };

typedef struct imu_csv_columns {
  double *const *col;        /* n_fields pointers */
  const size_t *stride;      /* n_fields strides (in doubles, >= 1), or NULL */
  size_t n_fields;           /* fields in a row, >= 1 */
  size_t cap;                /* rows each column has room for */
  size_t int_field;          /* index of the field also read as int64, or SIZE_MAX */
  int64_t *ints;             /* cap entries when int_field < n_fields, else unused (may be NULL) */
  const unsigned char *kind; /* n_fields IMU_CSV_* kinds, or NULL: every field a number */
} imu_csv_columns;

/* What a parse read. all_int: every int_field value was an integer (no '.', no exponent) that
 * fits int64. stop: offset of the row the parse stopped at (len when it read everything). */
typedef struct imu_csv_result {
  size_t rows;
  int all_int;
  size_t stop;
} imu_csv_result;

/* Parse text[0, len) into out's columns. IMU_OK when every row was read; IMU_ERR_VALUE when a
 * row is not in the form above (res->stop is where it starts, res->rows the rows before it);
 * IMU_ERR_SIZE when there are more than out->cap rows; IMU_ERR_NULL for a NULL pointer. */
imu_status imu_csv_numbers(const char *text, size_t len, char delimiter, const imu_csv_columns *out,
                           imu_csv_result *res);

/* The correctly rounded double of the decimal (-1)^negative * w * 10^e10 into *v (the routine
 * imu_csv_numbers uses). IMU_OK, or IMU_ERR_VALUE when it cannot decide (out of its range). */
imu_status imu_csv_decimal(uint64_t w, int e10, int negative, double *v);

/* Most marks imu_csv_census looks for. */
#define IMU_CSV_CENSUS_MARKS 8

/* One pass over text[0, len): the count of the byte count_byte (a text's line feeds) and which
 * of the n_marks (<= IMU_CSV_CENSUS_MARKS) bytes marks[k] occur (bit k of *found), so a reader
 * knows which layout quirks a chunk can hold (spaces, comments, quotes) without a scan for each.
 * IMU_ERR_NULL for a NULL pointer (text may be NULL when len is 0), IMU_ERR_SIZE for too many
 * marks. */
imu_status imu_csv_census(const char *text, size_t len, char count_byte, const char *marks,
                          size_t n_marks, size_t *count, unsigned *found);

#ifdef __cplusplus
}
#endif
#endif /* IMUCORE_CSVNUM_H */
