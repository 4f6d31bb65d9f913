/* Overlapping Allan variance, phase / cumulative-sum form. See include/imucore/allan.h. */
#include "imucore/allan.h"

#include <math.h>
#include <string.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
/* IMU_ALLAN_NO_AVX2 (the CMake option IMU_PORTABLE) leaves the AVX2 paths out, so the portable
 * ones are tested on a machine that has AVX2. */
#if defined(__x86_64__) && (defined(__GNUC__) || defined(__clang__)) && !defined(IMU_ALLAN_NO_AVX2)
#include <immintrin.h>
#define IMU_ALLAN_HAVE_AVX2 1
#endif

/* Samples per block of the phase build's running sum (see imu_allan_phase_range); sixteen of
 * them are IMU_ALLAN_PHASE_GROUP. */
#define IMU_ALLAN_PHASE_BLOCK 64u
#if IMU_ALLAN_PHASE_GROUP != 16 * IMU_ALLAN_PHASE_BLOCK
#error "IMU_ALLAN_PHASE_GROUP must be sixteen blocks"
#endif

/* Neumaier's compensated addition: (*sum + *comp) accumulates v with about one rounding. */
static void neumaier_add(double *sum, double *comp, double v) {
  double t = *sum + v;
  if (fabs(*sum) >= fabs(v)) {
    *comp += (*sum - t) + v;
  } else {
    *comp += (v - t) + *sum;
  }
  *sum = t;
}

/* 1 when this CPU runs the AVX2 + FMA kernels. */
static int simd_avx2(void) {
#if defined(IMU_ALLAN_HAVE_AVX2)
  return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
  return 0;
#endif
}

size_t imu_allan_max_m(size_t n) { return n < 3 ? 0 : (n - 1) / 2; }

size_t imu_allan_terms(size_t n, size_t m) {
  if (m == 0 || m > imu_allan_max_m(n)) {
    return 0;
  }
  return n - 2 * m + 1;
}

/* Add the locals of blocks b0 .. b1 (IMU_ALLAN_PHASE_BLOCK samples each, block b at o + b B,
 * local[b] the block's total) to the carried total, in block order: o[i] = carried + o[i], then
 * the block's total carried on with Neumaier compensation (o NULL: the totals only). */
static void phase_finish_blocks(double *o, const double *local, size_t b0, size_t b1, double *sum,
                                double *comp) {
  const size_t B = IMU_ALLAN_PHASE_BLOCK;
  for (size_t b = b0; b < b1; ++b) {
    double base = *sum + *comp;
    for (size_t i = 0; o != NULL && i < B; ++i) {
      o[b * B + i] = base + o[b * B + i];
    }
    neumaier_add(sum, comp, local[b]);
  }
}

/* Pass 2 of imu_allan_phase over the whole groups of four blocks from sample i0: out_x[i + 1]
 * for i below the returned index (out_x NULL: nothing written), and the carried total (*sum,
 * *comp) of those blocks. */
static size_t phase_four_blocks(const double *y, size_t n, size_t stride, double c, double *out_x,
                                size_t i0, double *sum, double *comp) {
  const size_t B = IMU_ALLAN_PHASE_BLOCK;
  for (; i0 + 4 * B <= n; i0 += 4 * B) {
    double *o = out_x != NULL ? out_x + i0 + 1 : NULL;
    const double *y0 = y + i0 * stride;
    double local[4] = {0.0, 0.0, 0.0, 0.0};
    for (size_t i = 0; i < B; ++i) { /* o holds the locals for now */
      for (size_t b = 0; b < 4; ++b) {
        local[b] += y0[(b * B + i) * stride] - c;
        if (o != NULL) {
          o[b * B + i] = local[b];
        }
      }
    }
    phase_finish_blocks(o, local, 0, 4, sum, comp);
  }
  return i0;
}

#if defined(IMU_ALLAN_HAVE_AVX2)
/* The 4 x 4 block of doubles at rows p, p + B, p + 2 B, p + 3 B (row l: four samples of block
 * l), transposed: r[j] lane l is sample j of row l. Built from 128-bit halves and in-lane
 * unpacks (a lane-crossing permute costs 8 micro-ops on some x86-64 CPUs). */
__attribute__((target("avx2,fma"))) static void load_transposed(const double *p, size_t B,
                                                                __m256d r[4]) {
  __m256d t0 =
      _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(p)), _mm_loadu_pd(p + 2 * B), 1);
  __m256d t1 =
      _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(p + B)), _mm_loadu_pd(p + 3 * B), 1);
  __m256d t2 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(p + 2)),
                                    _mm_loadu_pd(p + 2 * B + 2), 1);
  __m256d t3 = _mm256_insertf128_pd(_mm256_castpd128_pd256(_mm_loadu_pd(p + B + 2)),
                                    _mm_loadu_pd(p + 3 * B + 2), 1);
  r[0] = _mm256_unpacklo_pd(t0, t1);
  r[1] = _mm256_unpackhi_pd(t0, t1);
  r[2] = _mm256_unpacklo_pd(t2, t3);
  r[3] = _mm256_unpackhi_pd(t2, t3);
}

/* The inverse of load_transposed: sample j of row l (lane l of r[j]) stored at p + l B + j. */
__attribute__((target("avx2,fma"))) static void store_transposed(double *p, size_t B,
                                                                 const __m256d r[4]) {
  __m256d u0 = _mm256_unpacklo_pd(r[0], r[1]); /* row 0 samples 0, 1 | row 2 samples 0, 1 */
  __m256d u1 = _mm256_unpackhi_pd(r[0], r[1]); /* row 1 | row 3 */
  __m256d u2 = _mm256_unpacklo_pd(r[2], r[3]); /* row 0 samples 2, 3 | row 2 samples 2, 3 */
  __m256d u3 = _mm256_unpackhi_pd(r[2], r[3]); /* row 1 | row 3 */
  _mm_storeu_pd(p, _mm256_castpd256_pd128(u0));
  _mm_storeu_pd(p + 2, _mm256_castpd256_pd128(u2));
  _mm_storeu_pd(p + B, _mm256_castpd256_pd128(u1));
  _mm_storeu_pd(p + B + 2, _mm256_castpd256_pd128(u3));
  _mm_storeu_pd(p + 2 * B, _mm256_extractf128_pd(u0, 1));
  _mm_storeu_pd(p + 2 * B + 2, _mm256_extractf128_pd(u2, 1));
  _mm_storeu_pd(p + 3 * B, _mm256_extractf128_pd(u1, 1));
  _mm_storeu_pd(p + 3 * B + 2, _mm256_extractf128_pd(u3, 1));
}

/* phase_four_blocks for contiguous samples (stride 1), sixteen blocks side by side: lane l of
 * vector g runs block 4 g + l, four samples of four blocks at a time loaded as rows and
 * transposed, so each block's running sum is the scalar code's (the same operations on the
 * same operands, in the same order: the same bits). Returns the first sample not done; out_x
 * NULL: the carried total only. */
__attribute__((target("avx2,fma"))) static size_t
phase_sixteen_blocks_avx2(const double *y, size_t n, double c, double *out_x, double *sum,
                          double *comp) {
  const size_t B = IMU_ALLAN_PHASE_BLOCK;
  const __m256d vc = _mm256_set1_pd(c);
  size_t i0 = 0;
  for (; i0 + 16 * B <= n; i0 += 16 * B) {
    double *o = out_x != NULL ? out_x + i0 + 1 : NULL;
    const double *y0 = y + i0;
    __m256d acc[4];
    for (int g = 0; g < 4; ++g) {
      acc[g] = _mm256_setzero_pd();
    }
    for (size_t i = 0; i < B; i += 4) { /* o holds the locals for now */
      for (size_t g = 0; g < 4; ++g) {
        __m256d r[4];
        load_transposed(y0 + 4 * g * B + i, B, r); /* r[j] lane l: sample i + j of block 4 g + l */
        for (int j = 0; j < 4; ++j) {
          acc[g] = _mm256_add_pd(acc[g], _mm256_sub_pd(r[j], vc));
          r[j] = acc[g];
        }
        if (o != NULL) {
          store_transposed(o + 4 * g * B + i, B, r);
        }
      }
    }
    double local[16];
    for (int g = 0; g < 4; ++g) {
      _mm256_storeu_pd(local + 4 * g, acc[g]);
    }
    phase_finish_blocks(o, local, 0, 16, sum, comp);
  }
  return i0;
}

/* Pass 1 of imu_allan_phase for contiguous samples: the four sums and largest magnitudes of
 * samples i = l mod 4 (l the lane) below 4 floor(n / 4), as the scalar code. */
__attribute__((target("avx2,fma"))) static void phase_scan_avx2(const double *y, size_t n,
                                                                double s[4], double a[4]) {
  const __m256d sign = _mm256_set1_pd(-0.0);
  __m256d vs = _mm256_setzero_pd(), va = _mm256_setzero_pd();
  for (size_t i = 0; i + 4 <= n; i += 4) {
    __m256d v = _mm256_loadu_pd(y + i);
    vs = _mm256_add_pd(vs, v);
    /* max_pd(x, a) is x > a ? x : a: a NaN is skipped, as in the scalar code */
    va = _mm256_max_pd(_mm256_andnot_pd(sign, v), va);
  }
  _mm256_storeu_pd(s, vs);
  _mm256_storeu_pd(a, va);
}
#endif

