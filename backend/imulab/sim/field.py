"""Gravity, the earth magnetic field and magnetic disturbances, in the ENU earth frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from imulab.core import quaternion as quat
from imulab.core.units import GRAVITY
from imulab.errors import InputError


def gravity_specific_force() -> np.ndarray:
    """(3,) specific force of a body at rest in ENU, m/s^2: +g on the up axis."""
    return np.array([0.0, 0.0, GRAVITY])


def earth_field(strength_ut: float = 50.0, dip_deg: float = 60.0) -> np.ndarray:
    """(3,) earth magnetic field in ENU, uT, for a field strength and a dip (inclination).

    Magnetic north is taken as the y axis (zero declination: heading is then relative to
    magnetic north). A positive dip points the field below the horizon, as in the northern
    hemisphere: m = F (0, cos(dip), -sin(dip)). Typical values: 25 to 65 uT, dip -90 to 90 deg.
    """
    if not np.isfinite(strength_ut) or strength_ut < 0.0:
        raise InputError(f"field strength must be a finite value >= 0 uT, got {strength_ut}")
    if not np.isfinite(dip_deg) or abs(dip_deg) > 90.0:
        raise InputError(f"dip must be between -90 and 90 degrees, got {dip_deg}")
    dip = np.radians(dip_deg)
    return strength_ut * np.array([0.0, np.cos(dip), -np.sin(dip)])


@dataclass(frozen=True)
class MagneticDisturbance:
    """A nearby magnet: a field added to the magnetometer's input for a time window.

    Attributes
    ----------
    t_start, t_end : window in seconds from the first sample (t_start < t_end).
    field : (3,) added field in uT, in ``frame``.
    frame : "earth" for a magnet fixed in the room (the field is an ENU vector, rotated into the
        sensor as it turns) or "sensor" for one carried with the sensor (a phone case, a motor on
        the same frame).
    ramp : seconds of a smooth (C1) onset and release at each end of the window, the magnet
        approaching and leaving; shortened to half the window when the window is shorter.
    """

    t_start: float
    t_end: float
    field: tuple[float, float, float]
    frame: str = "earth"
    ramp: float = 0.5

    def __post_init__(self) -> None:
        if not (np.isfinite(self.t_start) and np.isfinite(self.t_end)):
            raise InputError("disturbance window must be finite seconds")
        if self.t_end <= self.t_start:
            raise InputError(
                f"disturbance window must end after it starts, got {self.t_start}:{self.t_end}"
            )
        if len(self.field) != 3 or not np.all(np.isfinite(self.field)):
            raise InputError("disturbance field must be 3 finite values in uT")
        if self.frame not in ("earth", "sensor"):
            raise InputError(f"disturbance frame must be 'earth' or 'sensor', got {self.frame!r}")
        if not np.isfinite(self.ramp) or self.ramp < 0.0:
            raise InputError(f"disturbance ramp must be >= 0 s, got {self.ramp}")

    @classmethod
    def parse(cls, text: str) -> MagneticDisturbance:
        """Parse "T0:T1:UT": a magnet of UT uT along earth east (x) from T0 to T1 seconds.

        East is perpendicular to the (northward) horizontal field, so the disturbance turns the
        apparent heading by up to atan(UT / (F cos dip)).
        """
        parts = text.split(":")
        if len(parts) != 3:
            raise InputError(f"disturbance must be T0:T1:UT (seconds, seconds, uT), got {text!r}")
        try:
            t0, t1, ut = (float(p) for p in parts)
        except ValueError:
            raise InputError(f"disturbance must be three numbers T0:T1:UT, got {text!r}") from None
        return cls(t0, t1, (ut, 0.0, 0.0))

    def window(self, t: np.ndarray) -> np.ndarray:
        """(n,) weight 0..1 of the disturbance at times ``t`` (s)."""
        ramp = min(self.ramp, 0.5 * (self.t_end - self.t_start))
        if ramp == 0.0:
            return ((t >= self.t_start) & (t < self.t_end)).astype(float)
        rise = smoothstep((t - self.t_start) / ramp)
        fall = smoothstep((self.t_end - t) / ramp)
        return np.minimum(rise, fall)

    def in_sensor_frame(self, t: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(n, 3) added field in the sensor frame, uT, for times ``t`` and orientations ``q``."""
        vec = np.asarray(self.field, dtype=float)
        if self.frame == "earth":
            body = quat.qrotate_inv(q, np.broadcast_to(vec, (t.shape[0], 3)))
        else:
            body = np.broadcast_to(vec, (t.shape[0], 3))
        return body * self.window(t)[:, None]

    def to_dict(self) -> dict[str, object]:
        """JSON-serializable description (seconds, uT)."""
        return {
            "t_start_s": float(self.t_start),
            "t_end_s": float(self.t_end),
            "field_ut": [float(v) for v in self.field],
            "frame": self.frame,
            "ramp_s": float(self.ramp),
        }


def smoothstep(x: np.ndarray) -> np.ndarray:
    """C1 step 3x^2 - 2x^3 on [0, 1], 0 below and 1 above."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def moving_hard_iron(
    t_on: float, field_ut: tuple[float, float, float], t_off: float | None = None, ramp: float = 1.0
) -> MagneticDisturbance:
    """A magnet that becomes attached to the sensor at ``t_on`` s (a hard-iron offset that
    appears during the log and moves with the sensor), removed at ``t_off`` s or never (None).

    ``field_ut`` is the offset in the sensor frame, uT: a small magnet 2 to 5 cm away adds 10 to
    100 uT, comparable to the earth field. ``ramp`` is the approach time, s.
    """
    return MagneticDisturbance(
        t_on, 1e9 if t_off is None else t_off, field_ut, frame="sensor", ramp=ramp
    )


def room_disturbances(
    duration: float,
    seed: int,
    count: int = 4,
    strength_ut: tuple[float, float] = (8.0, 30.0),
    length_s: tuple[float, float] = (3.0, 15.0),
) -> tuple[MagneticDisturbance, ...]:
    """``count`` disturbances fixed in the room (steel furniture, a loudspeaker, a magnet on the
    desk passed at 10 to 30 cm), each of a random ENU direction, a strength drawn uniformly in
    ``strength_ut`` (uT) and a length in ``length_s`` (s), with 1 s onsets, spread over the
    middle 80 % of a ``duration`` s log without overlapping. Seeded: the same seed gives the same
    disturbances."""
    if count < 1 or duration <= 0.0:
        raise InputError(
            f"room_disturbances: need count >= 1 and duration > 0, got {count}, {duration}"
        )
    rng = np.random.default_rng(seed)
    slot = 0.8 * duration / count
    out = []
    for i in range(count):
        length = min(rng.uniform(*length_s), 0.8 * slot)
        t0 = 0.1 * duration + i * slot + rng.uniform(0.0, slot - length)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        vec = rng.uniform(*strength_ut) * direction
        out.append(
            MagneticDisturbance(
                t0, t0 + length, (float(vec[0]), float(vec[1]), float(vec[2])), "earth", 1.0
            )
        )
    return tuple(out)
