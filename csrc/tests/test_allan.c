/* Tests of the overlapping Allan variance (include/imucore/allan.h): published values (NIST SP
 * 1065 NBS14 sets), a closed form (linear drift), invariants (offset, stride, blocked variant),
 * the status codes, and the noise type of power laws made here. Built twice by scripts/test:
 * with the AVX2 paths and (IMU_PORTABLE, under the sanitizers) without them. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "imucore/allan.h"

static int passed = 0, failed = 0;

static void check(int ok, const char *what) {
  if (ok) {
    passed++;
  } else {
    failed++;
    printf("FAIL: %s\n", what);
  }
}

static int rel_close(double a, double b, double rtol) { return fabs(a - b) <= rtol * fabs(b); }

#define N1000 1000
#define NBIG 200000

static double work[NBIG + 1];
static double ybig[NBIG * 3];

/* NBS14 1000-point set (NIST SP 1065 section 12.3): n0 = 1234567890,
 * n[i+1] = 16807 n[i] mod 2147483647, y = n / 2147483647. */
static void nbs14_1000(double *y) {
  uint64_t v = 1234567890u;
  for (int i = 0; i < N1000; ++i) {
    y[i] = (double)v / 2147483647.0;
    v = (16807u * v) % 2147483647u;
  }
}

static void test_nbs14_9(void) {
  /* NIST SP 1065 Table 31: OADEV at tau 1, 2 = 91.22945, 85.95287. */
  const double y[9] = {892, 809, 823, 798, 671, 644, 883, 903, 677};
  const size_t m[2] = {1, 2};
  double avar[2];
  size_t terms[2];
  double x[10];
  check(imu_allan_overlapping(y, 9, 1, m, 2, x, 0, avar, terms) == IMU_OK, "nbs14-9 ok");
  check(rel_close(sqrt(avar[0]), 91.22945, 1e-7), "nbs14-9 oadev tau 1");
  check(rel_close(sqrt(avar[1]), 85.95287, 1e-7), "nbs14-9 oadev tau 2");
  check(terms[0] == 8 && terms[1] == 6, "nbs14-9 terms");
}

static void test_nbs14_1000(void) {
  /* NIST SP 1065 Table 32: OADEV at tau 1, 10, 100 = 2.922319e-01, 9.159953e-02, 3.241343e-02 */
  double y[N1000];
  const size_t m[3] = {1, 10, 100};
  const double ref[3] = {2.922319e-01, 9.159953e-02, 3.241343e-02};
  double avar[3], avar_b[3];
  nbs14_1000(y);
  check(imu_allan_overlapping(y, N1000, 1, m, 3, work, 0, avar, NULL) == IMU_OK, "nbs14 ok");
  check(imu_allan_overlapping(y, N1000, 1, m, 3, work, 1, avar_b, NULL) == IMU_OK, "nbs14 ok b");
  for (int j = 0; j < 3; ++j) {
    check(rel_close(sqrt(avar[j]), ref[j], 2e-6), "nbs14-1000 oadev");
    check(avar[j] == avar_b[j], "nbs14-1000 blocked identical");
  }
}

/* Deterministic pseudo-random samples (xorshift64*, uniform in [-0.5, 0.5)). */
static double uniform(uint64_t *s) {
  *s ^= *s >> 12;
  *s ^= *s << 25;
  *s ^= *s >> 27;
  return (double)((*s * 2685821657736338717ull) >> 11) / 9007199254740992.0 - 0.5;
}