/* Pass 1 of imu_allan_phase: the four sums and largest magnitudes of the samples i = l mod 4
 * below 4 floor(n / 4) (accumulator l); vector (stride 1 on an AVX2 CPU) or scalar. */
static void phase_scan(int vector, const double *y, size_t n, size_t stride, double s[4],
                       double a[4]) {
#if defined(IMU_ALLAN_HAVE_AVX2)
  if (vector) {
    phase_scan_avx2(y, n, s, a);
    return;
  }
#endif
  (void)vector;
  for (int l = 0; l < 4; ++l) {
    s[l] = a[l] = 0.0;
  }
  for (size_t i = 0; i + 4 <= n; i += 4) {
    for (size_t l = 0; l < 4; ++l) {
      double v = y[(i + l) * stride];
      s[l] += v;
      a[l] = fabs(v) > a[l] ? fabs(v) : a[l];
    }
  }
}

imu_status imu_allan_phase_mean(const double *y, size_t n, size_t stride, double *out_c) {
  if (y == NULL || out_c == NULL) {
    return IMU_ERR_NULL;
  }
  if (n < 3 || stride == 0) {
    return IMU_ERR_SIZE;
  }
  /* The mean, only to keep X small (its rounding cancels in the second difference), and the
   * largest magnitude, with four accumulators each; a NaN or inf sample makes the total
   * non-finite. */
  double s[4], a[4];
  phase_scan(stride == 1 && simd_avx2(), y, n, stride, s, a);
  size_t i = n / 4 * 4;
  for (; i < n; ++i) {
    s[0] += y[i * stride];
    a[0] = fabs(y[i * stride]) > a[0] ? fabs(y[i * stride]) : a[0];
  }
  double total = (s[0] + s[1]) + (s[2] + s[3]);
  if (!isfinite(total)) {
    for (i = 0; i < n; ++i) {
      if (!isfinite(y[i * stride])) {
        return IMU_ERR_NONFINITE;
      }
    }
    return IMU_ERR_VALUE; /* finite samples whose sum overflows */
  }
  /* A NaN compares false and is skipped here, but it already made the total non-finite. */
  if (fmax(fmax(a[0], a[1]), fmax(a[2], a[3])) > IMU_ALLAN_MAX_ABS) {
    return IMU_ERR_VALUE; /* the squared second differences could overflow */
  }
  *out_c = total / (double)n;
  return IMU_OK;
}

/* imu_allan_phase_range's pass over [i0, i1) (arguments checked), out_x NULL: the carry only. */
static void phase_range(const double *y, size_t stride, double c, size_t i0, size_t i1,
                        double carry[2], double *out_x) {
  /* The running sum of y - c. Within a block of IMU_ALLAN_PHASE_BLOCK samples it is a plain
   * running sum from the block's start (short, so its rounding stays far below one ulp of X);
   * the block totals are carried with Neumaier compensation, and X = carried + local. The
   * running sums of different blocks are independent (each starts at 0), so several blocks are
   * summed side by side (sixteen in AVX2 lanes, or four dependency chains) and their locals
   * finished in block order: the same operations on the same operands as one block at a time.
   * A range starts on a group of sixteen blocks, so any cut gives the bits of one call. */
  const double *yr = y + i0 * stride;
  double *xr = out_x != NULL ? out_x + i0 : NULL;
  size_t len = i1 - i0, k = 0;
  double sum = carry[0], comp = carry[1];
  if (i0 == 0 && out_x != NULL) {
    out_x[0] = 0.0;
  }
#if defined(IMU_ALLAN_HAVE_AVX2)
  if (stride == 1 && simd_avx2()) {
    k = phase_sixteen_blocks_avx2(yr, len, c, xr, &sum, &comp);
  }
#endif
  k = phase_four_blocks(yr, len, stride, c, xr, k, &sum, &comp);
  for (; k < len; k += IMU_ALLAN_PHASE_BLOCK) {
    size_t k1 = k + IMU_ALLAN_PHASE_BLOCK < len ? k + IMU_ALLAN_PHASE_BLOCK : len;
    double base = sum + comp, local = 0.0;
    for (size_t i = k; i < k1; ++i) {
      local += yr[i * stride] - c;
      if (xr != NULL) {
        xr[i + 1] = base + local;
      }
    }
    neumaier_add(&sum, &comp, local);
  }
  carry[0] = sum;
  carry[1] = comp;
}

/* IMU_ERR_SIZE unless [i0, i1) is a range of imu_allan_phase_range on n samples. */
static imu_status check_range(size_t n, size_t stride, size_t i0, size_t i1) {
  if (n < 3 || stride == 0 || i0 > i1 || i1 > n || i0 % IMU_ALLAN_PHASE_GROUP != 0 ||
      (i1 != n && i1 % IMU_ALLAN_PHASE_GROUP != 0)) {
    return IMU_ERR_SIZE;
  }
  return IMU_OK;
}

imu_status imu_allan_phase_range(const double *y, size_t n, size_t stride, double c, size_t i0,
                                 size_t i1, double carry[2], double *out_x) {
  if (y == NULL || carry == NULL || out_x == NULL) {
    return IMU_ERR_NULL;
  }
  imu_status st = check_range(n, stride, i0, i1);
  if (st == IMU_OK) {
    phase_range(y, stride, c, i0, i1, carry, out_x);
  }
  return st;
}

imu_status imu_allan_phase_carry(const double *y, size_t n, size_t stride, double c, size_t i0,
                                 size_t i1, double carry[2]) {
  if (y == NULL || carry == NULL) {
    return IMU_ERR_NULL;
  }
  imu_status st = check_range(n, stride, i0, i1);
  if (st == IMU_OK) {
    phase_range(y, stride, c, i0, i1, carry, NULL);
  }
  return st;
}

imu_status imu_allan_phase(const double *y, size_t n, size_t stride, double *out_x) {
  if (y == NULL || out_x == NULL) {
    return IMU_ERR_NULL;
  }
  double c, carry[2] = {0.0, 0.0};
  imu_status st = imu_allan_phase_mean(y, n, stride, &c);
  return st != IMU_OK ? st : imu_allan_phase_range(y, n, stride, c, 0, n, carry, out_x);
}

/* Sum of (c[i] - 2 b[i] + a[i])^2 for i in [0, len): sixteen partial sums (term i goes to
 * partial i mod 16, the tail after the last full group of sixteen to partial 0), combined in a
 * fixed tree, so every code path gives the same bits. Three paths: AVX2 with FMA (four registers of
 * four lanes, chosen at run time on x86-64 CPUs that have both), SSE2 (eight registers of two
 * lanes, the x86-64 baseline) and scalar (a Cortex-M, say). c - 2 b is c - (b + b) (b + b is
 * exact) or, on AVX2, one fused multiply-add (one rounding of the exact c - 2 b): the same bits,
 * one add fewer. The square and its accumulation are never fused (the library is built with
 * -ffp-contract=off), so the roundings are those of the scalar code. */
static double combine16(const double s[16]) {
  double h[8];
  for (int i = 0; i < 8; ++i) {
    h[i] = s[i] + s[i + 8];
  }
  return ((h[0] + h[1]) + (h[2] + h[3])) + ((h[4] + h[5]) + (h[6] + h[7]));
}

static double tail_sum(const double *a, const double *b, const double *c, size_t i, size_t len,
                       double s0) {
  for (; i < len; ++i) {
    double d = (c[i] - (b[i] + b[i])) + a[i];
    s0 += d * d;
  }
  return s0;
}

#if defined(IMU_ALLAN_HAVE_AVX2)
__attribute__((target("avx2,fma"))) static double sum3_avx2(const double *a, const double *b,
                                                            const double *c, size_t len) {
  const __m256d two = _mm256_set1_pd(2.0);
  __m256d v[4];
  for (int r = 0; r < 4; ++r) {
    v[r] = _mm256_setzero_pd();
  }
  size_t i = 0;
  for (; i + 16 <= len; i += 16) {
    for (int r = 0; r < 4; ++r) {
      size_t o = i + 4 * (size_t)r;
      __m256d cb = _mm256_fnmadd_pd(two, _mm256_loadu_pd(b + o), _mm256_loadu_pd(c + o));
      __m256d d = _mm256_add_pd(cb, _mm256_loadu_pd(a + o));
      v[r] = _mm256_add_pd(v[r], _mm256_mul_pd(d, d));
    }
  }
  double s[16];
  for (int r = 0; r < 4; ++r) {
    _mm256_storeu_pd(s + 4 * r, v[r]);
  }
  s[0] = tail_sum(a, b, c, i, len, s[0]);
  return combine16(s);
}

/* sum3_avx2 of four cluster sizes m[0..3] over the same k range of a = x + k, sharing the loads
 * of a (the same partial sums per cluster size, so the same bits as four sum3_avx2 calls). */
