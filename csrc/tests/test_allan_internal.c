/* White-box tests of src/allan.c's static helpers (the file is included, not linked): the
 * noise identification's lag-1 autocorrelations, computed chunk by chunk of NOISE_CHUNK
 * residuals (lag1_all), against a plain two-pass oracle in long double over every residual at
 * once. An edge of a chunk that loses, repeats or misplaces one term moves r1 by ~1 / n, far
 * beyond the 1e-9 allowed; sizes around one, two and many chunks, and both vector widths'
 * remainders. Built twice by scripts/test: with the AVX2 paths and without them (SSE2). */
#include "../src/allan.c"

#include <stdint.h>
#include <stdio.h>

static int passed = 0, failed = 0;

static void check(int ok, const char *what, size_t n) {
  if (ok) {
    passed++;
  } else {
    failed++;
    printf("FAIL: %s (n = %zu)\n", what, n);
  }
}

static uint64_t lcg = 99u;

static double gauss(void) {
  double u[2];
  for (int k = 0; k < 2; ++k) {
    lcg = lcg * 6364136223846793005ULL + 1442695040888963407ULL;
    u[k] = ((double)(lcg >> 11) + 0.5) / 9007199254740992.0;
  }
  return sqrt(-2.0 * log(u[0])) * cos(6.283185307179586 * u[1]);
}

#define NMAX 6000
static long double res[NMAX];
static double pts[NMAX];

/* Lag-1 autocorrelation about the mean of z (len,), two passes in long double. */
static double lag1_oracle(const long double *z, size_t len) {
  long double mu = 0.0L, num = 0.0L, den = 0.0L;
  for (size_t i = 0; i < len; ++i) {
    mu += z[i];
  }
  mu /= (long double)len;
  for (size_t i = 0; i < len; ++i) {
    den += (z[i] - mu) * (z[i] - mu);
    if (i > 0) {
      num += (z[i] - mu) * (z[i - 1] - mu);
    }
  }
  return (double)(num / den);
}

/* r1[d] of the residuals (d = 0) and their first and second differences, by the oracle. */
static void oracle_r1(const quad_fit *q, const double *p, size_t n, double r1[3]) {
  for (size_t i = 0; i < n; ++i) {
    res[i] = residual_at(q, p, i, n);
  }
  for (int d = 0; d < 3; ++d) {
    r1[d] = lag1_oracle(res, n - (size_t)d);
    for (size_t i = 0; i + 1 < n - (size_t)d; ++i) { /* difference in place */
      res[i] = res[i + 1] - res[i];
    }
  }
}

static void test_lag1_chunks(void) {
  const size_t sizes[] = {30,  31,  32,  33,  34,  35,  36,  255, 256, 257,  258,  259,
                          260, 261, 262, 263, 511, 512, 513, 514, 515, 1000, 4099, NMAX};
  const int avx2 = simd_avx2();
  for (size_t s = 0; s < sizeof sizes / sizeof sizes[0]; ++s) {
    size_t n = sizes[s];
    /* a random walk (white FM's phase) on a quadratic trend, plus white phase noise */
    double walk = 0.0;
    for (size_t i = 0; i < n; ++i) {
      double t = (double)i / (double)n;
      walk += gauss();
      pts[i] = 50.0 + 3.0 * t - 20.0 * t * t + walk + 0.5 * gauss();
    }
    quad_fit q = fit_points(avx2, pts, n);
    double got[3], want[3];
    lag1_all(avx2, &q, pts, n, got);
    oracle_r1(&q, pts, n, want);
    for (int d = 0; d < 3; ++d) {
      check(fabs(got[d] - want[d]) < 1e-9, "lag-1 ACF chunk by chunk = one pass", n);
    }
  }
}

int main(void) {
  test_lag1_chunks();
  printf("test_allan_internal: %d passed, %d failed\n", passed, failed);
  return failed == 0 ? 0 : 1;
}