static void test_invariants(void) {
  uint64_t s = 42;
  for (size_t i = 0; i < (size_t)NBIG * 3; ++i) {
    ybig[i] = uniform(&s) + (i % 3 == 1 ? 9.81 : 0.0);
  }
  size_t m[40];
  size_t n_m = 0;
  for (size_t v = 1; v <= imu_allan_max_m(NBIG); v *= 2) {
    m[n_m++] = v;
  }
  for (size_t v = 3; v <= imu_allan_max_m(NBIG) && n_m < 40; v *= 3) {
    m[n_m++] = v;
  }
  m[n_m++] = imu_allan_max_m(NBIG);
  double a_col[40], a_blk[40], a_contig[40], a_off[40];
  size_t t_col[40];
  /* column 1 of the (n, 3) array, strided, per tau and blocked: identical bits */
  check(imu_allan_overlapping(ybig + 1, NBIG, 3, m, n_m, work, 0, a_col, t_col) == IMU_OK,
        "strided ok");
  check(imu_allan_overlapping(ybig + 1, NBIG, 3, m, n_m, work, 1, a_blk, NULL) == IMU_OK,
        "blocked ok");
  int same = 1, terms_ok = 1;
  for (size_t j = 0; j < n_m; ++j) {
    same &= a_col[j] == a_blk[j];
    terms_ok &= t_col[j] == NBIG - 2 * m[j] + 1;
  }
  check(same, "blocked == per-tau, bit for bit");
  check(terms_ok, "terms n - 2m + 1");
  /* the same column copied contiguous gives the same result */
  static double col[NBIG];
  for (size_t i = 0; i < NBIG; ++i) {
    col[i] = ybig[3 * i + 1];
  }
  check(imu_allan_overlapping(col, NBIG, 1, m, n_m, work, 0, a_contig, NULL) == IMU_OK,
        "contiguous ok");
  check(memcmp(a_contig, a_col, n_m * sizeof(double)) == 0, "stride == contiguous copy");
  /* an offset of 1e4 changes nothing but rounding (the second difference cancels it) */
  for (size_t i = 0; i < NBIG; ++i) {
    col[i] += 1.0e4;
  }
  check(imu_allan_overlapping(col, NBIG, 1, m, n_m, work, 1, a_off, NULL) == IMU_OK, "offset ok");
  int off_ok = 1;
  for (size_t j = 0; j < n_m; ++j) {
    off_ok &= rel_close(a_off[j], a_col[j], 1e-9);
  }
  check(off_ok, "offset 1e4 invariance to 1e-9");
  /* white uniform noise: AVAR(m) = var / m = 1 / (12 m), loosely (statistical) */
  check(rel_close(a_col[0], 1.0 / 12.0, 0.02), "white noise AVAR(1) = sigma^2");
  check(rel_close(a_col[4] * 16.0, 1.0 / 12.0, 0.05), "white noise AVAR(16) = sigma^2 / 16");
}

static void test_drift_closed_form(void) {
  /* y_i = a i + b: cluster means step by a m, so AVAR(m) = a^2 m^2 / 2 exactly. */
  double y[101];
  for (int i = 0; i < 101; ++i) {
    y[i] = 0.25 * i + 3.0;
  }
  const size_t m[4] = {1, 7, 33, 50};
  double avar[4], avar_b[4];
  check(imu_allan_overlapping(y, 101, 1, m, 4, work, 0, avar, NULL) == IMU_OK, "drift ok");
  check(imu_allan_overlapping(y, 101, 1, m, 4, work, 1, avar_b, NULL) == IMU_OK, "drift ok b");
  for (int j = 0; j < 4; ++j) {
    double md = (double)m[j];
    check(rel_close(avar[j], 0.0625 * md * md / 2.0, 1e-12), "drift AVAR = a^2 m^2 / 2");
    check(avar[j] == avar_b[j], "drift blocked identical");
  }
}

