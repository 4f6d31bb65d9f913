/* imulab's modern attitude estimator: see include/imucore/ahrs.h for the design. */
#include "imucore/ahrs.h"
#include "imucore/quat.h"

#include <math.h>
#include <string.h>

#define AHRS_PI 3.14159265358979323846

const imu_ahrs_params imu_ahrs_params_default = {
    3.0,                     /* tau_acc s */
    0.5,                     /* tau_acc_rest s */
    20.0,                    /* tau_mag s */
    0.005 * AHRS_PI / 180.0, /* gyr_noise rad/s/sqrt(Hz) (MPU-6050: 0.005 deg/s/sqrt(Hz)) */
    400e-6 * 9.80665,        /* acc_noise m/s^2/sqrt(Hz) (MPU-6050: 400 ug/sqrt(Hz)) */
    3.0,                     /* rest_k */
    0.2 * AHRS_PI / 180.0,   /* rest_gyr_floor rad/s */
    0.05,                    /* rest_acc_floor m/s^2 */
    0.5,                     /* rest_tau s */
    1.5,                     /* rest_min_time s */
    10.0,                    /* bias_tau_rest s */
    30.0,                    /* bias_tau_motion s */
    0.5 * AHRS_PI / 180.0,   /* bias_sigma_init rad/s */
    0.02 * AHRS_PI / 180.0,  /* bias_sigma_motion rad/s */
    1e-5,                    /* bias_drift rad/s/sqrt(s) */
    1.0,                     /* bias_mag */
    1.0,                     /* bias_acc_th m/s^2 */
    10.0 * AHRS_PI / 180.0,  /* bias_max rad/s (uncalibrated MEMS turn-on bias) */
    0.1,                     /* mag_norm_th */
    10.0 * AHRS_PI / 180.0,  /* mag_dip_th rad */
    20.0,                    /* mag_ref_tau s */
    20.0,                    /* mag_new_time s */
    20.0 * AHRS_PI / 180.0,  /* mag_new_min_gyr rad/s */
    0.0,                     /* mag_delay s */
    1.0,                     /* mag_delay_auto */
    2.0,                     /* mag_gyr_ref rad/s */
    1.0,                     /* tau_mag_min s */
    10.0 * AHRS_PI / 180.0,  /* mag_head_th rad */
    1.0,                     /* mag_head_tau s */
    60.0,                    /* mag_reject_max s */
    0.0,                     /* rest_bias_th rad/s (off) */
    1.0,                     /* rest_kalman */
    5.0,                     /* mag_hi_tau s */
    5.0,                     /* mag_hi_time s */
    3.0,                     /* rest_clip */
    0.0,                     /* mag_lin_ref m/s^2 (off) */
    40.0,                    /* tau_mag_offline s */
};

/* ---- quaternion helpers (w, x, y, z): imucore/quat.h, plus a normalize that falls back to
 * the identity for a zero quaternion ---- */

static inline void q_normalize(double q[4]) {
  if (imu_quat_normalize(q) != 0) {
    q[0] = 1.0;
    q[1] = q[2] = q[3] = 0.0;
  }
}

/* cos and sin of a half angle h, exact for large h, 4th-order series for small h. */
static inline void half_cs(double h, double *c, double *s_over_h) {
  if (fabs(h) < 0.05) {
    double h2 = h * h;
    *c = 1.0 - h2 * (0.5 - h2 / 24.0);
    *s_over_h = 1.0 - h2 * (1.0 / 6.0 - h2 / 120.0);
  } else {
    *c = cos(h);
    *s_over_h = sin(h) / h;
  }
}

static int finite3(const double v[3]) { return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]); }

/* IMU_OK for a usable sample triad (NULL allowed for an absent magnetometer), IMU_ERR_NONFINITE
 * for NaN or inf, IMU_ERR_VALUE beyond IMU_AHRS_MAX_ABS (found by the libFuzzer harness: a gyro
 * reading of -8.7e307 rad/s turned the quaternion into NaN with IMU_OK). */
static imu_status check_sample(const double *acc, const double *gyr, const double *mag) {
  if (!finite3(acc) || !finite3(gyr) || (mag != NULL && !finite3(mag))) {
    return IMU_ERR_NONFINITE;
  }
  for (int i = 0; i < 3; ++i) {
    if (fabs(acc[i]) > IMU_AHRS_MAX_ABS || fabs(gyr[i]) > IMU_AHRS_MAX_ABS ||
        (mag != NULL && fabs(mag[i]) > IMU_AHRS_MAX_ABS)) {
      return IMU_ERR_VALUE;
    }
  }
  return IMU_OK;
}

