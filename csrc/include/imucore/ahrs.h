/* imulab's modern attitude estimator ("imulab" / "imulab-offline").
 *
 * Structure (after Laidig & Seel, "VQF: Highly accurate IMU orientation estimation with bias
 * estimation and magnetic disturbance rejection", Information Fusion 91, 2023), written from the
 * published description:
 * - the gyroscope (minus the bias estimate) is integrated exactly into a quasi-inertial frame I;
 * - inclination: the accelerometer is rotated into I and low-passed there (2nd-order Butterworth,
 *   time constant tau_acc), so linear accelerations, which have zero mean over a few seconds in an
 *   inertial frame, average out instead of being treated as white noise; the 6-axis correction
 *   aligns that filtered vector with the vertical (a rotation about a horizontal axis only);
 * - heading: a rotation about the earth vertical only (it can never tilt roll or pitch), driven
 *   by the horizontal magnetometer direction with time constant tau_mag, gated on the field norm
 *   and dip against running reference values; a new field is accepted after it has stayed
 *   consistent for mag_new_time seconds of rotation; also rejected while the magnetometer heading
 *   disagrees with the gyro-propagated heading (mag_head_th, for at most mag_reject_max s);
 * - the heading gain (mag_gyr_ref > 0) is the Kalman gain of a heading variance that grows with
 *   the rotation rate and through rejections, capped at 1/tau_mag_min so that re-acquisition
 *   after a rejection turns smoothly;
 * - a magnet carried with the sensor (a hard-iron offset that appears and stays): a sphere fit of
 *   the raw field over mag_hi_tau; while the field is rejected, an offset (the fit's centre, or
 *   none) whose corrected field has the reference norm and dip for mag_hi_time s is adopted;
 * - the magnetometer's lag behind the gyro is compensated to first order, m(t) = m(t - d) -
 *   d w x m, with d learnt online by least squares (the earth-frame field wobbles by
 *   d R (w x m) as the sensor turns; mag_delay_auto) or given (mag_delay);
 * - gyro bias: at rest (detected with thresholds derived from the white noise densities; with
 *   rest_clip, deviations far above them restart the detector's low-passes so that short rests
 *   after fast motion are seen) a running mean of the gyroscope, or (rest_kalman) a Kalman
 *   update that weighs each rest against the bias already known; in motion without strong
 *   linear acceleration, from the inclination and heading correction rates (which measure the
 *   bias error), with time constant bias_tau_motion while the bias is uncertain and more slowly
 *   once a rest has pinned it down (a scalar bias variance tracks that);
 * - offline: forward pass, backward pass on the time-reversed signals started from the forward
 *   end state, a second forward pass started from the backward end state, and the average of the
 *   last two (both fully converged; their errors are lags of opposite sign). Those two passes
 *   use the heading time constant tau_mag_offline (slower: they start converged).
 *
 * Quaternions are Hamilton, scalar first (w, x, y, z), sensor -> earth (ENU: x east, y north,
 * z up). Accelerometer = specific force (about +9.81 m/s^2 on the up axis at rest). All
 * parameters are physical (seconds, rad/s, ...) and independent of the sample rate. */
#ifndef IMUCORE_AHRS_H
#define IMUCORE_AHRS_H

#include <stddef.h>
#include <stdint.h>

#include "imucore/status.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Lag estimate: high-pass time constant (s) and clip (s). */
#define IMU_AHRS_DELAY_HP_TAU 0.5
#define IMU_AHRS_DELAY_MAX 0.1

/* Bits of the per-sample flags output. */
/* Largest magnitude of an input component (acc, gyr or mag); beyond it a sample is refused with
 * IMU_ERR_VALUE, since squared norms could overflow a double. */
#define IMU_AHRS_MAX_ABS 1e100

#define IMU_AHRS_FLAG_REST 1u          /* rest detected (bias estimated from the gyro mean) */
#define IMU_AHRS_FLAG_MAG_DISTURBED 2u /* magnetometer rejected (norm or dip off its reference) */
#define IMU_AHRS_FLAG_MAG_NEW_FIELD 4u /* a new magnetic field was accepted at this sample */
#define IMU_AHRS_FLAG_MAG_HEADING 8u   /* magnetometer rejected: heading disagrees with the gyro */

