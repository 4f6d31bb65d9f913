/* Watson's 2013 quaternion + gyro-bias EKF (see include/imucore/ekf_thesis.h). */
#include <math.h>
#include <string.h>

#include "imucore/ekf_thesis.h"
#include "imucore/quat.h"

#define NX IMU_EKF_THESIS_NX

const imu_ekf_thesis_params imu_ekf_thesis_params_default = IMU_EKF_THESIS_PARAMS_DEFAULT;

static int finite3(const double v[3]) { return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]); }

imu_status imu_ekf_thesis_check(const imu_ekf_thesis_params *params) {
  if (params == NULL) {
    return IMU_ERR_NULL;
  }
  if (!(params->q_bias >= 0.0) || !isfinite(params->q_bias) || !(params->q_quat >= 0.0) ||
      !isfinite(params->q_quat) || !(params->r_acc > 0.0) || !isfinite(params->r_acc) ||
      !(params->r_mag > 0.0) || !isfinite(params->r_mag) || !(params->p0 > 0.0) ||
      !isfinite(params->p0)) {
    return IMU_ERR_VALUE;
  }
  if ((params->use_mag != 0 && params->use_mag != 1) ||
      (params->init_from_sample != 0 && params->init_from_sample != 1)) {
    return IMU_ERR_VALUE;
  }
  return IMU_OK;
}

imu_status imu_ekf_thesis_init(imu_ekf_thesis_state *state, const imu_ekf_thesis_params *params) {
  imu_status st;
  int i;
  if (state == NULL) {
    return IMU_ERR_NULL;
  }
  st = imu_ekf_thesis_check(params);
  if (st != IMU_OK) {
    return st;
  }
  memset(state, 0, sizeof(*state));
  state->x[0] = 1.0;
  for (i = 0; i < NX; i++) {
    state->p[i * NX + i] = params->p0;
  }
  state->k = 0;
  state->started = params->init_from_sample ? 0 : 1;
  return IMU_OK;
}

/* q from the first sample: tilt from the accelerometer (up = +z ENU), heading from the
 * magnetometer's horizontal component on the ENU y (north) axis. */
static void init_from_sample(imu_ekf_thesis_state *state, const double acc[3],
                             const double mag[3]) {
  static const double up[3] = {0.0, 0.0, 1.0};
  double q[4];
  if (imu_quat_from_two_vectors(acc, up, q) != 0) {
    return; /* zero accelerometer: keep identity */
  }
  if (mag != NULL) {
    double me[3], psi, qz[4];
    imu_quat_rotate(q, mag, me);
    if (me[0] * me[0] + me[1] * me[1] > 0.0) {
      psi = atan2(me[0], me[1]); /* rotation about z that puts the horizontal field on +y */
      qz[0] = cos(0.5 * psi);
      qz[1] = 0.0;
      qz[2] = 0.0;
      qz[3] = sin(0.5 * psi);
      imu_quat_mul(qz, q, q);
    }
  }
  state->x[0] = q[0];
  state->x[1] = q[1];
  state->x[2] = q[2];
  state->x[3] = q[3];
}

/* Jacobian of h(q) = R(q)' r with respect to q = [w x y z], from the homogeneous quadratic form
 * of R(q) (R_00 = w^2 + x^2 - y^2 - z^2, ...) as in Watson's Matlab code: it differs from the
 * derivative of the unit form (R_00 = 1 - 2 (y^2 + z^2)) by a radial component, which matters to
 * the update through the correlations of P (on BROAD trial 07 the unit form gives 16.7 deg total
 * RMSE instead of 3.2). Rows h[0..2] of 4 entries each, written at h[row * 4 + col]. */
static void jac_rt(const double q[4], const double r[3], double *h) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  double r0 = r[0], r1 = r[1], r2 = r[2];
  h[0] = 2.0 * (r0 * w + r1 * z - r2 * y);
  h[1] = 2.0 * (r0 * x + r1 * y + r2 * z);
  h[2] = 2.0 * (-r0 * y + r1 * x - r2 * w);
  h[3] = 2.0 * (-r0 * z + r1 * w + r2 * x);
  h[4] = 2.0 * (-r0 * z + r1 * w + r2 * x);
  h[5] = 2.0 * (r0 * y - r1 * x + r2 * w);
  h[6] = 2.0 * (r0 * x + r1 * y + r2 * z);
  h[7] = 2.0 * (-r0 * w - r1 * z + r2 * y);
  h[8] = 2.0 * (r0 * y - r1 * x + r2 * w);
  h[9] = 2.0 * (r0 * z - r1 * w - r2 * x);
  h[10] = 2.0 * (r0 * w + r1 * z - r2 * y);
  h[11] = 2.0 * (r0 * x + r1 * y + r2 * z);
}