static imu_status check_params(const imu_ahrs_params *p) {
  /* Written as !(x > 0) so NaN fails too. */
  if (!(p->tau_acc > 0.0) || !(p->tau_acc_rest >= 0.0) || !isfinite(p->tau_acc_rest) ||
      !(p->tau_mag > 0.0) || !(p->gyr_noise > 0.0) || !(p->acc_noise > 0.0) || !(p->rest_k > 0.0) ||
      !(p->rest_gyr_floor >= 0.0) || !(p->rest_acc_floor >= 0.0) || !(p->rest_tau > 0.0) ||
      !(p->rest_min_time >= 0.0) || !(p->bias_tau_rest > 0.0) || !(p->bias_tau_motion >= 0.0) ||
      !(p->bias_max > 0.0) || !(p->bias_acc_th > 0.0) || !(p->bias_sigma_init > 0.0) ||
      !isfinite(p->bias_sigma_init) || !(p->bias_sigma_motion > 0.0) ||
      !isfinite(p->bias_sigma_motion) || !(p->bias_drift >= 0.0) || !isfinite(p->bias_drift) ||
      !(p->mag_norm_th > 0.0) || !(p->mag_dip_th > 0.0) || !(p->mag_ref_tau > 0.0) ||
      !(p->mag_new_time > 0.0) || !(p->mag_new_min_gyr >= 0.0) || !(p->mag_delay >= 0.0) ||
      !(p->mag_delay < 1.0) || !(p->mag_delay_auto == 0.0 || p->mag_delay_auto == 1.0)) {
    return IMU_ERR_VALUE;
  }
  if (!(p->mag_gyr_ref >= 0.0) || !isfinite(p->mag_gyr_ref) || !(p->tau_mag_min > 0.0) ||
      !isfinite(p->tau_mag_min) || !(p->mag_head_th >= 0.0) || !isfinite(p->mag_head_th) ||
      !(p->mag_head_tau > 0.0) || !isfinite(p->mag_head_tau) || !(p->mag_reject_max > 0.0) ||
      !isfinite(p->mag_reject_max) || !(p->rest_bias_th >= 0.0) || !isfinite(p->rest_bias_th) ||
      !(p->rest_kalman == 0.0 || p->rest_kalman == 1.0) || !(p->mag_hi_tau >= 0.0) ||
      !isfinite(p->mag_hi_tau) || !(p->mag_hi_time > 0.0) || !isfinite(p->mag_hi_time) ||
      !(p->rest_clip >= 0.0) || !isfinite(p->rest_clip) || !(p->mag_lin_ref >= 0.0) ||
      !isfinite(p->mag_lin_ref) || !(p->tau_mag_offline >= 0.0) || !isfinite(p->tau_mag_offline)) {
    return IMU_ERR_VALUE;
  }
  if (!isfinite(p->tau_acc) || !isfinite(p->tau_mag) || !isfinite(p->gyr_noise) ||
      !isfinite(p->acc_noise) || !isfinite(p->rest_k) || !isfinite(p->rest_gyr_floor) ||
      !isfinite(p->rest_acc_floor) || !isfinite(p->rest_tau) || !isfinite(p->rest_min_time) ||
      !isfinite(p->bias_tau_rest) || !isfinite(p->bias_tau_motion) || !isfinite(p->bias_max) ||
      !isfinite(p->mag_norm_th) || !isfinite(p->mag_dip_th) || !isfinite(p->mag_ref_tau) ||
      !isfinite(p->mag_new_time) || !isfinite(p->mag_new_min_gyr)) {
    return IMU_ERR_VALUE;
  }
  return IMU_OK;
}

static double gain_from_tau(double tau, double dt) { return 1.0 - exp(-dt / tau); }

imu_status imu_ahrs_init(imu_ahrs_state *s, const imu_ahrs_params *p, double fs) {
  imu_status st;
  double dt, fc, c, d, sg2, sa2, thg, tha;
  if (s == NULL) {
    return IMU_ERR_NULL;
  }
  if (p == NULL) {
    p = &imu_ahrs_params_default;
  }
  st = check_params(p);
  if (st != IMU_OK) {
    return st;
  }
  if (!isfinite(fs) || !(fs > 0.0)) {
    return IMU_ERR_VALUE;
  }
  dt = 1.0 / fs;
  memset(s, 0, sizeof(*s));
  s->p = *p;
  s->dt = dt;
  /* 2nd-order Butterworth low-pass, cutoff sqrt(2) / (2 pi tau) so that its DC group delay is
   * tau; bilinear transform with pre-warping. */
  fc = sqrt(2.0) / (2.0 * AHRS_PI * p->tau_acc);
  if (fc >= 0.5 * fs * 0.99) {
    return IMU_ERR_VALUE; /* tau_acc too short for this rate */
  }
  c = tan(AHRS_PI * fc * dt);
  d = c * c + sqrt(2.0) * c + 1.0;
  s->acc_b[0] = c * c / d;
  s->acc_b[1] = 2.0 * s->acc_b[0];
  s->acc_b[2] = s->acc_b[0];
  s->acc_a[0] = 2.0 * (c * c - 1.0) / d;
  s->acc_a[1] = (1.0 - sqrt(2.0) * c + c * c) / d;
  s->k_rest = gain_from_tau(p->rest_tau, dt);
  s->k_acc_rest = p->tau_acc_rest > 0.0 ? gain_from_tau(p->tau_acc_rest, dt) : 0.0;
  s->k_mag = gain_from_tau(p->tau_mag, dt);
  s->k_bias_rest_min = gain_from_tau(p->bias_tau_rest, dt);
  s->k_bias_motion = p->bias_tau_motion > 0.0 ? 1.0 / p->bias_tau_motion : 0.0;
  s->gyr_var = p->gyr_noise * p->gyr_noise * fs;
  s->bias_var = p->bias_sigma_init * p->bias_sigma_init;
  s->k_mag_ref = gain_from_tau(p->mag_ref_tau, dt);
  s->k_dl = gain_from_tau(IMU_AHRS_DELAY_HP_TAU, dt);
  s->k_mag_max = gain_from_tau(p->tau_mag_min, dt);
  s->k_head = gain_from_tau(p->mag_head_tau, dt);
  s->k_hi = p->mag_hi_tau > 0.0 ? gain_from_tau(p->mag_hi_tau, dt) : 0.0;
  s->head_var = s->k_mag; /* steady state at rest: var = k / (1 - k) ~ k */
  /* Rest thresholds: the mean squared deviation of 3 axes of white noise sampled at fs is
   * 3 N^2 fs (N the density); rest if the RMS deviation is below rest_k times that. */
  sg2 = 3.0 * p->gyr_noise * p->gyr_noise * fs;
  sa2 = 3.0 * p->acc_noise * p->acc_noise * fs;
  thg = p->rest_k * sqrt(sg2);
  tha = p->rest_k * sqrt(sa2);
  if (thg < p->rest_gyr_floor) {
    thg = p->rest_gyr_floor;
  }
  if (tha < p->rest_acc_floor) {
    tha = p->rest_acc_floor;
  }
  s->rest_th_gyr2 = thg * thg;
  s->rest_th_acc2 = tha * tha;
  s->q_gyr[0] = 1.0;
  s->q_acc[0] = 1.0;
  s->q_mag[0] = 1.0;
  return IMU_OK;
}

/* Flip the processing direction (offline mode): the reversed gyro signal is -gyr, so its bias
 * is -bias; everything else carries over. */
