/* Numeric CSV rows into caller-owned columns. See include/imucore/csvnum.h. */
#include "imucore/csvnum.h"

#include <float.h>
#include <math.h>
#include <string.h>
/* IMU_CSV_NO_SSE2 (with IMU_PORTABLE) leaves the census's SSE2 pass out, so its byte-at-a-time
 * path is tested on x86-64 too. */
#if defined(__SSE2__) && !defined(IMU_CSV_NO_SSE2)
#define IMU_CSV_HAVE_SSE2 1
#include <emmintrin.h>
#endif

#if defined(__SIZEOF_INT128__)
__extension__ typedef unsigned __int128 imu_u128;
#define IMU_CSV_HAVE_U128 1
#endif
/* The x87's 80-bit format: a 64-bit mantissa, its low 8 bytes in memory. IMU_CSV_NO_X87 (the
 * CMake option IMU_PORTABLE) leaves it out, so the integer path is tested on every number. */
#if (defined(__x86_64__) || defined(__i386__)) && LDBL_MANT_DIG == 64 && !defined(IMU_CSV_NO_X87)
#define IMU_CSV_HAVE_X87 1
#endif

#define IMU_CSV_MAX_DIGITS 19 /* significant digits a uint64 always holds */
#define IMU_CSV_MAX_E10 27    /* 5^27 < 2^63, and 10^27 is exact in the x87 format */
#define IMU_CSV_MAX_EXP 9999  /* larger exponents stop the parse before they overflow an int */

static const double p10_exact[23] = {1e0,  1e1,  1e2,  1e3,  1e4,  1e5,  1e6,  1e7,
                                     1e8,  1e9,  1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
                                     1e16, 1e17, 1e18, 1e19, 1e20, 1e21, 1e22};

#if defined(IMU_CSV_HAVE_U128)
static uint64_t pow5(int k) {
  uint64_t p = 1;
  for (int i = 0; i < k; ++i) {
    p *= 5u;
  }
  return p;
}

static int bit_length(imu_u128 x) {
  uint64_t hi = (uint64_t)(x >> 64), lo = (uint64_t)x;
  if (hi != 0) {
    return 128 - __builtin_clzll(hi);
  }
  return lo != 0 ? 64 - __builtin_clzll(lo) : 0;
}

/* x * 2^exp2 rounded to 53 bits, half to even; sticky: bits below x were dropped (not zero). */
static double round53(imu_u128 x, int sticky, int exp2) {
  int shift = bit_length(x) - 53;
  if (shift <= 0) { /* exact in a double (sticky is 0 here: x then holds every bit) */
    return ldexp((double)(uint64_t)x, exp2);
  }
  uint64_t mant = (uint64_t)(x >> shift);
  imu_u128 rest = x & (((imu_u128)1 << shift) - 1);
  imu_u128 half = (imu_u128)1 << (shift - 1);
  if (rest > half || (rest == half && (sticky || (mant & 1u)))) {
    mant += 1u;
    if (mant == ((uint64_t)1 << 53)) {
      mant >>= 1;
      shift += 1;
    }
  }
  return ldexp((double)mant, shift + exp2);
}

/* w * 10^e10 (w > 0, |e10| <= IMU_CSV_MAX_E10), correctly rounded, in integers. */
static double decimal_exact(uint64_t w, int e10) {
  if (e10 >= 0) { /* w * 5^e * 2^e: the product is exact in 127 bits */
    return round53((imu_u128)w * pow5(e10), 0, e10);
  }
  int k = -e10;
  uint64_t d = pow5(k);
  int s = 127 - bit_length(w); /* w << s in [2^126, 2^127): the quotient keeps >= 64 bits */
  imu_u128 num = (imu_u128)w << s;
  imu_u128 q = num / d;
  return round53(q, num % d != 0, -s - k);
}
#endif