/* Predict over dt with the bias-corrected rate. */
static void predict(imu_ekf_thesis_state *s, const imu_ekf_thesis_params *params,
                    const double gyr[3], double dt) {
  double *x = s->x, *p = s->p;
  double wx = gyr[0] - x[4], wy = gyr[1] - x[5], wz = gyr[2] - x[6];
  double h = 0.5 * dt;
  double a[16], b[12], m[NX * NX];
  double q0 = x[0], q1 = x[1], q2 = x[2], q3 = x[3];
  int i, j, k;

  /* A = I4 + dt/2 Omega(w), B = dt/2 [[q1 q2 q3], [-q0 q3 -q2], [-q3 -q0 q1], [q2 -q1 -q0]] */
  a[0] = 1.0, a[1] = -h * wx, a[2] = -h * wy, a[3] = -h * wz;
  a[4] = h * wx, a[5] = 1.0, a[6] = h * wz, a[7] = -h * wy;
  a[8] = h * wy, a[9] = -h * wz, a[10] = 1.0, a[11] = h * wx;
  a[12] = h * wz, a[13] = h * wy, a[14] = -h * wx, a[15] = 1.0;
  b[0] = h * q1, b[1] = h * q2, b[2] = h * q3;
  b[3] = -h * q0, b[4] = h * q3, b[5] = -h * q2;
  b[6] = -h * q3, b[7] = -h * q0, b[8] = h * q1;
  b[9] = h * q2, b[10] = -h * q1, b[11] = -h * q0;

  /* state: q <- A q (= q + dt/2 q * (0, w)), normalized; b unchanged */
  for (i = 0; i < 4; i++) {
    x[i] = a[i * 4 + 0] * q0 + a[i * 4 + 1] * q1 + a[i * 4 + 2] * q2 + a[i * 4 + 3] * q3;
  }
  (void)imu_quat_normalize(x);

  /* m = F P: rows 0..3 = A P[0:4, :] + B P[4:7, :], rows 4..6 = P[4:7, :] */
  for (i = 0; i < 4; i++) {
    for (j = 0; j < NX; j++) {
      double acc = 0.0;
      for (k = 0; k < 4; k++) {
        acc += a[i * 4 + k] * p[k * NX + j];
      }
      for (k = 0; k < 3; k++) {
        acc += b[i * 3 + k] * p[(4 + k) * NX + j];
      }
      m[i * NX + j] = acc;
    }
  }
  for (i = 4; i < NX; i++) {
    for (j = 0; j < NX; j++) {
      m[i * NX + j] = p[i * NX + j];
    }
  }
  /* P = m F' (symmetric: the upper triangle, mirrored): columns 0..3 = m[:, 0:4] A' +
   * m[:, 4:7] B', columns 4..6 = m[:, 4:7] */
  for (j = 0; j < 4; j++) {
    for (i = 0; i <= j; i++) {
      double acc = 0.0;
      for (k = 0; k < 4; k++) {
        acc += m[i * NX + k] * a[j * 4 + k];
      }
      for (k = 0; k < 3; k++) {
        acc += m[i * NX + 4 + k] * b[j * 3 + k];
      }
      p[i * NX + j] = acc;
      p[j * NX + i] = acc;
    }
  }
  for (i = 0; i < NX; i++) {
    for (j = 4; j < NX; j++) {
      if (j >= i) {
        p[i * NX + j] = m[i * NX + j];
        p[j * NX + i] = m[i * NX + j];
      }
    }
  }
  for (i = 0; i < 4; i++) {
    p[i * NX + i] += params->q_quat;
  }
  for (i = 4; i < NX; i++) {
    p[i * NX + i] += params->q_bias;
  }
}