typedef struct imu_ahrs_params {
  double tau_acc;           /* s, > 0: time constant of the inclination correction (acc low-pass
                               in the quasi-inertial frame) */
  double tau_acc_rest;      /* s, >= 0: inclination time constant while at rest (no linear
                               acceleration then; 0 = keep tau_acc) */
  double tau_mag;           /* s, > 0: time constant of the heading correction */
  double gyr_noise;         /* rad/s/sqrt(Hz), > 0: gyro white noise density (Allan N) */
  double acc_noise;         /* m/s^2/sqrt(Hz), > 0: accelerometer white noise density */
  double rest_k;            /* -, > 0: rest if the RMS deviation from the rest low-pass is below
                               rest_k times the noise expected from the densities */
  double rest_gyr_floor;    /* rad/s, >= 0: lower bound of the gyro rest threshold (vibration,
                               quantization) */
  double rest_acc_floor;    /* m/s^2, >= 0: lower bound of the accelerometer rest threshold */
  double rest_tau;          /* s, > 0: low-pass time constant of the rest detector */
  double rest_min_time;     /* s, >= 0: the deviations must stay below threshold this long */
  double bias_tau_rest;     /* s, > 0: slowest time constant of the at-rest bias mean */
  double bias_tau_motion;   /* s, > 0 (or 0 = off): bias from inclination/heading corrections,
                               time constant while the bias is uncertain */
  double bias_sigma_init;   /* rad/s, > 0: bias uncertainty at start (1 sigma) */
  double bias_sigma_motion; /* rad/s, > 0: once the bias uncertainty falls below this (after a
                              rest), motion updates slow down by var / (var + sigma^2) */
  double bias_drift;        /* rad/s/sqrt(s), >= 0: bias random walk (uncertainty growth) */
  double bias_mag;          /* -, 0 or 1: heading corrections also feed the motion bias */
  double bias_acc_th;       /* m/s^2, > 0: motion bias only while the RMS linear acceleration
                               (acc in I minus its low-pass, over rest_tau) is below this */
  double bias_max;          /* rad/s, > 0: bias estimate clip; |gyro low-pass| above it is motion */
  double mag_norm_th;       /* -, > 0: relative field norm deviation accepted (0.1 = 10 %) */
  double mag_dip_th;        /* rad, > 0: dip angle deviation accepted */
  double mag_ref_tau;       /* s, > 0: the references follow an undisturbed field this slowly */
  double mag_new_time;      /* s, > 0: a consistent new field is accepted after this much time
                               of rotation faster than mag_new_min_gyr */
  double mag_new_min_gyr;   /* rad/s, >= 0: rotation needed to accumulate mag_new_time */
  double mag_delay;         /* s, in [0, 1): the magnetometer lags the gyroscope by this much
                               (output filters); compensated to first order with the gyro */
  double mag_delay_auto;    /* 0 or 1: learn the lag while running (imu_ahrs_mag_delay, over
                               undisturbed samples) and use it once identified (10 s of data
                               and enough rotation) instead of mag_delay; the offline mode uses
                               the whole first pass's estimate for its other passes */
  double mag_gyr_ref;       /* rad/s, >= 0 (0 = off: constant gain 1/tau_mag): the heading
                               uncertainty grows by (1 + (|w| / mag_gyr_ref)^2) times its at-rest
                               rate (gyro scale errors act in rotation), and while the
                               magnetometer is rejected; the heading gain is its Kalman gain,
                               1/tau_mag in the steady state at rest */
  double tau_mag_min;       /* s, > 0: shortest heading time constant (the gain cap, so that a
                               re-acquisition after a long rejection turns smoothly) */
  double mag_head_th;       /* rad, >= 0 (0 = off): reject the magnetometer while its heading
                               disagrees with the gyro-propagated heading by more than this
                               (low-passed over mag_head_tau), scaled by the heading standard
                               deviation relative to its steady state */
  double mag_head_tau;      /* s, > 0: low-pass of that disagreement */
  double mag_reject_max;    /* s, > 0: longest rejection by disagreement; after it the
                               magnetometer is trusted again (the gyro may be the one wrong) */
  double rest_bias_th;      /* rad/s, >= 0 (0 = off): a candidate rest whose gyro low-pass is
                               further than this plus 3 bias sigmas from the bias estimate is
                               motion (a slow steady turn is not a rest) */
  double rest_kalman;       /* 0 or 1: the at-rest bias update weighs the new mean against the
                               bias already known (Kalman gain var / (var + N^2 fs)), instead of
                               restarting a running mean at every rest */
  double mag_hi_tau;        /* s, >= 0 (0 = off): window of the sphere fit that finds a hard-iron
                               offset carried with the sensor (a magnet attached to it) */
  double mag_hi_time;       /* s, > 0: a rejected field whose fitted offset explains it (the
                               corrected field has the reference norm and dip) for this long
                               becomes the new offset (flag MAG_NEW_FIELD) */
  double rest_clip;         /* -, >= 0 (0 = off): a rest-detector deviation beyond rest_clip
                               times its threshold restarts that low-pass and is clipped there,
                               so that short rests right after fast motion are detected */
  double mag_lin_ref;       /* m/s^2, >= 0 (0 = off; with mag_gyr_ref > 0): the heading
                               measurement variance grows by (RMS linear acceleration /
                               mag_lin_ref)^2, as the inclination it is measured in degrades */
  double tau_mag_offline;   /* s, >= 0 (0 = tau_mag): heading time constant of the offline
                               mode's backward and last forward passes, which start converged:
                               a slower gain averages the magnetometer's motion-dependent heading
                               errors longer while the gyro carries what the other side knows */
} imu_ahrs_params;

