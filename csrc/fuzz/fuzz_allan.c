/* libFuzzer harness for imu_allan_*: random lengths, strides, cluster sizes and sample values.
 * Invariants: a status is always returned; on IMU_OK every AVAR is finite and >= 0, the term
 * counts are n - 2m + 1, and the blocked variant equals the plain one bit for bit; a NULL
 * sample array is rejected with IMU_ERR_NULL. */
#include "fuzz_common.h"
#include "imucore/allan.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
  fuzz_reader r = {data, size, 0};
  double y[FUZZ_MAX_N * 3], work[FUZZ_MAX_N + 1], avar[16], avar_b[16];
  size_t m[16], terms[16], terms_b[16];
  size_t n = fuzz_u8(&r) * 2u + fuzz_u8(&r) % 2u;
  size_t stride = 1u + fuzz_u8(&r) % 3u;
  size_t n_m = fuzz_u8(&r) % 17u;
  if (n > FUZZ_MAX_N) {
    n = FUZZ_MAX_N;
  }
  for (size_t i = 0; i < n * stride; i++) {
    y[i] = fuzz_value(&r);
  }
  for (size_t j = 0; j < n_m; j++) {
    m[j] = fuzz_u8(&r) % 300u;
  }
  imu_status st = imu_allan_overlapping(y, n, stride, m, n_m, work, 0, avar, terms);
  imu_status st_b = imu_allan_overlapping(y, n, stride, m, n_m, work, 1, avar_b, terms_b);
  FUZZ_CHECK(st == st_b, "blocked and plain variants disagree on the status");
  if (st == IMU_OK) {
    for (size_t j = 0; j < n_m; j++) {
      FUZZ_CHECK(isfinite(avar[j]) && avar[j] >= 0.0, "AVAR not finite or negative");
      FUZZ_CHECK(terms[j] == n - 2 * m[j] + 1, "wrong number of terms");
      FUZZ_CHECK(memcmp(&avar[j], &avar_b[j], sizeof(double)) == 0, "blocked AVAR differs");
    }
  }
  FUZZ_CHECK(imu_allan_overlapping(NULL, n, stride, m, n_m, work, 0, avar, terms) == IMU_ERR_NULL,
             "NULL samples not rejected");
  return 0;
}
