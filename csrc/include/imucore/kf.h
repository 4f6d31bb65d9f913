/* Linear Kalman filters with diagonal noise: every axis is an independent scalar filter.
 *
 * Random-walk model (the thesis's filter, docs/algorithms.md "Kalman filter"): per axis j
 *     x_t = x_{t-1} + w,  w ~ N(0, q_j)        (A = I, process noise variance q_j per step)
 *     y_t = x_t + v,      v ~ N(0, r_j)        (C = I, measurement noise variance r_j)
 * predict x' = x, P' = P + q; update K = P' / (P' + r), x = x' + K (y - x'), P = (1 - K) P'.
 * The thesis writes this with 3 x 3 matrices (A = C = I, Q and R diagonal); with diagonal P0 the
 * covariance stays diagonal, so this scalar form reproduces the matrix form exactly (up to the
 * rounding of a division instead of a 3 x 3 inverse; tests compare it with a numpy matrix twin).
 *
 * Constant-velocity model per axis, state [x, x_dot]:
 *     F = [[1, dt], [0, 1]],  H = [1, 0],
 *     Q = q [[dt^3 / 3, dt^2 / 2], [dt^2 / 2, dt]]  (continuous white acceleration of spectral
 *     density q in (unit/s^2)^2/Hz = unit^2/s^3, discretised exactly for a zero-order hold of dt)
 *     R = r (unit^2).
 *
 * Both have a forward filter that runs over N samples of a row-major (n, k) array with a state
 * the caller owns (so a long log can be filtered in chunks carrying the state), and a
 * Rauch-Tung-Striebel backward pass over the stored filtered means and covariances.
 *
 * First sample: when the state is uninitialised, the first row sets x_0 = y_0 and P_0 = p0 (the
 * thesis's initialisation; no update is applied to it). For the constant-velocity model the
 * velocity starts at 0 with variance p0v.
 *
 * Non-finite input: any NaN or infinite sample makes the call return IMU_ERR_NONFINITE; the
 * state is then left exactly as it was before the call and the outputs are unspecified. (NaN
 * always propagates into the running estimate, which is a convex combination of the samples,
 * so the check is one test per axis at the end of the batch.)
 *
 * Speed: the covariance recursion does not depend on the data; once it reaches its bit-exact
 * fixed point the batch calls update the mean alone with the (constant) gain, which gives the
 * same doubles as the full recursion (tested) at 2.5 times the speed.
 *
 * No malloc, no globals, no I/O. The caller owns every buffer. Units: "unit" is the unit of the
 * samples (m/s^2, rad/s, uT, ...). */
#ifndef IMUCORE_KF_H
#define IMUCORE_KF_H

#include <stddef.h>

#include "imucore/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Most axes one call handles (k <= IMU_KF_MAX_AXES, else IMU_ERR_SIZE): the running state is
 * copied into fixed-size locals, so a failed batch leaves the caller's state untouched. Stack
 * use on a Cortex-M4 (-Os, gcc -fstack-usage): about 0.6 KB for imu_kf_rw_run, 1.3 KB for
 * imu_kf_cv_run. On a microcontroller, call the batch functions with n = 1 per sample. */
#define IMU_KF_MAX_AXES 16

/* ---------------------------------------------------------------- random walk (A = C = I) */

/* Parameters of the random-walk filter. Arrays have one value per axis; there is no useful
 * default (q and r come from the noise analysis), so there is no const default struct. */
typedef struct imu_kf_rw_params {
  size_t k;         /* number of axes = columns of the (n, k) sample array, 1..16 */
  const double *q;  /* (k,) process noise variance per step, unit^2, >= 0 and finite */
  const double *r;  /* (k,) measurement noise variance, unit^2, > 0 and finite */
  const double *p0; /* (k,) initial variance set on the first sample, unit^2, >= 0 and finite */
} imu_kf_rw_params;

/* The running state, in buffers the caller owns (k values each). */
typedef struct imu_kf_rw_state {
  double *x;       /* (k,) estimate after the last processed sample, unit */
  double *p;       /* (k,) its variance, unit^2 */
  int initialised; /* 0: the next sample initialises x = y, p = p0; 1: x and p are valid */
} imu_kf_rw_state;

/* Check a parameter struct: IMU_ERR_NULL, IMU_ERR_SIZE (k == 0) or IMU_ERR_VALUE (q < 0,
 * r <= 0, p0 < 0 or any non-finite value). */
imu_status imu_kf_rw_check(const imu_kf_rw_params *params);

