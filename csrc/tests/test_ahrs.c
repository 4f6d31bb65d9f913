/* Tests of the modern attitude estimator (include/imucore/ahrs.h). Oracles: closed forms (a
 * constant rotation integrates to a known quaternion, gravity is vertical at rest) and the
 * injected gyro bias. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "imucore/ahrs.h"
#include "imucore/quat.h"

#define PI 3.14159265358979323846
#define N_MAX 40000

static int passed = 0, failed = 0;

#define CHECK(cond, ...)                                                                           \
  do {                                                                                             \
    if (cond) {                                                                                    \
      ++passed;                                                                                    \
    } else {                                                                                       \
      ++failed;                                                                                    \
      printf("FAIL %s:%d: ", __FILE__, __LINE__);                                                  \
      printf(__VA_ARGS__);                                                                         \
      printf("\n");                                                                                \
    }                                                                                              \
  } while (0)

static double acc_buf[N_MAX * 3], gyr_buf[N_MAX * 3], mag_buf[N_MAX * 3], q_buf[N_MAX * 4],
    b_buf[N_MAX * 3];
static uint8_t f_buf[N_MAX];

static uint64_t rng = 88172645463325252ull;
static double urand(void) {
  rng ^= rng << 13;
  rng ^= rng >> 7;
  rng ^= rng << 17;
  return ((double)(rng >> 11) + 0.5) / 9007199254740992.0;
}
static double nrand(void) { return sqrt(-2.0 * log(urand())) * cos(2.0 * PI * urand()); }

/* Inclination of q (sensor -> ENU) relative to a sensor whose up axis is `up` (unit, sensor
 * frame): angle between R(q) up and the earth vertical, rad. */
static double tilt_error(const double q[4], const double up[3]) {
  double w = q[0], x = q[1], y = q[2], z = q[3];
  double ez = 2.0 * (x * z - w * y) * up[0] + 2.0 * (y * z + w * x) * up[1] +
              (1.0 - 2.0 * (x * x + y * y)) * up[2];
  if (ez > 1.0) {
    ez = 1.0;
  }
  return acos(ez);
}

static void test_params(void) {
  imu_ahrs_state s;
  imu_ahrs_params p = imu_ahrs_params_default;
  CHECK(imu_ahrs_init(&s, NULL, 100.0) == IMU_OK, "defaults accepted");
  CHECK(imu_ahrs_init(NULL, NULL, 100.0) == IMU_ERR_NULL, "NULL state");
  CHECK(imu_ahrs_init(&s, NULL, 0.0) == IMU_ERR_VALUE, "fs 0");
  CHECK(imu_ahrs_init(&s, NULL, NAN) == IMU_ERR_VALUE, "fs NaN");
  p.mag_gyr_ref = -1.0;
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "mag_gyr_ref < 0");
  p = imu_ahrs_params_default;
  p.rest_kalman = 0.5;
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "rest_kalman not 0 or 1");
  p = imu_ahrs_params_default;
  p.mag_hi_tau = NAN;
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "mag_hi_tau NaN");
  p = imu_ahrs_params_default;
  p.tau_mag_offline = -1.0;
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "tau_mag_offline < 0");
  p = imu_ahrs_params_default;
  p.tau_acc = -1.0;
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "tau_acc < 0");
  p = imu_ahrs_params_default;
  p.gyr_noise = NAN;
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "gyr_noise NaN");
  p = imu_ahrs_params_default;
  p.mag_delay = -0.01;
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "mag_delay < 0");
  p = imu_ahrs_params_default;
  p.tau_acc = 1e-4; /* cutoff above Nyquist at 100 Hz */
  CHECK(imu_ahrs_init(&s, &p, 100.0) == IMU_ERR_VALUE, "tau_acc too short for the rate");
}

