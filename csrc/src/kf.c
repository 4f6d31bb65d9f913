/* Diagonal-noise linear Kalman filters and their RTS smoothers (see include/imucore/kf.h). */
#include "imucore/kf.h"

#include <math.h>
#include <string.h>

/* The running state is copied into fixed-size locals (IMU_KF_MAX_AXES) so that a batch can be
 * abandoned on non-finite input without touching the caller's state, and so the hot loop does
 * not reload it through pointers that might alias the sample buffers. */

static int finite_nonneg(double v) { return isfinite(v) && v >= 0.0; }

static imu_status check_arrays(size_t k, const double *q, const double *r, const double *p0) {
  size_t j;
  if (q == NULL || r == NULL || p0 == NULL) {
    return IMU_ERR_NULL;
  }
  if (k == 0 || k > IMU_KF_MAX_AXES) {
    return IMU_ERR_SIZE;
  }
  for (j = 0; j < k; ++j) {
    if (!finite_nonneg(q[j]) || !isfinite(r[j]) || r[j] <= 0.0 || !finite_nonneg(p0[j])) {
      return IMU_ERR_VALUE;
    }
  }
  return IMU_OK;
}

imu_status imu_kf_rw_check(const imu_kf_rw_params *params) {
  if (params == NULL) {
    return IMU_ERR_NULL;
  }
  return check_arrays(params->k, params->q, params->r, params->p0);
}

/* ------------------------------------------------------------------------ random walk */

/* Store row i of the state into the optional (n, k) outputs. */
static inline void rw_store(size_t k, size_t i, const double *x, const double *p, double *out_x,
                            double *out_p) {
  size_t j;
  if (out_x != NULL) {
    for (j = 0; j < k; ++j) {
      out_x[i * k + j] = x[j];
    }
  }
  if (out_p != NULL) {
    for (j = 0; j < k; ++j) {
      out_p[i * k + j] = p[j];
    }
  }
}

/* One batch over n rows for k axes (k is a literal at the k == 3 call site, so the compiler
 * unrolls the axis loop and keeps the state in registers). Returns 0 if the final state is not
 * finite (a non-finite sample was seen).
 *
 * The variance recursion does not depend on the data. Once it reaches a fixed point (P after an
 * update equals, bit for bit, P before it, on every axis), every later gain and variance is the
 * same double, so the rest of the batch runs the update of x alone with that gain: the same
 * results bit for bit, without the division on the critical path. */
static inline int rw_kernel(size_t k, const double *q, const double *r, double *x, double *p,
                            const double *y, size_t n, double *out_x, double *out_p) {
  double g[IMU_KF_MAX_AXES];
  size_t i = 0, j;
  int ok = 1, settled = 0;
  while (i < n && !settled) {
    const double *yi = y + i * k;
    settled = 1;
    for (j = 0; j < k; ++j) {
      double pp = p[j] + q[j];        /* predict: P' = P + Q */
      double gain = pp / (pp + r[j]); /* K = P' / (P' + R) */
      double pn = (1.0 - gain) * pp;  /* P = (1 - K) P' */
      x[j] += gain * (yi[j] - x[j]);  /* x = x' + K (y - x') */
      settled &= pn == p[j];
      p[j] = pn;
      g[j] = gain;
    }
    rw_store(k, i, x, p, out_x, out_p);
    ++i;
  }
  for (; i < n; ++i) { /* steady state: constant gain g, constant variance p */
    const double *yi = y + i * k;
    for (j = 0; j < k; ++j) {
      x[j] += g[j] * (yi[j] - x[j]);
    }
    rw_store(k, i, x, p, out_x, out_p);
  }
  for (j = 0; j < k; ++j) {
    ok &= isfinite(x[j]) && isfinite(p[j]);
  }
  return ok;
}

