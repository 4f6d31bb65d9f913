/* Tests of include/imucore/kf.h: closed forms, invariants and error paths. */
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "imucore/kf.h"

static int passed = 0, failed = 0;

#define CHECK(cond, msg)                                                                           \
  do {                                                                                             \
    if (cond) {                                                                                    \
      ++passed;                                                                                    \
    } else {                                                                                       \
      ++failed;                                                                                    \
      printf("FAIL %s:%d %s\n", __FILE__, __LINE__, msg);                                          \
    }                                                                                              \
  } while (0)

#define N 4000
#define K 3

static double y[N * K], xo[N * K], po[N * K], xo2[N * K], po2[N * K];

/* A deterministic pseudo-random sequence in [-0.5, 0.5) (LCG; no stdlib rand in tests either). */
static double lcg(unsigned long *s) {
  *s = (*s * 6364136223846793005UL + 1442695040888963407UL) & 0xffffffffffffUL;
  return (double)(*s >> 16) / 4294967296.0 - 0.5;
}

static void fill_random_walk(void) {
  unsigned long s = 12345;
  double truth[K] = {0.0, 1.0, -2.0};
  size_t i, j;
  for (i = 0; i < N; ++i) {
    for (j = 0; j < K; ++j) {
      truth[j] += 0.01 * lcg(&s);
      y[i * K + j] = truth[j] + 0.1 * lcg(&s);
    }
  }
}

static void test_check(void) {
  double q[K] = {1e-4, 1e-4, 1e-4}, r[K] = {1e-2, 1e-2, 1e-2}, p0[K] = {1e-2, 1e-2, 1e-2};
  imu_kf_rw_params prm = {K, q, r, p0};
  CHECK(imu_kf_rw_check(&prm) == IMU_OK, "valid params");
  r[1] = 0.0;
  CHECK(imu_kf_rw_check(&prm) == IMU_ERR_VALUE, "r = 0 rejected");
  r[1] = 1e-2;
  q[2] = -1e-9;
  CHECK(imu_kf_rw_check(&prm) == IMU_ERR_VALUE, "q < 0 rejected");
  q[2] = NAN;
  CHECK(imu_kf_rw_check(&prm) == IMU_ERR_VALUE, "q NaN rejected");
  q[2] = 0.0;
  CHECK(imu_kf_rw_check(&prm) == IMU_OK, "q = 0 allowed");
  prm.k = 0;
  CHECK(imu_kf_rw_check(&prm) == IMU_ERR_SIZE, "k = 0 rejected");
  prm.k = IMU_KF_MAX_AXES + 1;
  CHECK(imu_kf_rw_check(&prm) == IMU_ERR_SIZE, "k too large rejected");
  prm.k = K;
  prm.r = NULL;
  CHECK(imu_kf_rw_check(&prm) == IMU_ERR_NULL, "NULL r rejected");
  CHECK(imu_kf_rw_check(NULL) == IMU_ERR_NULL, "NULL params rejected");
}

/* First sample x_0 = y_0, P_0 = p0; the second follows the scalar recursion by hand. */
static void test_first_samples(void) {
  double q[1] = {0.5}, r[1] = {2.0}, p0[1] = {0.25}, sx[1], sp[1];
  double yy[2] = {3.0, 5.0}, ox[2], op[2];
  imu_kf_rw_params prm = {1, q, r, p0};
  imu_kf_rw_state st = {sx, sp, 0};
  double pp = 0.25 + 0.5, g = pp / (pp + 2.0);
  CHECK(imu_kf_rw_run(&prm, &st, yy, 2, ox, op) == IMU_OK, "run ok");
  CHECK(ox[0] == 3.0 && op[0] == 0.25, "first sample initialises x = y, P = p0");
  CHECK(fabs(ox[1] - (3.0 + g * 2.0)) < 1e-15, "second sample x");
  CHECK(fabs(op[1] - (1.0 - g) * pp) < 1e-15, "second sample P");
  CHECK(st.initialised == 1 && sx[0] == ox[1] && sp[0] == op[1], "state holds the last row");
}