/* Defaults. Noise densities: InvenSense MPU-6050 datasheet (gyro 0.005 deg/s/sqrt(Hz), acc 400
 * ug/sqrt(Hz)); replace them with the Allan fit of the sensor when available. */
extern const imu_ahrs_params imu_ahrs_params_default;

/* Caller-owned state; treat as opaque. */
typedef struct imu_ahrs_state {
  imu_ahrs_params p;
  double dt;                         /* s */
  double acc_b[3], acc_a[2];         /* Butterworth coefficients (b0 b1 b2, a1 a2) */
  double k_rest;                     /* rest low-pass gain per sample */
  double k_acc_rest;                 /* at-rest inclination low-pass gain per sample */
  double k_mag;                      /* heading gain per sample */
  double k_bias_rest_min;            /* slowest at-rest bias gain per sample */
  double k_bias_motion;              /* dt / bias_tau_motion */
  double k_mag_ref;                  /* reference tracking gain per sample */
  double k_dl;                       /* lag estimate high-pass gain per sample */
  double dl_lp_m[3], dl_lp_u[3];     /* low-passes of R m and R (w x m) */
  double dl_ru, dl_uu, dl_mm, dl_n;  /* lag least-squares sums */
  double dl_est;                     /* current lag estimate (s) */
  int dl_valid;                      /* 1 once the lag is identified */
  double rest_th_gyr2, rest_th_acc2; /* squared thresholds on the mean squared deviations */
  double q_gyr[4];                   /* sensor -> I (gyro strapdown) */
  double q_acc[4];                   /* I -> 6-axis earth */
  double q_mag[2];                   /* (w, z): 6-axis earth -> ENU, about the vertical */
  double bias[3];                    /* rad/s, in the sign of the signals being processed */
  double acc_lp[3];                  /* filtered acc in I (m/s^2) */
  double acc_z1[3], acc_z2[3];       /* filter delay states */
  double acc_fast[3];                /* acc in I, first-order low-pass with tau_acc_rest */
  double acc_init_sum[3];
  double acc_init_n; /* samples averaged during the start-up of the filter */
  double rest_gyr_lp[3], rest_acc_lp[3];
  double rest_dev_gyr, rest_dev_acc; /* low-passed squared deviations */
  double gyr_var;                    /* per-sample gyro noise variance N^2 fs (rad^2/s^2) */
  double bias_var;                   /* bias estimate variance (rad^2/s^2) */
  double lin_dev;                    /* low-passed squared linear acceleration in I (m^2/s^4) */
  double rest_time;                  /* s the detector has been below threshold */
  double rest_n;                     /* samples in the current rest mean */
  double mag_n;                      /* accepted magnetometer samples (start-up averaging) */
  double mag_norm_ref, mag_dip_ref;  /* reference norm (input unit) and dip (rad) */
  double mag_cand_norm, mag_cand_dip, mag_cand_time;
  double k_mag_max;                         /* heading gain cap per sample */
  double k_head;                            /* disagreement low-pass gain per sample */
  double head_var;                          /* heading variance, in units of the per-sample heading
                                               measurement variance */
  double head_err_lp;                       /* low-passed heading disagreement (rad) */
  double head_reject_time;                  /* s rejected by disagreement */
  double k_hi;                              /* sphere-fit moment gain per sample (0 = off) */
  double hi_n;                              /* samples in the moments */
  double hi_m[3], hi_mm[6], hi_qm[3], hi_q; /* E[m], E[m m'] (xx xy xz yy yz zz), E[|m|^2 m],
                                               E[|m|^2] */
  double hi_off[3];                         /* hard-iron offset subtracted from the field */
  int hi_was_disturbed;                     /* mag_disturbed at the previous sample (fit restart) */
  double hi_time;                           /* s the fitted offset has explained the field */
  double n_samples;
  int rest;          /* 1 while at rest */
  int mag_disturbed; /* 1 while the magnetometer is rejected */
  int mag_ref_valid;
  int reversed; /* 1 while processing time-reversed signals */
} imu_ahrs_state;