static void test_status(void) {
  double y[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9};
  double x[10], avar[2];
  size_t terms[2];
  size_t m_ok[1] = {4}, m_big[1] = {5}, m_zero[1] = {0};
  check(imu_allan_max_m(9) == 4 && imu_allan_max_m(2) == 0, "max_m");
  check(imu_allan_terms(9, 4) == 2 && imu_allan_terms(9, 5) == 0, "terms");
  check(imu_allan_overlapping(NULL, 9, 1, m_ok, 1, x, 0, avar, terms) == IMU_ERR_NULL, "NULL y");
  check(imu_allan_overlapping(y, 9, 1, m_ok, 1, NULL, 0, avar, terms) == IMU_ERR_NULL, "NULL w");
  check(imu_allan_overlapping(y, 9, 1, NULL, 1, x, 0, avar, terms) == IMU_ERR_NULL, "NULL m");
  check(imu_allan_overlapping(y, 9, 1, m_ok, 1, x, 0, NULL, terms) == IMU_ERR_NULL, "NULL out");
  check(imu_allan_overlapping(y, 9, 1, m_ok, 1, x, 0, avar, NULL) == IMU_OK, "terms NULL ok");
  check(imu_allan_overlapping(y, 2, 1, m_ok, 1, x, 0, avar, terms) == IMU_ERR_SIZE, "n < 3");
  check(imu_allan_overlapping(y, 9, 0, m_ok, 1, x, 0, avar, terms) == IMU_ERR_SIZE, "stride 0");
  check(imu_allan_overlapping(y, 9, 1, m_ok, 0, x, 0, avar, terms) == IMU_ERR_SIZE, "n_m 0");
  check(imu_allan_overlapping(y, 9, 1, m_big, 1, x, 1, avar, terms) == IMU_ERR_SIZE, "m big");
  check(imu_allan_overlapping(y, 9, 1, m_zero, 1, x, 0, avar, terms) == IMU_ERR_SIZE, "m 0");
  check(imu_allan_from_phase_blocked(x, 9, m_big, 1, avar, terms) == IMU_ERR_SIZE, "m big b");
  y[5] = NAN;
  check(imu_allan_overlapping(y, 9, 1, m_ok, 1, x, 0, avar, terms) == IMU_ERR_NONFINITE, "NaN");
  y[5] = INFINITY;
  check(imu_allan_phase(y, 9, 1, x) == IMU_ERR_NONFINITE, "inf");
  for (int i = 0; i < 9; ++i) {
    y[i] = 1.0e308;
  }
  check(imu_allan_phase(y, 9, 1, x) == IMU_ERR_VALUE, "finite overflow");
  /* Regression (libFuzzer, fuzz_allan.c): finite samples of mixed sign near 1e298 whose sum does
   * not overflow gave a NaN AVAR with IMU_OK; they are refused now. */
  double z[7] = {2.37964, 3.7e-294, 0.375732, -7.58331e298, 6.5, -0.25, 0.375732};
  double xz[8], az[1];
  size_t m1[1] = {3};
  check(imu_allan_overlapping(z, 7, 1, m1, 1, xz, 0, az, NULL) == IMU_ERR_VALUE, "huge sample");
  z[3] = 1e100;
  check(imu_allan_overlapping(z, 7, 1, m1, 1, xz, 0, az, NULL) == IMU_OK && isfinite(az[0]),
        "largest allowed sample");
}

/* The sixteen-partial-sum order of the kernel written out in plain scalar code: term i of a
 * block goes to partial i % 16 (the tail after the last full group of 16 to partial 0), the
 * partials combined pairwise. Whatever path the CPU takes (AVX2, SSE2, scalar) must give these
 * bits. */
static double twin_avar(const double *x, size_t n, size_t m) {
  size_t terms = n - 2 * m + 1;
  double sum = 0.0, comp = 0.0;
  for (size_t k0 = 0; k0 < terms; k0 += IMU_ALLAN_SUM_BLOCK) {
    size_t k1 = k0 + IMU_ALLAN_SUM_BLOCK < terms ? k0 + IMU_ALLAN_SUM_BLOCK : terms;
    size_t len = k1 - k0, full = len - len % 16;
    double p[16] = {0.0};
    for (size_t i = 0; i < len; ++i) {
      size_t k = k0 + i;
      double d = (x[k + 2 * m] - (x[k + m] + x[k + m])) + x[k];
      p[i < full ? i % 16 : 0] += d * d;
    }
    double h[8];
    for (int q = 0; q < 8; ++q) {
      h[q] = p[q] + p[q + 8];
    }
    double b = ((h[0] + h[1]) + (h[2] + h[3])) + ((h[4] + h[5]) + (h[6] + h[7]));
    double t = sum + b; /* Neumaier */
    comp += fabs(sum) >= fabs(b) ? (sum - t) + b : (b - t) + sum;
    sum = t;
  }
  return (sum + comp) / (2.0 * (double)m * (double)m * (double)terms);
}

