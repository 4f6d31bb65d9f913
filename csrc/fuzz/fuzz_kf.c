/* libFuzzer harness for the Kalman filters and smoothers (imu_kf_rw_*, imu_kf_cv_*): random
 * axes, noise values (including invalid ones) and samples, run in two chunks.
 * Invariants: on IMU_OK every estimate and covariance is finite (the random walk's variances
 * also >= 0; the constant-velocity update P = (I - K H) P' can round a variance below 0 at
 * extreme noise ratios, so only finiteness is required there); a rejected call leaves the state
 * untouched (bit for bit); smoothing in place never fails after a successful random-walk filter,
 * and every smoothed output is finite. */
#include "fuzz_common.h"
#include "imucore/kf.h"

#define K_MAX 4

static void check_finite(const double *a, size_t count, int nonneg, const char *what) {
  for (size_t i = 0; i < count; i++) {
    FUZZ_CHECK(isfinite(a[i]) && (!nonneg || a[i] >= 0.0), what);
  }
}

/* One random-walk filter call on a chunk; a rejected call must leave the state as it was. */
static imu_status rw_chunk(const imu_kf_rw_params *prm, imu_kf_rw_state *s, const double *y,
                           size_t n, double *x, double *p) {
  size_t k = prm->k;
  double bx[K_MAX], bp[K_MAX];
  int init = s->initialised;
  memcpy(bx, s->x, k * sizeof(double));
  memcpy(bp, s->p, k * sizeof(double));
  imu_status st = imu_kf_rw_run(prm, s, y, n, x, p);
  if (st != IMU_OK) {
    FUZZ_CHECK(s->initialised == init && memcmp(bx, s->x, k * sizeof(double)) == 0 &&
                   memcmp(bp, s->p, k * sizeof(double)) == 0,
               "random-walk filter changed the state of a rejected call");
  }
  return st;
}

static void fuzz_rw(fuzz_reader *r, size_t k, size_t n, const double *q, const double *rr,
                    const double *p0, const double *y) {
  static double x[FUZZ_MAX_N * K_MAX], p[FUZZ_MAX_N * K_MAX];
  double sx[K_MAX], sp[K_MAX];
  size_t split = n ? fuzz_u8(r) % (n + 1) : 0;
  imu_kf_rw_params rw = {k, q, rr, p0};
  imu_kf_rw_state s = {sx, sp, 0};
  for (size_t j = 0; j < k; j++) { /* defined contents, so that "untouched" can be checked */
    sx[j] = 0.0;
    sp[j] = 0.0;
  }
  imu_status st = rw_chunk(&rw, &s, y, split, x, p);
  if (st == IMU_OK) {
    st = rw_chunk(&rw, &s, y + split * k, n - split, x + split * k, p + split * k);
  }
  if (st == IMU_OK && n > 0) {
    check_finite(x, n * k, 0, "random-walk filter estimate not finite");
    check_finite(p, n * k, 1, "random-walk filter variance not finite or negative");
    FUZZ_CHECK(imu_kf_rw_smooth(&rw, n, x, p, x, p) == IMU_OK, "in-place RTS smoother failed");
    check_finite(x, n * k, 0, "RTS smoother estimate not finite");
    check_finite(p, n * k, 1, "RTS smoother variance not finite or negative");
  }
}

/* The constant-velocity outputs, (FUZZ_MAX_N, K_MAX) each, filled chunk by chunk. */
static double cv_x[FUZZ_MAX_N * K_MAX], cv_v[FUZZ_MAX_N * K_MAX], cv_pxx[FUZZ_MAX_N * K_MAX];
static double cv_pxv[FUZZ_MAX_N * K_MAX], cv_pvv[FUZZ_MAX_N * K_MAX];

/* One constant-velocity filter call on rows [at, at + n); a rejected call must leave the state
 * as it was. */
