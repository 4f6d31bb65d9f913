/* Tests of Watson's EKF (include/imucore/ekf_thesis.h) on synthetic, noise-free sensor signals
 * whose true orientation is known in closed form: the estimate must converge to it. */
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

#include "imucore/ekf_thesis.h"
#include "imucore/quat.h"

#define FS 200.0
#define NMAX 20000

static int passed = 0, failed = 0;
static double acc[NMAX * 3], gyr[NMAX * 3], mag[NMAX * 3], qout[NMAX * 4], bout[NMAX * 3];
static double tbuf[NMAX];

static void check(int ok, const char *what) {
  if (ok) {
    passed++;
  } else {
    failed++;
    printf("FAIL: %s\n", what);
  }
}

static const double G_UP[3] = {0.0, 0.0, 9.81};
static const double B_EARTH[3] = {0.0, 20.0, -40.0}; /* ENU field: north and down (uT) */
static const double PI = 3.14159265358979323846;

/* Angle in degrees of the rotation between unit quaternions a and b. */
static double angle_deg(const double a[4], const double b[4]) {
  double d = fabs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]);
  if (d > 1.0) {
    d = 1.0;
  }
  return 2.0 * acos(d) * 180.0 / PI;
}

/* Tilt angle (deg) between the estimated and the true up axis in the sensor frame. */
static double tilt_deg(const double qe[4], const double qt[4]) {
  double ue[3], ut[3], up[3] = {0.0, 0.0, 1.0}, c;
  imu_quat_rotate_inv(qe, up, ue);
  imu_quat_rotate_inv(qt, up, ut);
  c = ue[0] * ut[0] + ue[1] * ut[1] + ue[2] * ut[2];
  if (c > 1.0) {
    c = 1.0;
  }
  return acos(c) * 180.0 / PI;
}

static double yaw_deg(const double q[4]) {
  return atan2(2.0 * (q[0] * q[3] + q[1] * q[2]), 1.0 - 2.0 * (q[2] * q[2] + q[3] * q[3])) * 180.0 /
         PI;
}

/* Fill n samples of a sensor held still at orientation q (sensor -> ENU) with gyro bias b. */
static void static_signals(const double q[4], const double b[3], size_t n) {
  size_t i;
  double a[3], m[3];
  imu_quat_rotate_inv(q, G_UP, a);
  imu_quat_rotate_inv(q, B_EARTH, m);
  for (i = 0; i < n; i++) {
    memcpy(acc + 3 * i, a, sizeof(a));
    memcpy(mag + 3 * i, m, sizeof(m));
    memcpy(gyr + 3 * i, b, 3 * sizeof(double));
  }
}

static void test_static_level(void) {
  imu_ekf_thesis_state s;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double id[4] = {1.0, 0.0, 0.0, 0.0}, zero[3] = {0.0, 0.0, 0.0};
  size_t n = 2000, done = 99;
  static_signals(id, zero, n);
  check(imu_ekf_thesis_init(&s, &p) == IMU_OK, "init");
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, mag, n, 1.0 / FS, NULL, qout, bout, &done) == IMU_OK,
        "run static level");
  check(done == n && s.k == n, "done = n");
  check(angle_deg(qout + 4 * (n - 1), id) < 1e-6, "static level stays at identity");
}

