"""Physical constants used across the package (one definition each)."""

#: Standard gravity g0 in m/s^2 (CGPM 1901): the unit "g" of accelerometer datasheets.
STANDARD_GRAVITY = 9.80665