/* The variance converges to the closed-form steady state in docs/algorithms.md. */
static void test_steady_state(void) {
  double q[K] = {1e-4, 1e-2, 1.0}, r[K] = {1e-2, 1e-2, 1e-2}, p0[K] = {0.0, 1.0, 5.0};
  double sx[K], sp[K];
  size_t j;
  imu_kf_rw_params prm = {K, q, r, p0};
  imu_kf_rw_state st = {sx, sp, 0};
  fill_random_walk();
  CHECK(imu_kf_rw_run(&prm, &st, y, N, NULL, NULL) == IMU_OK, "run without outputs");
  for (j = 0; j < K; ++j) {
    double lam = q[j] / r[j];
    double kss = (sqrt(lam * lam + 4.0 * lam) - lam) / 2.0;
    /* P = (1 - K) P' and K = P' / (P' + R) give P = K R at steady state. */
    CHECK(fabs(sp[j] / r[j] - kss) < 1e-12, "P / R equals K_ss in steady state");
  }
}

/* The batch (which switches to a constant gain once P reaches its fixed point) is bit-identical
 * to the plain per-sample recursion, for fast and slow convergence. */
static void test_matches_plain_recursion(void) {
  double lams[4] = {1e-6, 1e-3, 1.0, 100.0};
  size_t c, i, j;
  fill_random_walk();
  for (c = 0; c < 4; ++c) {
    double q[K], r[K] = {1e-2, 2e-2, 5e-3}, p0[K] = {0.5, 0.0, 1e-6}, sx[K], sp[K];
    double x[K], p[K];
    int same = 1;
    imu_kf_rw_params prm = {K, q, r, p0};
    imu_kf_rw_state st = {sx, sp, 0};
    for (j = 0; j < K; ++j) {
      q[j] = lams[c] * r[j];
      x[j] = y[j];
      p[j] = p0[j];
    }
    CHECK(imu_kf_rw_run(&prm, &st, y, N, xo, po) == IMU_OK, "run");
    for (i = 1; i < N; ++i) {
      for (j = 0; j < K; ++j) {
        double pp = p[j] + q[j];
        double g = pp / (pp + r[j]);
        x[j] += g * (y[i * K + j] - x[j]);
        p[j] = (1.0 - g) * pp;
        same &= xo[i * K + j] == x[j] && po[i * K + j] == p[j];
      }
    }
    CHECK(same, "batch is bit-identical to the plain recursion");
  }
}

static void test_chunks_equal_one_shot(void) {
  double q[K] = {1e-4, 2e-4, 3e-4}, r[K] = {1e-2, 2e-2, 5e-3}, p0[K] = {1e-2, 1e-2, 1e-2};
  double sx[K], sp[K], sx2[K], sp2[K];
  size_t cuts[4] = {0, 1, 1777, N}, c;
  imu_kf_rw_params prm = {K, q, r, p0};
  imu_kf_rw_state st = {sx, sp, 0}, st2 = {sx2, sp2, 0};
  fill_random_walk();
  CHECK(imu_kf_rw_run(&prm, &st, y, N, xo, po) == IMU_OK, "one shot");
  for (c = 0; c + 1 < 4; ++c) {
    size_t a = cuts[c], b = cuts[c + 1];
    CHECK(imu_kf_rw_run(&prm, &st2, y + a * K, b - a, xo2 + a * K, po2 + a * K) == IMU_OK, "chunk");
  }
  CHECK(memcmp(xo, xo2, sizeof xo) == 0 && memcmp(po, po2, sizeof po) == 0,
        "chunked filtering is bit-identical to one shot");
  CHECK(imu_kf_rw_run(&prm, &st2, y, 0, NULL, NULL) == IMU_OK, "n = 0 is a no-op");
}