static void ahrs_reverse(imu_ahrs_state *s) {
  int i;
  for (i = 0; i < 3; ++i) {
    s->bias[i] = -s->bias[i];
    s->rest_gyr_lp[i] = -s->rest_gyr_lp[i];
  }
  s->reversed = !s->reversed;
}

static void clip_bias(imu_ahrs_state *s) {
  int i;
  for (i = 0; i < 3; ++i) {
    if (s->bias[i] > s->p.bias_max) {
      s->bias[i] = s->p.bias_max;
    } else if (s->bias[i] < -s->p.bias_max) {
      s->bias[i] = -s->p.bias_max;
    }
  }
}

/* ---- the named steps of one sample (ahrs_step calls them in this order) ---- */

/* A candidate rest whose gyro low-pass (rad/s) is within rest_bias_th plus 3 bias sigmas of the
 * bias estimate; further away it is a slow steady rotation, not a rest. */
static int rest_consistent_with_bias(const imu_ahrs_state *s) {
  double e0 = s->rest_gyr_lp[0] - s->bias[0], e1 = s->rest_gyr_lp[1] - s->bias[1];
  double e2 = s->rest_gyr_lp[2] - s->bias[2], th = s->p.rest_bias_th + 3.0 * sqrt(s->bias_var);
  return e0 * e0 + e1 * e1 + e2 * e2 < th * th;
}

/* Motion far above the rest thresholds (squared deviation dg or da beyond rest_clip^2 times the
 * squared threshold) restarts that low-pass at the sample, and the squared deviations entering
 * their low-passes are clipped at that level: after fast motion the detector then settles in
 * about rest_tau ln(rest_clip^2) instead of rest_tau ln(deviation / threshold)^2. */
static void rest_clip_deviations(imu_ahrs_state *s, const double acc[3], const double gyr[3],
                                 double *dg, double *da) {
  double c2 = s->p.rest_clip * s->p.rest_clip;
  if (*dg > c2 * s->rest_th_gyr2) {
    memcpy(s->rest_gyr_lp, gyr, sizeof(s->rest_gyr_lp));
    *dg = c2 * s->rest_th_gyr2;
  }
  if (*da > c2 * s->rest_th_acc2) {
    memcpy(s->rest_acc_lp, acc, sizeof(s->rest_acc_lp));
    *da = c2 * s->rest_th_acc2;
  }
}

/* Rest detection: low-passed squared deviations of gyr and acc from their low-passes, below the
 * thresholds for rest_min_time; at rest the bias is the running mean of the gyro. Returns
 * IMU_AHRS_FLAG_REST or 0. */
static unsigned rest_update(imu_ahrs_state *s, const double acc[3], const double gyr[3]) {
  double dg = 0.0, da = 0.0, k;
  int below, i;
  if (s->n_samples == 0.0) {
    memcpy(s->rest_gyr_lp, gyr, sizeof(s->rest_gyr_lp));
    memcpy(s->rest_acc_lp, acc, sizeof(s->rest_acc_lp));
  }
  for (i = 0; i < 3; ++i) {
    double eg, ea;
    s->rest_gyr_lp[i] += s->k_rest * (gyr[i] - s->rest_gyr_lp[i]);
    s->rest_acc_lp[i] += s->k_rest * (acc[i] - s->rest_acc_lp[i]);
    eg = gyr[i] - s->rest_gyr_lp[i];
    ea = acc[i] - s->rest_acc_lp[i];
    dg += eg * eg;
    da += ea * ea;
  }
  if (s->p.rest_clip > 0.0) {
    rest_clip_deviations(s, acc, gyr, &dg, &da);
  }
  s->rest_dev_gyr += s->k_rest * (dg - s->rest_dev_gyr);
  s->rest_dev_acc += s->k_rest * (da - s->rest_dev_acc);
  below = s->rest_dev_gyr < s->rest_th_gyr2 && s->rest_dev_acc < s->rest_th_acc2 &&
          fabs(s->rest_gyr_lp[0]) < s->p.bias_max && fabs(s->rest_gyr_lp[1]) < s->p.bias_max &&
          fabs(s->rest_gyr_lp[2]) < s->p.bias_max;
  if (below && s->p.rest_bias_th > 0.0) {
    below = rest_consistent_with_bias(s);
  }
  if (below) {
    s->rest_time += s->dt;
  } else {
    s->rest_time = 0.0;
    s->rest_n = 0.0;
  }
  s->rest = below && s->rest_time >= s->p.rest_min_time;
  if (!s->rest) {
    return 0u;
  }
  s->rest_n += 1.0;
  if (s->p.rest_kalman != 0.0) {
    k = s->bias_var / (s->bias_var + s->gyr_var);
    if (k < s->k_bias_rest_min) {
      k = s->k_bias_rest_min;
    }
    s->bias_var *= 1.0 - k;
  } else {
    k = 1.0 / s->rest_n;
    if (k < s->k_bias_rest_min) {
      k = s->k_bias_rest_min;
    }
  }
  for (i = 0; i < 3; ++i) {
    s->bias[i] += k * (gyr[i] - s->bias[i]);
  }
  clip_bias(s);
  /* variance of that mean of white noise (per-sample variance N^2 fs) */
  if (s->bias_var > k * s->gyr_var) {
    s->bias_var = k * s->gyr_var;
  }
  return IMU_AHRS_FLAG_REST;
}

/* Gyro propagation: exact strapdown integration of w (bias removed, rad/s) into I. */
static void gyro_propagate(imu_ahrs_state *s, const double w[3]) {
  double c, soh, dq[4];
  double wn2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
  double h = 0.5 * sqrt(wn2) * s->dt;
  half_cs(h, &c, &soh);
  soh *= 0.5 * s->dt;
  dq[0] = c;
  dq[1] = w[0] * soh;
  dq[2] = w[1] * soh;
  dq[3] = w[2] * soh;
  imu_quat_mul(s->q_gyr, dq, s->q_gyr);
  q_normalize(s->q_gyr);
}

/* Sets the Butterworth delay states so that the filter sits in its steady state at acc_lp. */
static void acc_filter_hold(imu_ahrs_state *s) {
  int i;
  for (i = 0; i < 3; ++i) {
    s->acc_z1[i] = (1.0 - s->acc_b[0]) * s->acc_lp[i];
    s->acc_z2[i] = (s->acc_b[2] - s->acc_a[1]) * s->acc_lp[i];
  }
}

