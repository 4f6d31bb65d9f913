/* Small quaternion helpers shared by the attitude estimators.
 *
 * Convention (docs/algorithms.md): Hamilton product, scalar first q = [w, x, y, z], a unit
 * quaternion rotates sensor-frame vectors into the earth frame (ENU):
 *   v_earth = q * v_sensor * conj(q) = R(q) v_sensor.
 * Rotation matrices are row-major 3 x 3 arrays r[9] with r[3 * i + j] = R_ij.
 * All functions are header-inline (no allocation, no globals); out may alias an input unless a
 * comment says otherwise. */
#ifndef IMUCORE_QUAT_H
#define IMUCORE_QUAT_H

#include <math.h>

#ifdef __cplusplus
extern "C" {
#endif

/* out = a * b (Hamilton product). out may alias a or b. */
static inline void imu_quat_mul(const double a[4], const double b[4], double out[4]) {
  double w = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
  double x = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
  double y = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
  double z = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
  out[0] = w;
  out[1] = x;
  out[2] = y;
  out[3] = z;
}

/* out = conj(q) = [w, -x, -y, -z]. out may alias q. */
static inline void imu_quat_conj(const double q[4], double out[4]) {
  out[0] = q[0];
  out[1] = -q[1];
  out[2] = -q[2];
  out[3] = -q[3];
}

/* Euclidean norm of q. */
static inline double imu_quat_norm(const double q[4]) {
  return sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
}

/* Normalize q in place. Returns 0, or -1 (q untouched) when its norm is zero or not finite. */
static inline int imu_quat_normalize(double q[4]) {
  double n = imu_quat_norm(q);
  if (!(n > 0.0) || !isfinite(n)) {
    return -1;
  }
  n = 1.0 / n;
  q[0] *= n;
  q[1] *= n;
  q[2] *= n;
  q[3] *= n;
  return 0;
}

/* out = R(q) v = q * v * conj(q) for a unit quaternion q (sensor -> earth). out may alias v. */
static inline void imu_quat_rotate(const double q[4], const double v[3], double out[3]) {
  /* t = 2 (u x v), out = v + w t + u x t with u = [x, y, z] (exact for unit q) */
  double tx = 2.0 * (q[2] * v[2] - q[3] * v[1]);
  double ty = 2.0 * (q[3] * v[0] - q[1] * v[2]);
  double tz = 2.0 * (q[1] * v[1] - q[2] * v[0]);
  double ox = v[0] + q[0] * tx + (q[2] * tz - q[3] * ty);
  double oy = v[1] + q[0] * ty + (q[3] * tx - q[1] * tz);
  double oz = v[2] + q[0] * tz + (q[1] * ty - q[2] * tx);
  out[0] = ox;
  out[1] = oy;
  out[2] = oz;
}

/* out = R(q)^T v = conj(q) * v * q (earth -> sensor) for a unit quaternion q. out may alias v. */
static inline void imu_quat_rotate_inv(const double q[4], const double v[3], double out[3]) {
  double qc[4];
  imu_quat_conj(q, qc);
  imu_quat_rotate(qc, v, out);
}

/* Rotation matrix R(q) (row-major 3 x 3, sensor -> earth) of a unit quaternion q. */
static inline void imu_quat_to_matrix(const double q[4], double r[9]) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  r[0] = 1.0 - 2.0 * (y * y + z * z);
  r[1] = 2.0 * (x * y - w * z);
  r[2] = 2.0 * (x * z + w * y);
  r[3] = 2.0 * (x * y + w * z);
  r[4] = 1.0 - 2.0 * (x * x + z * z);
  r[5] = 2.0 * (y * z - w * x);
  r[6] = 2.0 * (x * z - w * y);
  r[7] = 2.0 * (y * z + w * x);
  r[8] = 1.0 - 2.0 * (x * x + y * y);
}

/* Unit quaternion (w >= 0) of a proper rotation matrix r (row-major 3 x 3), Shepperd's method
 * (numerically stable for every rotation). Implemented in src/quat.c. */
void imu_quat_from_matrix(const double r[9], double q[4]);

/* Quaternion of a rotation by angle |rotvec| (rad) about rotvec's direction: exp(rotvec / 2).
 * Exact (sin/cos), with a Taylor branch for tiny angles. Implemented in src/quat.c. */
void imu_quat_from_rotvec(const double rotvec[3], double q[4]);

/* The smallest rotation q (w >= 0) with R(q) u = v for nonzero vectors u, v (need not be unit).
 * For opposite vectors a rotation by pi about an axis orthogonal to u. Returns 0, or -1 when u or
 * v is zero or not finite (q set to identity). Implemented in src/quat.c. */
int imu_quat_from_two_vectors(const double u[3], const double v[3], double q[4]);

#ifdef __cplusplus
}
#endif
#endif /* IMUCORE_QUAT_H */
