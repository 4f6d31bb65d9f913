"""Physical constants and unit factors shared by every layer (one definition each)."""

from __future__ import annotations

import math

GRAVITY = 9.80665
"""Standard gravity, m/s^2 (the "g" of accelerometer data sheets and exports)."""

RAD2DEG = 180.0 / math.pi
"""Degrees per radian."""
