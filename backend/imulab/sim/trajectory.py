"""Motion profiles with exactly consistent truth: orientation, body rate and specific force.

Each profile defines the body angular rate omega(t) as a smooth closed-form function (and, for
profiles that travel, a forward speed s(t)). Gyro sample k describes the step that ends at t_k,
as every attitude estimator reads it (VQF, Madgwick, Fusion, the thesis EKF: sample k moves the
orientation from t_{k-1} to t_k): omega_k = omega(t_k - dt / 2), held constant over
(t_{k-1}, t_k], and the orientation is its exact integral under that model:

    q_k = q_{k-1} * exp(omega_k dt / 2)

so integrating the simulated true gyro reproduces the true orientation to rounding error (the
products are formed with a parallel prefix scan, see
``imulab.core.quaternion.cumulative_product``). Sampling at the step midpoint makes the track
follow the designed smooth motion to second order in dt. (Sampling the rate of the step that
*starts* at t_k instead puts the gyro one sample ahead of what the estimators assume, which costs
them a measurable error on fast motion.)

Vehicles move along their body x axis (forward; body frame x forward, y left, z up, so a level
body with zero yaw faces east). With v_body = (s, 0, 0) the earth acceleration is
R (v_body' + omega x v_body), hence the body-frame specific force

    f_k = (s'_k, omega_z,k s_k, -omega_y,k s_k) + R(q_k)^T (0, 0, g)

exact at t_k for the rate of step k. Velocity is R(q_k) v_body (exact); position is its
trapezoidal integral.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from imulab.core import quaternion as quat
from imulab.core.units import GRAVITY
from imulab.errors import InputError

_DEG = np.pi / 180.0


@dataclass(frozen=True)
class Trajectory:
    """True motion of the sensor, sampled at t_k = k / rate.

    Attributes
    ----------
    t : (n,) seconds from the first sample.
    q : (n, 4) true orientation, wxyz, sensor to ENU.
    gyr : (n, 3) true body angular rate in rad/s, constant over [t_k, t_k+1).
    acc : (n, 3) true specific force in the body frame, m/s^2 (+9.80665 up at rest).
    vel : (n, 3) ENU velocity, m/s.
    pos : (n, 3) ENU position from the start, m (trapezoidal integral of ``vel``).
    movement : (n,) bool, True where the body rotates or travels.
    profile : the profile name.
    rate : sample rate in Hz.
    """

    t: np.ndarray
    q: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    vel: np.ndarray
    pos: np.ndarray
    movement: np.ndarray
    profile: str
    rate: float


@dataclass(frozen=True)
class _Motion:
    """What a profile defines: q0, the step rates, and the forward speed at the samples."""

    q0: np.ndarray  # (4,)
    omega: np.ndarray  # (n, 3) rad/s at the midpoints of the steps ending at t_k
    speed: np.ndarray  # (n,) m/s at t_k
    speed_dot: np.ndarray  # (n,) m/s^2 at t_k


def _window(t: np.ndarray, duration: float, ramp_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Motion envelope W(t) in 0..1 and its derivative (1/s).

    Rest for the first and last min(5 s, 10 % of the log) (filters converge, biases show), a C1
    ramp of min(ramp_max, 10 % of the log) into and out of the motion.
    """
    rest = min(5.0, 0.1 * duration)
    ramp = min(ramp_max, 0.1 * duration)
    start, stop = rest, duration - rest
    x_up = np.clip((t - start) / ramp, 0.0, 1.0)
    x_dn = np.clip((stop - t) / ramp, 0.0, 1.0)
    up, dn = x_up * x_up * (3 - 2 * x_up), x_dn * x_dn * (3 - 2 * x_dn)
    d_up = 6 * x_up * (1 - x_up) / ramp
    d_dn = -6 * x_dn * (1 - x_dn) / ramp
    return up * dn, d_up * dn + up * d_dn