imu_status imu_kf_rw_run(const imu_kf_rw_params *params, imu_kf_rw_state *state, const double *y,
                         size_t n, double *out_x, double *out_p) {
  double x[IMU_KF_MAX_AXES], p[IMU_KF_MAX_AXES], q[IMU_KF_MAX_AXES], r[IMU_KF_MAX_AXES];
  size_t j, k, start = 0;
  int ok;
  imu_status st = imu_kf_rw_check(params);
  if (st != IMU_OK) {
    return st;
  }
  if (state == NULL || state->x == NULL || state->p == NULL || (n > 0 && y == NULL)) {
    return IMU_ERR_NULL;
  }
  if (n == 0) {
    return IMU_OK;
  }
  k = params->k;
  memcpy(q, params->q, k * sizeof(double));
  memcpy(r, params->r, k * sizeof(double));
  if (state->initialised) {
    memcpy(x, state->x, k * sizeof(double));
    memcpy(p, state->p, k * sizeof(double));
  } else {
    /* The thesis's first sample: x_0 = y_0 with P_0 = p0, no update. */
    for (j = 0; j < k; ++j) {
      x[j] = y[j];
      p[j] = params->p0[j];
      if (out_x != NULL) {
        out_x[j] = x[j];
      }
      if (out_p != NULL) {
        out_p[j] = p[j];
      }
    }
    start = 1;
  }
  if (k == 3) {
    ok = rw_kernel(3, q, r, x, p, y + 3 * start, n - start, out_x ? out_x + 3 * start : NULL,
                   out_p ? out_p + 3 * start : NULL);
  } else {
    ok = rw_kernel(k, q, r, x, p, y + k * start, n - start, out_x ? out_x + k * start : NULL,
                   out_p ? out_p + k * start : NULL);
  }
  if (!ok) {
    return IMU_ERR_NONFINITE;
  }
  memcpy(state->x, x, k * sizeof(double));
  memcpy(state->p, p, k * sizeof(double));
  state->initialised = 1;
  return IMU_OK;
}

imu_status imu_kf_rw_smooth(const imu_kf_rw_params *params, size_t n, const double *x,
                            const double *p, double *out_x, double *out_p) {
  double xs[IMU_KF_MAX_AXES], ps[IMU_KF_MAX_AXES];
  size_t i, j, k;
  if (params == NULL || params->q == NULL || x == NULL || p == NULL || out_x == NULL) {
    return IMU_ERR_NULL;
  }
  k = params->k;
  if (k == 0 || k > IMU_KF_MAX_AXES || n == 0) {
    return IMU_ERR_SIZE;
  }
  for (j = 0; j < k; ++j) {
    if (!finite_nonneg(params->q[j])) {
      return IMU_ERR_VALUE;
    }
    /* Terminal condition: the last row is already "smoothed". */
    xs[j] = x[(n - 1) * k + j];
    ps[j] = p[(n - 1) * k + j];
    out_x[(n - 1) * k + j] = xs[j];
    if (out_p != NULL) {
      out_p[(n - 1) * k + j] = ps[j];
    }
  }
  for (i = n - 1; i-- > 0;) {
    for (j = 0; j < k; ++j) {
      double pf = p[i * k + j];
      double pp = pf + params->q[j]; /* P'_{t+1} = P_t + Q */
      double g = pp > 0.0 ? pf / pp : 0.0;
      xs[j] = x[i * k + j] + g * (xs[j] - x[i * k + j]);
      ps[j] = pf + g * g * (ps[j] - pp);
      out_x[i * k + j] = xs[j];
      if (out_p != NULL) {
        out_p[i * k + j] = ps[j];
      }
    }
  }
  return IMU_OK;
}

/* ------------------------------------------------------------------ constant velocity */

imu_status imu_kf_cv_check(const imu_kf_cv_params *params) {
  size_t j;
  imu_status st;
  if (params == NULL || params->p0v == NULL) {
    return IMU_ERR_NULL;
  }
  st = check_arrays(params->k, params->q, params->r, params->p0);
  if (st != IMU_OK) {
    return st;
  }
  if (!isfinite(params->dt) || params->dt <= 0.0) {
    return IMU_ERR_VALUE;
  }
  for (j = 0; j < params->k; ++j) {
    if (!finite_nonneg(params->p0v[j])) {
      return IMU_ERR_VALUE;
    }
  }
  return IMU_OK;
}

/* The 2 x 2 state of one axis. */
typedef struct cv_axis {
  double x, v, a, b, c; /* mean [x, v] and covariance [[a, b], [b, c]] */
} cv_axis;

/* Process noise of one axis for spectral density q and step dt. */
typedef struct cv_noise {
  double qa, qb, qc; /* q dt^3 / 3, q dt^2 / 2, q dt */
} cv_noise;