#if defined(IMU_CSV_HAVE_X87)
static const long double p10_x87[IMU_CSV_MAX_E10 + 1] = {
    1e0L,  1e1L,  1e2L,  1e3L,  1e4L,  1e5L,  1e6L,  1e7L,  1e8L,  1e9L,
    1e10L, 1e11L, 1e12L, 1e13L, 1e14L, 1e15L, 1e16L, 1e17L, 1e18L, 1e19L,
    1e20L, 1e21L, 1e22L, 1e23L, 1e24L, 1e25L, 1e26L, 1e27L};

/* w * 10^e10 in one x87 rounding (w and 10^|e10| are exact there); 0 when the result is on a
 * midpoint between two doubles, where rounding it again could differ from rounding the exact
 * value once. Off a midpoint it cannot: the exact value is within half an x87 ulp of the
 * result, and the midpoints are on the x87 grid. */
static int decimal_x87(uint64_t w, int e10, double *v) {
  long double r = e10 >= 0 ? (long double)w * p10_x87[e10] : (long double)w / p10_x87[-e10];
  uint64_t mant;
  memcpy(&mant, &r, sizeof mant);
  if ((mant & 0x7ffu) == 0x400u) {
    return 0;
  }
  *v = (double)r;
  return 1;
}
#endif

static imu_status decimal(uint64_t w, int e10, int negative, double *v) {
  double x;
  if (w == 0) {
    x = 0.0;
  } else if (w <= ((uint64_t)1 << 53) && e10 >= -22 && e10 <= 22) {
    x = e10 >= 0 ? (double)w * p10_exact[e10] : (double)w / p10_exact[-e10];
  } else if (e10 < -IMU_CSV_MAX_E10 || e10 > IMU_CSV_MAX_E10) {
    return IMU_ERR_VALUE;
  } else {
#if defined(IMU_CSV_HAVE_X87)
    if (decimal_x87(w, e10, &x)) {
      *v = negative ? -x : x;
      return IMU_OK;
    }
#endif
#if defined(IMU_CSV_HAVE_U128)
    x = decimal_exact(w, e10);
#else
    return IMU_ERR_VALUE;
#endif
  }
  *v = negative ? -x : x;
  return IMU_OK;
}

imu_status imu_csv_decimal(uint64_t w, int e10, int negative, double *v) {
  return v == NULL ? IMU_ERR_NULL : decimal(w, e10, negative, v);
}

/* One number field at s[*pos] (its end: the delimiter, CR, LF or the end of the text). Returns
 * 1 and the value (and whether it is an integer, with its int64 value) or 0 if not in form. */
typedef struct number {
  double value;
  int is_int;
  int64_t int_value;
} number;

static int digit(char c) { return c >= '0' && c <= '9'; }

/* Eight digits at a time on little-endian 64-bit targets (a 64-bit count of trailing zeros is
 * one instruction there; a Cortex-M would call libgcc for it): else one at a time. */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__ &&                        \
    defined(__SIZEOF_POINTER__) && __SIZEOF_POINTER__ == 8
#define IMU_CSV_SWAR 1
/* The value of eight ASCII digits (the first in the lowest byte): Lemire's SWAR form, as in
 * fast_float. */
static uint64_t eight_value(uint64_t v) {
  const uint64_t mask = 0x000000ff000000ffu;
  v -= 0x3030303030303030u;
  v = v * 10u + (v >> 8);
  return ((v & mask) * 0x000f424000000064u + ((v >> 16) & mask) * 0x0000271000000001u) >> 32;
}
#endif

/* The digits at s[*p] added to *w (at most IMU_CSV_MAX_DIGITS significant ones in *digits, a
 * zero before any other not counted); returns how many there were, or -1 past the limit. */
#if defined(IMU_CSV_SWAR)
static const uint64_t pow10_u64[9] = {1u,      10u,      100u,      1000u,     10000u,
                                      100000u, 1000000u, 10000000u, 100000000u};

/* 0x80 in each byte of v that is not an ASCII digit. */
static uint64_t non_digits(uint64_t v) {
  uint64_t hi = (v & 0xf0f0f0f0f0f0f0f0u) ^ 0x3030303030303030u;
  uint64_t lo = ((v & 0x0f0f0f0f0f0f0f0fu) + 0x0606060606060606u) & 0xf0f0f0f0f0f0f0f0u;
  uint64_t m = hi | lo;
  return (((m & 0x7f7f7f7f7f7f7f7fu) + 0x7f7f7f7f7f7f7f7fu) | m) & 0x8080808080808080u;
}
#endif

