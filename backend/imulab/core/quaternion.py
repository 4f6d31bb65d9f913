"""Vectorized quaternion helpers (numpy).

Convention (docs/algorithms.md, "Conventions"): Hamilton product, scalar first ``(w, x, y, z)``,
a unit quaternion rotates sensor-frame vectors into the ENU earth frame, ``v_e = q * v_s *
conj(q)``. Every function takes ``(4,)`` or ``(n, 4)`` arrays and broadcasts like numpy. The one
quaternion module of the package (the simulator's track integration lives here too).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of (..., 4) wxyz quaternions."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def qconj(q: np.ndarray) -> np.ndarray:
    """Conjugate ``(w, -x, -y, -z)`` of (..., 4) quaternions."""
    out = np.array(q, dtype=np.float64, copy=True)
    out[..., 1:] *= -1.0
    return out


def qnormalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions; rows of zero or non-finite norm become NaN."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = q / n
    bad = ~(np.isfinite(n) & (n > 0))
    return np.where(bad, np.nan, out)


def qrotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q) v`` for unit quaternions q (..., 4) and vectors v (..., 3): sensor -> earth."""
    q = np.asarray(q, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def qrotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``R(q)^T v`` for unit quaternions q (..., 4): earth -> sensor."""
    return qrotate(qconj(q), v)


def from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion ``exp(rotvec / 2)`` of rotation vectors (..., 3) in rad (axis * angle)."""
    r = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    small = angle < 1e-6
    safe = np.where(small, 1.0, angle)
    k = np.where(small, 0.5 - angle**2 / 48.0, np.sin(0.5 * safe) / safe)
    return np.concatenate((np.cos(0.5 * angle), k * r), axis=-1)


def from_axis_angle(axis: np.ndarray | list[float], angle: np.ndarray | float) -> np.ndarray:
    """Quaternion of a rotation by ``angle`` (rad, scalar or (n,)) about ``axis`` (3,)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    ang = np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate((np.cos(0.5 * ang), np.sin(0.5 * ang) * a), axis=-1)


def to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) ``R(q)`` (sensor -> earth) of unit quaternions."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = np.moveaxis(q, -1, 0)
    r = np.stack(
        (
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ),
        axis=-1,
    )
    return r.reshape(q.shape[:-1] + (3, 3))


def from_matrix(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (w >= 0) of rotation matrices (..., 3, 3), Shepperd's method."""
    r = np.asarray(r, dtype=np.float64)
    shape = r.shape[:-2]
    m = r.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    # the largest of 4w^2, 4x^2, 4y^2, 4z^2 picks the stable formula
    cand = np.stack(
        (
            1 + tr,
            1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
            1 - m[:, 0, 0] + m[:, 1, 1] - m[:, 2, 2],
            1 - m[:, 0, 0] - m[:, 1, 1] + m[:, 2, 2],
        ),
        axis=-1,
    )
    k = np.argmax(cand, axis=-1)
    s = np.sqrt(np.maximum(cand[np.arange(len(k)), k], 0.0)) * 2.0  # 4 * component
    q = np.empty((len(k), 4))
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s01, s02, s12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    rows = [
        (s / 4, d21 / s, d02 / s, d10 / s),
        (d21 / s, s / 4, s01 / s, s02 / s),
        (d02 / s, s01 / s, s / 4, s12 / s),
        (d10 / s, s02 / s, s12 / s, s / 4),
    ]
    with np.errstate(invalid="ignore", divide="ignore"):
        for j, comps in enumerate(rows):
            sel = k == j
            q[sel] = np.stack([c[sel] for c in comps], axis=-1)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(shape + (4,))


def euler_zyx(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw in rad (..., 3), ZYX intrinsic relative to ENU (docs/algorithms.md).

    yaw = atan2(2(wz + xy), 1 - 2(y^2 + z^2)), pitch = asin(2(wy - zx)),
    roll = atan2(2(wx + yz), 1 - 2(x^2 + y^2)). NaN rows stay NaN.
    """
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = np.moveaxis(q, -1, 0)
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack((roll, pitch, yaw), axis=-1)


def from_euler(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """q = qz(yaw) qy(pitch) qx(roll) (ZYX intrinsic relative to ENU), angles in rad."""
    roll, pitch, yaw = np.asarray(roll), np.asarray(pitch), np.asarray(yaw)
    cr, sr = np.cos(0.5 * roll), np.sin(0.5 * roll)
    cp, sp = np.cos(0.5 * pitch), np.sin(0.5 * pitch)
    cy, sy = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    return np.stack(
        (
            cy * cp * cr + sy * sp * sr,
            cy * cp * sr - sy * sp * cr,
            cy * sp * cr + sy * cp * sr,
            sy * cp * cr - cy * sp * sr,
        ),
        axis=-1,
    )


def exp_half(omega: np.ndarray, dt: float) -> np.ndarray:
    """exp(omega dt / 2): the exact rotation of a constant body rate over dt.

    Parameters
    ----------
    omega : (..., 3) body angular rate in rad/s.
    dt : step in seconds.

    Returns
    -------
    (..., 4) unit quaternion (cos(|w| dt/2), sin(|w| dt/2) w / |w|), exact at |w| = 0 as well.
    """
    half = 0.5 * dt * np.linalg.norm(omega, axis=-1)
    # sin(h) / |w| written as (dt/2) sinc(h): finite and exact at zero rate.
    scale = 0.5 * dt * np.sinc(half / np.pi)
    return np.concatenate((np.cos(half)[..., None], omega * scale[..., None]), axis=-1)


def cumulative_product(q0: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Orientation track q_0, q_0 d_0, q_0 d_0 d_1, ... without a per-sample Python loop.

    Parameters
    ----------
    q0 : (4,) initial unit quaternion.
    steps : (m, 4) unit step quaternions d_k (body-frame increments, right-multiplied).

    Returns
    -------
    (m + 1, 4) unit quaternions.

    Notes
    -----
    A two-level scan: the steps are cut into about sqrt(m) blocks of about sqrt(m); the running
    product inside every block is formed for all blocks at once (sqrt(m) vectorized passes), then
    the block totals are chained (sqrt(m) small products) and each block is left-multiplied by the
    product of the blocks before it (one vectorized pass). About 3 m quaternion products and
    2 sqrt(m) Python-level steps; each result is a chain of at most 2 sqrt(m) + 1 products, so the
    rounding error stays near sqrt(m) eps (1e-13 rad for a million steps).
    """
    steps = np.asarray(steps, dtype=float)
    m = steps.shape[0]
    out = np.empty((m + 1, 4))
    out[0] = q0
    if m == 0:
        return out
    if not np.any(steps[:, 1:]):  # no rotation at all (the static profile)
        out[1:] = out[0]
        return out
    length = int(np.ceil(np.sqrt(m)))
    blocks = -(-m // length)
    padded = np.zeros((blocks * length, 4))
    padded[:, 0] = 1.0
    padded[:m] = steps
    scan = padded.reshape(blocks, length, 4)
    for j in range(1, length):
        scan[:, j] = qmul(scan[:, j - 1], scan[:, j])
    before = np.empty((blocks, 4))
    before[0] = q0
    for b in range(1, blocks):
        before[b] = qmul(before[b - 1], scan[b - 1, -1])
    track = qmul(before[:, None, :], scan).reshape(-1, 4)[:m]
    out[1:] = track / np.linalg.norm(track, axis=1, keepdims=True)
    return out


def angle(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle of p * conj(q) in rad (0..pi), accurate for tiny angles."""
    e = qmul(p, qconj(q))
    return 2.0 * np.arctan2(np.linalg.norm(e[..., 1:], axis=-1), np.abs(e[..., 0]))
