/* Overlapping Allan variance of rate ("frequency") samples, IEEE Std 952 / 1293, NIST SP 1065
 * eq. (14), in the phase / cumulative-sum form of docs/algorithms.md ("Allan deviation"):
 *
 *   X_0 = 0, X_k = sum_{i<k} (y_i - c)          (k = 0..n, c = an estimate of mean(y))
 *   AVAR(m) = sum_{k=0}^{n-2m} (X_{k+2m} - 2 X_{k+m} + X_k)^2 / (2 m^2 (n - 2m + 1))
 *
 * The second difference is blind to c (it cancels any linear term in k), so c only serves the
 * accuracy of the running sum: it is removed so X stays near zero even when y has a large offset
 * (an accelerometer axis at 9.81 m/s^2), and X is accumulated with Neumaier compensation. The
 * squared second differences are summed in blocks of IMU_ALLAN_SUM_BLOCK terms, each block with
 * four independent accumulators, and the block sums with Neumaier compensation, so the relative
 * error of AVAR stays near 1e-15 on 1e7 samples.
 *
 * The result is in the squared unit of y (rad^2/s^2 for a gyro); no sample period enters, since
 * X is kept in units of "y times samples" (AVAR at tau = m tau0 of the data y). tau0 only names
 * the abscissa.
 *
 * No malloc: the caller passes a workspace of n + 1 doubles for X. Strided input lets one call
 * read column j of a row-major (n, k) array: y = base + j, stride = k. */
#ifndef IMUCORE_ALLAN_H
#define IMUCORE_ALLAN_H

#include <stddef.h>

#include "imucore/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Terms per block in the sum of squared second differences (and k indices per cache block in
 * imu_allan_overlapping_blocked). 2048 doubles = 16 KiB per stream window. */
#define IMU_ALLAN_SUM_BLOCK 2048u

/* Largest magnitude of a rate sample: beyond it the squared second differences of the phase
 * could overflow a double, so imu_allan_phase refuses it with IMU_ERR_VALUE (no physical sensor
 * comes near it; found by the libFuzzer harness csrc/fuzz/fuzz_allan.c). */
#define IMU_ALLAN_MAX_ABS 1e100

/* Largest cluster size allowed for n rate samples: m <= (n - 1) / 2 (integer division), so
 * every AVAR has at least two terms (n - 2m + 1 >= 2). Returns 0 when n < 3. */
size_t imu_allan_max_m(size_t n);

/* Number of terms of the overlapping estimator at cluster size m: n - 2m + 1, or 0 when m is
 * out of range (m == 0 or m > imu_allan_max_m(n)). */
size_t imu_allan_terms(size_t n, size_t m);

/* Build the phase array X (see above) from n rate samples.
 *   y:      rate samples [any unit], y[i * stride] for i = 0..n-1
 *   n:      number of samples, >= 3
 *   stride: distance between consecutive samples in doubles, >= 1
 *   out_x:  (n + 1,) phase in [unit of y times samples], X_0 = 0
 * Returns IMU_ERR_NULL, IMU_ERR_SIZE (n < 3 or stride 0), IMU_ERR_NONFINITE (a NaN or inf
 * sample), IMU_ERR_VALUE (finite samples so large their sum overflows, or a sample beyond
 * IMU_ALLAN_MAX_ABS) or IMU_OK; on error out_x is unspecified. */
imu_status imu_allan_phase(const double *y, size_t n, size_t stride, double *out_x);

/* imu_allan_phase in steps, so two threads can build one phase (each a range, the later one
 * from the carry of the earlier, imu_allan_phase_carry) or one can read its first points while
 * the rest is built, with the same bits as one call.
 * imu_allan_phase_mean: pass 1, the checks of imu_allan_phase (the same status codes) and the
 * mean c of the samples, into *out_c.
 * imu_allan_phase_range: pass 2 over the samples [i0, i1): out_x[i0 + 1 .. i1] (and out_x[0] = 0
 * when i0 == 0), carry (2,) the compensated running total, {0, 0} at i0 = 0 and updated for the
 * next range. i0 must be a multiple of IMU_ALLAN_PHASE_GROUP samples, and i1 one too or n
 * (otherwise IMU_ERR_SIZE). Ranges in order from 0 to n give the bits of imu_allan_phase. */
#define IMU_ALLAN_PHASE_GROUP 1024u
imu_status imu_allan_phase_mean(const double *y, size_t n, size_t stride, double *out_c);
imu_status imu_allan_phase_range(const double *y, size_t n, size_t stride, double c, size_t i0,
                                 size_t i1, double carry[2], double *out_x);
/* imu_allan_phase_carry: the carry imu_allan_phase_range leaves after [i0, i1), without
 * writing the phase (the same checks): so a second thread can build a later range (from the
 * carry at its start) while the first builds the earlier one. */
imu_status imu_allan_phase_carry(const double *y, size_t n, size_t stride, double c, size_t i0,
                                 size_t i1, double carry[2]);