/* Check params (NULL = defaults) and initialise the state for sample rate fs (Hz, > 0).
 * IMU_ERR_NULL, IMU_ERR_VALUE (a parameter out of its domain, fs not finite or <= 0). */
imu_status imu_ahrs_init(imu_ahrs_state *s, const imu_ahrs_params *p, double fs);

/* One sample: acc [3] m/s^2, gyr [3] rad/s, mag [3] any unit or NULL (6-axis). q_out [4] wxyz
 * (nullable), bias_out [3] rad/s (nullable), flags_out (nullable). IMU_ERR_NONFINITE (or
 * IMU_ERR_VALUE for a component beyond IMU_AHRS_MAX_ABS) leaves the
 * state unchanged. An all-zero acc (or mag) sample is treated as missing. */
imu_status imu_ahrs_update(imu_ahrs_state *s, const double acc[3], const double gyr[3],
                           const double mag[3], double q_out[4], double bias_out[3],
                           uint8_t *flags_out);

/* n samples, row-major: acc, gyr [n x 3], mag [n x 3] or NULL (6-axis). Outputs nullable:
 * q_out [n x 4], bias_out [n x 3], flags_out [n]. Stops at the first non-finite sample with
 * IMU_ERR_NONFINITE (outputs before it are written). */
imu_status imu_ahrs_batch(imu_ahrs_state *s, size_t n, const double *acc, const double *gyr,
                          const double *mag, double *q_out, double *bias_out, uint8_t *flags_out);

/* The magnetometer lag (s) measured so far when params.mag_delay_auto is 1: least squares of
 * the high-passed earth-frame field on the high-passed d R (w x m) term, clipped to
 * [0, IMU_AHRS_DELAY_MAX]; 0 when the rotation so far does not identify it (or no mag). */
imu_status imu_ahrs_mag_delay(const imu_ahrs_state *s, double *delay);

/* Offline forward-backward estimate of a whole log (n >= 2): q_out [n x 4] required, bias_out
 * [n x 3] and flags_out [n] (of the last forward pass) nullable, mag_delay_out (s, the lag
 * used: measured in the first pass when params.mag_delay_auto is 1) nullable. params NULL =
 * defaults. */
imu_status imu_ahrs_offline(const imu_ahrs_params *p, double fs, size_t n, const double *acc,
                            const double *gyr, const double *mag, double *q_out, double *bias_out,
                            uint8_t *flags_out, double *mag_delay_out);

#ifdef __cplusplus
}
#endif
#endif /* IMUCORE_AHRS_H */