/* Update with nm = 3 or 6 stacked unit-vector measurements z, predictions hz, Jacobian rows hq
 * (nm x 4, the bias columns being zero) and variances rv (R diagonal).
 *
 * With a diagonal R the batch update K = P H' (H P H' + R)^-1 equals nm scalar updates in turn,
 * each on the covariance left by the previous one, with H and h linearized once at the predicted
 * state (innovation z_j - h_j - H_j dx, dx the correction so far): the same estimate, at about
 * half the cost of the 6 x 6 solve. Returns 0, or -1 when an innovation variance is not positive
 * (state untouched up to that measurement: cannot happen with R > 0 and P >= 0). */
static inline int update(imu_ekf_thesis_state *s, const int nm, const double *z, const double *hz,
                         const double *hq, const double *rv) {
  double *x = s->x, *p = s->p;
  double dx[NX] = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
  double ph[NX], kg[NX];
  int i, j, l;
  for (j = 0; j < nm; j++) {
    const double *h = hq + 4 * j;
    double sv, inn, sinv;
    for (i = 0; i < NX; i++) { /* ph = P h' (P symmetric, stored in full) */
      ph[i] =
          p[i * NX + 0] * h[0] + p[i * NX + 1] * h[1] + p[i * NX + 2] * h[2] + p[i * NX + 3] * h[3];
    }
    sv = h[0] * ph[0] + h[1] * ph[1] + h[2] * ph[2] + h[3] * ph[3] + rv[j];
    if (!(sv > 0.0)) {
      return -1;
    }
    sinv = 1.0 / sv;
    inn = z[j] - hz[j] - (h[0] * dx[0] + h[1] * dx[1] + h[2] * dx[2] + h[3] * dx[3]);
    for (i = 0; i < NX; i++) {
      kg[i] = ph[i] * sinv;
      dx[i] += kg[i] * inn;
    }
    for (i = 0; i < NX; i++) { /* P <- P - k ph' (symmetric: upper triangle, mirrored) */
      for (l = i; l < NX; l++) {
        double v = p[i * NX + l] - kg[i] * ph[l];
        p[i * NX + l] = v;
        p[l * NX + i] = v;
      }
    }
  }
  for (i = 0; i < NX; i++) {
    x[i] += dx[i];
  }
  (void)imu_quat_normalize(x);
  return 0;
}

/* 1 when the state is usable: q, b and P finite and q of unit norm (|q|^2 within 1e-6 of 1). */
static int state_ok(const imu_ekf_thesis_state *s) {
  /* v * 0 is 0 for a finite v and NaN otherwise; four independent sums keep the check short
   * (a serial chain of 56 additions cost 14 % of a step; this check and the state copy ~5 %) */
  double z0 = 0.0, z1 = 0.0, z2 = 0.0, z3 = 0.0, n2;
  int i;
  for (i = 0; i + 3 < NX * NX; i += 4) {
    z0 += s->p[i] * 0.0;
    z1 += s->p[i + 1] * 0.0;
    z2 += s->p[i + 2] * 0.0;
    z3 += s->p[i + 3] * 0.0;
  }
  for (; i < NX * NX; i++) {
    z0 += s->p[i] * 0.0;
  }
  for (i = 0; i < NX; i++) {
    z1 += s->x[i] * 0.0;
  }
  if (!(z0 + z1 + z2 + z3 == 0.0)) { /* a NaN or an infinity in q, b or P */
    return 0;
  }
  n2 = s->x[0] * s->x[0] + s->x[1] * s->x[1] + s->x[2] * s->x[2] + s->x[3] * s->x[3];
  return fabs(n2 - 1.0) <= 1e-6;
}