static long read_digits(const char *s, size_t len, size_t *p, uint64_t *w, int *digits) {
  size_t q = *p;
  for (; q < len && *w == 0 && s[q] == '0'; ++q) {
  }
#if defined(IMU_CSV_SWAR)
  while (q + 8 <= len) {
    uint64_t v;
    memcpy(&v, s + q, sizeof v);
    uint64_t bad = non_digits(v);
    int nd = bad != 0 ? __builtin_ctzll(bad) >> 3 : 8;
    if ((*digits += nd) > IMU_CSV_MAX_DIGITS) {
      return -1;
    }
    if (nd == 8) {
      *w = *w * 100000000u + eight_value(v);
      q += 8;
      continue;
    }
    if (nd > 0) { /* the nd digits as an 8-digit number with leading zeros */
      uint64_t t = (v << (8 * (8 - nd))) | (0x3030303030303030u >> (8 * nd));
      *w = *w * pow10_u64[nd] + eight_value(t);
      q += (size_t)nd;
    }
    long count = (long)(q - *p);
    *p = q;
    return count;
  }
#endif
  for (; q < len && digit(s[q]); ++q) {
    if (*w == 0 && s[q] == '0') {
      continue;
    }
    if (++*digits > IMU_CSV_MAX_DIGITS) {
      return -1;
    }
    *w = *w * 10u + (uint64_t)(s[q] - '0');
  }
  long count = (long)(q - *p);
  *p = q;
  return count;
}

static int read_number(const char *s, size_t len, size_t *pos, number *out) {
  size_t p = *pos;
  int negative = 0, digits = 0, e10 = 0;
  uint64_t w = 0;
  if (p < len && s[p] == '-') {
    negative = 1;
    ++p;
  }
  if (read_digits(s, len, &p, &w, &digits) <= 0) {
    return 0; /* no digit before the point, or too many */
  }
  out->is_int = 1;
  if (p < len && s[p] == '.') {
    out->is_int = 0;
    ++p;
    long fraction = read_digits(s, len, &p, &w, &digits);
    if (fraction <= 0 || fraction > IMU_CSV_MAX_EXP) {
      return 0; /* "5.", too many digits, or a fraction of thousands of zeros */
    }
    e10 = -(int)fraction;
  }
  if (p < len && (s[p] == 'e' || s[p] == 'E')) {
    int exp_negative = 0, exp = 0;
    out->is_int = 0;
    ++p;
    if (p < len && (s[p] == '-' || s[p] == '+')) {
      exp_negative = s[p] == '-';
      ++p;
    }
    size_t first = p;
    for (; p < len && digit(s[p]); ++p) {
      exp = exp * 10 + (s[p] - '0');
      if (exp > IMU_CSV_MAX_EXP) {
        return 0;
      }
    }
    if (p == first) {
      return 0;
    }
    e10 += exp_negative ? -exp : exp;
  }
  if (decimal(w, e10, negative, &out->value) != IMU_OK) {
    return 0;
  }
  if (out->is_int) { /* |value| = w < 10^19 < 2^64: fits int64 unless past its range */
    uint64_t limit = (uint64_t)INT64_MAX + (uint64_t)negative;
    if (w > limit) {
      out->is_int = 0;
    } else {
      /* -(w - 1) - 1: INT64_MIN without converting 2^63 to int64 */
      out->int_value = !negative ? (int64_t)w : w == 0 ? 0 : -(int64_t)(w - 1u) - 1;
    }
  }
  *pos = p;
  return 1;
}

static int field_end(char c, char delimiter) { return c == delimiter || c == '\n' || c == '\r'; }

/* pyarrow's null tokens as the loader gives them (textread._NULLS; the empty field too), with
 * their lengths (compared here: the bare-metal build links no string function but memcpy). */
typedef struct null_token {
  const char *text;
  size_t len;
} null_token;