static void test_known_rotation(void) {
  imu_ekf_thesis_state s;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double rv[3] = {0.35, -0.2, 0.9}, q[4], zero[3] = {0.0, 0.0, 0.0};
  size_t n = (size_t)(60.0 * FS); /* Watson's filter converges from identity in tens of s */
  int mode;
  imu_quat_from_rotvec(rv, q);
  static_signals(q, zero, n);
  /* 9-axis from identity (Watson's start): the full orientation converges */
  imu_ekf_thesis_init(&s, &p);
  imu_ekf_thesis_run(&s, &p, acc, gyr, mag, n, 1.0 / FS, NULL, qout, NULL, NULL);
  check(angle_deg(qout + 4 * (n - 1), q) < 0.1, "9-axis from identity converges to q");
  /* 9-axis from the first sample: right from the start */
  p.init_from_sample = 1;
  imu_ekf_thesis_init(&s, &p);
  imu_ekf_thesis_run(&s, &p, acc, gyr, mag, n, 1.0 / FS, NULL, qout, NULL, NULL);
  check(angle_deg(qout, q) < 1e-6, "init from sample: first output is q");
  check(angle_deg(qout + 4 * (n - 1), q) < 1e-6, "init from sample: stays at q");
  /* 6-axis: inclination converges, heading is unobservable */
  for (mode = 0; mode < 2; mode++) {
    p = imu_ekf_thesis_params_default;
    p.use_mag = mode; /* mode 1 with mag = NULL is also 6-axis */
    imu_ekf_thesis_init(&s, &p);
    imu_ekf_thesis_run(&s, &p, acc, gyr, NULL, n, 1.0 / FS, NULL, qout, NULL, NULL);
    check(tilt_deg(qout + 4 * (n - 1), q) < 0.1, "6-axis: tilt converges");
  }
}

/* Constant rate about the earth's up axis: yaw integrates exactly (no bias), tilt stays level. */
static void test_constant_rate(void) {
  imu_ekf_thesis_state s;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double rate = 0.5; /* rad/s about z */
  size_t n = (size_t)(10.0 * FS), i;
  double worst = 0.0;
  for (i = 0; i < n; i++) {
    double ang = rate * (double)(i + 1) / FS; /* orientation after sample i's step */
    double rv[3] = {0.0, 0.0, ang}, q[4];
    imu_quat_from_rotvec(rv, q);
    imu_quat_rotate_inv(q, G_UP, acc + 3 * i);
    imu_quat_rotate_inv(q, B_EARTH, mag + 3 * i);
    gyr[3 * i + 0] = 0.0;
    gyr[3 * i + 1] = 0.0;
    gyr[3 * i + 2] = rate;
  }
  p.init_from_sample = 1;
  imu_ekf_thesis_init(&s, &p);
  /* the first sample initialises to its own orientation, then steps by dt: shift the truth */
  imu_ekf_thesis_run(&s, &p, acc, gyr, mag, n, 1.0 / FS, NULL, qout, NULL, NULL);
  for (i = 1; i < n; i++) {
    double rv[3] = {0.0, 0.0, rate * (double)(i + 1) / FS}, q[4], e;
    imu_quat_from_rotvec(rv, q);
    e = angle_deg(qout + 4 * i, q);
    if (e > worst) {
      worst = e;
    }
  }
  check(worst < 0.05, "constant rate about z tracked within 0.05 deg");
  {
    double y = yaw_deg(qout + 4 * (n - 1)),
           expect = fmod(rate * (double)n / FS * 180.0 / PI, 360.0);
    if (expect > 180.0) {
      expect -= 360.0;
    }
    check(fabs(y - expect) < 0.05, "yaw = rate * t");
  }
}

/* Static with an injected gyro bias: the bias estimate converges toward it. */
static void test_bias(void) {
  imu_ekf_thesis_state s;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double rv[3] = {0.3, 0.2, -0.5}, q[4], b[3] = {0.01, -0.02, 0.015};
  size_t n = (size_t)(60.0 * FS), i, bad = 0;
  imu_quat_from_rotvec(rv, q);
  static_signals(q, b, n);
  imu_ekf_thesis_init(&s, &p);
  imu_ekf_thesis_run(&s, &p, acc, gyr, mag, n, 1.0 / FS, NULL, qout, bout, NULL);
  for (i = 0; i < 3; i++) {
    if (!(fabs(bout[3 * (n - 1) + i] - b[i]) < 0.1 * fabs(b[i]))) {
      bad++;
    }
  }
  check(bad == 0, "9-axis bias estimate within 10 % of the injected bias after 60 s");
  check(angle_deg(qout + 4 * (n - 1), q) < 0.2, "orientation with bias within 0.2 deg");
}