__attribute__((target("avx2,fma"))) static void sum3x4_avx2(const double *a, const size_t m[4],
                                                            size_t len, double out[4]) {
  const __m256d two = _mm256_set1_pd(2.0);
  __m256d v[4][4];
  for (int q = 0; q < 4; ++q) {
    for (int r = 0; r < 4; ++r) {
      v[q][r] = _mm256_setzero_pd();
    }
  }
  size_t i = 0;
  for (; i + 16 <= len; i += 16) {
    for (int r = 0; r < 4; ++r) {
      size_t o = i + 4 * (size_t)r;
      __m256d aa = _mm256_loadu_pd(a + o);
      for (int q = 0; q < 4; ++q) {
        const double *b = a + m[q] + o, *c = a + 2 * m[q] + o;
        __m256d d =
            _mm256_add_pd(_mm256_fnmadd_pd(two, _mm256_loadu_pd(b), _mm256_loadu_pd(c)), aa);
        v[q][r] = _mm256_add_pd(v[q][r], _mm256_mul_pd(d, d));
      }
    }
  }
  for (int q = 0; q < 4; ++q) {
    double s[16];
    for (int r = 0; r < 4; ++r) {
      _mm256_storeu_pd(s + 4 * r, v[q][r]);
    }
    s[0] = tail_sum(a, a + m[q], a + 2 * m[q], i, len, s[0]);
    out[q] = combine16(s);
  }
}

/* sum3_avx2 of two cluster sizes over the same k range, sharing the loads of a = x[k] (the same
 * partial sums per cluster size, so the same bits as two sum3_avx2 calls). */
__attribute__((target("avx2,fma"))) static void sum3x2_avx2(const double *a, const double *b1,
                                                            const double *c1, const double *b2,
                                                            const double *c2, size_t len,
                                                            double out[2]) {
  const __m256d two = _mm256_set1_pd(2.0);
  __m256d v[4], w[4];
  for (int r = 0; r < 4; ++r) {
    v[r] = _mm256_setzero_pd();
    w[r] = _mm256_setzero_pd();
  }
  size_t i = 0;
  for (; i + 16 <= len; i += 16) {
    for (int r = 0; r < 4; ++r) {
      size_t o = i + 4 * (size_t)r;
      __m256d aa = _mm256_loadu_pd(a + o);
      __m256d d = _mm256_add_pd(
          _mm256_fnmadd_pd(two, _mm256_loadu_pd(b1 + o), _mm256_loadu_pd(c1 + o)), aa);
      __m256d e = _mm256_add_pd(
          _mm256_fnmadd_pd(two, _mm256_loadu_pd(b2 + o), _mm256_loadu_pd(c2 + o)), aa);
      v[r] = _mm256_add_pd(v[r], _mm256_mul_pd(d, d));
      w[r] = _mm256_add_pd(w[r], _mm256_mul_pd(e, e));
    }
  }
  double s[16], t[16];
  for (int r = 0; r < 4; ++r) {
    _mm256_storeu_pd(s + 4 * r, v[r]);
    _mm256_storeu_pd(t + 4 * r, w[r]);
  }
  s[0] = tail_sum(a, b1, c1, i, len, s[0]);
  t[0] = tail_sum(a, b2, c2, i, len, t[0]);
  out[0] = combine16(s);
  out[1] = combine16(t);
}
#endif

static double sum3_portable(const double *a, const double *b, const double *c, size_t len) {
  double s[16];
  size_t i = 0;
#if defined(__SSE2__)
  __m128d v[8];
  for (int r = 0; r < 8; ++r) {
    v[r] = _mm_setzero_pd();
  }
  for (; i + 16 <= len; i += 16) {
    for (int r = 0; r < 8; ++r) {
      size_t o = i + 2 * (size_t)r;
      __m128d bb = _mm_loadu_pd(b + o);
      __m128d d =
          _mm_add_pd(_mm_sub_pd(_mm_loadu_pd(c + o), _mm_add_pd(bb, bb)), _mm_loadu_pd(a + o));
      v[r] = _mm_add_pd(v[r], _mm_mul_pd(d, d));
    }
  }
  for (int r = 0; r < 8; ++r) {
    _mm_storeu_pd(s + 2 * r, v[r]);
  }
#else
  for (int r = 0; r < 16; ++r) {
    s[r] = 0.0;
  }
  for (; i + 16 <= len; i += 16) {
    for (size_t r = 0; r < 16; ++r) {
      double d = (c[i + r] - (b[i + r] + b[i + r])) + a[i + r];
      s[r] += d * d;
    }
  }
#endif
  s[0] = tail_sum(a, b, c, i, len, s[0]);
  return combine16(s);
}

static double sum3(const double *a, const double *b, const double *c, size_t len) {
#if defined(IMU_ALLAN_HAVE_AVX2)
  if (simd_avx2()) {
    return sum3_avx2(a, b, c, len);
  }
#endif
  return sum3_portable(a, b, c, len);
}

/* sum3 of the four cluster sizes m[0..3] over the same k range [k0, k0 + len) of x, into out. */
static void sum3_quad(const double *x, size_t k0, size_t len, const size_t m[4], double out[4]) {
  const double *a = x + k0;
#if defined(IMU_ALLAN_HAVE_AVX2)
  if (simd_avx2()) {
    sum3x4_avx2(a, m, len, out);
    return;
  }
#endif
  for (int q = 0; q < 4; ++q) {
    out[q] = sum3(a, a + m[q], a + 2 * m[q], len);
  }
}

/* sum3 of cluster sizes m1 and m2 over the same k range [k0, k0 + len) of x, into out[2]. */
static void sum3_pair(const double *x, size_t k0, size_t len, size_t m1, size_t m2, double out[2]) {
  const double *a = x + k0;
#if defined(IMU_ALLAN_HAVE_AVX2)
  if (simd_avx2()) {
    sum3x2_avx2(a, a + m1, a + 2 * m1, a + m2, a + 2 * m2, len, out);
    return;
  }
#endif
  out[0] = sum3(a, a + m1, a + 2 * m1, len);
  out[1] = sum3(a, a + m2, a + 2 * m2, len);
}

/* Sum of (x[k + 2m] - 2 x[k + m] + x[k])^2 for k in [k0, k1). */
static double second_diff_sq_sum(const double *x, size_t k0, size_t k1, size_t m) {
  return sum3(x + k0, x + k0 + m, x + k0 + 2 * m, k1 - k0);
}

/* Check every cluster size; 0 when all are valid. */
static int check_m(size_t n, const size_t *m, size_t n_m) {
  size_t max_m = imu_allan_max_m(n);
  for (size_t j = 0; j < n_m; ++j) {
    if (m[j] == 0 || m[j] > max_m) {
      return -1;
    }
  }
  return 0;
}

static imu_status check_args(const double *x, size_t n, const size_t *m, size_t n_m,
                             const double *out_avar) {
  if (x == NULL || m == NULL || out_avar == NULL) {
    return IMU_ERR_NULL;
  }
  if (n < 3 || n_m == 0 || check_m(n, m, n_m) != 0) {
    return IMU_ERR_SIZE;
  }
  return IMU_OK;
}

/* AVAR from the compensated total of the block sums of cluster size m over `terms` terms. */
static double finish(double sum, double comp, size_t m, size_t terms) {
  double md = (double)m;
  return (sum + comp) / (2.0 * md * md * (double)terms);
}

imu_status imu_allan_from_phase(const double *x, size_t n, const size_t *m, size_t n_m,
                                double *out_avar, size_t *out_terms) {
  imu_status st = check_args(x, n, m, n_m, out_avar);
  if (st != IMU_OK) {
    return st;
  }
  for (size_t j = 0; j < n_m; ++j) {
    size_t terms = n - 2 * m[j] + 1;
    double sum = 0.0, comp = 0.0;
    for (size_t k0 = 0; k0 < terms; k0 += IMU_ALLAN_SUM_BLOCK) {
      size_t k1 = k0 + IMU_ALLAN_SUM_BLOCK < terms ? k0 + IMU_ALLAN_SUM_BLOCK : terms;
      neumaier_add(&sum, &comp, second_diff_sq_sum(x, k0, k1, m[j]));
    }
    out_avar[j] = finish(sum, comp, m[j], terms);
    if (out_terms != NULL) {
      out_terms[j] = terms;
    }
  }
  return IMU_OK;
}

/* 1 when the cluster sizes m[j + 1 .. j + count) have block [k0, k1) of m[j] too (k1 < their
 * term counts, or the same end). */
static int same_block(size_t n, const size_t *m, size_t j, size_t count, size_t k0, size_t k1) {
  for (size_t q = 1; q < count; ++q) {
    size_t terms = n - 2 * m[j + q] + 1;
    size_t end = k0 + IMU_ALLAN_SUM_BLOCK < terms ? k0 + IMU_ALLAN_SUM_BLOCK : terms;
    if (k0 >= terms || end != k1) {
      return 0;
    }
  }
  return 1;
}