static const null_token null_tokens[] = {{"nan", 3},  {"NaN", 3},  {"NAN", 3}, {"-nan", 4},
                                         {"-NaN", 4}, {"NA", 2},   {"N/A", 3}, {"n/a", 3},
                                         {"null", 4}, {"NULL", 4}, {"None", 4}};

/* Kept out of the number loop (inlined, it slowed every number by a quarter). */
#if defined(__GNUC__) || defined(__clang__)
#define IMU_CSV_COLD __attribute__((noinline, cold))
#else
#define IMU_CSV_COLD
#endif

/* 1 when the field at s[p] is empty or one of the null tokens, whole; *end: where it ends. */
IMU_CSV_COLD static int is_null(const char *s, size_t len, size_t p, char delimiter, size_t *end) {
  size_t e = p;
  while (e < len && !field_end(s[e], delimiter)) {
    ++e;
  }
  *end = e;
  size_t n = e - p;
  if (n == 0) {
    return 1;
  }
  for (size_t i = 0; i < sizeof null_tokens / sizeof null_tokens[0]; ++i) {
    if (null_tokens[i].len != n) {
      continue;
    }
    size_t k = 0;
    while (k < n && null_tokens[i].text[k] == s[p + k]) {
      ++k;
    }
    if (k == n) {
      return 1;
    }
  }
  return 0;
}

/* The quiet NaN 0x7ff8000000000000 (the NaN numpy gives a pyarrow null). */
static double quiet_nan(void) {
  uint64_t bits = 0x7ff8000000000000u;
  double v;
  memcpy(&v, &bits, sizeof v);
  return v;
}

/* Length of the line break at s[p] (LF or CRLF), or 0 if there is none there. */
static size_t line_break(const char *s, size_t len, size_t p) {
  if (p < len && s[p] == '\n') {
    return 1;
  }
  return p + 1 < len && s[p] == '\r' && s[p + 1] == '\n' ? 2 : 0;
}

/* One row at s[*pos] into row `row` of out; 1 when it is in form (*pos past its line break). */
static int read_row(const char *s, size_t len, char delimiter, const imu_csv_columns *out,
                    size_t row, size_t *pos, int *all_int) {
  size_t p = *pos;
  for (size_t j = 0; j < out->n_fields; ++j) {
    if (j > 0) {
      if (p >= len || s[p] != delimiter) {
        return 0;
      }
      ++p;
    }
    if (out->col[j] == NULL) {
      while (p < len && !field_end(s[p], delimiter)) {
        ++p;
      }
      continue;
    }
    number x;
    int kind = out->kind != NULL ? out->kind[j] : IMU_CSV_NUMBER;
    size_t start = p;
    if (kind == IMU_CSV_FLAG) {
      if (p >= len || (s[p] != '0' && s[p] != '1') ||
          (p + 1 < len && !field_end(s[p + 1], delimiter))) {
        return 0;
      }
      x.value = s[p++] == '1' ? 1.0 : 0.0;
      x.is_int = 0;
    } else if (!read_number(s, len, &p, &x) || (p < len && !field_end(s[p], delimiter))) {
      if (kind != IMU_CSV_NULLABLE || !is_null(s, len, start, delimiter, &p)) {
        return 0;
      }
      x.value = quiet_nan(); /* a null */
      x.is_int = 0;
    }
    out->col[j][out->stride != NULL ? row * out->stride[j] : row] = x.value;
    if (j == out->int_field) {
      if (x.is_int) {
        out->ints[row] = x.int_value;
      } else {
        *all_int = 0;
      }
    }
  }
  size_t brk = line_break(s, len, p);
  if (brk == 0 && p < len) {
    return 0; /* more fields than n_fields, or a lone CR */
  }
  *pos = p + brk;
  return 1;
}