static void test_nonfinite(void) {
  double q[K] = {1e-4, 1e-4, 1e-4}, r[K] = {1e-2, 1e-2, 1e-2}, p0[K] = {1e-2, 1e-2, 1e-2};
  double sx[K] = {1.0, 2.0, 3.0}, sp[K] = {0.1, 0.2, 0.3};
  imu_kf_rw_params prm = {K, q, r, p0};
  imu_kf_rw_state st = {sx, sp, 1};
  fill_random_walk();
  y[100 * K + 1] = NAN;
  CHECK(imu_kf_rw_run(&prm, &st, y, N, xo, NULL) == IMU_ERR_NONFINITE, "NaN sample detected");
  CHECK(sx[0] == 1.0 && sx[1] == 2.0 && sx[2] == 3.0 && sp[1] == 0.2 && st.initialised == 1,
        "state untouched after NaN");
  y[100 * K + 1] = INFINITY;
  CHECK(imu_kf_rw_run(&prm, &st, y, N, NULL, NULL) == IMU_ERR_NONFINITE, "inf sample detected");
  fill_random_walk();
  y[(N - 1) * K] = -INFINITY;
  CHECK(imu_kf_rw_run(&prm, &st, y, N, NULL, NULL) == IMU_ERR_NONFINITE, "last-row inf");
  CHECK(imu_kf_rw_run(&prm, &st, NULL, N, NULL, NULL) == IMU_ERR_NULL, "NULL samples");
}

static void test_smoother(void) {
  double q[K] = {1e-4, 2e-4, 3e-4}, r[K] = {1e-2, 2e-2, 5e-3}, p0[K] = {1e-2, 1e-2, 1e-2};
  double sx[K], sp[K];
  size_t j, i;
  int ok = 1;
  imu_kf_rw_params prm = {K, q, r, p0};
  imu_kf_rw_state st = {sx, sp, 0};
  fill_random_walk();
  CHECK(imu_kf_rw_run(&prm, &st, y, N, xo, po) == IMU_OK, "filter");
  CHECK(imu_kf_rw_smooth(&prm, N, xo, po, xo2, po2) == IMU_OK, "smooth out of place");
  /* In place, backwards in two chunks that overlap by one row. */
  CHECK(imu_kf_rw_smooth(&prm, N - 2000, xo + 2000 * K, po + 2000 * K, xo + 2000 * K,
                         po + 2000 * K) == IMU_OK,
        "smooth last chunk in place");
  CHECK(imu_kf_rw_smooth(&prm, 2001, xo, po, xo, po) == IMU_OK, "smooth first chunk in place");
  CHECK(memcmp(xo, xo2, sizeof xo) == 0 && memcmp(po, po2, sizeof po) == 0,
        "chunked in-place smoothing is bit-identical to out of place");
  /* The smoothed variance never exceeds the filtered one and is positive. */
  CHECK(imu_kf_rw_run(&prm, &(imu_kf_rw_state){sx, sp, 0}, y, N, xo, po) == IMU_OK, "refilter");
  for (i = 0; i < N; ++i) {
    for (j = 0; j < K; ++j) {
      ok &= po2[i * K + j] <= po[i * K + j] * (1.0 + 1e-12) && po2[i * K + j] > 0.0;
    }
  }
  CHECK(ok, "0 < Ps <= P");
  CHECK(imu_kf_rw_smooth(&prm, 0, xo, po, xo2, po2) == IMU_ERR_SIZE, "n = 0 rejected");
}

/* The random-walk RTS smoother against the textbook recursion written out here with the
 * filter's stored means and variances (Rauch, Tung & Striebel: G = P F' P'^-1 with F = 1,
 * xs_t = x_t + G (xs_{t+1} - x'_{t+1}), Ps_t = P_t + G (Ps_{t+1} - P'_{t+1}) G'). */
static void test_smoother_matches_hand_recursion(void) {
  double q[K] = {1e-4, 1e-2, 0.0}, r[K] = {1e-2, 2e-2, 5e-3}, p0[K] = {1.0, 1e-2, 0.5};
  double sx[K], sp[K], xs[K], ps[K], worst_x = 0.0, worst_p = 0.0, moved = 0.0;
  size_t i, j;
  imu_kf_rw_params prm = {K, q, r, p0};
  imu_kf_rw_state st = {sx, sp, 0};
  fill_random_walk();
  CHECK(imu_kf_rw_run(&prm, &st, y, N, xo, po) == IMU_OK, "filter");
  CHECK(imu_kf_rw_smooth(&prm, N, xo, po, xo2, po2) == IMU_OK, "smooth");
  for (j = 0; j < K; ++j) {
    xs[j] = xo[(N - 1) * K + j];
    ps[j] = po[(N - 1) * K + j];
  }
  for (i = N - 1; i-- > 0;) {
    for (j = 0; j < K; ++j) {
      double x_f = xo[i * K + j], p_f = po[i * K + j];
      double x_pred = x_f, p_pred = p_f + q[j]; /* prediction of row i + 1 from row i */
      double gain = p_pred > 0.0 ? p_f * (1.0 / p_pred) : 0.0;
      xs[j] = x_f + gain * (xs[j] - x_pred);
      ps[j] = p_f + gain * (ps[j] - p_pred) * gain;
      worst_x = fmax(worst_x, fabs(xo2[i * K + j] - xs[j]));
      worst_p = fmax(worst_p, fabs(po2[i * K + j] - ps[j]) / ps[j]);
      moved = fmax(moved, fabs(xs[j] - x_f));
    }
  }
  CHECK(worst_x < 1e-12, "RTS smoother mean equals the hand-written recursion");
  CHECK(worst_p < 1e-9, "RTS smoother variance equals the hand-written recursion");
  CHECK(moved > 1e-3, "the smoother moved the estimate (the comparison can fail)");
}

