"""IMU simulator with known truth: motion profiles, sensor error models, presets, the demo log.

``simulate(duration, rate, profile, sensor, seed, ...)`` returns a :class:`Simulation` (an
:class:`~imulab.core.log.ImuLog` with the true orientation as ``q_ref``, the truth arrays and the
injected noise parameters); ``demo_log()`` is the cached AUV log the dashboard opens on.
Conventions (docs/algorithms.md): SI units, magnetometer in uT, quaternions wxyz rotating
sensor-frame vectors into ENU, accelerometer = specific force (+9.80665 m/s^2 up at rest).
"""

from __future__ import annotations

from imulab.sim.field import (
    GRAVITY,
    MagneticDisturbance,
    earth_field,
    moving_hard_iron,
    room_disturbances,
)
from imulab.sim.presets import PRESETS, SensorModel, get_preset
from imulab.sim.sensor import TriadErrors
from imulab.sim.simulation import Simulation, Truth, demo_log, demo_static_log, simulate
from imulab.sim.trajectory import PROFILES, Trajectory, make_trajectory

__all__ = [
    "GRAVITY",
    "PRESETS",
    "PROFILES",
    "MagneticDisturbance",
    "SensorModel",
    "Simulation",
    "Trajectory",
    "TriadErrors",
    "Truth",
    "demo_log",
    "demo_static_log",
    "earth_field",
    "get_preset",
    "make_trajectory",
    "moving_hard_iron",
    "room_disturbances",
    "simulate",
]