imu_status imu_allan_from_phase_blocked(const double *x, size_t n, const size_t *m, size_t n_m,
                                        double *out_avar, size_t *out_terms) {
  imu_status st = check_args(x, n, m, n_m, out_avar);
  if (st != IMU_OK) {
    return st;
  }
  /* out_avar holds the running sums and out_terms (or nothing) is filled at the end; the
   * compensations live in a small stack array per chunk of cluster sizes. */
  enum { CHUNK = 64 };
  for (size_t j0 = 0; j0 < n_m; j0 += CHUNK) {
    size_t j1 = j0 + CHUNK < n_m ? j0 + CHUNK : n_m;
    double sum[CHUNK], comp[CHUNK];
    size_t max_terms = 0;
    for (size_t j = j0; j < j1; ++j) {
      sum[j - j0] = 0.0;
      comp[j - j0] = 0.0;
      size_t terms = n - 2 * m[j] + 1;
      max_terms = terms > max_terms ? terms : max_terms;
    }
    for (size_t k0 = 0; k0 < max_terms; k0 += IMU_ALLAN_SUM_BLOCK) {
      for (size_t j = j0; j < j1; ++j) {
        size_t terms = n - 2 * m[j] + 1;
        if (k0 >= terms) {
          continue;
        }
        size_t k1 = k0 + IMU_ALLAN_SUM_BLOCK < terms ? k0 + IMU_ALLAN_SUM_BLOCK : terms;
        if (j + 3 < j1 && same_block(n, m, j, 4, k0, k1)) { /* four sizes share x[k] */
          double quad[4];
          sum3_quad(x, k0, k1 - k0, m + j, quad);
          for (size_t q = 0; q < 4; ++q) {
            neumaier_add(&sum[j + q - j0], &comp[j + q - j0], quad[q]);
          }
          j += 3;
          continue;
        }
        if (j + 1 < j1 && same_block(n, m, j, 2, k0, k1)) { /* two sizes share x[k] */
          double pair[2];
          sum3_pair(x, k0, k1 - k0, m[j], m[j + 1], pair);
          neumaier_add(&sum[j - j0], &comp[j - j0], pair[0]);
          neumaier_add(&sum[j + 1 - j0], &comp[j + 1 - j0], pair[1]);
          ++j;
          continue;
        }
        neumaier_add(&sum[j - j0], &comp[j - j0], second_diff_sq_sum(x, k0, k1, m[j]));
      }
    }
    for (size_t j = j0; j < j1; ++j) {
      size_t terms = n - 2 * m[j] + 1;
      out_avar[j] = finish(sum[j - j0], comp[j - j0], m[j], terms);
      if (out_terms != NULL) {
        out_terms[j] = terms;
      }
    }
  }
  return IMU_OK;
}

imu_status imu_allan_overlapping(const double *y, size_t n, size_t stride, const size_t *m,
                                 size_t n_m, double *work, int blocked, double *out_avar,
                                 size_t *out_terms) {
  if (y == NULL || m == NULL || work == NULL || out_avar == NULL) {
    return IMU_ERR_NULL;
  }
  if (n < 3 || stride == 0 || n_m == 0 || check_m(n, m, n_m) != 0) {
    return IMU_ERR_SIZE;
  }
  imu_status st = imu_allan_phase(y, n, stride, work);
  if (st != IMU_OK) {
    return st;
  }
  if (blocked) {
    return imu_allan_from_phase_blocked(work, n, m, n_m, out_avar, out_terms);
  }
  return imu_allan_from_phase(work, n, m, n_m, out_avar, out_terms);
}

/* --- out-of-core ------------------------------------------------------------------------- */

size_t imu_allan_stream_ring_len(size_t n, size_t m_max) {
  size_t cap = 2 * m_max + IMU_ALLAN_SUM_BLOCK;
  cap = cap < n + 1 ? cap : n + 1;
  return cap + IMU_ALLAN_SUM_BLOCK;
}

imu_status imu_allan_stream_init(imu_allan_stream *st, size_t n, const size_t *m, size_t n_m,
                                 size_t ring_len, double *sum, double *comp) {
  if (st == NULL || m == NULL || sum == NULL || comp == NULL) {
    return IMU_ERR_NULL;
  }
  if (n < 3 || n_m == 0 || check_m(n, m, n_m) != 0) {
    return IMU_ERR_SIZE;
  }
  size_t m_max = 0, m_min = m[0];
  for (size_t j = 0; j < n_m; ++j) {
    m_max = m[j] > m_max ? m[j] : m_max;
    m_min = m[j] < m_min ? m[j] : m_min;
    sum[j] = 0.0;
    comp[j] = 0.0;
  }
  size_t need = imu_allan_stream_ring_len(n, m_max);
  if (ring_len < need) {
    return IMU_ERR_SIZE;
  }
  memset(st, 0, sizeof *st);
  st->n = n;
  st->n_m = n_m;
  st->m_max = m_max;
  st->cap = need - IMU_ALLAN_SUM_BLOCK;
  st->max_terms = n - 2 * m_min + 1;
  st->bad_row = n;
  return IMU_OK;
}

imu_status imu_allan_stream_mean(imu_allan_stream *st, const double *y, size_t len, size_t stride) {
  if (st == NULL || (y == NULL && len > 0)) {
    return IMU_ERR_NULL;
  }
  if (st->phase != 0) {
    return IMU_ERR_VALUE;
  }
  if (stride == 0 || len > st->n - st->seen1) {
    return IMU_ERR_SIZE;
  }
  /* imu_allan_phase's pass 1: sample i goes to accumulator i % 4 while i < 4 floor(n / 4), the
   * tail to accumulator 0. */
  size_t main_end = st->n - st->n % 4;
  for (size_t r = 0; r < len; ++r) {
    double v = y[r * stride];
    size_t i = st->seen1 + r;
    size_t q = i < main_end ? i % 4 : 0;
    st->s[q] += v;
    st->a[q] = fabs(v) > st->a[q] ? fabs(v) : st->a[q];
    if (!isfinite(v) && st->bad_row == st->n) {
      st->bad_row = i;
    }
  }
  st->seen1 += len;
  return IMU_OK;
}

static void ring_put(const imu_allan_stream *st, double *ring, size_t pos, double v) {
  ring[pos] = v;
  if (pos < IMU_ALLAN_SUM_BLOCK) {
    ring[st->cap + pos] = v; /* mirror: a window of <= B doubles never wraps */
  }
}

imu_status imu_allan_stream_begin_phase(imu_allan_stream *st, double *ring) {
  if (st == NULL || ring == NULL) {
    return IMU_ERR_NULL;
  }
  if (st->phase != 0) {
    return IMU_ERR_VALUE;
  }
  if (st->seen1 != st->n) {
    return IMU_ERR_SIZE;
  }
  double total = (st->s[0] + st->s[1]) + (st->s[2] + st->s[3]);
  if (!isfinite(total)) {
    return st->bad_row < st->n ? IMU_ERR_NONFINITE : IMU_ERR_VALUE;
  }
  if (fmax(fmax(st->a[0], st->a[1]), fmax(st->a[2], st->a[3])) > IMU_ALLAN_MAX_ABS) {
    return IMU_ERR_VALUE;
  }
  st->c = total / (double)st->n;
  ring_put(st, ring, 0, 0.0);
  st->wpos = 1 % st->cap;
  st->phase = 1;
  return IMU_OK;
}

/* Serve block [k0, k1) of every cluster size whose k range reaches it (imu_allan_from_phase's
 * blocks: the same k0, k1 and partial sums). */
static void serve_block(imu_allan_stream *st, const size_t *m, const double *ring, double *sum,
                        double *comp, size_t k1) {
  size_t k0 = st->k0, cap = st->cap;
  for (size_t j = 0; j < st->n_m; ++j) {
    size_t terms = st->n - 2 * m[j] + 1;
    if (k0 >= terms) {
      continue;
    }
    size_t kj = k1 < terms ? k1 : terms;
    const double *a = ring + k0 % cap;
    const double *b = ring + (k0 + m[j]) % cap;
    const double *c = ring + (k0 + 2 * m[j]) % cap;
    neumaier_add(&sum[j], &comp[j], sum3(a, b, c, kj - k0));
  }
  st->k0 = k1;
}

/* Serve every block whose last window X[k1 - 1 + 2 m_max] (or X[n]) has arrived; x_last is the
 * index of the newest phase point. */
static void serve_ready(imu_allan_stream *st, const size_t *m, const double *ring, double *sum,
                        double *comp, size_t x_last) {
  while (st->k0 < st->max_terms) {
    size_t k1 = st->k0 + IMU_ALLAN_SUM_BLOCK;
    k1 = k1 < st->max_terms ? k1 : st->max_terms;
    size_t need = k1 - 1 + 2 * st->m_max;
    need = need < st->n ? need : st->n;
    if (x_last < need) {
      return;
    }
    serve_block(st, m, ring, sum, comp, k1);
  }
}