imu_status imu_ekf_thesis_step(imu_ekf_thesis_state *state, const imu_ekf_thesis_params *params,
                               const double acc[3], const double gyr[3], const double mag[3],
                               double dt, double q_out[4]) {
  static const double down[3] = {0.0, 0.0, -1.0};
  double z[6], hz[6], hq[24], rv[6];
  double na, nm2 = 0.0;
  int nmeas = 0, use_mag;
  imu_ekf_thesis_state saved;
  if (state == NULL || params == NULL || acc == NULL || gyr == NULL) {
    return IMU_ERR_NULL;
  }
  if (!(dt > 0.0) || !(dt <= IMU_EKF_THESIS_DT_MAX)) { /* also rejects NaN and infinity */
    return IMU_ERR_VALUE;
  }
  use_mag = params->use_mag && mag != NULL;
  if (!finite3(acc) || !finite3(gyr) || (use_mag && !finite3(mag))) {
    return IMU_ERR_NONFINITE;
  }
  saved = *state; /* restored when the step would leave a non-finite or non-unit state */
  if (!state->started) {
    init_from_sample(state, acc, use_mag ? mag : NULL);
    state->started = 1;
  }
  predict(state, params, gyr, dt);

  na = sqrt(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2]);
  if (na > 0.0) {
    /* Watson's filter takes the negated specific force and predicts R(q)' [0 0 -1] */
    z[0] = -acc[0] / na;
    z[1] = -acc[1] / na;
    z[2] = -acc[2] / na;
    imu_quat_rotate_inv(state->x, down, hz);
    jac_rt(state->x, down, hq);
    rv[0] = rv[1] = rv[2] = params->r_acc;
    nmeas = 3;
  }
  if (use_mag) {
    nm2 = sqrt(mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2]);
  }
  if (nm2 > 0.0) {
    double mu[3], me[3], bref[3];
    mu[0] = mag[0] / nm2;
    mu[1] = mag[1] / nm2;
    mu[2] = mag[2] / nm2;
    imu_quat_rotate(state->x, mu, me);
    bref[0] = 0.0; /* ENU: the horizontal reference is north = +y */
    bref[1] = sqrt(me[0] * me[0] + me[1] * me[1]);
    bref[2] = me[2];
    z[nmeas + 0] = mu[0];
    z[nmeas + 1] = mu[1];
    z[nmeas + 2] = mu[2];
    imu_quat_rotate_inv(state->x, bref, hz + nmeas);
    jac_rt(state->x, bref, hq + 4 * nmeas);
    rv[nmeas + 0] = rv[nmeas + 1] = rv[nmeas + 2] = params->r_mag;
    nmeas += 3;
  }
  /* literal sizes, so that the compiler specializes the inlined update */
  if ((nmeas == 6 && update(state, 6, z, hz, hq, rv) != 0) ||
      (nmeas == 3 && update(state, 3, z, hz, hq, rv) != 0)) {
    /* a non-positive innovation variance: from an overflowed prediction (non-finite P), as
     * R > 0 and P positive semi-definite rule it out otherwise */
    imu_status why = state_ok(state) ? IMU_ERR_VALUE : IMU_ERR_NONFINITE;
    *state = saved;
    return why;
  }
  if (!state_ok(state)) { /* overflow from extreme (finite) inputs: refuse the step */
    *state = saved;
    return IMU_ERR_NONFINITE;
  }
  state->k++;
  if (q_out != NULL) {
    q_out[0] = state->x[0];
    q_out[1] = state->x[1];
    q_out[2] = state->x[2];
    q_out[3] = state->x[3];
  }
  return IMU_OK;
}

imu_status imu_ekf_thesis_run(imu_ekf_thesis_state *state, const imu_ekf_thesis_params *params,
                              const double *acc, const double *gyr, const double *mag, size_t n,
                              double dt, const double *t, double *q_out, double *bias_out,
                              size_t *done) {
  size_t i;
  imu_status st;
  if (done != NULL) {
    *done = 0;
  }
  if (state == NULL || params == NULL || acc == NULL || gyr == NULL) {
    return IMU_ERR_NULL;
  }
  st = imu_ekf_thesis_check(params);
  if (st != IMU_OK) {
    return st;
  }
  if (!(dt > 0.0) || !(dt <= IMU_EKF_THESIS_DT_MAX)) {
    return IMU_ERR_VALUE;
  }
  for (i = 0; i < n; i++) {
    double step = dt;
    if (t != NULL && i > 0) {
      step = t[i] - t[i - 1];
      if (!isfinite(step)) {
        st = IMU_ERR_NONFINITE;
      } else if (!(step > 0.0)) {
        st = IMU_ERR_VALUE;
      }
    }
    if (st == IMU_OK) {
      st = imu_ekf_thesis_step(state, params, acc + 3 * i, gyr + 3 * i,
                               mag != NULL ? mag + 3 * i : NULL, step,
                               q_out != NULL ? q_out + 4 * i : NULL);
    }
    if (st != IMU_OK) {
      if (done != NULL) {
        *done = i;
      }
      return st;
    }
    if (bias_out != NULL) {
      bias_out[3 * i + 0] = state->x[4];
      bias_out[3 * i + 1] = state->x[5];
      bias_out[3 * i + 2] = state->x[6];
    }
  }
  if (done != NULL) {
    *done = n;
  }
  return IMU_OK;
}