static void test_nonfinite(void) {
  imu_ahrs_state s;
  double a[3] = {0.0, 0.0, 9.81}, g[3] = {0.0, NAN, 0.0}, q[4];
  imu_ahrs_init(&s, NULL, 100.0);
  CHECK(imu_ahrs_update(&s, a, g, NULL, q, NULL, NULL) == IMU_ERR_NONFINITE, "NaN gyro");
  CHECK(s.n_samples == 0.0, "state unchanged after NaN");
  CHECK(imu_ahrs_update(&s, NULL, g, NULL, q, NULL, NULL) == IMU_ERR_NULL, "NULL acc");
  /* Regression (libFuzzer, fuzz_attitude.c): a finite gyro reading of -8.7e307 rad/s made the
   * quaternion NaN with IMU_OK. Components beyond IMU_AHRS_MAX_ABS are refused. */
  double m[3] = {20.0, 0.0, -40.0}, huge[3] = {-8.71855e307, 6.76, 6.76};
  CHECK(imu_ahrs_update(&s, a, huge, m, q, NULL, NULL) == IMU_ERR_VALUE, "huge gyro");
  CHECK(s.n_samples == 0.0, "state unchanged after a huge gyro");
  huge[0] = 1e300;
  CHECK(imu_ahrs_update(&s, huge, a, m, q, NULL, NULL) == IMU_ERR_VALUE, "huge acc");
  double gyr_ok[3] = {IMU_AHRS_MAX_ABS, 0.0, 0.0};
  CHECK(imu_ahrs_update(&s, a, gyr_ok, m, q, NULL, NULL) == IMU_OK &&
            fabs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1.0) < 1e-9,
        "largest allowed gyro keeps a unit quaternion");
}

/* Static sensor tilted 30 deg about x with a constant gyro bias and white noise: the estimate is
 * gravity-aligned and the bias converges to the injected one. */
static void test_static_bias(int offline) {
  const double fs = 200.0, bias[3] = {0.01, -0.02, 0.015}; /* rad/s */
  const size_t n = 12000;                                  /* 60 s */
  const double tilt = 30.0 * PI / 180.0;
  const double up[3] = {0.0, sin(tilt), cos(tilt)}; /* earth up seen in the sensor frame */
  const double sg = imu_ahrs_params_default.gyr_noise * sqrt(fs);
  const double sa = imu_ahrs_params_default.acc_noise * sqrt(fs);
  imu_ahrs_state s;
  size_t k;
  int i;
  double worst = 0.0, berr = 0.0;
  for (k = 0; k < n; ++k) {
    for (i = 0; i < 3; ++i) {
      acc_buf[3 * k + (size_t)i] = 9.81 * up[i] + sa * nrand();
      gyr_buf[3 * k + (size_t)i] = bias[i] + sg * nrand();
    }
    /* the earth field (0, 20, -40) uT (north, down) seen from the sensor: R_x(tilt)^T m */
    mag_buf[3 * k] = 0.0;
    mag_buf[3 * k + 1] = 20.0 * cos(tilt) - 40.0 * sin(tilt);
    mag_buf[3 * k + 2] = -20.0 * sin(tilt) - 40.0 * cos(tilt);
  }
  if (offline) {
    CHECK(imu_ahrs_offline(NULL, fs, n, acc_buf, gyr_buf, mag_buf, q_buf, b_buf, f_buf, NULL) ==
              IMU_OK,
          "offline static run");
  } else {
    imu_ahrs_init(&s, NULL, fs);
    CHECK(imu_ahrs_batch(&s, n, acc_buf, gyr_buf, mag_buf, q_buf, b_buf, f_buf) == IMU_OK,
          "batch static run");
  }
  for (k = n / 2; k < n; ++k) {
    double e = tilt_error(q_buf + 4 * k, up);
    if (e > worst) {
      worst = e;
    }
  }
  for (i = 0; i < 3; ++i) {
    double d = fabs(b_buf[3 * (n - 1) + (size_t)i] - bias[i]);
    if (d > berr) {
      berr = d;
    }
  }
  CHECK(worst < 0.1 * PI / 180.0, "%s: tilt error %.4f deg >= 0.1", offline ? "offline" : "fwd",
        worst * 180.0 / PI);
  /* 50 s of rest at N = 0.005 deg/s/sqrt(Hz): bias std N / sqrt(T) ~ 1.2e-5 rad/s */
  CHECK(berr < 1e-4, "%s: bias error %.2e rad/s", offline ? "offline" : "fwd", berr);
  CHECK(f_buf[n - 1] & IMU_AHRS_FLAG_REST, "rest detected at the end");
}