imu_status imu_allan_stream_feed(imu_allan_stream *st, const size_t *m, double *ring, double *sum,
                                 double *comp, const double *y, size_t len, size_t stride,
                                 double *out_x) {
  if (st == NULL || m == NULL || ring == NULL || sum == NULL || comp == NULL ||
      (y == NULL && len > 0)) {
    return IMU_ERR_NULL;
  }
  if (st->phase != 1) {
    return IMU_ERR_VALUE;
  }
  if (stride == 0 || len > st->n - st->seen2) {
    return IMU_ERR_SIZE;
  }
  const double c = st->c;
  for (size_t r = 0; r < len; ++r) {
    size_t i = st->seen2; /* sample index; X[i + 1] is built */
    if (i % IMU_ALLAN_PHASE_BLOCK == 0) {
      st->base = st->sum + st->comp;
      st->local = 0.0;
    }
    st->local += y[r * stride] - c;
    double x = st->base + st->local;
    if (i % IMU_ALLAN_PHASE_BLOCK == IMU_ALLAN_PHASE_BLOCK - 1 || i + 1 == st->n) {
      neumaier_add(&st->sum, &st->comp, st->local);
    }
    ring_put(st, ring, st->wpos, x);
    st->wpos = st->wpos + 1 == st->cap ? 0 : st->wpos + 1;
    if (out_x != NULL) {
      out_x[r] = x;
    }
    st->seen2 = i + 1;
    serve_ready(st, m, ring, sum, comp, i + 1);
  }
  return IMU_OK;
}

imu_status imu_allan_stream_finish(imu_allan_stream *st, const size_t *m, const double *sum,
                                   const double *comp, double *out_avar, size_t *out_terms) {
  if (st == NULL || m == NULL || sum == NULL || comp == NULL || out_avar == NULL) {
    return IMU_ERR_NULL;
  }
  if (st->phase != 1 || st->seen2 != st->n || st->k0 < st->max_terms) {
    return IMU_ERR_SIZE;
  }
  for (size_t j = 0; j < st->n_m; ++j) {
    size_t terms = st->n - 2 * m[j] + 1;
    out_avar[j] = finish(sum[j], comp[j], m[j], terms);
    if (out_terms != NULL) {
      out_terms[j] = terms;
    }
  }
  st->phase = 2;
  return IMU_OK;
}

/* --- noise identification (Riley & Greenhall's lag-1 autocorrelation) ----------------------- */

/* The abscissa of point i of n: t = linspace(-1, 1, n)[i] (numpy's formula, last point exact). */
static double lin_t(size_t i, size_t n, double step) {
  /* through a signed integer: x86-64 converts int64 to double in one instruction */
  return i + 1 == n ? 1.0 : (double)(long long)i * step + -1.0;
}

/* Least-squares quadratic c0 + c1 t + c2 t^2 in t = linspace(-1, 1, n) of the n points
 * p[0..n), and the sum of its residuals (analytic: B0 - n c0 - S2 c2, as sum t = 0). The
 * moments of t are closed forms: with u_i = 2 i - (n - 1), sum u^2 = n (n^2 - 1) / 3 and
 * sum u^4 = n (n^2 - 1) (3 n^2 - 7) / 15. */
typedef struct {
  double c0, c1, c2, step, sum_r;
} quad_fit;

#if defined(IMU_ALLAN_HAVE_AVX2)
/* B0, B1, B2 = sum v, sum t v, sum t^2 v of the points w (n,) before the last, eight at a time
 * (two sets of four lanes: two dependency chains per sum); returns the first point not done
 * (the caller adds the rest in scalar code). */
__attribute__((target("avx2,fma"))) static size_t moments_avx2(const double *w, size_t n,
                                                               double step, double b[3]) {
  __m256d v[2][3];
  for (int h = 0; h < 2; ++h) {
    v[h][0] = v[h][1] = v[h][2] = _mm256_setzero_pd();
  }
  __m256d idx = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
  const __m256d four = _mm256_set1_pd(4.0), eight = _mm256_set1_pd(8.0);
  const __m256d st = _mm256_set1_pd(step), one = _mm256_set1_pd(1.0);
  size_t i = 0;
  for (; i + 9 <= n; i += 8) { /* i + 7 < n - 1: all eight before the last */
    __m256d at[2] = {idx, _mm256_add_pd(idx, four)};
    for (int h = 0; h < 2; ++h) {
      __m256d val = _mm256_loadu_pd(w + i + 4 * (size_t)h);
      __m256d t = _mm256_sub_pd(_mm256_mul_pd(at[h], st), one);
      __m256d tv = _mm256_mul_pd(t, val);
      v[h][0] = _mm256_add_pd(v[h][0], val);
      v[h][1] = _mm256_add_pd(v[h][1], tv);
      v[h][2] = _mm256_fmadd_pd(t, tv, v[h][2]);
    }
    idx = _mm256_add_pd(idx, eight);
  }
  double l[4];
  for (int k = 0; k < 3; ++k) {
    _mm256_storeu_pd(l, _mm256_add_pd(v[0][k], v[1][k]));
    b[k] = (l[0] + l[1]) + (l[2] + l[3]);
  }
  return i;
}
#endif

/* moments_avx2 on SSE2, two points at a time. */
static size_t moments_sse2(const double *w, size_t n, double step, double b[3]) {
  size_t i = 0;
#if defined(__SSE2__)
  __m128d v0 = _mm_setzero_pd(), v1 = v0, v2 = v0;
  __m128d idx = _mm_set_pd(1.0, 0.0);
  const __m128d two = _mm_set1_pd(2.0), st = _mm_set1_pd(step), one = _mm_set1_pd(1.0);
  for (; i + 3 <= n; i += 2) { /* i + 1 < n - 1: both points before the last */
    __m128d v = _mm_loadu_pd(w + i);
    __m128d t = _mm_sub_pd(_mm_mul_pd(idx, st), one);
    __m128d tv = _mm_mul_pd(t, v);
    v0 = _mm_add_pd(v0, v);
    v1 = _mm_add_pd(v1, tv);
    v2 = _mm_add_pd(v2, _mm_mul_pd(t, tv));
    idx = _mm_add_pd(idx, two);
  }
  double lanes[2];
  __m128d acc[3] = {v0, v1, v2};
  for (int k = 0; k < 3; ++k) {
    _mm_storeu_pd(lanes, acc[k]);
    b[k] = lanes[0] + lanes[1];
  }
#else
  (void)w;
  (void)n;
  (void)step;
  b[0] = b[1] = b[2] = 0.0;
#endif
  return i;
}

/* B0, B1, B2 = sum v, sum t v, sum t^2 v over the points p (n,), vectorized, the last point
 * (t = 1) and any left over in scalar code. */
static void moments(int avx2, const double *p, size_t n, double step, double b[3]) {
  size_t i;
#if defined(IMU_ALLAN_HAVE_AVX2)
  if (avx2) {
    i = moments_avx2(p, n, step, b);
  } else
#endif
  {
    (void)avx2;
    i = moments_sse2(p, n, step, b);
  }
  for (; i < n; ++i) {
    double v = p[i], t = lin_t(i, n, step);
    b[0] += v;
    b[1] += t * v;
    b[2] += t * (t * v);
  }
}

static quad_fit fit_points(int avx2, const double *p, size_t n) {
  quad_fit q;
  q.step = 2.0 / (double)(n - 1);
  double b[3];
  moments(avx2, p, n, q.step, b);
  double nd = (double)n, h = nd - 1.0;
  double S2 = nd * (nd * nd - 1.0) / (3.0 * h * h);
  double S4 = nd * (nd * nd - 1.0) * (3.0 * nd * nd - 7.0) / (15.0 * h * h * h * h);
  double det = nd * S4 - S2 * S2;
  q.c1 = b[1] / S2;
  q.c0 = (b[0] * S4 - S2 * b[2]) / det;
  q.c2 = (nd * b[2] - S2 * b[0]) / det;
  q.sum_r = (b[0] - nd * q.c0) - S2 * q.c2;
  return q;
}

/* The residual of point i of p (n,) about the fit: ((p - c0) - c1 t) - c2 t^2, t = 1 exactly at
 * the last point. Element by element with the same roundings on every path (no fused
 * multiply-add), so a residual computed twice (at a chunk's edge) is the same number. */
static double residual_at(const quad_fit *q, const double *p, size_t i, size_t n) {
  if (i + 1 == n) {
    return ((p[i] - q->c0) - q->c1) - q->c2;
  }
  double t = (double)(long long)i * q->step + -1.0;
  return ((p[i] - q->c0) - q->c1 * t) - q->c2 * (t * t);
}

#if defined(IMU_ALLAN_HAVE_AVX2)
/* residual_at of the points i in [i0, i1) (i1 < n: the last point apart) into out[i - i0], four
 * at a time; returns the first i not done. */
__attribute__((target("avx2,fma"))) static size_t
residuals_avx2(const quad_fit *q, const double *p, size_t i0, size_t i1, double *out) {
  const __m256d v0 = _mm256_set1_pd(q->c0), v1 = _mm256_set1_pd(q->c1);
  const __m256d v2 = _mm256_set1_pd(q->c2), st = _mm256_set1_pd(q->step);
  const __m256d one = _mm256_set1_pd(1.0), four = _mm256_set1_pd(4.0);
  double i0d = (double)(long long)i0;
  __m256d idx = _mm256_set_pd(i0d + 3.0, i0d + 2.0, i0d + 1.0, i0d);
  size_t i = i0;
  for (; i + 4 <= i1; i += 4) {
    __m256d t = _mm256_sub_pd(_mm256_mul_pd(idx, st), one);
    __m256d r = _mm256_sub_pd(_mm256_loadu_pd(p + i), v0);
    r = _mm256_sub_pd(r, _mm256_mul_pd(v1, t));
    r = _mm256_sub_pd(r, _mm256_mul_pd(v2, _mm256_mul_pd(t, t)));
    _mm256_storeu_pd(out + (i - i0), r);
    idx = _mm256_add_pd(idx, four);
  }
  return i;
}
#endif