static cv_noise cv_noise_for(double q, double dt) {
  cv_noise w;
  w.qa = q * dt * dt * dt / 3.0;
  w.qb = q * dt * dt / 2.0;
  w.qc = q * dt;
  return w;
}

/* Predict: x' = F x, P' = F P F' + Q with F = [[1, dt], [0, 1]]. */
static cv_axis cv_predict(cv_axis s, double dt, cv_noise w) {
  cv_axis o;
  o.x = s.x + dt * s.v;
  o.v = s.v;
  o.a = s.a + dt * (2.0 * s.b + dt * s.c) + w.qa;
  o.b = s.b + dt * s.c + w.qb;
  o.c = s.c + w.qc;
  return o;
}

/* Update with y: K = P' H' / (H P' H' + r), H = [1, 0]; P = (I - K H) P'. */
static cv_axis cv_update(cv_axis s, double y, double r) {
  double S = s.a + r;
  double kx = s.a / S, kv = s.b / S, e = y - s.x;
  cv_axis o;
  o.x = s.x + kx * e;
  o.v = s.v + kv * e;
  o.a = s.a - kx * s.a;
  o.b = s.b - kx * s.b;
  o.c = s.c - kv * s.b;
  return o;
}

static void cv_store(double *out, size_t idx, double value) {
  if (out != NULL) {
    out[idx] = value;
  }
}

/* Row i of every axis into the optional (n, k) outputs. */
static void cv_store_row(size_t k, size_t i, const cv_axis *s, double *out_x, double *out_v,
                         double *out_pxx, double *out_pxv, double *out_pvv) {
  size_t j;
  for (j = 0; j < k; ++j) {
    size_t idx = i * k + j;
    cv_store(out_x, idx, s[j].x);
    cv_store(out_v, idx, s[j].v);
    cv_store(out_pxx, idx, s[j].a);
    cv_store(out_pxv, idx, s[j].b);
    cv_store(out_pvv, idx, s[j].c);
  }
}

imu_status imu_kf_cv_run(const imu_kf_cv_params *params, imu_kf_cv_state *state, const double *y,
                         size_t n, double *out_x, double *out_v, double *out_pxx, double *out_pxv,
                         double *out_pvv) {
  cv_axis s[IMU_KF_MAX_AXES];
  cv_noise w[IMU_KF_MAX_AXES];
  double kx[IMU_KF_MAX_AXES], kv[IMU_KF_MAX_AXES];
  size_t i, j, k;
  int ok = 1, settled = 0;
  imu_status st = imu_kf_cv_check(params);
  if (st != IMU_OK) {
    return st;
  }
  if (state == NULL || state->x == NULL || state->v == NULL || state->pxx == NULL ||
      state->pxv == NULL || state->pvv == NULL || (n > 0 && y == NULL)) {
    return IMU_ERR_NULL;
  }
  if (n == 0) {
    return IMU_OK;
  }
  k = params->k;
  for (j = 0; j < k; ++j) {
    w[j] = cv_noise_for(params->q[j], params->dt);
    if (state->initialised) {
      s[j].x = state->x[j];
      s[j].v = state->v[j];
      s[j].a = state->pxx[j];
      s[j].b = state->pxv[j];
      s[j].c = state->pvv[j];
    } else {
      s[j].x = y[j];
      s[j].v = 0.0;
      s[j].a = params->p0[j];
      s[j].b = 0.0;
      s[j].c = params->p0v[j];
    }
  }
  i = 0;
  if (!state->initialised) { /* the first row only initialises */
    cv_store_row(k, 0, s, out_x, out_v, out_pxx, out_pxv, out_pvv);
    i = 1;
  }
  /* As for the random walk: once the covariance is at its bit-exact fixed point, the gains are
   * constant and only the mean is updated (same operations, same results). */
  while (i < n && !settled) {
    settled = 1;
    for (j = 0; j < k; ++j) {
      cv_axis pr = cv_predict(s[j], params->dt, w[j]);
      cv_axis nx = cv_update(pr, y[i * k + j], params->r[j]);
      settled &= nx.a == s[j].a && nx.b == s[j].b && nx.c == s[j].c;
      kx[j] = pr.a / (pr.a + params->r[j]);
      kv[j] = pr.b / (pr.a + params->r[j]);
      s[j] = nx;
    }
    cv_store_row(k, i, s, out_x, out_v, out_pxx, out_pxv, out_pvv);
    ++i;
  }
  for (; i < n; ++i) {
    for (j = 0; j < k; ++j) {
      double xp = s[j].x + params->dt * s[j].v;
      double e = y[i * k + j] - xp;
      s[j].x = xp + kx[j] * e;
      s[j].v = s[j].v + kv[j] * e;
    }
    cv_store_row(k, i, s, out_x, out_v, out_pxx, out_pxv, out_pvv);
  }
  for (j = 0; j < k; ++j) {
    ok &= isfinite(s[j].x) && isfinite(s[j].v) && isfinite(s[j].a) && isfinite(s[j].b) &&
          isfinite(s[j].c);
  }
  if (!ok) {
    return IMU_ERR_NONFINITE;
  }
  for (j = 0; j < k; ++j) {
    state->x[j] = s[j].x;
    state->v[j] = s[j].v;
    state->pxx[j] = s[j].a;
    state->pxv[j] = s[j].b;
    state->pvv[j] = s[j].c;
  }
  state->initialised = 1;
  return IMU_OK;
}