def _static(t: np.ndarray, tm: np.ndarray, duration: float) -> _Motion:
    """At rest, tilted (roll 2 deg, pitch -3 deg, yaw 30 deg) so every axis sees gravity."""
    n = t.shape[0]
    q0 = quat.from_euler(2 * _DEG, -3 * _DEG, 30 * _DEG)
    return _Motion(q0, np.zeros((n, 3)), np.zeros(n), np.zeros(n))


def _rotation(amplitude: float, freqs: tuple[float, float, float]) -> Callable[..., _Motion]:
    """Rotation in place about a wandering axis: omega_i = W(t) A sin(2 pi f_i t + phi_i)."""

    def profile(t: np.ndarray, tm: np.ndarray, duration: float) -> _Motion:
        n = t.shape[0]
        w, _ = _window(tm, duration, 2.0)
        phases = np.array([0.0, 1.0, 2.0])
        arg = 2 * np.pi * np.asarray(freqs)[None, :] * tm[:, None] + phases[None, :]
        omega = amplitude * w[:, None] * np.sin(arg)
        q0 = quat.from_euler(0.0, 0.0, 20 * _DEG)
        return _Motion(q0, omega, np.zeros(n), np.zeros(n))

    return profile


def _vehicle(t: np.ndarray, tm: np.ndarray, duration: float) -> _Motion:
    """A car on a level road: starts from rest, cruises at 8 to 14 m/s, turns +-90 deg.

    Speed 11 + 3 sin(2 pi t / 40) m/s inside the drive envelope (8 s ramps: about 2 m/s^2 from
    rest); every 20 s an 8 s turn of 90 deg, alternating left and right (peak yaw rate
    0.29 rad/s, lateral acceleration about 3 m/s^2). The heading starts at 30 deg (from east).
    """
    w, w_dot = _window(t, duration, 8.0)
    base = 11.0 + 3.0 * np.sin(2 * np.pi * t / 40.0)
    base_dot = 3.0 * 2 * np.pi / 40.0 * np.cos(2 * np.pi * t / 40.0)
    speed = w * base
    speed_dot = w_dot * base + w * base_dot
    wm, _ = _window(tm, duration, 8.0)
    period, turn_start, turn_len = 20.0, 10.0, 8.0
    phase = np.mod(tm, period)
    x = np.clip((phase - turn_start) / turn_len, 0.0, 1.0)
    sign = np.where(np.floor(tm / period) % 2 == 0, 1.0, -1.0)
    yaw_rate = sign * (np.pi / 2) * 6 * x * (1 - x) / turn_len * wm
    omega = np.zeros((t.shape[0], 3))
    omega[:, 2] = yaw_rate
    q0 = quat.from_euler(0.0, 0.0, 30 * _DEG)
    return _Motion(q0, omega, speed, speed_dot)


def _auv(t: np.ndarray, tm: np.ndarray, duration: float) -> _Motion:
    """An underwater vehicle: slow yaw, rolling and pitching in the swell, 1.5 m/s forward.

    Designed Euler angles (ZYX) inside the envelope W: roll 10 deg sin(2 pi t / 9 s), pitch
    5 deg sin(2 pi t / 13 s + 0.6), yaw rate 2 + 3 sin(2 pi t / 90 s) deg/s; heading starts at
    -40 deg. The body rate follows from the Euler kinematics
    p = phi' - psi' sin(theta), q = theta' cos(phi) + psi' sin(phi) cos(theta),
    r = -theta' sin(phi) + psi' cos(phi) cos(theta), and the orientation is its integral.
    """
    w, w_dot = _window(tm, duration, 4.0)
    roll_a, roll_w = 10 * _DEG, 2 * np.pi / 9.0
    pitch_a, pitch_w = 5 * _DEG, 2 * np.pi / 13.0
    roll = w * roll_a * np.sin(roll_w * tm)
    roll_dot = w_dot * roll_a * np.sin(roll_w * tm) + w * roll_a * roll_w * np.cos(roll_w * tm)
    pitch = w * pitch_a * np.sin(pitch_w * tm + 0.6)
    pitch_dot = w_dot * pitch_a * np.sin(pitch_w * tm + 0.6) + w * pitch_a * pitch_w * np.cos(
        pitch_w * tm + 0.6
    )
    yaw_dot = w * (2.0 + 3.0 * np.sin(2 * np.pi * tm / 90.0)) * _DEG
    omega = np.stack(
        (
            roll_dot - yaw_dot * np.sin(pitch),
            pitch_dot * np.cos(roll) + yaw_dot * np.sin(roll) * np.cos(pitch),
            -pitch_dot * np.sin(roll) + yaw_dot * np.cos(roll) * np.cos(pitch),
        ),
        axis=1,
    )
    ws, ws_dot = _window(t, duration, 4.0)
    q0 = quat.from_euler(0.0, 0.0, -40 * _DEG)
    return _Motion(q0, omega, 1.5 * ws, 1.5 * ws_dot)