/* residuals_avx2 on SSE2, two points at a time. */
static size_t residuals_sse2(const quad_fit *q, const double *p, size_t i0, size_t i1,
                             double *out) {
  size_t i = i0;
#if defined(__SSE2__)
  const __m128d v0 = _mm_set1_pd(q->c0), v1 = _mm_set1_pd(q->c1), v2 = _mm_set1_pd(q->c2);
  const __m128d st = _mm_set1_pd(q->step), one = _mm_set1_pd(1.0), two = _mm_set1_pd(2.0);
  double i0d = (double)(long long)i0;
  __m128d idx = _mm_set_pd(i0d + 1.0, i0d);
  for (; i + 2 <= i1; i += 2) {
    __m128d t = _mm_sub_pd(_mm_mul_pd(idx, st), one);
    __m128d r = _mm_sub_pd(_mm_sub_pd(_mm_sub_pd(_mm_loadu_pd(p + i), v0), _mm_mul_pd(v1, t)),
                           _mm_mul_pd(v2, _mm_mul_pd(t, t)));
    _mm_storeu_pd(out + (i - i0), r);
    idx = _mm_add_pd(idx, two);
  }
#else
  (void)q;
  (void)p;
  (void)i1;
  (void)out;
#endif
  return i;
}

/* The residuals of the points i in [i0, i1) of p (n,) into out[i - i0]. */
static void residuals_into(int avx2, const quad_fit *q, const double *p, size_t i0, size_t i1,
                           size_t n, double *out) {
  size_t vec_end = i1 < n ? i1 : n - 1; /* the last point (t = 1 exactly) in scalar code */
  size_t i;
#if defined(IMU_ALLAN_HAVE_AVX2)
  if (avx2) {
    i = residuals_avx2(q, p, i0, vec_end, out);
  } else
#endif
  {
    (void)avx2;
    i = residuals_sse2(q, p, i0, vec_end, out);
  }
  for (; i < i1; ++i) {
    out[i - i0] = residual_at(q, p, i, n);
  }
}

/* The plain (uncentred) sums of the lag-1 autocorrelations of the residuals r (n,), of their
 * first differences e_i = r_i - r_{i-1} and of their second differences f_i = e_i - e_{i-1}:
 * zz[d] the sum of squares, z1[d] the sum of lag-1 products, every term at its later index i. */
typedef struct {
  double zz[3], z1[3];
} acf_sums;

/* The terms of acf_sums at the later indices i in [i0, n) of r (i0 >= 3). */
static void stencil_scalar(const double *r, size_t i0, size_t n, acf_sums *acc) {
  for (size_t i = i0; i < n; ++i) {
    double e = r[i] - r[i - 1], ep = r[i - 1] - r[i - 2], epp = r[i - 2] - r[i - 3];
    double f = e - ep, fp = ep - epp;
    acc->zz[0] += r[i] * r[i];
    acc->z1[0] += r[i] * r[i - 1];
    acc->zz[1] += e * e;
    acc->z1[1] += e * ep;
    acc->zz[2] += f * f;
    acc->z1[2] += f * fp;
  }
}

#if defined(__SSE2__)
/* Add the lanes of six accumulators (zz0, z10, zz1, z11, zz2, z12) of `width` lanes each. */
static void add_lanes(const double *lanes, int width, acf_sums *acc) {
  for (int k = 0; k < 6; ++k) {
    double sum = 0.0;
    for (int l = 0; l < width; ++l) {
      sum += lanes[k * width + l];
    }
    if (k % 2 == 0) {
      acc->zz[k / 2] += sum;
    } else {
      acc->z1[k / 2] += sum;
    }
  }
}
#endif

#if defined(IMU_ALLAN_HAVE_AVX2)
/* The terms of stencil_scalar at the indices i = 3, 7, ... < len of r (len - 3 a multiple of
 * four), four lanes at a time with fused multiply-adds, into the six accumulators of four lanes
 * each held in lanes (24,) (carried from one chunk of residuals to the next). */
__attribute__((target("avx2,fma"))) static void stencil_avx2(const double *r, size_t len,
                                                             double lanes[24]) {
  __m256d v[6];
  for (int k = 0; k < 6; ++k) {
    v[k] = _mm256_loadu_pd(lanes + 4 * k);
  }
  for (size_t i = 3; i + 4 <= len; i += 4) {
    __m256d r0 = _mm256_loadu_pd(r + i), r1 = _mm256_loadu_pd(r + i - 1);
    __m256d r2 = _mm256_loadu_pd(r + i - 2), r3 = _mm256_loadu_pd(r + i - 3);
    __m256d e = _mm256_sub_pd(r0, r1), ep = _mm256_sub_pd(r1, r2), epp = _mm256_sub_pd(r2, r3);
    __m256d f = _mm256_sub_pd(e, ep), fp = _mm256_sub_pd(ep, epp);
    v[0] = _mm256_fmadd_pd(r0, r0, v[0]);
    v[1] = _mm256_fmadd_pd(r0, r1, v[1]);
    v[2] = _mm256_fmadd_pd(e, e, v[2]);
    v[3] = _mm256_fmadd_pd(e, ep, v[3]);
    v[4] = _mm256_fmadd_pd(f, f, v[4]);
    v[5] = _mm256_fmadd_pd(f, fp, v[5]);
  }
  for (int k = 0; k < 6; ++k) {
    _mm256_storeu_pd(lanes + 4 * k, v[k]);
  }
}
#endif

/* stencil_avx2 on SSE2: two lanes at a time (len - 3 a multiple of two), lanes (12,). */
static void stencil_sse2(const double *r, size_t len, double lanes[12]) {
#if defined(__SSE2__)
  __m128d v[6];
  for (int k = 0; k < 6; ++k) {
    v[k] = _mm_loadu_pd(lanes + 2 * k);
  }
  for (size_t i = 3; i + 2 <= len; i += 2) {
    __m128d r0 = _mm_loadu_pd(r + i), r1 = _mm_loadu_pd(r + i - 1);
    __m128d r2 = _mm_loadu_pd(r + i - 2), r3 = _mm_loadu_pd(r + i - 3);
    __m128d e = _mm_sub_pd(r0, r1), ep = _mm_sub_pd(r1, r2), epp = _mm_sub_pd(r2, r3);
    __m128d f = _mm_sub_pd(e, ep), fp = _mm_sub_pd(ep, epp);
    v[0] = _mm_add_pd(v[0], _mm_mul_pd(r0, r0));
    v[1] = _mm_add_pd(v[1], _mm_mul_pd(r0, r1));
    v[2] = _mm_add_pd(v[2], _mm_mul_pd(e, e));
    v[3] = _mm_add_pd(v[3], _mm_mul_pd(e, ep));
    v[4] = _mm_add_pd(v[4], _mm_mul_pd(f, f));
    v[5] = _mm_add_pd(v[5], _mm_mul_pd(f, fp));
  }
  for (int k = 0; k < 6; ++k) {
    _mm_storeu_pd(lanes + 2 * k, v[k]);
  }
#else
  (void)r;
  (void)len;
  (void)lanes;
#endif
}

/* Lanes of the stencil's vector path: 4 (AVX2), 2 (SSE2) or 1 (scalar: no lanes). */
static int stencil_width(int avx2) {
#if defined(__SSE2__)
  return avx2 ? 4 : 2;
#else
  (void)avx2;
  return 1;
#endif
}

/* Lag-1 autocorrelation of a sequence z_0..z_{L-1} about its mean mu = total / L, from its
 * plain sums zz = sum z^2 and z1 = sum_{i>=1} z_i z_{i-1} and its ends:
 *   sum (z_i - mu)^2 = zz - L mu^2,
 *   sum (z_i - mu)(z_{i-1} - mu) = z1 - (L + 1) mu^2 + mu (z_0 + z_{L-1}).
 * The mean of a detrended residual or of its differences is tiny beside its spread (the
 * quadratic fit removed the offset and the drift), so the corrections cost no accuracy. */
static double lag1_about_mean(double zz, double z1, double total, double first, double last,
                              size_t len) {
  double L = (double)len, mu = total / L;
  double den = zz - L * mu * mu;
  double num = (z1 - (L + 1.0) * mu * mu) + mu * (first + last);
  return den > 0.0 ? num / den : 0.0;
}

/* Residuals per chunk of the stencil: computed into a stack buffer and summed while in L1, so
 * the points are read twice in all (moments, residuals), never written. 8 (NOISE_CHUNK + 3)
 * bytes of stack (see allan.h); any multiple of four gives the same bits. */
