"""Frame conventions: PX4's NED earth / FRD body frames to imulab's ENU earth / FLU body frames.

imulab (like ROS, REP-103) uses an ENU earth frame (x east, y north, z up) and an FLU body frame
(x forward, y left, z up); PX4 logs use NED (x north, y east, z down) and FRD (x forward, y right,
z down). Both changes are proper rotations by 180 degrees (every reader of such a log, the
PX4 CSV and ULog formats and a CSV marked ``--frame ned``, converts through this module):

- body, FRD -> FLU: ``C_b = diag(1, -1, -1)``, a half turn about x; quaternion
  ``q_b = (0, 1, 0, 0)``;
- earth, NED -> ENU: ``C_e = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]`` (swap x and y, negate z), a half
  turn about ``(x + y) / sqrt(2)``; quaternion ``q_e = (0, 1/sqrt(2), 1/sqrt(2), 0)``.

A PX4 attitude ``q`` rotates FRD vectors into NED, ``v_ned = R(q) v_frd``. With ``v_frd = C_b^T
v_flu`` and ``v_enu = C_e v_ned``: ``v_enu = C_e R(q) C_b^T v_flu``, so the same attitude in
imulab's convention is ``q' = q_e * q * conj(q_b)`` (Hamilton products, scalar first).
"""

from __future__ import annotations

import math

import numpy as np

from imulab.core.quaternion import qconj, qmul

#: v_flu = FRD_TO_FLU @ v_frd (its own inverse).
FRD_TO_FLU = np.diag([1.0, -1.0, -1.0])
#: v_enu = NED_TO_ENU @ v_ned (its own inverse).
NED_TO_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: FRD -> FLU as a unit quaternion (w, x, y, z): half turn about x.
Q_FRD_TO_FLU = np.array([0.0, 1.0, 0.0, 0.0])
#: NED -> ENU as a unit quaternion (w, x, y, z): half turn about (x + y) / sqrt(2).
Q_NED_TO_ENU = np.array([0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0])
#: NWU -> ENU (iOS's "x north, z vertical" reference) as a unit quaternion: a quarter turn about z.
Q_ENU_FROM_NWU = np.array([math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)])


def frd_to_flu(v_frd: np.ndarray) -> np.ndarray:
    """Body vectors (..., 3) from FRD to FLU (y and z negated), any unit."""
    return np.asarray(v_frd, dtype=np.float64) * np.array([1.0, -1.0, -1.0])


def ned_to_enu(v_ned: np.ndarray) -> np.ndarray:
    """Earth vectors (..., 3) from NED to ENU (x and y swapped, z negated), any unit."""
    v = np.asarray(v_ned, dtype=np.float64)
    return np.stack((v[..., 1], v[..., 0], -v[..., 2]), axis=-1)


def frd_ned_to_flu_enu(q_frd_to_ned: np.ndarray) -> np.ndarray:
    """Attitudes (..., 4) wxyz rotating FRD body into NED earth -> FLU body into ENU earth.

    ``q' = Q_NED_TO_ENU * q * conj(Q_FRD_TO_FLU)``; the sign is chosen so that w >= 0. NaN rows
    stay NaN.
    """
    return ned_quaternion_to_enu(q_frd_to_ned, body_frd=True)


def ned_quaternion_to_enu(q: np.ndarray, body_frd: bool = True) -> np.ndarray:
    """Attitudes (..., 4) wxyz rotating the body into NED -> the body (FLU) into ENU.

    ``q' = Q_NED_TO_ENU * q`` and, when the body axes are FRD, ``* conj(Q_FRD_TO_FLU)``; the sign
    is chosen so that w >= 0. NaN rows stay NaN.
    """
    out = qmul(Q_NED_TO_ENU, np.asarray(q, dtype=np.float64))
    if body_frd:
        out = qmul(out, qconj(Q_FRD_TO_FLU))
    return np.ascontiguousarray(np.where(out[..., :1] < 0.0, -out, out))


Triads = tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray | None]


def ned_log_to_enu(
    acc: np.ndarray | None,
    gyr: np.ndarray | None,
    mag: np.ndarray | None,
    q_ref: np.ndarray | None,
    body_frd: bool = True,
) -> Triads:
    """A log's sensors (FRD body -> FLU) and reference (body->NED -> body->ENU) in one call.

    ``acc``, ``gyr``, ``mag``: (n, 3) body vectors (any unit) or None, converted only when
    ``body_frd``; ``q_ref``: (n, 4) wxyz body -> NED or None. ``body_frd`` False: only the
    reference's earth frame is NED, the sensors are already FLU. Returns (acc, gyr, mag, q_ref)
    in FLU / ENU.
    """
    if body_frd:
        acc, gyr, mag = (None if v is None else frd_to_flu(v) for v in (acc, gyr, mag))
    if q_ref is not None:
        q_ref = ned_quaternion_to_enu(q_ref, body_frd=body_frd)
    return acc, gyr, mag, q_ref