static double sbuf_ring[2 * 4096 + 2 * IMU_ALLAN_SUM_BLOCK + 16];
static double sbuf_x[NBIG];

/* Stream ybig (column 1 of the (NBIG, 3) array) in chunks of `chunk`; 0 when the AVAR equals the
 * in-memory one bit for bit. */
static int stream_matches(size_t chunk, const size_t *m, size_t n_m, const double *ref) {
  imu_allan_stream st;
  double sum[8], comp[8], avar[8];
  size_t ring_len = imu_allan_stream_ring_len(NBIG, 4096);
  if (ring_len > sizeof sbuf_ring / sizeof sbuf_ring[0] ||
      imu_allan_stream_init(&st, NBIG, m, n_m, ring_len, sum, comp) != IMU_OK) {
    return -1;
  }
  for (size_t i = 0; i < NBIG; i += chunk) {
    size_t len = i + chunk <= NBIG ? chunk : NBIG - i;
    if (imu_allan_stream_mean(&st, ybig + 3 * i + 1, len, 3) != IMU_OK) {
      return -1;
    }
  }
  if (imu_allan_stream_begin_phase(&st, sbuf_ring) != IMU_OK) {
    return -1;
  }
  for (size_t i = 0; i < NBIG; i += chunk) {
    size_t len = i + chunk <= NBIG ? chunk : NBIG - i;
    if (imu_allan_stream_feed(&st, m, sbuf_ring, sum, comp, ybig + 3 * i + 1, len, 3, sbuf_x + i) !=
        IMU_OK) {
      return -1;
    }
  }
  if (imu_allan_stream_finish(&st, m, sum, comp, avar, NULL) != IMU_OK) {
    return -1;
  }
  for (size_t j = 0; j < n_m; ++j) {
    if (memcmp(&avar[j], &ref[j], sizeof(double)) != 0) {
      return -1;
    }
  }
  /* the phase handed back equals imu_allan_phase's */
  return memcmp(sbuf_x, work + 1, NBIG * sizeof(double)) == 0 ? 0 : -1;
}

static void test_stream_and_twin(void) {
  /* ybig holds the signal of test_invariants (column 1: uniform noise + 9.81) */
  const size_t m[6] = {1, 7, 16, 100, 2049, 4096};
  double ref[6];
  check(imu_allan_overlapping(ybig + 1, NBIG, 3, m, 6, work, 1, ref, NULL) == IMU_OK, "ref ok");
  int twin_ok = 1;
  for (size_t j = 0; j < 6; ++j) {
    double t = twin_avar(work, NBIG, m[j]);
    twin_ok &= memcmp(&t, &ref[j], sizeof t) == 0;
  }
  check(twin_ok, "kernel equals its sixteen-partial-sum scalar twin bit for bit");
  const size_t chunks[5] = {1, 3, 2048, 5001, NBIG};
  for (size_t c = 0; c < 5; ++c) {
    check(stream_matches(chunks[c], m, 6, ref) == 0, "stream equals in-memory bit for bit");
  }
  /* status codes */
  imu_allan_stream st;
  double sum[1], comp[1];
  size_t big[1] = {NBIG};
  check(imu_allan_stream_init(&st, NBIG, big, 1, 1u << 20, sum, comp) == IMU_ERR_SIZE, "m range");
  check(imu_allan_stream_init(&st, NBIG, m, 1, 10, sum, comp) == IMU_ERR_SIZE, "short ring");
  check(imu_allan_stream_init(&st, NBIG, m, 1, imu_allan_stream_ring_len(NBIG, 1), sum, comp) ==
            IMU_OK,
        "init");
  check(imu_allan_stream_begin_phase(&st, sbuf_ring) == IMU_ERR_SIZE, "pass 1 incomplete");
  check(imu_allan_stream_feed(&st, m, sbuf_ring, sum, comp, ybig, 1, 1, NULL) == IMU_ERR_VALUE,
        "feed before begin_phase");
  double nan_y[3] = {1.0, NAN, 2.0};
  size_t m1[1] = {1};
  check(imu_allan_stream_init(&st, 3, m1, 1, imu_allan_stream_ring_len(3, 1), sum, comp) == IMU_OK,
        "init 3");
  check(imu_allan_stream_mean(&st, nan_y, 3, 1) == IMU_OK, "mean with nan");
  check(imu_allan_stream_begin_phase(&st, sbuf_ring) == IMU_ERR_NONFINITE && st.bad_row == 1,
        "nan row");
  /* edf: Stable32's figures for white FM on 1001 phase points (as the Python test) */
  check(fabs(imu_allan_edf(0, 1, 1001, 1) - 782.03) < 0.01, "edf m 1");
  check(fabs(imu_allan_edf(0, 128, 1001, 1) - 9.551) < 0.001, "edf m 128");
  check(isnan(imu_allan_edf(3, 1, 1001, 1)), "edf alpha out of range");
}