/* The accelerometer aI (in I, m/s^2) through the inclination low-pass: a running mean at
 * start-up, the Butterworth filter after, the fast at-rest low-pass while at rest. Also tracks
 * the linear acceleration (deviation of aI from the low-pass). */
static void acc_lowpass(imu_ahrs_state *s, const double aI[3]) {
  double e0, e1, e2;
  int i;
  if (s->acc_init_n * s->dt < s->p.tau_acc) {
    s->acc_init_n += 1.0;
    for (i = 0; i < 3; ++i) {
      s->acc_init_sum[i] += aI[i];
      s->acc_lp[i] = s->acc_init_sum[i] / s->acc_init_n;
    }
    acc_filter_hold(s);
  } else {
    for (i = 0; i < 3; ++i) {
      double y = s->acc_b[0] * aI[i] + s->acc_z1[i];
      s->acc_z1[i] = s->acc_b[1] * aI[i] - s->acc_a[0] * y + s->acc_z2[i];
      s->acc_z2[i] = s->acc_b[2] * aI[i] - s->acc_a[1] * y;
      s->acc_lp[i] = y;
    }
  }
  if (s->k_acc_rest > 0.0) {
    /* at rest there is no linear acceleration: a faster first-order low-pass, which the
     * inclination filter follows while the rest lasts */
    for (i = 0; i < 3; ++i) {
      s->acc_fast[i] += s->k_acc_rest * (aI[i] - s->acc_fast[i]);
    }
    if (s->n_samples == 0.0) {
      memcpy(s->acc_fast, aI, sizeof(s->acc_fast));
    }
    if (s->rest) {
      memcpy(s->acc_lp, s->acc_fast, sizeof(s->acc_lp));
      acc_filter_hold(s);
    }
  }
  e0 = aI[0] - s->acc_lp[0];
  e1 = aI[1] - s->acc_lp[1];
  e2 = aI[2] - s->acc_lp[2];
  s->lin_dev += s->k_rest * (e0 * e0 + e1 * e1 + e2 * e2 - s->lin_dev);
}

/* Inclination correction: rotate q_acc about a horizontal axis so that the low-passed
 * accelerometer points up; corr[0..1] receive the correction angles (rad). */
static void inclination_correct(imu_ahrs_state *s, const double acc[3], double corr[3]) {
  double aI[3], aE[3], n, qw, cq[4];
  imu_quat_rotate(s->q_gyr, acc, aI);
  acc_lowpass(s, aI);
  imu_quat_rotate(s->q_acc, s->acc_lp, aE);
  n = sqrt(aE[0] * aE[0] + aE[1] * aE[1] + aE[2] * aE[2]);
  if (!(n > 0.0)) {
    return;
  }
  aE[0] /= n;
  aE[1] /= n;
  aE[2] /= n;
  qw = sqrt(0.5 * (aE[2] + 1.0));
  if (qw > 1e-6) {
    cq[0] = qw;
    cq[1] = 0.5 * aE[1] / qw;
    cq[2] = -0.5 * aE[0] / qw;
    cq[3] = 0.0;
    corr[0] = 2.0 * cq[1];
    corr[1] = 2.0 * cq[2];
  } else {
    cq[0] = 0.0;
    cq[1] = 1.0;
    cq[2] = 0.0;
    cq[3] = 0.0;
  }
  imu_quat_mul(cq, s->q_acc, s->q_acc);
  q_normalize(s->q_acc);
}

/* The field in the 6-axis earth frame, advanced by the magnetometer lag to first order:
 * m6 = R m - d R (w x m). In reversed time the lag is a lead (and w is negated), so the sign
 * flips. rm = R m and ru = R (w x m) are returned for the lag estimate. */
static void mag_earth(const imu_ahrs_state *s, const double mag[3], const double w[3],
                      const double q6[4], double m6[3], double rm[3], double ru[3]) {
  double mc[3], d = s->p.mag_delay;
  int i;
  if (s->p.mag_delay_auto != 0.0 && s->dl_valid) {
    d = s->dl_est;
  }
  if (s->reversed) {
    d = -d;
  }
  mc[0] = w[1] * mag[2] - w[2] * mag[1];
  mc[1] = w[2] * mag[0] - w[0] * mag[2];
  mc[2] = w[0] * mag[1] - w[1] * mag[0];
  imu_quat_rotate(q6, mag, rm);
  imu_quat_rotate(q6, mc, ru);
  for (i = 0; i < 3; ++i) {
    m6[i] = rm[i] - d * ru[i];
  }
}

/* Lag estimate: with a lag d the earth-frame field wobbles by d R (w x m); least squares of the
 * high-passed field on the high-passed rotation term (forward, undisturbed samples only). */
static void mag_delay_learn(imu_ahrs_state *s, const double rm[3], const double ru[3]) {
  int i;
  for (i = 0; i < 3; ++i) {
    double hr, hu;
    if (s->dl_n == 0.0) {
      s->dl_lp_m[i] = rm[i];
      s->dl_lp_u[i] = ru[i];
    }
    s->dl_lp_m[i] += s->k_dl * (rm[i] - s->dl_lp_m[i]);
    s->dl_lp_u[i] += s->k_dl * (ru[i] - s->dl_lp_u[i]);
    hr = rm[i] - s->dl_lp_m[i];
    hu = ru[i] - s->dl_lp_u[i];
    s->dl_ru += hr * hu;
    s->dl_uu += hu * hu;
    s->dl_mm += rm[i] * rm[i];
  }
  s->dl_n += 1.0;
  s->dl_valid = imu_ahrs_mag_delay(s, &s->dl_est) == IMU_OK && s->dl_n * s->dt >= 10.0 &&
                s->dl_uu >= 0.01 * s->dl_mm;
}

/* Magnetic disturbance detection from the field norm and dip (rad) against their references;
 * a consistent new field (candidate) becomes the reference after mag_new_time s of rotation
 * faster than mag_new_min_gyr. Sets s->mag_disturbed; returns the flags. */