def _breaks(base: Callable[..., _Motion], period: float, rest: float) -> Callable[..., _Motion]:
    """``base`` with a rest of ``rest`` s every ``period`` s (1 s C1 ramps): short rests inside
    the motion, where a rest detector must start and stop cleanly."""

    def profile(t: np.ndarray, tm: np.ndarray, duration: float) -> _Motion:
        m = base(t, tm, duration)
        phase = np.mod(tm, period)
        x_dn = np.clip((period - rest - phase) / 1.0, 0.0, 1.0)
        x_up = np.clip(phase / 1.0, 0.0, 1.0)
        gate = x_dn * x_dn * (3 - 2 * x_dn) * x_up * x_up * (3 - 2 * x_up)
        return _Motion(m.q0, m.omega * gate[:, None], m.speed, m.speed_dot)

    return profile


def _vibration(
    base: Callable[..., _Motion], freq: float, rate_amp: float, acc_amp: float
) -> Callable[..., _Motion]:
    """``base`` plus a vibration inside its motion envelope W (a phone buzzing on the sensor):
    body rates rate_amp sin(2 pi freq t + phi_i) (rad/s) and a forward acceleration
    acc_amp cos(2 pi freq t) (m/s^2), both times W; the speed is its exact integral."""

    def profile(t: np.ndarray, tm: np.ndarray, duration: float) -> _Motion:
        m = base(t, tm, duration)
        w_m, _ = _window(tm, duration, 2.0)
        w, w_dot = _window(t, duration, 2.0)
        arg = 2 * np.pi * freq * tm[:, None] + np.array([0.0, 2.1, 4.2])[None, :]
        omega = m.omega + rate_amp * w_m[:, None] * np.sin(arg)
        om = 2 * np.pi * freq
        speed = m.speed + w * acc_amp / om * np.sin(om * t)
        speed_dot = (
            m.speed_dot + w_dot * acc_amp / om * np.sin(om * t) + w * acc_amp * np.cos(om * t)
        )
        return _Motion(m.q0, omega, speed, speed_dot)

    return profile


def _taps(
    base: Callable[..., _Motion], every: float, width: float, rate_amp: float, acc_amp: float
) -> Callable[..., _Motion]:
    """``base`` plus a tap every ``every`` s inside the motion (from 1 s after the rest to 1 s
    before the end rest): one full sine period of ``width`` s of forward acceleration
    (acc_amp, m/s^2) and of rate about body y (rate_amp, rad/s), so that neither velocity nor
    orientation is changed by a tap."""

    def pulse(x: np.ndarray) -> np.ndarray:
        return np.where((x >= 0.0) & (x < 1.0), np.sin(2 * np.pi * x), 0.0)

    def profile(t: np.ndarray, tm: np.ndarray, duration: float) -> _Motion:
        m = base(t, tm, duration)
        rest = min(5.0, 0.1 * duration)
        lo, hi = rest + 1.0, duration - rest - 1.0
        starts = np.arange(lo, hi - width, every)
        omega, speed, speed_dot = m.omega.copy(), m.speed.copy(), m.speed_dot.copy()
        for t0 in starts:
            omega[:, 1] += rate_amp * pulse((tm - t0) / width)
            x = (t - t0) / width
            inside = (x >= 0.0) & (x < 1.0)
            speed_dot += acc_amp * pulse(x)
            speed += np.where(
                inside, acc_amp * width / (2 * np.pi) * (1 - np.cos(2 * np.pi * x)), 0
            )
        return _Motion(m.q0, omega, speed, speed_dot)

    return profile