/* The phase built in ranges (imu_allan_phase_mean, then imu_allan_phase_range cut at group
 * boundaries) equals imu_allan_phase bit for bit, contiguous (AVX2 path) and strided; a range
 * that does not start on a group is refused. */
static void test_phase_in_ranges(void) {
  static double whole[NBIG + 1], parts[NBIG + 1];
  const size_t G = IMU_ALLAN_PHASE_GROUP;
  const size_t cuts[4] = {G, 97 * G, (NBIG / G) * G, NBIG}; /* the last group is partial */
  for (size_t stride = 1; stride <= 3; stride += 2) {
    const double *y = stride == 1 ? ybig : ybig + 1;
    size_t n = NBIG; /* 195.3 groups: the last range ends inside one */
    check(imu_allan_phase(y, n, stride, whole) == IMU_OK, "phase ok");
    double c, carry[2] = {0.0, 0.0};
    check(imu_allan_phase_mean(y, n, stride, &c) == IMU_OK, "mean ok");
    size_t i0 = 0;
    int ok = 1;
    for (size_t k = 0; k < 4; ++k) {
      size_t i1 = cuts[k] < n ? cuts[k] : n;
      ok &= imu_allan_phase_range(y, n, stride, c, i0, i1, carry, parts) == IMU_OK;
      i0 = i1;
    }
    ok &= memcmp(whole, parts, (n + 1) * sizeof(double)) == 0;
    check(ok, "phase in ranges equals one call bit for bit");
  }
  /* two threads' way: the later range [cut, n) built first, from imu_allan_phase_carry of
   * [0, cut), then [0, cut): the same bits, and the same carry as the range's */
  for (size_t stride = 1; stride <= 3; stride += 2) {
    const double *y = stride == 1 ? ybig : ybig + 1;
    const size_t cut = 107 * G; /* ~55 % of NBIG, as the Python caller cuts */
    double c, at_cut[2] = {0.0, 0.0}, front[2] = {0.0, 0.0};
    memset(parts, 0, sizeof parts);
    check(imu_allan_phase(y, NBIG, stride, whole) == IMU_OK, "phase ok");
    check(imu_allan_phase_mean(y, NBIG, stride, &c) == IMU_OK, "mean ok");
    check(imu_allan_phase_carry(y, NBIG, stride, c, 0, cut, at_cut) == IMU_OK, "carry ok");
    check(imu_allan_phase_range(y, NBIG, stride, c, cut, NBIG, at_cut, parts) == IMU_OK, "back");
    check(imu_allan_phase_range(y, NBIG, stride, c, 0, cut, front, parts) == IMU_OK, "front");
    check(memcmp(whole, parts, (NBIG + 1) * sizeof(double)) == 0,
          "back range from the carry, then the front: one call's bits");
    double again[2] = {0.0, 0.0};
    check(imu_allan_phase_carry(y, NBIG, stride, c, 0, cut, again) == IMU_OK &&
              memcmp(again, front, sizeof again) == 0,
          "the carry of [0, cut) is the range's");
  }
  double c = 0.0, carry[2] = {0.0, 0.0};
  check(imu_allan_phase_carry(ybig, NBIG, 1, c, 1, G, carry) == IMU_ERR_SIZE, "carry i0 off");
  check(imu_allan_phase_carry(ybig, NBIG, 1, c, 0, G, NULL) == IMU_ERR_NULL, "carry NULL");
  check(imu_allan_phase_range(ybig, NBIG, 1, c, 1, G, carry, parts) == IMU_ERR_SIZE, "i0 off");
  check(imu_allan_phase_range(ybig, NBIG, 1, c, 0, G + 1, carry, parts) == IMU_ERR_SIZE, "i1 off");
  check(imu_allan_phase_range(ybig, NBIG, 1, c, 2 * G, G, carry, parts) == IMU_ERR_SIZE, "i0 > i1");
  check(imu_allan_phase_range(ybig, NBIG, 1, c, 0, NBIG + 1, carry, parts) == IMU_ERR_SIZE,
        "i1 > n");
  check(imu_allan_phase_range(ybig, NBIG, 1, c, 0, G, NULL, parts) == IMU_ERR_NULL, "NULL carry");
  check(imu_allan_phase_mean(ybig, 2, 1, &c) == IMU_ERR_SIZE, "mean n < 3");
}

