"""Earth and body frame conversions: NED world / FRD body (PX4, aerospace) to ENU / FLU.

imulab's convention is an ENU earth frame and an FLU-like body frame in which the specific force
at rest points up (+9.81 m/s^2 on the up axis). Aerospace logs use NED (x north, y east, z down)
and FRD bodies (x forward, y right, z down). :func:`ned_to_enu` converts one log's vectors and
reference quaternions in one call; every format that reads such a log (PX4 CSV, ULog, a CSV the
user marks ``--frame ned``) calls it.
"""

from __future__ import annotations

import math

import numpy as np

from imulab.core.quaternion import qmul

_S = math.sqrt(0.5)
#: Rotation NED -> ENU (x' = y, y' = x, z' = -z): a half turn about the (1, 1, 0)/sqrt2 axis.
Q_ENU_FROM_NED = np.array([0.0, _S, _S, 0.0])
#: Rotation FLU -> FRD (and back): a half turn about x (y' = -y, z' = -z).
Q_FRD_FROM_FLU = np.array([0.0, 1.0, 0.0, 0.0])
#: Rotation NWU -> ENU (iOS's "x north, z vertical" reference): a quarter turn about z.
Q_ENU_FROM_NWU = np.array([_S, 0.0, 0.0, _S])


def frd_to_flu(v: np.ndarray | None) -> np.ndarray | None:
    """Body vectors (n, 3) from FRD to FLU axes: (x, -y, -z). None passes through."""
    if v is None:
        return None
    out = np.array(v, dtype=np.float64, copy=True)
    out[:, 1:] *= -1.0
    return out


def ned_quaternion_to_enu(q: np.ndarray, body_frd: bool = True) -> np.ndarray:
    """Reference quaternions (n, 4) wxyz rotating body to NED, as body (FLU) to ENU.

    ``q_enu = Q_ENU_FROM_NED * q_ned * Q_FRD_FROM_FLU`` (the last factor only when the body is
    FRD). NaN rows stay NaN.
    """
    out = qmul(Q_ENU_FROM_NED, np.asarray(q, dtype=np.float64))
    if body_frd:
        out = qmul(out, Q_FRD_FROM_FLU)
    return np.ascontiguousarray(out)


def ned_to_enu(
    acc: np.ndarray | None,
    gyr: np.ndarray | None,
    mag: np.ndarray | None,
    q_ref: np.ndarray | None,
    body_frd: bool = True,
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """Convert a log's sensors (FRD body -> FLU) and reference (body->NED -> body->ENU).

    Parameters
    ----------
    acc, gyr, mag:
        (n, 3) body-frame vectors (any unit) or None; converted only when ``body_frd``.
    q_ref:
        (n, 4) wxyz body -> NED quaternions or None.
    body_frd:
        True when the body axes are FRD (PX4, most NED logs); False when only the earth frame
        of the reference is NED and the sensors are already FLU.

    Returns
    -------
    (acc, gyr, mag, q_ref) in FLU / ENU.
    """
    if body_frd:
        acc, gyr, mag = frd_to_flu(acc), frd_to_flu(gyr), frd_to_flu(mag)
    if q_ref is not None:
        q_ref = ned_quaternion_to_enu(q_ref, body_frd=body_frd)
    return acc, gyr, mag, q_ref