_SLOW = _rotation(20 * _DEG, (0.050, 0.037, 0.061))
_FAST = _rotation(150 * _DEG, (0.35, 0.27, 0.43))

#: Profile name -> generator. Amplitudes: slow-rotation 20 deg/s per axis, fast-rotation
#: 150 deg/s per axis (up to about 260 deg/s in norm), both about a wandering axis.
#: fast-rotation-breaks: fast rotation with a 3 s rest every 10 s; vibration: slow rotation plus
#: a 45 Hz buzz (0.3 rad/s, 3 m/s^2); tapping: slow rotation plus a tap every 2.5 s (20 ms,
#: 40 m/s^2 and 2 rad/s peak).
PROFILES: dict[str, Callable[[np.ndarray, np.ndarray, float], _Motion]] = {
    "static": _static,
    "slow-rotation": _SLOW,
    "fast-rotation": _FAST,
    "vehicle": _vehicle,
    "auv": _auv,
    "fast-rotation-breaks": _breaks(_FAST, 10.0, 3.0),
    "vibration": _vibration(_SLOW, 45.0, 0.3, 3.0),
    "tapping": _taps(_SLOW, 2.5, 0.02, 2.0, 40.0),
}


def make_trajectory(profile: str, duration: float, rate: float) -> Trajectory:
    """The true motion of ``profile`` for ``duration`` seconds at ``rate`` Hz.

    Parameters
    ----------
    profile : one of ``PROFILES`` ("static", "slow-rotation", "fast-rotation", "vehicle", "auv").
    duration : seconds (> 0); the log has round(duration * rate) samples, t_k = k / rate.
    rate : sample rate in Hz (> 0).

    Raises
    ------
    InputError : unknown profile, non-positive duration or rate, fewer than 2 samples.
    """
    if profile not in PROFILES:
        raise InputError(f"unknown profile {profile!r}; expected one of {', '.join(PROFILES)}")
    n = sample_count(duration, rate)
    dt = 1.0 / rate
    t = np.arange(n) * dt
    motion = PROFILES[profile](t, t - 0.5 * dt, float(duration))
    q = quat.cumulative_product(motion.q0, quat.exp_half(motion.omega[1:], dt))
    omega, s = motion.omega, motion.speed
    a_body = np.stack((motion.speed_dot, omega[:, 2] * s, -omega[:, 1] * s), axis=1)
    up = np.broadcast_to(np.array([0.0, 0.0, GRAVITY]), (n, 3))
    acc = a_body + quat.qrotate_inv(q, up)
    vel = quat.qrotate(q, np.stack((s, np.zeros(n), np.zeros(n)), axis=1))
    pos = np.zeros((n, 3))
    pos[1:] = np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)
    movement = (np.linalg.norm(omega, axis=1) > 0.0) | (s != 0.0) | (motion.speed_dot != 0.0)
    return Trajectory(t, q, omega, acc, vel, pos, movement, profile, float(rate))


def sample_count(duration: float, rate: float) -> int:
    """round(duration * rate), checked: InputError for bad values or fewer than 2 samples."""
    if not np.isfinite(duration) or duration <= 0.0:
        raise InputError(f"duration must be > 0 s, got {duration}")
    if not np.isfinite(rate) or rate <= 0.0:
        raise InputError(f"rate must be > 0 Hz, got {rate}")
    n = int(round(duration * rate))
    if n < 2:
        raise InputError(f"duration * rate gives {n} samples; need at least 2")
    if n > MAX_SAMPLES:
        raise InputError(f"duration * rate gives {n} samples; the limit is {MAX_SAMPLES}")
    return n


#: Largest log the simulator builds: peak memory is about 380 bytes per sample (measured: 850 MB
#: for 2,000,000 samples of "auv" with "mpu6050"), so about 3.8 GB at the limit.
MAX_SAMPLES = 10_000_000