/* AVAR from a phase array built by imu_allan_phase, one pass over x per cluster size.
 *   x:         (n + 1,) phase from imu_allan_phase
 *   n:         number of rate samples (x has n + 1 points), >= 3
 *   m:         (n_m,) cluster sizes [samples], each in 1..imu_allan_max_m(n), any order
 *   n_m:       number of cluster sizes, >= 1
 *   out_avar:  (n_m,) overlapping Allan variance [unit of y squared]
 *   out_terms: (n_m,) number of terms n - 2m + 1, or NULL to skip
 * Returns IMU_ERR_NULL, IMU_ERR_SIZE (n < 3, n_m == 0, an m out of range) or IMU_OK; on error
 * no output is written. */
imu_status imu_allan_from_phase(const double *x, size_t n, const size_t *m, size_t n_m,
                                double *out_avar, size_t *out_terms);

/* Same result as imu_allan_from_phase (bit for bit), cache-blocked: the k range is cut into
 * blocks of IMU_ALLAN_SUM_BLOCK indices and every cluster size is served per block, so windows
 * shared between cluster sizes (X[k + 2m] of one octave is X[k + m'] of the next) are read from
 * cache instead of memory. Same arguments and status codes. */
imu_status imu_allan_from_phase_blocked(const double *x, size_t n, const size_t *m, size_t n_m,
                                        double *out_avar, size_t *out_terms);

/* Convenience: imu_allan_phase into work, then imu_allan_from_phase (blocked != 0: the blocked
 * variant).
 *   y, n, stride: as imu_allan_phase
 *   m, n_m, out_avar, out_terms: as imu_allan_from_phase
 *   work:    (n + 1,) caller-owned workspace (holds X on return)
 *   blocked: 0 one pass per cluster size, nonzero cache-blocked
 * Returns the first non-OK status of the checks (NULL, SIZE, NONFINITE, VALUE) or IMU_OK. */
imu_status imu_allan_overlapping(const double *y, size_t n, size_t stride, const size_t *m,
                                 size_t n_m, double *work, int blocked, double *out_avar,
                                 size_t *out_terms);

/* --- out-of-core: the same AVAR over consecutive chunks of the samples -------------------------
 *
 * Two passes over the samples, each in chunks of any length (1 included): pass 1 gives the mean
 * c (the same four accumulators as imu_allan_phase, so the same c), pass 2 builds the phase X
 * sample by sample (the same blocks of 64 as imu_allan_phase) into a caller-owned ring buffer and
 * serves every cluster size block by block of IMU_ALLAN_SUM_BLOCK indices k, as soon as the
 * block's last window X[k1 - 1 + 2 m_max] has arrived. The result is bit for bit that of
 * imu_allan_from_phase on the whole array.
 *
 * All state lives in caller memory: the POD struct below (sizes and doubles, no pointers), the
 * ring (imu_allan_stream_ring_len doubles: 2 m_max + 2 IMU_ALLAN_SUM_BLOCK), and the running
 * sums and compensations of every cluster size (n_m doubles each). The cluster sizes m must be
 * passed unchanged to every call. */
typedef struct imu_allan_stream {
  size_t n;         /* total rate samples the stream receives */
  size_t n_m;       /* number of cluster sizes */
  size_t m_max;     /* largest cluster size */
  size_t cap;       /* ring period: X[i] lives at ring[i % cap] (and ring[cap + i % cap] if < B) */
  size_t seen1;     /* samples seen by pass 1 */
  size_t seen2;     /* samples seen by pass 2 */
  size_t wpos;      /* seen2 + 1 modulo cap: where X[seen2 + 1] goes */
  size_t k0;        /* first k of the next block to serve */
  size_t max_terms; /* n - 2 min(m) + 1: the k range of the smallest cluster size */
  size_t bad_row;   /* first NaN / inf sample of pass 1, or n when none */
  double s[4];      /* pass 1 sums */
  double a[4];      /* pass 1 largest magnitudes */
  double c;         /* the mean removed from y (set by imu_allan_stream_begin_phase) */
  double sum;       /* phase: compensated total of the closed 64-sample blocks */
  double comp;
  double base;  /* sum + comp at the start of the current 64-sample block */
  double local; /* running sum within the current 64-sample block */
  int phase;    /* 0: pass 1, 1: pass 2, 2: finished */
} imu_allan_stream;

/* Doubles of ring a stream over n samples with largest cluster size m_max needs. */
size_t imu_allan_stream_ring_len(size_t n, size_t m_max);

/* Start a stream over n rate samples with the cluster sizes m (as imu_allan_from_phase).
 *   ring:     (ring_len,) caller-owned, ring_len >= imu_allan_stream_ring_len(n, max(m))
 *   sum, comp:(n_m,) caller-owned running sums
 * Returns IMU_ERR_NULL, IMU_ERR_SIZE (n < 3, n_m == 0, an m out of range, ring too short) or
 * IMU_OK. */