static unsigned mag_disturbance_check(imu_ahrs_state *s, double norm, double dip, double wn) {
  unsigned flags = 0;
  int disturbed;
  if (!s->mag_ref_valid) {
    s->mag_norm_ref = norm;
    s->mag_dip_ref = dip;
    s->mag_cand_norm = norm;
    s->mag_cand_dip = dip;
    s->mag_ref_valid = 1;
  }
  disturbed = fabs(norm - s->mag_norm_ref) > s->p.mag_norm_th * s->mag_norm_ref ||
              fabs(dip - s->mag_dip_ref) > s->p.mag_dip_th;
  if (disturbed) {
    if (fabs(norm - s->mag_cand_norm) <= s->p.mag_norm_th * s->mag_cand_norm &&
        fabs(dip - s->mag_cand_dip) <= s->p.mag_dip_th) {
      s->mag_cand_norm += s->k_mag_ref * (norm - s->mag_cand_norm);
      s->mag_cand_dip += s->k_mag_ref * (dip - s->mag_cand_dip);
      if (wn >= s->p.mag_new_min_gyr) {
        s->mag_cand_time += s->dt;
      }
      if (s->mag_cand_time >= s->p.mag_new_time) {
        s->mag_norm_ref = s->mag_cand_norm;
        s->mag_dip_ref = s->mag_cand_dip;
        s->mag_cand_time = 0.0;
        disturbed = 0;
        flags |= IMU_AHRS_FLAG_MAG_NEW_FIELD;
      }
    } else {
      s->mag_cand_norm = norm;
      s->mag_cand_dip = dip;
      s->mag_cand_time = 0.0;
    }
  }
  s->mag_disturbed = disturbed;
  if (disturbed) {
    return flags | IMU_AHRS_FLAG_MAG_DISTURBED;
  }
  s->mag_norm_ref += s->k_mag_ref * (norm - s->mag_norm_ref);
  s->mag_dip_ref += s->k_mag_ref * (dip - s->mag_dip_ref);
  s->mag_cand_norm = norm;
  s->mag_cand_dip = dip;
  s->mag_cand_time = 0.0;
  return flags;
}

/* Azimuth (rad, clockwise from north) of the horizontal field m6 after the current heading
 * rotation: the heading correction brings it to 0. Returns 0 when the field is vertical. */
static int heading_error(const imu_ahrs_state *s, const double m6[3], double *err) {
  double cd = s->q_mag[0] * s->q_mag[0] - s->q_mag[1] * s->q_mag[1];
  double sd = 2.0 * s->q_mag[0] * s->q_mag[1];
  double mex = cd * m6[0] - sd * m6[1];
  double mey = sd * m6[0] + cd * m6[1];
  if (mex == 0.0 && mey == 0.0) {
    return 0;
  }
  *err = atan2(mex, mey);
  return 1;
}

/* Heading gain per sample: 1/tau_mag, or (mag_gyr_ref > 0) the Kalman gain of the heading
 * variance, capped at k_mag_max; a running mean at start-up. Sets *startup. */
static double heading_gain(imu_ahrs_state *s, int *startup) {
  double k = s->k_mag;
  if (s->p.mag_gyr_ref > 0.0) {
    /* measurement variance 1, more under linear acceleration (the inclination the heading is
     * measured in is then less certain) */
    double r =
        s->p.mag_lin_ref > 0.0 ? 1.0 + s->lin_dev / (s->p.mag_lin_ref * s->p.mag_lin_ref) : 1.0;
    k = s->head_var / (s->head_var + r);
    if (k > s->k_mag_max) {
      k = s->k_mag_max;
    }
    s->head_var *= 1.0 - k;
  }
  s->mag_n += 1.0;
  *startup = 1.0 / s->mag_n > k;
  if (*startup) {
    k = 1.0 / s->mag_n; /* running mean of the heading at start-up */
  }
  return k;
}

/* Heading correction: rotate q_mag about the vertical by k err (err from heading_error, rad);
 * corr[2] receives the angle (rad) for the motion bias once the start-up is over. */
static void heading_correct(imu_ahrs_state *s, double err, double corr[3]) {
  double k, alpha, c, soh, dq0, dq3, qw, qz, nq;
  int startup;
  k = heading_gain(s, &startup);
  alpha = k * err;
  half_cs(0.5 * alpha, &c, &soh);
  dq0 = c;
  dq3 = 0.5 * alpha * soh;
  qw = dq0 * s->q_mag[0] - dq3 * s->q_mag[1];
  qz = dq0 * s->q_mag[1] + dq3 * s->q_mag[0];
  nq = 1.0 / sqrt(qw * qw + qz * qz);
  s->q_mag[0] = qw * nq;
  s->q_mag[1] = qz * nq;
  if (!startup && s->p.bias_mag) {
    corr[2] = alpha;
  }
}

/* Heading variance growth per sample: k_mag^2 (the steady state gives gain k_mag at rest) times
 * 1 + (|w| / mag_gyr_ref)^2; wn is |w| in rad/s. */
static void heading_predict(imu_ahrs_state *s, double wn) {
  double r = wn / s->p.mag_gyr_ref;
  s->head_var += s->k_mag * s->k_mag * (1.0 + r * r);
}

/* Disagreement between the magnetometer heading and the gyro-propagated one (err, rad): 1
 * (reject) while the low-passed error exceeds mag_head_th (scaled by the heading sigma relative
 * to its steady state) and the rejection has lasted less than mag_reject_max. */
static int heading_disagrees(imu_ahrs_state *s, double err) {
  double th = s->p.mag_head_th;
  if (s->p.mag_gyr_ref > 0.0) {
    double ratio = s->head_var / s->k_mag;
    th *= ratio > 1.0 ? sqrt(ratio) : 1.0;
  }
  s->head_err_lp += s->k_head * (err - s->head_err_lp);
  if (fabs(s->head_err_lp) <= th) {
    s->head_reject_time -= s->dt;
    if (s->head_reject_time < 0.0) {
      s->head_reject_time = 0.0;
    }
    return 0;
  }
  if (s->head_reject_time >= s->p.mag_reject_max) {
    return 0;
  }
  s->head_reject_time += s->dt;
  return 1;
}