static imu_status cv_chunk(const imu_kf_cv_params *prm, imu_kf_cv_state *s, const double *y,
                           size_t at, size_t n) {
  size_t k = prm->k, o = at * k;
  double before[5][K_MAX];
  double *parts[5] = {s->x, s->v, s->pxx, s->pxv, s->pvv};
  int init = s->initialised;
  for (size_t e = 0; e < 5; e++) {
    memcpy(before[e], parts[e], k * sizeof(double));
  }
  imu_status st =
      imu_kf_cv_run(prm, s, y + o, n, cv_x + o, cv_v + o, cv_pxx + o, cv_pxv + o, cv_pvv + o);
  if (st != IMU_OK) {
    FUZZ_CHECK(s->initialised == init, "constant-velocity filter changed a rejected state");
    for (size_t e = 0; e < 5; e++) {
      FUZZ_CHECK(memcmp(before[e], parts[e], k * sizeof(double)) == 0,
                 "constant-velocity filter changed the state of a rejected call");
    }
  }
  return st;
}

static void fuzz_cv(fuzz_reader *r, size_t k, size_t n, const double *q, const double *rr,
                    const double *p0, const double *p0v, const double *y) {
  double c[5][K_MAX] = {{0.0}};
  double dt = fabs(fuzz_value(r));
  size_t split = n ? fuzz_u8(r) % (n + 1) : 0, count = n * k;
  imu_kf_cv_params cvp = {k, dt, q, rr, p0, p0v};
  imu_kf_cv_state cs = {c[0], c[1], c[2], c[3], c[4], 0};
  imu_status st = cv_chunk(&cvp, &cs, y, 0, split);
  if (st == IMU_OK) {
    st = cv_chunk(&cvp, &cs, y, split, n - split);
  }
  if (st != IMU_OK || n == 0) {
    return;
  }
  check_finite(cv_x, count, 0, "constant-velocity filter position not finite");
  check_finite(cv_v, count, 0, "constant-velocity filter velocity not finite");
  check_finite(cv_pxx, count, 0, "constant-velocity filter covariance not finite");
  check_finite(cv_pxv, count, 0, "constant-velocity filter covariance not finite");
  check_finite(cv_pvv, count, 0, "constant-velocity filter covariance not finite");
  st = imu_kf_cv_smooth(&cvp, n, cv_x, cv_v, cv_pxx, cv_pxv, cv_pvv);
  FUZZ_CHECK(st == IMU_OK || st == IMU_ERR_VALUE || st == IMU_ERR_NONFINITE,
             "constant-velocity smoother: unknown status");
  if (st == IMU_OK) {
    check_finite(cv_x, count, 0, "constant-velocity smoother position not finite");
    check_finite(cv_v, count, 0, "constant-velocity smoother velocity not finite");
    check_finite(cv_pxx, count, 0, "constant-velocity smoother covariance not finite");
    check_finite(cv_pxv, count, 0, "constant-velocity smoother covariance not finite");
    check_finite(cv_pvv, count, 0, "constant-velocity smoother covariance not finite");
  }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  fuzz_reader r = {data, size, 0};
  static double y[FUZZ_MAX_N * K_MAX];
  double q[K_MAX], rr[K_MAX], p0[K_MAX], p0v[K_MAX];
  size_t k = 1u + fuzz_u8(&r) % K_MAX;
  size_t n = fuzz_u8(&r) * 2u;
  if (n > FUZZ_MAX_N) {
    n = FUZZ_MAX_N;
  }
  for (size_t j = 0; j < k; j++) {
    q[j] = fabs(fuzz_value(&r));
    rr[j] = fuzz_value(&r);
    p0[j] = fabs(fuzz_value(&r));
    p0v[j] = fabs(fuzz_value(&r));
  }
  for (size_t i = 0; i < n * k; i++) {
    y[i] = fuzz_value(&r);
  }
  fuzz_rw(&r, k, n, q, rr, p0, y);
  fuzz_cv(&r, k, n, q, rr, p0, p0v, y);
  return 0;
}