/* Filter n rows of y (row-major (n, k), unit) starting from *state, and leave the state after
 * the last row in *state. out_x (n, k) gets the filtered estimate and out_p (n, k) its variance;
 * either may be NULL. n == 0 is allowed (nothing happens). Returns IMU_OK, IMU_ERR_NULL,
 * IMU_ERR_SIZE, IMU_ERR_VALUE or IMU_ERR_NONFINITE (state untouched, see above). */
imu_status imu_kf_rw_run(const imu_kf_rw_params *params, imu_kf_rw_state *state, const double *y,
                         size_t n, double *out_x, double *out_p);

/* RTS smoother backward pass for the random-walk model over n filtered rows x, p ((n, k) each,
 * as written by imu_kf_rw_run with the same q):
 *     G_t = P_t / (P_t + q)                      (P'_{t+1} = P_t + q, x'_{t+1} = x_t)
 *     xs_t = x_t + G_t (xs_{t+1} - x_t),  Ps_t = P_t + G_t^2 (Ps_{t+1} - P'_{t+1}),
 * with xs = x and Ps = P on the last row (G_t = 0 where P_t + q == 0). Writes xs into out_x and
 * Ps into out_p ((n, k), out_p may be NULL). out_x may be x and out_p may be p (in place; no other
 * overlap is allowed). Because the last row is only read as the terminal condition, a long log
 * can be smoothed in place backwards in chunks that overlap by one row. Only params->k and
 * params->q are used. Returns IMU_OK, IMU_ERR_NULL, IMU_ERR_SIZE (n == 0), IMU_ERR_VALUE. */
imu_status imu_kf_rw_smooth(const imu_kf_rw_params *params, size_t n, const double *x,
                            const double *p, double *out_x, double *out_p);

/* -------------------------------------------------------- constant velocity ([x, x_dot]) */

typedef struct imu_kf_cv_params {
  size_t k;          /* number of axes, 1..IMU_KF_MAX_AXES */
  double dt;         /* sample interval, s, > 0 and finite */
  const double *q;   /* (k,) white-acceleration spectral density, unit^2/s^3, >= 0 */
  const double *r;   /* (k,) measurement noise variance, unit^2, > 0 */
  const double *p0;  /* (k,) initial position variance, unit^2, >= 0 */
  const double *p0v; /* (k,) initial velocity variance, (unit/s)^2, >= 0 */
} imu_kf_cv_params;

typedef struct imu_kf_cv_state {
  double *x;       /* (k,) position estimate, unit */
  double *v;       /* (k,) velocity estimate, unit/s */
  double *pxx;     /* (k,) position variance, unit^2 */
  double *pxv;     /* (k,) position-velocity covariance, unit^2/s */
  double *pvv;     /* (k,) velocity variance, unit^2/s^2 */
  int initialised; /* 0: the next sample sets x = y, v = 0, P = diag(p0, p0v) */
} imu_kf_cv_state;

/* Check a parameter struct (as imu_kf_rw_check, plus dt > 0). */
imu_status imu_kf_cv_check(const imu_kf_cv_params *params);

/* Filter n rows of y ((n, k), unit). Outputs, each (n, k) and each nullable: out_x position,
 * out_v velocity, out_pxx, out_pxv, out_pvv the covariance entries (units as in the state).
 * Same status codes and non-finite rule as imu_kf_rw_run. */
imu_status imu_kf_cv_run(const imu_kf_cv_params *params, imu_kf_cv_state *state, const double *y,
                         size_t n, double *out_x, double *out_v, double *out_pxx, double *out_pxv,
                         double *out_pvv);

/* RTS smoother for the constant-velocity model, in place over the filtered rows ((n, k) each,
 * all required): G_t = P_t F' (P'_{t+1})^-1, xs_t = x_t + G_t (xs_{t+1} - F x_t),
 * Ps_t = P_t + G_t (Ps_{t+1} - P'_{t+1}) G_t'. The last row is the terminal condition (only
 * read), so chunks overlapping by one row can be smoothed backwards. Returns IMU_ERR_VALUE if
 * a predicted covariance is singular (possible only with q == 0 and a converged P), or
 * IMU_ERR_NONFINITE if a smoothed value overflows (variances near DBL_MAX); the arrays are then
 * partly smoothed. */
imu_status imu_kf_cv_smooth(const imu_kf_cv_params *params, size_t n, double *x, double *v,
                            double *pxx, double *pxv, double *pvv);

#ifdef __cplusplus
}
#endif
#endif /* IMUCORE_KF_H */