/* Moving hard iron (a magnet carried with the sensor): exponentially weighted moments of the
 * raw field over mag_hi_tau, for the sphere fit |m|^2 = 2 h.m + c. */
static void hard_iron_accumulate(imu_ahrs_state *s, const double mag[3]) {
  double k = s->k_hi, q = mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2];
  int i, j, n = 0;
  s->hi_n += 1.0;
  if (k < 1.0 / s->hi_n) {
    k = 1.0 / s->hi_n; /* running mean until the window is full */
  }
  for (i = 0; i < 3; ++i) {
    s->hi_m[i] += k * (mag[i] - s->hi_m[i]);
    s->hi_qm[i] += k * (q * mag[i] - s->hi_qm[i]);
    for (j = i; j < 3; ++j, ++n) {
      s->hi_mm[n] += k * (mag[i] * mag[j] - s->hi_mm[n]);
    }
  }
  s->hi_q += k * (q - s->hi_q);
}

/* Centre h of the sphere through the recent raw field (the hard-iron offset) and the earth
 * field norm it implies, sqrt(c + |h|^2). Returns 0 when the rotation does not span the sphere
 * (the field's covariance has a determinant below (0.2 |m|)^6). */
static int hard_iron_fit(const imu_ahrs_state *s, double h[3], double *earth_norm) {
  double c[6], b[3], det, inv[6], cc, lim;
  int i, j, n = 0;
  for (i = 0; i < 3; ++i) {
    b[i] = 0.5 * (s->hi_qm[i] - s->hi_q * s->hi_m[i]);
    for (j = i; j < 3; ++j, ++n) {
      c[n] = s->hi_mm[n] - s->hi_m[i] * s->hi_m[j];
    }
  }
  /* c = [xx xy xz yy yz zz] */
  inv[0] = c[3] * c[5] - c[4] * c[4];
  inv[1] = c[2] * c[4] - c[1] * c[5];
  inv[2] = c[1] * c[4] - c[2] * c[3];
  inv[3] = c[0] * c[5] - c[2] * c[2];
  inv[4] = c[1] * c[2] - c[0] * c[4];
  inv[5] = c[0] * c[3] - c[1] * c[1];
  det = c[0] * inv[0] + c[1] * inv[1] + c[2] * inv[2];
  lim = 0.04 * s->hi_q;
  if (!(det > lim * lim * lim)) {
    return 0;
  }
  h[0] = (inv[0] * b[0] + inv[1] * b[1] + inv[2] * b[2]) / det;
  h[1] = (inv[1] * b[0] + inv[3] * b[1] + inv[4] * b[2]) / det;
  h[2] = (inv[2] * b[0] + inv[4] * b[1] + inv[5] * b[2]) / det;
  cc = s->hi_q - 2.0 * (h[0] * s->hi_m[0] + h[1] * s->hi_m[1] + h[2] * s->hi_m[2]);
  cc += h[0] * h[0] + h[1] * h[1] + h[2] * h[2];
  if (!(cc > 0.0)) {
    return 0;
  }
  *earth_norm = sqrt(cc);
  return 1;
}

/* 1 when the field mag - h (sensor frame), rotated by q6, has the reference norm and dip. */
static int field_matches_ref(const imu_ahrs_state *s, const double mag[3], const double h[3],
                             const double q6[4]) {
  double mc[3], me[3], norm, dip;
  mc[0] = mag[0] - h[0];
  mc[1] = mag[1] - h[1];
  mc[2] = mag[2] - h[2];
  imu_quat_rotate(q6, mc, me);
  norm = sqrt(me[0] * me[0] + me[1] * me[1] + me[2] * me[2]);
  if (!(norm > 0.0)) {
    return 0;
  }
  dip = asin(me[2] / norm);
  return fabs(norm - s->mag_norm_ref) <= s->p.mag_norm_th * s->mag_norm_ref &&
         fabs(dip - s->mag_dip_ref) <= s->p.mag_dip_th;
}

/* While the field is rejected: an offset that explains it (the corrected field has the
 * reference norm and dip) for mag_hi_time seconds becomes the new hard-iron offset. The
 * candidates are no offset (the magnet went away) and the centre of the sphere fit (whose
 * implied earth field norm must match the reference). Returns IMU_AHRS_FLAG_MAG_NEW_FIELD when
 * adopted. */
static unsigned hard_iron_update(imu_ahrs_state *s, const double mag[3], const double q6[4]) {
  const double zero[3] = {0.0, 0.0, 0.0};
  double h[3], en;
  int has_off = s->hi_off[0] != 0.0 || s->hi_off[1] != 0.0 || s->hi_off[2] != 0.0;
  if (has_off && field_matches_ref(s, mag, zero, q6)) {
    memcpy(h, zero, sizeof(h));
  } else if (!hard_iron_fit(s, h, &en) ||
             fabs(en - s->mag_norm_ref) > s->p.mag_norm_th * s->mag_norm_ref ||
             !field_matches_ref(s, mag, h, q6)) {
    s->hi_time = 0.0;
    return 0u;
  }
  s->hi_time += s->dt;
  if (s->hi_time < s->p.mag_hi_time) {
    return 0u;
  }
  memcpy(s->hi_off, h, sizeof(s->hi_off));
  s->hi_time = 0.0;
  s->mag_disturbed = 0;
  return IMU_AHRS_FLAG_MAG_NEW_FIELD;
}

/* While an adopted offset explains the field: follow the sphere fit's centre (gain k_hi per
 * sample) as its window fills with samples taken after the magnet arrived, as long as the fit
 * implies the reference norm and stays within mag_norm_th |m| of the offset. */
