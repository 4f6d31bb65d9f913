/* libFuzzer harness for the attitude estimators (imu_ekf_thesis_run, imu_ahrs_batch,
 * imu_ahrs_offline): random rates, parameters near and beyond their domains, 6- and 9-axis.
 * Invariants: on IMU_OK every output quaternion is finite and of unit norm and every bias
 * estimate is finite. */
#include "fuzz_common.h"
#include "imucore/ahrs.h"
#include "imucore/ekf_thesis.h"

#define N_ATT 256

static void check_quats(const double *q, size_t n, const char *who) {
  for (size_t i = 0; i < n; i++) {
    const double *qi = q + 4 * i;
    double norm = sqrt(qi[0] * qi[0] + qi[1] * qi[1] + qi[2] * qi[2] + qi[3] * qi[3]);
    FUZZ_CHECK(isfinite(norm) && fabs(norm - 1.0) < 1e-6, who);
  }
}

static void check_finite(const double *a, size_t count, const char *who) {
  for (size_t i = 0; i < count; i++) {
    FUZZ_CHECK(isfinite(a[i]), who);
  }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  fuzz_reader r = {data, size, 0};
  static double acc[N_ATT * 3], gyr[N_ATT * 3], mag[N_ATT * 3], q[N_ATT * 4], b[N_ATT * 3];
  static uint8_t flags[N_ATT];
  size_t n = fuzz_u8(&r) % (N_ATT + 1);
  int use_mag = fuzz_u8(&r) & 1;
  double fs = fabs(fuzz_value(&r)) * 50.0;
  for (size_t i = 0; i < n * 3; i++) {
    acc[i] = fuzz_value(&r) * 4.0;
    gyr[i] = fuzz_value(&r);
    mag[i] = fuzz_value(&r) * 20.0;
  }

  imu_ekf_thesis_params ep = imu_ekf_thesis_params_default;
  imu_ekf_thesis_state es;
  size_t done = 0;
  ep.use_mag = use_mag;
  ep.init_from_sample = fuzz_u8(&r) & 1;
  if (fuzz_u8(&r) > 200) {
    ep.r_acc = fuzz_value(&r);
  }
  if (imu_ekf_thesis_init(&es, &ep) == IMU_OK && fs > 0.0) {
    imu_status st = imu_ekf_thesis_run(&es, &ep, acc, gyr, use_mag ? mag : NULL, n, 1.0 / fs, NULL,
                                       q, b, &done);
    if (st == IMU_OK) {
      check_quats(q, n, "thesis-ekf quaternion not unit");
      check_finite(b, 3 * n, "thesis-ekf bias not finite");
    }
  }

  imu_ahrs_params ap = imu_ahrs_params_default;
  imu_ahrs_state as;
  if (fuzz_u8(&r) > 200) {
    ap.tau_acc = fuzz_value(&r);
  }
  if (imu_ahrs_init(&as, &ap, fs) == IMU_OK) {
    if (imu_ahrs_batch(&as, n, acc, gyr, use_mag ? mag : NULL, q, b, flags) == IMU_OK) {
      check_quats(q, n, "ahrs quaternion not unit");
      check_finite(b, 3 * n, "ahrs bias not finite");
    }
    double delay = 0.0;
    if (imu_ahrs_offline(&ap, fs, n, acc, gyr, use_mag ? mag : NULL, q, b, flags, &delay) ==
        IMU_OK) {
      FUZZ_CHECK(isfinite(delay) && delay >= 0.0, "ahrs offline magnetometer delay invalid");
      check_quats(q, n, "ahrs offline quaternion not unit");
      check_finite(b, 3 * n, "ahrs offline bias not finite");
    }
  }
  return 0;
}