imu_status imu_allan_stream_init(imu_allan_stream *st, size_t n, const size_t *m, size_t n_m,
                                 size_t ring_len, double *sum, double *comp);

/* Pass 1: feed the next len samples y[i * stride]. IMU_ERR_SIZE when more than n samples in
 * all or stride 0, IMU_ERR_VALUE when called after pass 1 ended. */
imu_status imu_allan_stream_mean(imu_allan_stream *st, const double *y, size_t len, size_t stride);

/* End pass 1 (all n samples seen): the same checks as imu_allan_phase (IMU_ERR_NONFINITE with
 * st->bad_row the first bad sample, IMU_ERR_VALUE), then the mean c. IMU_ERR_SIZE when fewer
 * than n samples were fed. */
imu_status imu_allan_stream_begin_phase(imu_allan_stream *st, double *ring);

/* Pass 2: feed the next len samples (the same as pass 1, in the same order, any chunking).
 *   out_x: (len,) or NULL: the phase X[i + 1] after each sample [unit of y times samples]
 * Serves every block whose windows are complete. IMU_ERR_SIZE when more than n samples. */
imu_status imu_allan_stream_feed(imu_allan_stream *st, const size_t *m, double *ring, double *sum,
                                 double *comp, const double *y, size_t len, size_t stride,
                                 double *out_x);

/* After all n samples of pass 2: out_avar (n_m,) and out_terms (n_m,) or NULL, bit for bit
 * imu_allan_from_phase's. IMU_ERR_SIZE when samples are missing. */
imu_status imu_allan_stream_finish(imu_allan_stream *st, const size_t *m, const double *sum,
                                   const double *comp, double *out_avar, size_t *out_terms);

/* --- noise identification and equivalent degrees of freedom ------------------------------- */

/* Stack: the noise identification sums its residuals in chunks of IMU_ALLAN_NOISE_CHUNK (256)
 * held on the stack, and the edf of the short taus uses a table of IMU_ALLAN_EDF_TABLE (256)
 * doubles: about 2.4 KB and 2.2 KB on a Cortex-M4 (-Os, gcc -fstack-usage), the deepest frames
 * of the library. For a small stack, build with e.g. -DIMU_ALLAN_NOISE_CHUNK=32
 * -DIMU_ALLAN_EDF_TABLE=32: the noise type is the same bit for bit (any multiple of four), the
 * edf moves by less than 2e-13 of itself (fewer taus use the table). */

/* Returned in *out_alpha when fewer than min_points decimated phase points are left. */
#define IMU_ALLAN_ALPHA_NONE 99

/* Power-law exponent alpha (-2..2) of S_y(f) at cluster size m by Riley and Greenhall's lag-1
 * autocorrelation method: the phase decimated by m (x[0], x[m], ..., at most max_points), less
 * its least-squares quadratic, differenced until rho = r1 / (1 + r1) < 0.25 or dmax differences;
 * alpha = 2 - round(2 rho) - 2 d (ties to even), clipped to -2..2.
 *   x:        (n_x,) phase [any unit]
 *   work:     (max_points,) caller-owned scratch
 *   out_alpha: alpha, or IMU_ALLAN_ALPHA_NONE when fewer than min_points points (min >= 3)
 * Returns IMU_ERR_NULL, IMU_ERR_SIZE (m == 0, min_points < 3, max_points < min_points) or
 * IMU_OK. */
imu_status imu_allan_noise_id(const double *x, size_t n_x, size_t m, size_t max_points,
                              size_t min_points, int dmax, double *work, int *out_alpha);

/* imu_allan_noise_id for every cluster size m[j] into out_alpha[j] (bit for bit the same), the
 * taus in groups whose decimated points fit in work together, each group's points gathered in
 * one sweep over x in L2-sized chunks (the phase is read once per group, not once per tau).
 *   work:  (work_len,) caller-owned scratch, work_len >= max_points
 *   next:  (n_m,) caller-owned scratch
 * Returns IMU_ERR_NULL, IMU_ERR_SIZE (an m == 0, min_points < 3, max_points < min_points,
 * work_len < max_points) or IMU_OK. */
imu_status imu_allan_noise_id_all(const double *x, size_t n_x, const size_t *m, size_t n_m,
                                  size_t max_points, size_t min_points, int dmax, double *work,
                                  size_t work_len, size_t *next, int *out_alpha);

/* Equivalent degrees of freedom of the overlapping (or not) Allan variance at cluster size m
 * over n_phase phase points for the noise exponent alpha (-2..2), by Greenhall and Riley's
 * algorithm (PTTI 2003; unmodified variance, d = 2, F = m, S = m or 1). Returns NaN for an alpha
 * out of range or m == 0. */
double imu_allan_edf(int alpha, size_t m, size_t n_phase, int overlapping);

#ifdef __cplusplus
}
#endif
#endif /* IMUCORE_ALLAN_H */