static void hard_iron_refine(imu_ahrs_state *s) {
  double h[3], en, d0, d1, d2, lim = s->p.mag_norm_th * s->mag_norm_ref;
  int i;
  if ((s->hi_off[0] == 0.0 && s->hi_off[1] == 0.0 && s->hi_off[2] == 0.0) ||
      !hard_iron_fit(s, h, &en) || fabs(en - s->mag_norm_ref) > lim) {
    return;
  }
  d0 = h[0] - s->hi_off[0];
  d1 = h[1] - s->hi_off[1];
  d2 = h[2] - s->hi_off[2];
  if (d0 * d0 + d1 * d1 + d2 * d2 > lim * lim) {
    return;
  }
  for (i = 0; i < 3; ++i) {
    s->hi_off[i] += s->k_hi * (h[i] - s->hi_off[i]);
  }
}

/* The magnetometer step: lag compensation, disturbance checks (norm and dip, then the heading
 * disagreement), heading correction. */
static unsigned heading_update(imu_ahrs_state *s, const double mag_raw[3], const double w[3],
                               const double q6[4], double corr[3]) {
  double m6[3], rm[3], ru[3], norm, dip, wn, err, mag_hi[3];
  const double *mag = mag_raw;
  unsigned flags;
  if (s->k_hi > 0.0) {
    if (s->mag_disturbed && !s->hi_was_disturbed) {
      s->hi_n = 0.0; /* a disturbance starts: fit only the field since */
    }
    s->hi_was_disturbed = s->mag_disturbed;
    hard_iron_accumulate(s, mag_raw);
    mag_hi[0] = mag_raw[0] - s->hi_off[0];
    mag_hi[1] = mag_raw[1] - s->hi_off[1];
    mag_hi[2] = mag_raw[2] - s->hi_off[2];
    mag = mag_hi;
  }
  mag_earth(s, mag, w, q6, m6, rm, ru);
  if (s->p.mag_delay_auto != 0.0 && !s->reversed && !s->mag_disturbed) {
    mag_delay_learn(s, rm, ru);
  }
  norm = sqrt(m6[0] * m6[0] + m6[1] * m6[1] + m6[2] * m6[2]);
  dip = asin(m6[2] / norm);
  wn = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
  if (s->p.mag_gyr_ref > 0.0) {
    heading_predict(s, wn);
  }
  flags = mag_disturbance_check(s, norm, dip, wn);
  if (s->k_hi > 0.0 && s->mag_disturbed) {
    flags |= hard_iron_update(s, mag_raw, q6);
    if (!s->mag_disturbed) {
      return flags; /* the new offset applies from the next sample */
    }
  } else if (s->k_hi > 0.0) {
    hard_iron_refine(s);
  }
  if (s->mag_disturbed || !heading_error(s, m6, &err)) {
    return flags;
  }
  if (s->p.mag_head_th > 0.0 && s->mag_n * s->dt > s->p.tau_mag && heading_disagrees(s, err)) {
    return flags | IMU_AHRS_FLAG_MAG_DISTURBED | IMU_AHRS_FLAG_MAG_HEADING;
  }
  heading_correct(s, err, corr);
  return flags;
}

/* Bias update in motion: the correction angles corr (rad, earth frame), rotated into the sensor,
 * measure the bias error; gain k_bias_motion var / (var + sigma_motion^2). */
static void bias_motion_update(imu_ahrs_state *s, const double q6[4], const double corr[3]) {
  double cs[3], sm2, ratio, g;
  int i;
  s->bias_var += s->p.bias_drift * s->p.bias_drift * s->dt;
  if (s->rest || !(s->k_bias_motion > 0.0) || s->acc_init_n * s->dt < s->p.tau_acc ||
      !(s->lin_dev < s->p.bias_acc_th * s->p.bias_acc_th)) {
    return;
  }
  sm2 = s->p.bias_sigma_motion * s->p.bias_sigma_motion;
  ratio = s->bias_var / (s->bias_var + sm2);
  g = s->k_bias_motion * ratio;
  imu_quat_rotate_inv(q6, corr, cs);
  for (i = 0; i < 3; ++i) {
    s->bias[i] -= g * cs[i];
  }
  clip_bias(s);
  s->bias_var *= 1.0 - s->dt * g;
}

/* The output: heading rotation (about the vertical) times the 6-axis orientation. */
static void compose_output(const imu_ahrs_state *s, const double q6[4], double q_out[4]) {
  double a = s->q_mag[0], z = s->q_mag[1];
  q_out[0] = a * q6[0] - z * q6[3];
  q_out[1] = a * q6[1] - z * q6[2];
  q_out[2] = a * q6[2] + z * q6[1];
  q_out[3] = a * q6[3] + z * q6[0];
}

/* One sample: rest detection, gyro propagation, inclination correction, heading correction, bias
 * update in motion. gyr is integrated (if integrate) and seen by the rest detector. Inputs are
 * finite (checked by the callers). Returns the flags. */
static unsigned ahrs_step(imu_ahrs_state *s, const double acc[3], const double gyr[3],
                          const double mag[3], int integrate, double q_out[4]) {
  unsigned flags = 0;
  double w[3], q6[4], corr[3] = {0.0, 0.0, 0.0};
  int have_acc = acc != NULL && (acc[0] != 0.0 || acc[1] != 0.0 || acc[2] != 0.0);
  int have_mag = mag != NULL && (mag[0] != 0.0 || mag[1] != 0.0 || mag[2] != 0.0);
  w[0] = gyr[0] - s->bias[0];
  w[1] = gyr[1] - s->bias[1];
  w[2] = gyr[2] - s->bias[2];
  if (have_acc) {
    flags |= rest_update(s, acc, gyr);
  }
  if (integrate) {
    gyro_propagate(s, w);
  }
  if (have_acc) {
    inclination_correct(s, acc, corr);
  }
  imu_quat_mul(s->q_acc, s->q_gyr, q6);
  if (have_mag) {
    flags |= heading_update(s, mag, w, q6, corr);
  }
  bias_motion_update(s, q6, corr);
  s->n_samples += 1.0;
  if (q_out != NULL) {
    compose_output(s, q6, q_out);
  }
  return flags;
}