/* 2 x 2 matrices for the constant-velocity smoother's oracle, row-major [[m0, m1], [m2, m3]]. */
typedef struct mat2 {
  double m[4];
} mat2;

static mat2 mat2_mul(mat2 a, mat2 b) {
  mat2 o = {{a.m[0] * b.m[0] + a.m[1] * b.m[2], a.m[0] * b.m[1] + a.m[1] * b.m[3],
             a.m[2] * b.m[0] + a.m[3] * b.m[2], a.m[2] * b.m[1] + a.m[3] * b.m[3]}};
  return o;
}

static mat2 mat2_add(mat2 a, mat2 b, double sign) {
  mat2 o = {{a.m[0] + sign * b.m[0], a.m[1] + sign * b.m[1], a.m[2] + sign * b.m[2],
             a.m[3] + sign * b.m[3]}};
  return o;
}

static mat2 mat2_t(mat2 a) {
  mat2 o = {{a.m[0], a.m[2], a.m[1], a.m[3]}};
  return o;
}

static mat2 mat2_inv(mat2 a) {
  double det = a.m[0] * a.m[3] - a.m[1] * a.m[2];
  mat2 o = {{a.m[3] / det, -a.m[1] / det, -a.m[2] / det, a.m[0] / det}};
  return o;
}

/* The constant-velocity RTS smoother against the textbook matrix recursion written out here:
 * P' = F P F' + Q, G = P F' P'^-1, xs = x + G (xs_{t+1} - F x), Ps = P + G (Ps_{t+1} - P') G'. */
static void test_cv_smoother_matches_hand_recursion(void) {
  double q[K] = {1e-3, 1.0, 300.0}, r[K] = {1e-2, 2e-2, 3e-2}, p0[K] = {1e-2, 1.0, 5.0};
  double p0v[K] = {1.0, 2.0, 3.0}, s1[5][K], dt = 0.004, worst = 0.0, moved = 0.0;
  static double fx[N * K], fv[N * K], fa[N * K], fb[N * K], fc[N * K];
  static double ov[N * K], oa[N * K], ob[N * K], oc[N * K];
  size_t i, j;
  imu_kf_cv_params prm = {K, dt, q, r, p0, p0v};
  imu_kf_cv_state st = {s1[0], s1[1], s1[2], s1[3], s1[4], 0};
  fill_random_walk();
  CHECK(imu_kf_cv_run(&prm, &st, y, N, fx, fv, fa, fb, fc) == IMU_OK, "cv filter");
  memcpy(xo, fx, sizeof fx);
  memcpy(ov, fv, sizeof fv);
  memcpy(oa, fa, sizeof fa);
  memcpy(ob, fb, sizeof fb);
  memcpy(oc, fc, sizeof fc);
  CHECK(imu_kf_cv_smooth(&prm, N, xo, ov, oa, ob, oc) == IMU_OK, "cv smooth");
  for (j = 0; j < K; ++j) {
    mat2 f = {{1.0, dt, 0.0, 1.0}};
    mat2 qm = {{q[j] * dt * dt * dt / 3.0, q[j] * dt * dt / 2.0, q[j] * dt * dt / 2.0, q[j] * dt}};
    double xs = fx[(N - 1) * K + j], vs = fv[(N - 1) * K + j];
    mat2 ps = {
        {fa[(N - 1) * K + j], fb[(N - 1) * K + j], fb[(N - 1) * K + j], fc[(N - 1) * K + j]}};
    for (i = N - 1; i-- > 0;) {
      size_t t = i * K + j;
      mat2 pf = {{fa[t], fb[t], fb[t], fc[t]}};
      mat2 pp = mat2_add(mat2_mul(mat2_mul(f, pf), mat2_t(f)), qm, 1.0);
      mat2 g = mat2_mul(mat2_mul(pf, mat2_t(f)), mat2_inv(pp));
      double dx = xs - (fx[t] + dt * fv[t]), dv = vs - fv[t];
      xs = fx[t] + g.m[0] * dx + g.m[1] * dv;
      vs = fv[t] + g.m[2] * dx + g.m[3] * dv;
      ps = mat2_add(pf, mat2_mul(mat2_mul(g, mat2_add(ps, pp, -1.0)), mat2_t(g)), 1.0);
      worst = fmax(worst, fabs(xo[t] - xs) + fabs(ov[t] - vs) / 100.0);
      worst = fmax(worst, fabs(oa[t] - ps.m[0]) / ps.m[0] + fabs(oc[t] - ps.m[3]) / ps.m[3]);
      worst = fmax(worst, fabs(ob[t] - ps.m[1]) / sqrt(ps.m[0] * ps.m[3]));
      moved = fmax(moved, fabs(xs - fx[t]));
    }
  }
  CHECK(worst < 1e-9, "cv RTS smoother equals the hand-written matrix recursion");
  CHECK(moved > 1e-3, "the cv smoother moved the estimate (the comparison can fail)");
}