#ifndef IMU_ALLAN_NOISE_CHUNK
#define IMU_ALLAN_NOISE_CHUNK 256
#endif
#if IMU_ALLAN_NOISE_CHUNK < 4 || IMU_ALLAN_NOISE_CHUNK % 4 != 0
#error "IMU_ALLAN_NOISE_CHUNK must be a positive multiple of 4"
#endif
#define NOISE_CHUNK ((size_t)IMU_ALLAN_NOISE_CHUNK)

/* The acf_sums terms at the later indices i in [3, n) of the residuals of p (n,), chunk by
 * chunk: the vector path over [3, v_end) (its lanes carried across chunks, added at the end),
 * the scalar code after it: the same terms in the same order as one pass over all residuals. */
static void stencil_chunks(int avx2, const quad_fit *q, const double *p, size_t n, acf_sums *acc) {
  double buf[NOISE_CHUNK + 3];
  double lanes[24] = {0.0};
  const int width = stencil_width(avx2);
  const size_t v_end = 3 + (n - 3) / (size_t)width * (size_t)width;
  for (size_t s = 3; s < v_end; s += NOISE_CHUNK) {
    size_t e = s + NOISE_CHUNK < v_end ? s + NOISE_CHUNK : v_end;
    residuals_into(avx2, q, p, s - 3, e, n, buf); /* r[s - 3 .. e) */
    if (width == 1) {
      stencil_scalar(buf, 3, e - s + 3, acc);
    }
#if defined(IMU_ALLAN_HAVE_AVX2)
    else if (width == 4) {
      stencil_avx2(buf, e - s + 3, lanes);
    }
#endif
    else {
      stencil_sse2(buf, e - s + 3, lanes);
    }
  }
#if defined(__SSE2__)
  if (width > 1) {
    add_lanes(lanes, width, acc);
  }
#endif
  if (v_end < n) {
    residuals_into(avx2, q, p, v_end - 3, n, n, buf);
    stencil_scalar(buf, 3, n - v_end + 3, acc);
  }
}

/* Lag-1 autocorrelations r1[d] of the residuals r of p (n,) about the fit (d = 0), of their
 * first (d = 1) and second (d = 2) differences (plain sums, centred afterwards: the totals are
 * the fit's residual sum and the telescoped sums of the differences). n >= 4. */
static void lag1_all(int avx2, const quad_fit *q, const double *p, size_t n, double r1[3]) {
  double r0 = residual_at(q, p, 0, n), r1_ = residual_at(q, p, 1, n);
  double r2 = residual_at(q, p, 2, n);
  double last = residual_at(q, p, n - 1, n), prev = residual_at(q, p, n - 2, n);
  double prev2 = residual_at(q, p, n - 3, n);
  acf_sums acc = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
  /* the terms with later index 0, 1, 2 */
  double e1 = r1_ - r0, e2 = r2 - r1_;
  acc.zz[0] = (r0 * r0 + r1_ * r1_) + r2 * r2;
  acc.z1[0] = r1_ * r0 + r2 * r1_;
  acc.zz[1] = e1 * e1 + e2 * e2;
  acc.z1[1] = e2 * e1;
  acc.zz[2] = (e2 - e1) * (e2 - e1);
  stencil_chunks(avx2, q, p, n, &acc);
  double e_first = e1, e_last = last - prev, e_prev = prev - prev2;
  r1[0] = lag1_about_mean(acc.zz[0], acc.z1[0], q->sum_r, r0, last, n);
  r1[1] = lag1_about_mean(acc.zz[1], acc.z1[1], last - r0, e_first, e_last, n - 1);
  r1[2] = lag1_about_mean(acc.zz[2], acc.z1[2], e_last - e_first, e2 - e1, e_last - e_prev, n - 2);
}

/* Points of the phase decimated by m that the identification uses: min(ceil(n_x / m), max). */
static size_t decimated_count(size_t n_x, size_t m, size_t max_points) {
  size_t count = n_x / m + (n_x % m != 0);
  return count < max_points ? count : max_points;
}

/* v rounded to the nearest integer, ties to even (Python's round; nearbyint is not on every
 * bare-metal libm). */
static double round_half_even(double v) {
  double f = floor(v), frac = v - f;
  if (frac != 0.5) {
    return frac > 0.5 ? f + 1.0 : f;
  }
  return f * 0.5 == floor(f * 0.5) ? f : f + 1.0;
}

/* alpha of the n points x[0], x[m], ... (gathered into w (n,) unless m == 1: then read in place):
 * Riley's rule on the lag-1 autocorrelations of the detrended points and their differences, the
 * first d with rho = r1 / (1 + r1) < 0.25 (or d = dmax) deciding. */
static int alpha_of(const double *x, size_t m, size_t n, double *w, int dmax) {
  const int avx2 = simd_avx2();
  const double *p = x;
  if (m != 1) {
    for (size_t i = 0; i < n; ++i) {
      w[i] = x[i * m];
    }
    p = w;
  }
  quad_fit q = fit_points(avx2, p, n);
  double r1[3];
  lag1_all(avx2, &q, p, n, r1);
  int dlim = dmax < 2 ? dmax : 2;
  for (int d = 0;; ++d) {
    if (!(r1[d] > -1.0)) {
      return 2; /* rho = -inf: the most negative correlation, clipped */
    }
    double rho = r1[d] / (1.0 + r1[d]);
    if (rho < 0.25 || d >= dlim) {
      double alpha = -round_half_even(2.0 * rho) - 2.0 * (double)d + 2.0;
      return alpha < -2.0 ? -2 : (alpha > 2.0 ? 2 : (int)alpha);
    }
  }
}

imu_status imu_allan_noise_id(const double *x, size_t n_x, size_t m, size_t max_points,
                              size_t min_points, int dmax, double *work, int *out_alpha) {
  if (x == NULL || work == NULL || out_alpha == NULL) {
    return IMU_ERR_NULL;
  }
  if (m == 0 || min_points < 3 || max_points < min_points || dmax < 0) {
    return IMU_ERR_SIZE;
  }
  size_t count = decimated_count(n_x, m, max_points);
  if (count < min_points) {
    *out_alpha = IMU_ALLAN_ALPHA_NONE;
    return IMU_OK;
  }
  *out_alpha = alpha_of(x, m, count, work, dmax);
  return IMU_OK;
}

/* Phase points per sweep chunk of imu_allan_noise_id_all: 64 KiB, resident in L2 while every
 * tau of a group takes its points from it. */
#define NOISE_SWEEP 8192u

/* Decimated points of cluster size m that imu_allan_noise_id_all keeps in work: none below
 * min_points (not identified) or at m = 1 (the phase itself is the points, read in place). */
static size_t stored_count(size_t n_x, size_t m, size_t max_points, size_t min_points) {
  size_t c = decimated_count(n_x, m, max_points);
  return c < min_points || m == 1 ? 0 : c;
}

/* One sweep over x in chunks of NOISE_SWEEP points: every tau j of [j0, j1) takes its points
 * x[i m] (i from next[j], below stored_count) inside the chunk, into its place in work. */
static void gather_sweep(const double *x, size_t n_x, const size_t *m, size_t j0, size_t j1,
                         size_t max_points, size_t min_points, size_t hi, double *work,
                         size_t *next) {
  for (size_t p0 = 0; p0 <= hi; p0 += NOISE_SWEEP) {
    size_t p1 = p0 + NOISE_SWEEP;
    double *w = work;
    for (size_t j = j0; j < j1; ++j) {
      size_t c = stored_count(n_x, m[j], max_points, min_points);
      size_t i = next[j], mj = m[j];
      size_t end = p1 / mj + (p1 % mj != 0); /* points with i m < p1 */
      end = end < c ? end : c;
      for (; i < end; ++i) {
        w[i] = x[i * mj];
      }
      next[j] = i;
      w += c;
    }
  }
}

imu_status imu_allan_noise_id_all(const double *x, size_t n_x, const size_t *m, size_t n_m,
                                  size_t max_points, size_t min_points, int dmax, double *work,
                                  size_t work_len, size_t *next, int *out_alpha) {
  if (x == NULL || m == NULL || work == NULL || next == NULL || out_alpha == NULL) {
    return IMU_ERR_NULL;
  }
  if (min_points < 3 || max_points < min_points || dmax < 0 || work_len < max_points) {
    return IMU_ERR_SIZE;
  }
  for (size_t j = 0; j < n_m; ++j) {
    if (m[j] == 0) {
      return IMU_ERR_SIZE;
    }
  }
  size_t j0 = 0;
  while (j0 < n_m) {
    /* a group of taus whose points fit in work together */
    size_t j1 = j0, used = 0, hi = 0;
    while (j1 < n_m) {
      size_t c = stored_count(n_x, m[j1], max_points, min_points);
      if (used + c > work_len) {
        break;
      }
      next[j1] = 0;
      used += c;
      hi = c > 0 && (c - 1) * m[j1] > hi ? (c - 1) * m[j1] : hi;
      ++j1;
    }
    gather_sweep(x, n_x, m, j0, j1, max_points, min_points, hi, work, next);
    double *w = work;
    for (size_t j = j0; j < j1; ++j) {
      size_t c = decimated_count(n_x, m[j], max_points);
      if (c < min_points) {
        out_alpha[j] = IMU_ALLAN_ALPHA_NONE;
      } else if (m[j] == 1) {
        out_alpha[j] = alpha_of(x, 1, c, work, dmax);
      } else {
        out_alpha[j] = alpha_of(w, 1, c, w, dmax);
        w += c;
      }
    }
    j0 = j1;
  }
  return IMU_OK;
}