imu_status imu_ahrs_update(imu_ahrs_state *s, const double acc[3], const double gyr[3],
                           const double mag[3], double q_out[4], double bias_out[3],
                           uint8_t *flags_out) {
  unsigned f;
  if (s == NULL || acc == NULL || gyr == NULL) {
    return IMU_ERR_NULL;
  }
  imu_status st = check_sample(acc, gyr, mag);
  if (st != IMU_OK) {
    return st;
  }
  f = ahrs_step(s, acc, gyr, mag, 1, q_out);
  if (bias_out != NULL) {
    double sign = s->reversed ? -1.0 : 1.0;
    bias_out[0] = sign * s->bias[0];
    bias_out[1] = sign * s->bias[1];
    bias_out[2] = sign * s->bias[2];
  }
  if (flags_out != NULL) {
    *flags_out = (uint8_t)f;
  }
  return IMU_OK;
}

imu_status imu_ahrs_batch(imu_ahrs_state *s, size_t n, const double *acc, const double *gyr,
                          const double *mag, double *q_out, double *bias_out, uint8_t *flags_out) {
  size_t k;
  if (s == NULL || acc == NULL || gyr == NULL) {
    return IMU_ERR_NULL;
  }
  for (k = 0; k < n; ++k) {
    imu_status st = imu_ahrs_update(
        s, acc + 3 * k, gyr + 3 * k, mag ? mag + 3 * k : NULL, q_out ? q_out + 4 * k : NULL,
        bias_out ? bias_out + 3 * k : NULL, flags_out ? flags_out + k : NULL);
    if (st != IMU_OK) {
      return st;
    }
  }
  return IMU_OK;
}

imu_status imu_ahrs_mag_delay(const imu_ahrs_state *s, double *delay) {
  double d;
  if (s == NULL || delay == NULL) {
    return IMU_ERR_NULL;
  }
  *delay = 0.0;
  /* identifiable only with rotation: RMS of the high-passed w x m term >= 0.1 rad/s x |m| */
  if (s->dl_n < 1.0 || !(s->dl_uu > 0.0) || s->dl_uu < 0.01 * s->dl_mm) {
    return IMU_OK;
  }
  d = s->dl_ru / s->dl_uu;
  if (d < 0.0) {
    d = 0.0;
  } else if (d > IMU_AHRS_DELAY_MAX) {
    d = IMU_AHRS_DELAY_MAX;
  }
  *delay = d;
  return IMU_OK;
}

/* Before the offline mode's second pass: the lag learnt over the whole first pass, and the
 * heading time constant tau_mag_offline (the heading variance keeps its ratio to the steady
 * state). */
static void offline_second_pass_params(imu_ahrs_state *s) {
  if (s->p.mag_delay_auto != 0.0) {
    if (s->dl_valid) {
      s->p.mag_delay = s->dl_est; /* the whole first pass's estimate for passes 2 and 3 */
    }
    s->p.mag_delay_auto = 0.0;
  }
  if (s->p.tau_mag_offline > 0.0) {
    double k = gain_from_tau(s->p.tau_mag_offline, s->dt);
    s->head_var *= k / s->k_mag;
    s->k_mag = k;
  }
}

imu_status imu_ahrs_offline(const imu_ahrs_params *p, double fs, size_t n, const double *acc,
                            const double *gyr, const double *mag, double *q_out, double *bias_out,
                            uint8_t *flags_out, double *mag_delay_out) {
  imu_ahrs_state s;
  imu_status st;
  size_t k, j;
  if (acc == NULL || gyr == NULL || q_out == NULL) {
    return IMU_ERR_NULL;
  }
  if (n < 2) {
    return IMU_ERR_SIZE;
  }
  st = imu_ahrs_init(&s, p, fs);
  if (st != IMU_OK) {
    return st;
  }
  for (k = 0; k < n; ++k) {
    st = check_sample(acc + 3 * k, gyr + 3 * k, mag != NULL ? mag + 3 * k : NULL);
    if (st != IMU_OK) {
      return st;
    }
  }
  /* 1. forward: converge bias, field reference and heading (and measure the mag lag) */
  for (k = 0; k < n; ++k) {
    (void)ahrs_step(&s, acc + 3 * k, gyr + 3 * k, mag ? mag + 3 * k : NULL, 1, NULL);
  }
  offline_second_pass_params(&s);
  if (mag_delay_out != NULL) {
    *mag_delay_out = s.p.mag_delay;
  }
  /* 2. backward from the forward end state. Going from sample k+1 to k integrates -gyr[k+1]. */
  ahrs_reverse(&s);
  for (j = 0; j < n; ++j) {
    double g[3];
    const double *src;
    k = n - 1 - j;
    src = gyr + 3 * (j == 0 ? k : k + 1);
    g[0] = -src[0];
    g[1] = -src[1];
    g[2] = -src[2];
    (void)ahrs_step(&s, acc + 3 * k, g, mag ? mag + 3 * k : NULL, j != 0, q_out + 4 * k);
    if (bias_out != NULL) {
      bias_out[3 * k] = -s.bias[0];
      bias_out[3 * k + 1] = -s.bias[1];
      bias_out[3 * k + 2] = -s.bias[2];
    }
  }
  /* 3. forward again from the backward end state; average with the backward estimate */
  ahrs_reverse(&s);
  for (k = 0; k < n; ++k) {
    double q[4], *qo = q_out + 4 * k, sg, dot;
    unsigned f = ahrs_step(&s, acc + 3 * k, gyr + 3 * k, mag ? mag + 3 * k : NULL, k != 0, q);
    dot = q[0] * qo[0] + q[1] * qo[1] + q[2] * qo[2] + q[3] * qo[3];
    sg = dot < 0.0 ? -1.0 : 1.0;
    qo[0] += sg * q[0];
    qo[1] += sg * q[1];
    qo[2] += sg * q[2];
    qo[3] += sg * q[3];
    q_normalize(qo);
    if (bias_out != NULL) {
      bias_out[3 * k] = 0.5 * (bias_out[3 * k] + s.bias[0]);
      bias_out[3 * k + 1] = 0.5 * (bias_out[3 * k + 1] + s.bias[1]);
      bias_out[3 * k + 2] = 0.5 * (bias_out[3 * k + 2] + s.bias[2]);
    }
    if (flags_out != NULL) {
      flags_out[k] = (uint8_t)f;
    }
  }
  return IMU_OK;
}