/* A sensor rotated +90 deg about z (its x axis points north) reads yaw +90 deg. */
static void test_convention(void) {
  imu_ekf_thesis_state s;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double rv[3] = {0.0, 0.0, PI / 2}, q[4], zero[3] = {0.0, 0.0, 0.0};
  size_t n = (size_t)(60.0 * FS);
  imu_quat_from_rotvec(rv, q);
  static_signals(q, zero, n);
  check(fabs(mag[0] - 20.0) < 1e-12 && fabs(mag[1]) < 1e-12, "sensor x reads the north field");
  imu_ekf_thesis_init(&s, &p);
  imu_ekf_thesis_run(&s, &p, acc, gyr, mag, n, 1.0 / FS, NULL, qout, NULL, NULL);
  check(fabs(yaw_deg(qout + 4 * (n - 1)) - 90.0) < 0.1, "yaw +90 deg");
}

static void test_errors(void) {
  imu_ekf_thesis_state s;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double id[4] = {1.0, 0.0, 0.0, 0.0}, zero[3] = {0.0, 0.0, 0.0};
  size_t done = 0, i;
  static_signals(id, zero, 10);
  check(imu_ekf_thesis_init(NULL, &p) == IMU_ERR_NULL, "init NULL state");
  check(imu_ekf_thesis_init(&s, NULL) == IMU_ERR_NULL, "init NULL params");
  p.r_acc = 0.0;
  check(imu_ekf_thesis_init(&s, &p) == IMU_ERR_VALUE, "r_acc = 0 refused");
  p = imu_ekf_thesis_params_default;
  p.q_bias = NAN;
  check(imu_ekf_thesis_check(&p) == IMU_ERR_VALUE, "NaN q_bias refused");
  p = imu_ekf_thesis_params_default;
  p.use_mag = 2;
  check(imu_ekf_thesis_check(&p) == IMU_ERR_VALUE, "use_mag = 2 refused");
  p = imu_ekf_thesis_params_default;
  imu_ekf_thesis_init(&s, &p);
  check(imu_ekf_thesis_run(&s, &p, NULL, gyr, mag, 10, 0.01, NULL, NULL, NULL, NULL) ==
            IMU_ERR_NULL,
        "NULL acc");
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, mag, 10, 0.0, NULL, NULL, NULL, NULL) == IMU_ERR_VALUE,
        "dt = 0");
  gyr[3 * 4 + 1] = NAN;
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, mag, 10, 0.01, NULL, qout, NULL, &done) ==
                IMU_ERR_NONFINITE &&
            done == 4 && s.k == 4,
        "NaN gyro at row 4 reported with its index");
  gyr[3 * 4 + 1] = 0.0;
  for (i = 0; i < 10; i++) {
    tbuf[i] = 0.01 * (double)i;
  }
  tbuf[6] = tbuf[5];
  imu_ekf_thesis_init(&s, &p);
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, mag, 10, 0.01, tbuf, NULL, NULL, &done) ==
                IMU_ERR_VALUE &&
            done == 6,
        "non-increasing timestamps refused at their row");
  /* a zero accelerometer / magnetometer sample skips its update instead of dividing by zero */
  memset(acc, 0, 3 * sizeof(double));
  memset(mag, 0, 3 * sizeof(double));
  imu_ekf_thesis_init(&s, &p);
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, mag, 1, 0.01, NULL, qout, NULL, NULL) == IMU_OK &&
            fabs(qout[0] - 1.0) < 1e-15,
        "zero vectors skip the update");
}

/* Fuzz finding (scripts/fuzz, fuzz_attitude): fs = 2.7e-241 Hz, i.e. dt = 3.7e240 s, returned
 * IMU_OK with a quaternion of -9.6e240. Steps above IMU_EKF_THESIS_DT_MAX are refused, and a
 * step that finite but extreme inputs would overflow changes nothing and says so. */