/* Constant velocity: a noiseless ramp is tracked with zero steady-state error (a type-2 loop). */
static void test_cv_ramp(void) {
  double q[K] = {1e-3, 1e-1, 10.0}, r[K] = {1e-2, 1e-2, 1e-2}, p0[K] = {1e-2, 1e-2, 1e-2};
  double p0v[K] = {1.0, 1.0, 1.0}, sx[K], sv[K], sa[K], sb[K], sc[K];
  static double ov[N * K], oa[N * K], ob[N * K], oc[N * K];
  size_t i, j;
  double dt = 0.01, slope[K] = {0.5, -2.0, 7.0}, maxerr = 0.0, verr = 0.0;
  imu_kf_cv_params prm = {K, dt, q, r, p0, p0v};
  imu_kf_cv_state st = {sx, sv, sa, sb, sc, 0};
  for (i = 0; i < N; ++i) {
    for (j = 0; j < K; ++j) {
      y[i * K + j] = 1.0 + slope[j] * dt * (double)i;
    }
  }
  CHECK(imu_kf_cv_check(&prm) == IMU_OK, "cv params ok");
  CHECK(imu_kf_cv_run(&prm, &st, y, N, xo, ov, oa, ob, oc) == IMU_OK, "cv run");
  for (j = 0; j < K; ++j) {
    maxerr = fmax(maxerr, fabs(xo[(N - 1) * K + j] - y[(N - 1) * K + j]));
    verr = fmax(verr, fabs(ov[(N - 1) * K + j] - slope[j]));
  }
  CHECK(maxerr < 1e-9, "cv: zero steady-state lag on a ramp");
  CHECK(verr < 1e-9, "cv: velocity converges to the slope");
  CHECK(imu_kf_cv_smooth(&prm, N, xo, ov, oa, ob, oc) == IMU_OK, "cv smooth");
  maxerr = 0.0;
  for (i = N / 2; i < N; ++i) {
    for (j = 0; j < K; ++j) {
      maxerr = fmax(maxerr, fabs(xo[i * K + j] - y[i * K + j]));
    }
  }
  CHECK(maxerr < 1e-9, "cv smoother keeps a noiseless ramp");
  prm.dt = 0.0;
  CHECK(imu_kf_cv_check(&prm) == IMU_ERR_VALUE, "dt = 0 rejected");
  prm.dt = dt;
  r[0] = -1.0;
  CHECK(imu_kf_cv_run(&prm, &st, y, N, NULL, NULL, NULL, NULL, NULL) == IMU_ERR_VALUE,
        "cv r < 0 rejected");
  r[0] = 1e-2;
  y[7] = NAN;
  st.initialised = 0;
  CHECK(imu_kf_cv_run(&prm, &st, y, N, NULL, NULL, NULL, NULL, NULL) == IMU_ERR_NONFINITE,
        "cv NaN detected");
  CHECK(st.initialised == 0, "cv state untouched after NaN");
}