/* --- equivalent degrees of freedom (Greenhall & Riley 2003, d = 2) ------------------------- */

#define EDF_J_MAX 100.0

/* log |t|, and 0 at t = 0 (where t^k log |t| -> 0); only the odd alphas need it. */
static double log_or_zero(double at) { return at > 0.0 ? log(at) : 0.0; }

/* Eq. (7): the generalized autocovariance kernel of the phase for exponent alpha. */
static double edf_sw(double t, int alpha) {
  double at = fabs(t);
  switch (alpha) {
  case 2:
    return -at;
  case 1:
    return t * t * log_or_zero(at);
  case 0:
    return pow(at, 3.0);
  case -1:
    return pow(t, 4.0) * log_or_zero(at);
  case -2:
    return pow(at, 5.0);
  case -3:
    return pow(t, 6.0) * log_or_zero(at);
  default: /* -4 */
    return pow(at, 7.0);
  }
}

/* Eq. (8): sw filtered by the rate-averaging filter of length 1/f (f = inf: the limit). */
static double edf_sx(double t, double f, int alpha) {
  if (isinf(f)) {
    return edf_sw(t, alpha + 2);
  }
  return f * f * (2.0 * edf_sw(t, alpha) - edf_sw(t - 1.0 / f, alpha) - edf_sw(t + 1.0 / f, alpha));
}

/* Eq. (9) for the second difference. */
static double edf_sz(double t, double f, int alpha) {
  return 6.0 * edf_sx(t, f, alpha) - 4.0 * edf_sx(t - 1.0, f, alpha) -
         4.0 * edf_sx(t + 1.0, f, alpha) + edf_sx(t - 2.0, f, alpha) + edf_sx(t + 2.0, f, alpha);
}

/* Eq. (10): sz(0)^2 + (1 - J/M) sz(J/S)^2 + 2 sum_{j=1}^{J-1} (1 - j/M) sz(j/S)^2.
 * For white phase noise (alpha = 2, sw(t) = -|t|) filtered at f = S, sx(t) vanishes unless
 * |t| < 1/f, so sz(j/S) vanishes unless j is a multiple of S: the sum takes only those terms
 * (the others are rounding residue, each some 1e-24 of the total): at most three terms where
 * the plain loop took up to 3 m (10 ms a tau at m = 50,000). */
static double edf_basic_sum(double jj, double mm, double s, double f, int alpha) {
  double z0 = edf_sz(0.0, f, alpha);
  double zj = edf_sz(jj / s, f, alpha);
  double third = 0.0;
  double step = alpha == 2 && f == s && s >= 1.0 && s == floor(s) ? s : 1.0;
  for (double j = step; j < floor(jj); j += step) {
    double z = edf_sz(j / s, f, alpha);
    third += 2.0 * (1.0 - j / mm) * (z * z);
  }
  return z0 * z0 + (1.0 - jj / mm) * (zj * zj) + third;
}

/* Largest table of edf_table_sum: J + 4 S + 3 values of sw (J <= J_max = 100, S <= 33: 234), 8
 * bytes each on the stack (see allan.h); a smaller table leaves the longer of those taus to the
 * direct sum. */
#ifndef IMU_ALLAN_EDF_TABLE
#define IMU_ALLAN_EDF_TABLE 256
#endif
#define EDF_TABLE_MAX IMU_ALLAN_EDF_TABLE

/* edf_basic_sum for f = s = S an integer (the overlapping variance with J <= J_max): every
 * argument of sw in sz(j / S) (j / S + i and j / S + i +- 1 / f, i = -2..2) is k / S for an
 * integer k, so sw is evaluated once per k into a table (J + 4 S + 3 values) instead of 15 times
 * per term (the edf of the dense grid's short taus: 7x fewer sw calls). The arguments k / S are
 * rounded once where the direct sum rounds j / S + i +- 1 / f two or three times: the edf moves by
 * up to ~2e-13 of itself. Returns 0 (table too small: use edf_basic_sum) or 1, with the sum in
 * *sum and sz(0) in *z0. */
static int edf_table_sum(double jj, double mm, size_t S, int alpha, double *sum, double *z0) {
  const long jn = (long)jj, lo = 2 * (long)S + 1, s = (long)S;
  const long len = jn + 2 * lo + 1; /* k = -lo .. jn + lo */
  if (len > EDF_TABLE_MAX) {
    return 0;
  }
  double sw[EDF_TABLE_MAX];
  for (long k = 0; k < len; ++k) {
    sw[k] = edf_sw((double)(k - lo) / (double)S, alpha);
  }
  const double f2 = (double)S * (double)S;
  /* sx at (k - lo) / S; sz at j / S from sx at j / S + i, i = -2..2: table index j + lo + i s */
#define EDF_SX(k) (f2 * (2.0 * sw[k] - sw[(k)-1] - sw[(k) + 1]))
#define EDF_SZ(j)                                                                                  \
  (6.0 * EDF_SX((j) + lo) - 4.0 * EDF_SX((j) + lo - s) - 4.0 * EDF_SX((j) + lo + s) +              \
   EDF_SX((j) + lo - 2 * s) + EDF_SX((j) + lo + 2 * s))
  double zero = EDF_SZ(0), zj = EDF_SZ(jn), third = 0.0;
  for (long j = 1; j < jn; ++j) {
    double z = EDF_SZ(j);
    third += 2.0 * (1.0 - (double)j / mm) * (z * z);
  }
#undef EDF_SZ
#undef EDF_SX
  *sum = zero * zero + (1.0 - jj / mm) * (zj * zj) + third;
  *z0 = zero;
  return 1;
}

/* edf_basic_sum / (sz(0)^2 M): by the table when f = s is a whole number, directly otherwise
 * (and for white PM, alpha = 2, whose direct sum takes only the multiples of S: cheaper). */
static double edf_basic_ratio(double jj, double mm, double s, double f, int alpha) {
  double sum, z0;
  if (alpha != 2 && f == s && s >= 1.0 && s == floor(s) && jj == floor(jj) &&
      edf_table_sum(jj, mm, (size_t)s, alpha, &sum, &z0)) {
    return sum / (z0 * z0 * mm);
  }
  z0 = edf_sz(0.0, f, alpha);
  return edf_basic_sum(jj, mm, s, f, alpha) / (z0 * z0 * mm);
}

double imu_allan_edf(int alpha, size_t m, size_t n_phase, int overlapping) {
  /* Table 2 of Greenhall & Riley (d = 2) for alpha = 2..-2, and table 3 (alpha = 1). */
  static const double a0_tab[5] = {35.0 / 18.0, 790.0, 2.0 / 3.0, 0.852, 1.079};
  static const double a1_tab[5] = {1.0, 410.0, 1.0 / 3.0, 0.375, 0.368};
  const double b0 = 15.23, b1 = 12.0, d = 2.0;
  if (alpha < -2 || alpha > 2 || m == 0) {
    return NAN;
  }
  double md = (double)m, f = md, s = overlapping ? md : 1.0;
  double big_l = md / f + md * d;
  double big_m = 1.0 + floor(s * ((double)n_phase - big_l) / md);
  double jj = fmin(big_m, (d + 1.0) * s);
  double r = big_m / s;
  double inv;
  if (alpha <= 0) {
    if (jj <= EDF_J_MAX) {
      double mp = md * (d + 1.0) <= EDF_J_MAX ? md : INFINITY;
      inv = edf_basic_ratio(jj, big_m, s, mp, alpha);
    } else if (r > d + 1.0) {
      inv = (a0_tab[2 - alpha] - a1_tab[2 - alpha] / r) / r;
    } else {
      inv = edf_basic_ratio(EDF_J_MAX, EDF_J_MAX, EDF_J_MAX / r, INFINITY, alpha);
    }
    return 1.0 / inv;
  }
  if (alpha == 1 || ceil(r) <= d) {
    /* alpha = 2 with K = ceil(r) <= d: the direct sum whatever J (the J > J_max forms below hold
     * for alpha = 1 only), as core/allan.py's edf_greenhall */
    if (jj <= EDF_J_MAX || alpha == 2) {
      inv = edf_basic_ratio(jj, big_m, s, md, alpha);
    } else if (alpha == 1 && r > d + 1.0) {
      double b = b0 + b1 * log(md);
      inv = (a0_tab[1] - a1_tab[1] / r) / (b * b * r);
    } else {
      double mp = EDF_J_MAX / r;
      double b = b0 + b1 * log(md);
      inv = edf_basic_sum(EDF_J_MAX, EDF_J_MAX, mp, mp, 1) / (b * b * EDF_J_MAX);
    }
    return 1.0 / inv;
  }
  /* alpha = 2, K > d: a0 = C(8, 4) / C(4, 2)^2 */
  return 1.0 / ((70.0 / 36.0 - (d / 2.0) / r) / big_m);
}