static void test_extreme_inputs(void) {
  imu_ekf_thesis_state s, before;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double id[4] = {1.0, 0.0, 0.0, 0.0}, zero[3] = {0.0, 0.0, 0.0}, q[4];
  double big_gyr[3] = {1e200, -3e199, 2e200};
  size_t done = 7, i;
  static_signals(id, zero, 10);
  imu_ekf_thesis_init(&s, &p);
  imu_ekf_thesis_run(&s, &p, acc, gyr, mag, 5, 0.01, NULL, NULL, NULL, NULL);
  before = s;
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, mag, 10, 1.0 / 2.7e-241, NULL, qout, NULL, &done) ==
                IMU_ERR_VALUE &&
            done == 0 && memcmp(&s, &before, sizeof(s)) == 0,
        "dt = 3.7e240 s (the fuzz finding) refused, state untouched");
  check(imu_ekf_thesis_step(&s, &p, acc, gyr, mag, IMU_EKF_THESIS_DT_MAX * (1.0 + 1e-12), q) ==
                IMU_ERR_VALUE &&
            memcmp(&s, &before, sizeof(s)) == 0,
        "step just above IMU_EKF_THESIS_DT_MAX refused");
  check(imu_ekf_thesis_step(&s, &p, acc, gyr, mag, INFINITY, q) == IMU_ERR_VALUE,
        "infinite dt refused");
  check(imu_ekf_thesis_step(&s, &p, acc, gyr, mag, IMU_EKF_THESIS_DT_MAX, q) == IMU_OK &&
            fabs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1.0) < 1e-12,
        "step of exactly IMU_EKF_THESIS_DT_MAX accepted, unit quaternion");
  /* a timestamp gap above the limit is refused at its row */
  for (i = 0; i < 10; i++) {
    tbuf[i] = 0.01 * (double)i + (i >= 3 ? 2.0 * IMU_EKF_THESIS_DT_MAX : 0.0);
  }
  imu_ekf_thesis_init(&s, &p);
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, mag, 10, 0.01, tbuf, NULL, NULL, &done) ==
                IMU_ERR_VALUE &&
            done == 3 && s.k == 3,
        "timestamp gap of 2000 s refused at its row");
  /* finite rates that overflow the prediction: IMU_ERR_NONFINITE, state untouched */
  imu_ekf_thesis_init(&s, &p);
  before = s;
  check(imu_ekf_thesis_step(&s, &p, acc, big_gyr, mag, 0.01, q) == IMU_ERR_NONFINITE &&
            memcmp(&s, &before, sizeof(s)) == 0,
        "gyro of 1e200 rad/s: IMU_ERR_NONFINITE, state untouched");
  memcpy(gyr + 3 * 2, big_gyr, sizeof(big_gyr));
  check(imu_ekf_thesis_run(&s, &p, acc, gyr, NULL, 10, 0.01, NULL, qout, bout, &done) ==
                IMU_ERR_NONFINITE &&
            done == 2 && s.k == 2,
        "6-axis run stops at the overflowing row with its index");
  check(fabs(qout[4] * qout[4] + qout[5] * qout[5] + qout[6] * qout[6] + qout[7] * qout[7] - 1.0) <
            1e-12,
        "rows before the overflow keep unit quaternions");
  memset(gyr + 3 * 2, 0, sizeof(big_gyr));
}

static void bench(void) {
  imu_ekf_thesis_state s;
  imu_ekf_thesis_params p = imu_ekf_thesis_params_default;
  double rv[3] = {0.3, 0.2, -0.5}, q[4], b[3] = {0.01, -0.02, 0.015};
  size_t n = NMAX, rep;
  clock_t c0, c1;
  imu_quat_from_rotvec(rv, q);
  static_signals(q, b, n);
  c0 = clock();
  for (rep = 0; rep < 10; rep++) {
    imu_ekf_thesis_init(&s, &p);
    imu_ekf_thesis_run(&s, &p, acc, gyr, mag, n, 1.0 / FS, NULL, qout, bout, NULL);
  }
  c1 = clock();
  printf("thesis-ekf 9-axis: %.2f M samples/s\n",
         10.0 * (double)n / ((double)(c1 - c0) / CLOCKS_PER_SEC) / 1e6);
}

int main(void) {
  test_static_level();
  test_known_rotation();
  test_constant_rate();
  test_bias();
  test_convention();
  test_errors();
  test_extreme_inputs();
  bench();
  printf("%d passed, %d failed\n", passed, failed);
  return failed != 0;
}