imu_status imu_kf_cv_smooth(const imu_kf_cv_params *params, size_t n, double *x, double *v,
                            double *pxx, double *pxv, double *pvv) {
  cv_noise w[IMU_KF_MAX_AXES];
  size_t i, j, k;
  double dt;
  if (params == NULL || params->q == NULL || x == NULL || v == NULL || pxx == NULL || pxv == NULL ||
      pvv == NULL) {
    return IMU_ERR_NULL;
  }
  k = params->k;
  dt = params->dt;
  if (k == 0 || k > IMU_KF_MAX_AXES || n == 0) {
    return IMU_ERR_SIZE;
  }
  if (!isfinite(dt) || dt <= 0.0) {
    return IMU_ERR_VALUE;
  }
  for (j = 0; j < k; ++j) {
    if (!finite_nonneg(params->q[j])) {
      return IMU_ERR_VALUE;
    }
    w[j] = cv_noise_for(params->q[j], dt);
  }
  for (i = n - 1; i-- > 0;) {
    for (j = 0; j < k; ++j) {
      size_t t = i * k + j, u = (i + 1) * k + j;
      cv_axis f, pr;
      double det, g00, g01, g10, g11, fa, fb, fc, fd, dx, dv, d0, d1, d2, h00, h01, h10, h11;
      f.x = x[t];
      f.v = v[t];
      f.a = pxx[t];
      f.b = pxv[t];
      f.c = pvv[t];
      pr = cv_predict(f, dt, w[j]);
      det = pr.a * pr.c - pr.b * pr.b;
      if (!(det > 0.0) || !isfinite(det)) {
        return IMU_ERR_VALUE;
      }
      /* P F' = [[a + dt b, b], [b + dt c, c]]; G = P F' P'^-1. */
      fa = f.a + dt * f.b;
      fb = f.b;
      fc = f.b + dt * f.c;
      fd = f.c;
      g00 = (fa * pr.c - fb * pr.b) / det;
      g01 = (fb * pr.a - fa * pr.b) / det;
      g10 = (fc * pr.c - fd * pr.b) / det;
      g11 = (fd * pr.a - fc * pr.b) / det;
      dx = x[u] - pr.x;
      dv = v[u] - pr.v;
      x[t] = f.x + g00 * dx + g01 * dv;
      v[t] = f.v + g10 * dx + g11 * dv;
      /* Ps = P + G D G' with D = Ps_{t+1} - P'_{t+1}. */
      d0 = pxx[u] - pr.a;
      d1 = pxv[u] - pr.b;
      d2 = pvv[u] - pr.c;
      h00 = g00 * d0 + g01 * d1;
      h01 = g00 * d1 + g01 * d2;
      h10 = g10 * d0 + g11 * d1;
      h11 = g10 * d1 + g11 * d2;
      pxx[t] = f.a + h00 * g00 + h01 * g01;
      pxv[t] = f.b + h00 * g10 + h01 * g11;
      pvv[t] = f.c + h10 * g10 + h11 * g11;
      if (!isfinite(x[t]) || !isfinite(v[t]) || !isfinite(pxx[t]) || !isfinite(pxv[t]) ||
          !isfinite(pvv[t])) {
        return IMU_ERR_NONFINITE; /* an intermediate overflowed (variances near DBL_MAX) */
      }
    }
  }
  return IMU_OK;
}