/* Ideal sensors rotating about z at 0.5 rad/s (6-axis): the estimate equals the integrated
 * rotation (a 2 s rotation gives 1 rad of yaw from the start). */
static void test_rotation(void) {
  const double fs = 100.0, rate = 0.5;
  const size_t n = 1000;
  imu_ahrs_state s;
  size_t k;
  double worst = 0.0;
  for (k = 0; k < n; ++k) {
    acc_buf[3 * k] = 0.0;
    acc_buf[3 * k + 1] = 0.0;
    acc_buf[3 * k + 2] = 9.81;
    gyr_buf[3 * k] = 0.0;
    gyr_buf[3 * k + 1] = 0.0;
    gyr_buf[3 * k + 2] = k == 0 ? 0.0 : rate;
  }
  imu_ahrs_init(&s, NULL, fs);
  CHECK(imu_ahrs_batch(&s, n, acc_buf, gyr_buf, NULL, q_buf, NULL, NULL) == IMU_OK, "6-axis batch");
  for (k = 0; k < n; ++k) {
    double yaw_true = rate * (double)k / fs;
    double qw = cos(0.5 * yaw_true), qz = sin(0.5 * yaw_true);
    /* error quaternion q_est * conj(q_true); its angle from atan2 (acos loses precision) */
    const double *qe = q_buf + 4 * k;
    double ew = qe[0] * qw + qe[3] * qz;
    double ex = qe[1] * qw - qe[2] * qz, ey = qe[2] * qw + qe[1] * qz;
    double ez = qe[3] * qw - qe[0] * qz;
    double e = 2.0 * atan2(sqrt(ex * ex + ey * ey + ez * ez), fabs(ew));
    if (e > worst) {
      worst = e;
    }
  }
  CHECK(worst < 1e-9, "rotation about z integrates exactly: worst %.3e rad", worst);
}

/* Orientation of the lag test: angle theta(t) = (A / W) (1 - cos(W t)) about a fixed tilted
 * axis (rate A sin(W t)). */
static double lag_angle(double t) { return (2.0 / 1.5) * (1.0 - cos(1.5 * t)); }

/* v = conj(q) e q for q = exp(theta axis / 2): an earth vector e seen from the sensor. */
static void to_sensor(double theta, const double axis[3], const double e[3], double v[3]) {
  double c = cos(0.5 * theta), sn = sin(0.5 * theta);
  double ux = -sn * axis[0], uy = -sn * axis[1], uz = -sn * axis[2];
  double tx = 2.0 * (uy * e[2] - uz * e[1]);
  double ty = 2.0 * (uz * e[0] - ux * e[2]);
  double tz = 2.0 * (ux * e[1] - uy * e[0]);
  v[0] = e[0] + c * tx + (uy * tz - uz * ty);
  v[1] = e[1] + c * ty + (uz * tx - ux * tz);
  v[2] = e[2] + c * tz + (ux * ty - uy * tx);
}

/* A magnetometer that reads the field of 4 samples ago (40 ms at 100 Hz) on a sensor swinging
 * about a tilted axis: the online least-squares estimate recovers the lag. */
static void test_mag_delay(void) {
  const double fs = 100.0, m_e[3] = {0.0, 20.0, -40.0}, g_e[3] = {0.0, 0.0, 9.81};
  const double axis[3] = {0.6, 0.0, 0.8};
  const size_t n = 3000, lag = 4;
  imu_ahrs_state s;
  size_t k;
  double d = -1.0, dnull;
  for (k = 0; k < n; ++k) {
    size_t j = k >= lag ? k - lag : 0;
    double th = lag_angle((double)k / fs);
    double rate = k == 0 ? 0.0 : (th - lag_angle((double)(k - 1) / fs)) * fs;
    int i;
    to_sensor(lag_angle((double)j / fs), axis, m_e, mag_buf + 3 * k);
    to_sensor(th, axis, g_e, acc_buf + 3 * k);
    for (i = 0; i < 3; ++i) {
      gyr_buf[3 * k + (size_t)i] = rate * axis[i]; /* exact for the per-sample integration */
    }
  }
  imu_ahrs_init(&s, NULL, fs);
  CHECK(imu_ahrs_batch(&s, n, acc_buf, gyr_buf, mag_buf, q_buf, NULL, NULL) == IMU_OK,
        "lagged-mag batch");
  CHECK(imu_ahrs_mag_delay(&s, &d) == IMU_OK, "mag delay estimate");
  CHECK(fabs(d - (double)lag / fs) < 0.1 * (double)lag / fs, "mag delay %.4f s, expected %.4f", d,
        (double)lag / fs);
  CHECK(s.dl_valid, "lag identified");
  CHECK(imu_ahrs_mag_delay(NULL, &dnull) == IMU_ERR_NULL, "NULL state");
  imu_ahrs_init(&s, NULL, fs);
  CHECK(imu_ahrs_mag_delay(&s, &dnull) == IMU_OK && dnull == 0.0, "no data: no lag");
}