/* Noise identification of power laws made here (a 64-bit LCG and Box-Muller, fixed seed): white
 * PM (y = first difference of white noise) alpha 2, white FM (y white) 0, random-walk FM (y = the
 * running sum of white noise) -2, at cluster sizes 1, 4 and 16; imu_allan_noise_id_all gives
 * imu_allan_noise_id's alpha for every size. */
#define NNOISE 20000
static double noise_y[NNOISE], noise_x[NNOISE + 1], noise_work[NNOISE + 1];
static uint64_t lcg_state;

static double uniform01(void) {
  lcg_state = lcg_state * 6364136223846793005ULL + 1442695040888963407ULL;
  return ((double)(lcg_state >> 11) + 0.5) / 9007199254740992.0;
}

static double gauss(void) {
  double u = uniform01(), v = uniform01();
  return sqrt(-2.0 * log(u)) * cos(6.283185307179586 * v);
}

static void test_noise_id(void) {
  const int expect[3] = {2, 0, -2};
  const size_t m[3] = {1, 4, 16};
  for (int kind = 0; kind < 3; ++kind) {
    lcg_state = 12345u;
    double prev = gauss(), run = 0.0;
    for (size_t i = 0; i < NNOISE; ++i) {
      double w = gauss();
      run += w;
      noise_y[i] = kind == 0 ? w - prev : (kind == 1 ? w : run);
      prev = w;
    }
    check(imu_allan_phase(noise_y, NNOISE, 1, noise_x) == IMU_OK, "noise id: phase");
    int all[3];
    size_t next[3];
    check(imu_allan_noise_id_all(noise_x, NNOISE + 1, m, 3, NNOISE + 1, 30, 2, noise_work,
                                 NNOISE + 1, next, all) == IMU_OK,
          "noise id: every size at once");
    for (int j = 0; j < 3; ++j) {
      int one = -9;
      check(imu_allan_noise_id(noise_x, NNOISE + 1, m[j], NNOISE + 1, 30, 2, noise_work, &one) ==
                IMU_OK,
            "noise id: one size");
      check(one == expect[kind], "noise id: the power law's alpha");
      check(all[j] == one, "noise id: every size at once equals one at a time");
    }
  }
}

int main(void) {
  test_nbs14_9();
  test_nbs14_1000();
  test_invariants();
  test_drift_closed_form();
  test_status();
  test_stream_and_twin();
  test_phase_in_ranges();
  test_noise_id();
  printf("%d passed, %d failed\n", passed, failed);
  return failed != 0;
}
