/* The thesis's attitude estimator: Watson's 2013 quaternion + gyro-bias EKF ("thesis-ekf").
 *
 * J. Watson, "The Design and Implementation of a Robust AHRS for Integration into a Quadrotor
 * Platform" (2013), as transcribed in docs/algorithms.md from his Matlab EKF.m:
 *   state x = [q0 q1 q2 q3 bx by bz], q Hamilton scalar-first rotating sensor-frame vectors into
 *   the ENU earth frame (v_earth = q * v_sensor * conj(q)), b the gyro bias in rad/s;
 *   predict   q <- normalize(q + dt/2 q * (0, omega - b)), b <- b,
 *             F = [[I4 + dt/2 Omega(omega - b), dt/2 Xi(q)], [0, I3]],  P <- F P F' + Q;
 *   measure   z = [-a/|a|; m/|m|] (Watson's filter takes the negated specific force),
 *             h_a(q) = R(q)' [0 0 -1],
 *             h_m(q) = R(q)' [0 b_h b_z] with [b_e b_n b_z] = R(q) m/|m| and b_h = hypot(b_e, b_n)
 *             (Madgwick's reference-direction trick; north is the ENU y axis here, where Watson's
 *             NED code puts it on x: the heading of the estimate is therefore magnetic-north ENU);
 *   update    K = P H' (H P H' + R)^-1, x <- x + K (z - h), P <- (I - K H) P, q <- normalize(q).
 *             (computed as equivalent scalar updates, R being diagonal: no matrix inverse).
 * The Jacobian H is the derivative of the homogeneous quadratic form of R(q)' r, as in Watson's
 * code (the bias columns are zero; b_h, b_z are held constant, as in Madgwick's filter).
 * Noise (Watson's tuning, per step at 400 Hz; only ratios matter): Q = diag(0,0,0,0, 0.2 x 3),
 * R = diag(5e5 x 3, 1e7 x 3), P0 = 1e8 I. No quaternion process noise: the magnetometer update also
 * tilts the estimate, and convergence from identity takes seconds. This is the faithful reference
 * estimator of the thesis, not a good one (see the "imulab" estimator in ahrs.h).
 *
 * 6-axis mode (use_mag = 0 or mag == NULL): the accelerometer update only; heading then drifts
 * with the gyro. */
#ifndef IMUCORE_EKF_THESIS_H
#define IMUCORE_EKF_THESIS_H

#include <stddef.h>

#include "imucore/status.h"

#ifdef __cplusplus
extern "C" {
#endif

#define IMU_EKF_THESIS_NX 7 /* state size */

/* Largest accepted step in s (dt, or t[k] - t[k-1]). The prediction is first order in dt: beyond
 * a few hundredths of a radian per step it is no longer an estimate, and a step of 1e240 s
 * (a rate of 2.7e-241 Hz) overflowed the quaternion. 1000 s is far above any IMU log's
 * sample period (a gap that long has no attitude to carry over) and keeps dt * omega finite. */
#define IMU_EKF_THESIS_DT_MAX 1e3

/* Parameters (Watson's values are the defaults). */
typedef struct imu_ekf_thesis_params {
  double
      q_bias; /* process variance added to each gyro-bias state per step, (rad/s)^2; >= 0 (0.2) */
  double q_quat; /* process variance added to each quaternion state per step; >= 0 (0: Watson) */
  double r_acc;  /* measurement variance of each unit-accelerometer component; > 0 (5e5) */
  double r_mag;  /* measurement variance of each unit-magnetometer component; > 0 (1e7) */
  double p0;     /* initial variance of every state; > 0 (1e8) */
  int use_mag;   /* 1: 9-axis (accelerometer + magnetometer updates), 0: 6-axis (1) */
  int init_from_sample; /* 0: start from identity (Watson), 1: from the first acc (+ mag) (0) */
} imu_ekf_thesis_params;

/* Watson's tuning, as an initializer and as a constant. */
#define IMU_EKF_THESIS_PARAMS_DEFAULT                                                              \
  { 0.2, 0.0, 5e5, 1e7, 1e8, 1, 0 }
extern const imu_ekf_thesis_params imu_ekf_thesis_params_default;

/* Caller-owned filter state. */
typedef struct imu_ekf_thesis_state {
  double x[IMU_EKF_THESIS_NX];                     /* [q0 q1 q2 q3] wxyz sensor->ENU, [b] rad/s */
  double p[IMU_EKF_THESIS_NX * IMU_EKF_THESIS_NX]; /* covariance, row-major 7 x 7 */
  size_t k;                                        /* samples processed since init */
  int started; /* 0 until the first sample when init_from_sample is set */
} imu_ekf_thesis_state;

/* Check a parameter set. IMU_ERR_NULL, or IMU_ERR_VALUE for a negative or non-finite variance,
 * a non-positive r_acc / r_mag / p0, or flags other than 0 / 1. */
imu_status imu_ekf_thesis_check(const imu_ekf_thesis_params *params);

/* Reset the state: q = identity, b = 0, P = p0 I (the first sample may re-initialise q when
 * params->init_from_sample is set). */
imu_status imu_ekf_thesis_init(imu_ekf_thesis_state *state, const imu_ekf_thesis_params *params);

/* One sample: predict with gyr over dt, then update with acc (and mag).
 * acc: [3] specific force, any unit (only the direction is used; a zero vector skips the update).
 * gyr: [3] angular rate in rad/s.   mag: [3] field, any unit, or NULL (6-axis step).
 * dt: step in s, 0 < dt <= IMU_EKF_THESIS_DT_MAX (else IMU_ERR_VALUE).
 * q_out: [4] wxyz after the update, or NULL.
 * Returns IMU_ERR_NONFINITE (state untouched) for a NaN / infinite input, and also when finite
 * but extreme inputs would leave a non-finite state or a quaternion that is not unit: the step
 * either succeeds with a finite state and |q| = 1, or changes nothing. */
imu_status imu_ekf_thesis_step(imu_ekf_thesis_state *state, const imu_ekf_thesis_params *params,
                               const double acc[3], const double gyr[3], const double mag[3],
                               double dt, double q_out[4]);

/* Batch call over n samples (row-major n x 3 inputs).
 * acc, gyr: (n, 3).   mag: (n, 3) or NULL (6-axis).
 * dt: fixed step in s (0 < dt <= IMU_EKF_THESIS_DT_MAX), used when t is NULL and for the first
 * sample.
 * t: (n,) timestamps in s (strictly increasing), or NULL; when given, step k uses t[k] - t[k-1]
 * (IMU_ERR_VALUE at a step above IMU_EKF_THESIS_DT_MAX).
 * q_out: (n, 4) wxyz after each sample, or NULL.   bias_out: (n, 3) rad/s, or NULL.
 * On IMU_ERR_NONFINITE, *done (when not NULL) holds the index of the offending sample; otherwise
 * the number of samples processed (n). The state is left after the last good sample. */
imu_status imu_ekf_thesis_run(imu_ekf_thesis_state *state, const imu_ekf_thesis_params *params,
                              const double *acc, const double *gyr, const double *mag, size_t n,
                              double dt, const double *t, double *q_out, double *bias_out,
                              size_t *done);

#ifdef __cplusplus
}
#endif
#endif /* IMUCORE_EKF_THESIS_H */
