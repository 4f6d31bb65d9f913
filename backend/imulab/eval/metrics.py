"""Attitude error metrics: BROAD's quaternion errors and Euler-angle errors, NaN-safe.

BROAD (Laidig, Caruso, Cereatti, Seel, "BROAD - A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7):72, 2021): with the earth-frame error ``q_err = q_est * conj(q_ref)``,

- total = 2 acos(|w|), heading = 2 atan(|z / w|), inclination = 2 acos(sqrt(w^2 + z^2)),
- RMSE = sqrt(nanmean(e^2)) over the samples with a valid reference (and movement, when the log
  marks it).

Heading is meaningful only for 9-axis estimates; a 6-axis estimate (or a reference in an
arbitrary-heading earth frame) needs ``align_heading=True``, which removes the constant heading
offset between the two earth frames before measuring (and says so in the result).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imulab.core.quaternion import euler_zyx, from_axis_angle, qconj, qmul
from imulab.errors import InputError


@dataclass(frozen=True)
class AttitudeErrors:
    """Attitude errors of an estimate against a reference.

    Attributes:
        total_rmse_deg, heading_rmse_deg, inclination_rmse_deg: BROAD's RMSE in degrees over the
            ``n_used`` samples (valid reference, finite estimate, and movement when given).
        roll_rmse_deg, pitch_rmse_deg, yaw_rmse_deg: RMSE in degrees of the ZYX Euler-angle
            differences, each wrapped to [-180, 180) (display-grade: they blow up near pitch 90).
        total_deg, heading_deg, inclination_deg: (n,) per-sample errors in degrees, NaN where the
            reference or estimate is missing (movement is not applied to these).
        roll_err_deg, pitch_err_deg, yaw_err_deg: (n,) signed wrapped Euler errors in degrees.
        used: (n,) bool mask of the samples the RMSE averages over.
        n_used: number of such samples.
        heading_aligned: whether a constant heading offset was removed first.
        heading_offset_deg: the offset removed (estimate earth frame relative to the reference
            one, about the vertical), or the one measured when not removed (for information).
    """

    total_rmse_deg: float
    heading_rmse_deg: float
    inclination_rmse_deg: float
    roll_rmse_deg: float
    pitch_rmse_deg: float
    yaw_rmse_deg: float
    total_deg: np.ndarray
    heading_deg: np.ndarray
    inclination_deg: np.ndarray
    roll_err_deg: np.ndarray
    pitch_err_deg: np.ndarray
    yaw_err_deg: np.ndarray
    used: np.ndarray
    n_used: int
    heading_aligned: bool
    heading_offset_deg: float

    def summary(self) -> dict[str, float | int | bool]:
        """The scalar fields, for JSON."""
        return {
            "total_rmse_deg": self.total_rmse_deg,
            "heading_rmse_deg": self.heading_rmse_deg,
            "inclination_rmse_deg": self.inclination_rmse_deg,
            "roll_rmse_deg": self.roll_rmse_deg,
            "pitch_rmse_deg": self.pitch_rmse_deg,
            "yaw_rmse_deg": self.yaw_rmse_deg,
            "n_used": self.n_used,
            "heading_aligned": self.heading_aligned,
            "heading_offset_deg": self.heading_offset_deg,
        }


def clean_quaternions(q: np.ndarray, name: str = "q_ref", n: int | None = None) -> np.ndarray:
    """Validate (n, 4) wxyz quaternions and normalize them.

    Rows with a NaN, or of zero norm (a tracker's "no data" marker), become all-NaN and are then
    ignored by the metrics. Infinite values and norms far from 1 (a sign of another unit or
    layout, e.g. Euler angles in degrees) are refused.

    Raises
    ------
    InputError
        Wrong shape, infinite values, or a row whose norm is not within [0.9, 1.1] (the message
        names the row).
    """
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 4:
        raise InputError(f"{name}: expected an (n, 4) array of quaternions, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise InputError(f"{name}: expected {n} rows, got {arr.shape[0]}")
    if np.isinf(arr).any():
        row = int(np.nonzero(np.isinf(arr).any(axis=1))[0][0])
        raise InputError(f"{name}: infinite value at row {row}")
    norm = np.linalg.norm(arr, axis=1)
    nan_rows = ~np.isfinite(norm) | (norm == 0.0)
    off = ~nan_rows & ((norm < 0.9) | (norm > 1.1))
    if off.any():
        row = int(np.nonzero(off)[0][0])
        raise InputError(
            f"{name}: row {row} has norm {norm[row]:.4g}, expected unit quaternions (w, x, y, z)"
        )
    out = np.full_like(arr, np.nan)
    ok = ~nan_rows
    out[ok] = arr[ok] / norm[ok, None]
    return out


def euler_deg(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw in degrees, (n, 3), ZYX intrinsic relative to ENU (docs/algorithms.md)."""
    return np.degrees(euler_zyx(np.asarray(q, dtype=np.float64)))


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return (a + 180.0) % 360.0 - 180.0


def _rmse(e: np.ndarray, mask: np.ndarray) -> float:
    if not mask.any():
        return float("nan")
    return float(np.sqrt(np.mean(e[mask] ** 2)))


def _signed_heading(q_err: np.ndarray) -> np.ndarray:
    """Signed heading angle (rad) of earth-frame errors: 2 atan2(z, w) with w >= 0."""
    s = np.where(q_err[:, 0] < 0, -1.0, 1.0)
    return 2.0 * np.arctan2(s * q_err[:, 3], s * q_err[:, 0])


def error_angles_deg(q_err: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """BROAD's total, heading and inclination error (deg) of earth-frame error quaternions.

    ``q_err = q_est * conj(q_ref)``, shape (..., 4) wxyz: total = 2 acos(|w|), heading =
    2 atan(|z / w|), inclination = 2 acos(sqrt(w^2 + z^2)). The one error formula: the RMSE
    table and the 3D view's readout both use it. NaN rows give NaN.
    """
    w = np.abs(np.asarray(q_err, dtype=np.float64)[..., 0])
    z = np.abs(np.asarray(q_err, dtype=np.float64)[..., 3])
    with np.errstate(invalid="ignore", divide="ignore"):
        total = np.degrees(2.0 * np.arccos(np.clip(w, 0.0, 1.0)))
        heading = np.degrees(2.0 * np.arctan2(z, w))  # = 2 atan(|z / w|), safe at w = 0
        inclination = np.degrees(2.0 * np.arccos(np.clip(np.sqrt(w * w + z * z), 0.0, 1.0)))
    return total, heading, inclination


def attitude_errors(
    q_est: np.ndarray,
    q_ref: np.ndarray,
    movement: np.ndarray | None = None,
    align_heading: bool = False,
) -> AttitudeErrors:
    """BROAD's attitude error metric plus Euler-angle errors.

    Parameters
    ----------
    q_est : (n, 4) array
        Estimated orientation, wxyz sensor -> ENU. NaN rows are ignored.
    q_ref : (n, 4) array
        Reference orientation, same convention; NaN or all-zero rows are ignored.
    movement : (n,) bool array, optional
        When given, the RMSE averages only over samples where it is true (BROAD); a mask that
        is false everywhere (a static recording) is ignored.
    align_heading : bool
        Remove the constant heading offset (circular mean, over the samples the RMSE uses, of the
        signed heading of ``q_est * conj(q_ref)``) before measuring: for 6-axis estimates and
        references in an arbitrary-heading earth frame.

    Returns
    -------
    AttitudeErrors

    Raises
    ------
    InputError
        Mismatched shapes, a bad reference (see :func:`clean_quaternions`), or no sample left to
        average over.
    """
    qe = clean_quaternions(q_est, "q_est")
    qr = clean_quaternions(q_ref, "q_ref", n=qe.shape[0])
    n = qe.shape[0]
    valid = np.isfinite(qe).all(axis=1) & np.isfinite(qr).all(axis=1)
    used = valid.copy()
    if movement is not None:
        mv = np.asarray(movement)
        if mv.shape != (n,):
            raise InputError(f"movement: expected shape ({n},), got {mv.shape}")
        moving = mv.astype(bool)
        # a log that never moves (a static recording) is scored over all its valid samples
        if moving.any():
            used &= moving
    if not used.any():
        what = "a valid reference and movement" if movement is not None else "a valid reference"
        raise InputError(f"q_ref: no sample with {what} to measure the attitude error on")

    q_err = qmul(qe, qconj(qr))
    psi = _signed_heading(q_err[used])
    offset = float(np.arctan2(np.mean(np.sin(psi)), np.mean(np.cos(psi))))
    if align_heading:
        qe = qmul(from_axis_angle([0.0, 0.0, 1.0], -offset), qe)
        q_err = qmul(qe, qconj(qr))

    total, heading, inclination = error_angles_deg(q_err)
    de = _wrap_deg(euler_deg(qe) - euler_deg(qr))
    for arr in (total, heading, inclination):
        arr[~valid] = np.nan
    de[~valid] = np.nan
    return AttitudeErrors(
        total_rmse_deg=_rmse(total, used),
        heading_rmse_deg=_rmse(heading, used),
        inclination_rmse_deg=_rmse(inclination, used),
        roll_rmse_deg=_rmse(de[:, 0], used),
        pitch_rmse_deg=_rmse(de[:, 1], used),
        yaw_rmse_deg=_rmse(de[:, 2], used),
        total_deg=total,
        heading_deg=heading,
        inclination_deg=inclination,
        roll_err_deg=de[:, 0],
        pitch_err_deg=de[:, 1],
        yaw_err_deg=de[:, 2],
        used=used,
        n_used=int(used.sum()),
        heading_aligned=bool(align_heading),
        heading_offset_deg=float(np.degrees(offset)),
    )