imu_status imu_csv_numbers(const char *text, size_t len, char delimiter, const imu_csv_columns *out,
                           imu_csv_result *res) {
  if (res == NULL || out == NULL || out->col == NULL || (text == NULL && len > 0)) {
    return IMU_ERR_NULL;
  }
  if (out->n_fields == 0) {
    return IMU_ERR_SIZE;
  }
  for (size_t j = 0; out->stride != NULL && j < out->n_fields; ++j) {
    if (out->stride[j] == 0) {
      return IMU_ERR_SIZE;
    }
  }
  if (out->int_field < out->n_fields && (out->ints == NULL || out->col[out->int_field] == NULL)) {
    return IMU_ERR_NULL;
  }
  size_t pos = 0, row = 0;
  int all_int = 1;
  imu_status st = IMU_OK;
  while (pos < len) {
    size_t brk = line_break(text, len, pos);
    if (brk > 0) { /* an empty line */
      pos += brk;
      continue;
    }
    if (row == out->cap) {
      st = IMU_ERR_SIZE;
      break;
    }
    if (!read_row(text, len, delimiter, out, row, &pos, &all_int)) {
      st = IMU_ERR_VALUE;
      break;
    }
    ++row;
  }
  res->rows = row;
  res->all_int = all_int;
  res->stop = st == IMU_OK ? len : pos;
  return st;
}

/* --- census: line feeds and marks in one pass ---------------------------------------------- */

#if defined(IMU_CSV_HAVE_SSE2)
/* imu_csv_census over the whole 16-byte blocks of text: line feeds counted in byte lanes (each
 * compare's -1 subtracted, the lanes added up every 255 blocks before they can wrap), each mark's
 * compares or-ed into its own register; returns the bytes done. */
static size_t census_sse2(const char *text, size_t len, char count_byte, const char *marks,
                          size_t n_marks, size_t *count, unsigned *found) {
  const __m128i want = _mm_set1_epi8(count_byte), zero = _mm_setzero_si128();
  __m128i mark[IMU_CSV_CENSUS_MARKS], seen[IMU_CSV_CENSUS_MARKS];
  for (size_t k = 0; k < n_marks; ++k) {
    mark[k] = _mm_set1_epi8(marks[k]);
    seen[k] = _mm_setzero_si128();
  }
  size_t i = 0, total = 0;
  while (i + 16 <= len) {
    __m128i lanes = _mm_setzero_si128();
    for (int b = 0; b < 255 && i + 16 <= len; ++b, i += 16) {
      __m128i v = _mm_loadu_si128((const __m128i *)(const void *)(text + i));
      lanes = _mm_sub_epi8(lanes, _mm_cmpeq_epi8(v, want));
      for (size_t k = 0; k < n_marks; ++k) {
        seen[k] = _mm_or_si128(seen[k], _mm_cmpeq_epi8(v, mark[k]));
      }
    }
    __m128i sums = _mm_sad_epu8(lanes, zero); /* two 64-bit sums of eight lanes each */
    total += (size_t)_mm_cvtsi128_si32(sums) + (size_t)_mm_cvtsi128_si32(_mm_srli_si128(sums, 8));
  }
  for (size_t k = 0; k < n_marks; ++k) {
    if (_mm_movemask_epi8(seen[k]) != 0) {
      *found |= 1u << k;
    }
  }
  *count = total;
  return i;
}
#endif

imu_status imu_csv_census(const char *text, size_t len, char count_byte, const char *marks,
                          size_t n_marks, size_t *count, unsigned *found) {
  if (count == NULL || found == NULL || (text == NULL && len > 0) ||
      (marks == NULL && n_marks > 0)) {
    return IMU_ERR_NULL;
  }
  if (n_marks > IMU_CSV_CENSUS_MARKS) {
    return IMU_ERR_SIZE;
  }
  size_t i = 0, total = 0;
  unsigned seen = 0;
#if defined(IMU_CSV_HAVE_SSE2)
  i = census_sse2(text, len, count_byte, marks, n_marks, &total, &seen);
#endif
  for (; i < len; ++i) { /* the tail (every byte without SSE2) */
    total += text[i] == count_byte;
    for (size_t k = 0; k < n_marks; ++k) {
      if (text[i] == marks[k]) {
        seen |= 1u << k;
      }
    }
  }
  *count = total;
  *found = seen;
  return IMU_OK;
}