/* Moving hard iron. Oracle: the injected offset. A sensor turning (ideal
 * gyro, no linear acceleration; the axis wanders so that the field spans the sphere) in a field
 * of 44.7 uT; from 20 s on a magnet attached to it adds h = (15, -10, 8) uT in the sensor frame.
 * The field is rejected, the sphere fit finds h, and the corrected field becomes the new reference:
 * the state's offset equals h and the heading is right again at the end. */
static void test_hard_iron(void) {
  const double fs = 100.0, h[3] = {15.0, -10.0, 8.0}, m_e[3] = {0.0, 20.0, -40.0};
  const double g_e[3] = {0.0, 0.0, 9.81};
  const size_t n = 9000;
  double q[4] = {1.0, 0.0, 0.0, 0.0}, dq[4], rv[3], qe[4], qc[4], w[3], err = 0.0;
  imu_ahrs_state s;
  size_t k;
  int adopted_at = -1;
  CHECK(imu_ahrs_init(&s, NULL, fs) == IMU_OK, "init");
  for (k = 0; k < n; ++k) {
    double acc[3], mag[3], out[4];
    uint8_t f;
    double t = (double)k / fs;
    w[0] = 0.8 * sin(2.0 * PI * 0.05 * t);
    w[1] = 0.8 * cos(2.0 * PI * 0.037 * t);
    w[2] = 0.6;
    if (k > 0) { /* sample k is the rate of the step that ends at k */
      rv[0] = w[0] / fs;
      rv[1] = w[1] / fs;
      rv[2] = w[2] / fs;
      imu_quat_from_rotvec(rv, dq);
      imu_quat_mul(q, dq, q);
    }
    imu_quat_rotate_inv(q, g_e, acc);
    imu_quat_rotate_inv(q, m_e, mag);
    if (t >= 20.0) {
      mag[0] += h[0];
      mag[1] += h[1];
      mag[2] += h[2];
    }
    CHECK(imu_ahrs_update(&s, acc, w, mag, out, NULL, &f) == IMU_OK, "update %zu", k);
    if ((f & IMU_AHRS_FLAG_MAG_NEW_FIELD) && adopted_at < 0) {
      adopted_at = (int)k;
    }
    memcpy(qe, out, sizeof(qe));
  }
  CHECK(adopted_at > 2000 && adopted_at < 6000, "offset adopted at sample %d", adopted_at);
  CHECK(fabs(s.hi_off[0] - h[0]) < 0.05 && fabs(s.hi_off[1] - h[1]) < 0.05 &&
            fabs(s.hi_off[2] - h[2]) < 0.05,
        "offset (%g, %g, %g)", s.hi_off[0], s.hi_off[1], s.hi_off[2]);
  CHECK(!s.mag_disturbed, "field accepted at the end");
  imu_quat_conj(q, qc);
  imu_quat_mul(qe, qc, qc);
  err = 2.0 * acos(fmin(1.0, fabs(qc[0])));
  CHECK(err < 0.5 * PI / 180.0, "final error %g deg", err * 180.0 / PI);
}

int main(void) {
  test_params();
  test_nonfinite();
  test_static_bias(0);
  test_static_bias(1);
  test_rotation();
  test_mag_delay();
  test_hard_iron();
  printf("%d passed, %d failed\n", passed, failed);
  return failed != 0;
}