/* Constant velocity: the batch (constant gains after the covariance's fixed point) is
 * bit-identical to the plain per-sample recursion written out here. */
static void test_cv_matches_plain_recursion(void) {
  double q[K] = {1e-3, 1.0, 300.0}, r[K] = {1e-2, 2e-2, 3e-2}, p0[K] = {1e-2, 0.0, 5.0};
  double p0v[K] = {1.0, 2.0, 3.0}, s1[5][K], dt = 0.004;
  static double ov[N * K];
  double x[K], v[K], a[K], b[K], c[K];
  size_t i, j;
  int same = 1;
  imu_kf_cv_params prm = {K, dt, q, r, p0, p0v};
  imu_kf_cv_state st = {s1[0], s1[1], s1[2], s1[3], s1[4], 0};
  fill_random_walk();
  CHECK(imu_kf_cv_run(&prm, &st, y, N, xo, ov, po, NULL, NULL) == IMU_OK, "cv run");
  for (j = 0; j < K; ++j) {
    x[j] = y[j];
    v[j] = 0.0;
    a[j] = p0[j];
    b[j] = 0.0;
    c[j] = p0v[j];
  }
  for (i = 1; i < N; ++i) {
    for (j = 0; j < K; ++j) {
      double xp = x[j] + dt * v[j];
      double ap = a[j] + dt * (2.0 * b[j] + dt * c[j]) + q[j] * dt * dt * dt / 3.0;
      double bp = b[j] + dt * c[j] + q[j] * dt * dt / 2.0;
      double cp = c[j] + q[j] * dt;
      double S = ap + r[j], kx = ap / S, kv = bp / S, e = y[i * K + j] - xp;
      x[j] = xp + kx * e;
      v[j] = v[j] + kv * e;
      a[j] = ap - kx * ap;
      b[j] = bp - kx * bp;
      c[j] = cp - kv * bp;
      same &= xo[i * K + j] == x[j] && ov[i * K + j] == v[j] && po[i * K + j] == a[j];
    }
  }
  CHECK(same, "cv batch is bit-identical to the plain recursion");
}

/* Constant velocity, chunked equals one shot. */
static void test_cv_chunks(void) {
  double q[K] = {1e-3, 1e-1, 10.0}, r[K] = {1e-2, 2e-2, 3e-2}, p0[K] = {1e-2, 1e-2, 1e-2};
  double p0v[K] = {1.0, 2.0, 3.0}, s1[5][K], s2[5][K];
  imu_kf_cv_params prm = {K, 0.005, q, r, p0, p0v};
  imu_kf_cv_state st = {s1[0], s1[1], s1[2], s1[3], s1[4], 0};
  imu_kf_cv_state st2 = {s2[0], s2[1], s2[2], s2[3], s2[4], 0};
  fill_random_walk();
  CHECK(imu_kf_cv_run(&prm, &st, y, N, xo, NULL, po, NULL, NULL) == IMU_OK, "cv one shot");
  CHECK(imu_kf_cv_run(&prm, &st2, y, 1001, xo2, NULL, po2, NULL, NULL) == IMU_OK, "cv chunk 1");
  CHECK(imu_kf_cv_run(&prm, &st2, y + 1001 * K, N - 1001, xo2 + 1001 * K, NULL, po2 + 1001 * K,
                      NULL, NULL) == IMU_OK,
        "cv chunk 2");
  CHECK(memcmp(xo, xo2, sizeof xo) == 0 && memcmp(po, po2, sizeof po) == 0,
        "cv chunked filtering is bit-identical to one shot");
}

int main(void) {
  test_check();
  test_first_samples();
  test_steady_state();
  test_matches_plain_recursion();
  test_chunks_equal_one_shot();
  test_nonfinite();
  test_smoother();
  test_smoother_matches_hand_recursion();
  test_cv_ramp();
  test_cv_matches_plain_recursion();
  test_cv_chunks();
  test_cv_smoother_matches_hand_recursion();
  printf("%d passed, %d failed\n", passed, failed);
  return failed != 0;
}
