"""Kalibr's IMU noise model (imu.yaml) from fitted noise terms: continuous-time densities of
the white noise and the bias random walk, the maximum over the identified axes."""

from __future__ import annotations

import math

from imulab.core.noise import NoiseParameters
from imulab.errors import InputError


def _axis_max(params: NoiseParameters, name: str, what: str) -> float:
    vals = [v for v in params.axis(name) if v is not None]
    if not vals:
        why = next((r for r in params.reasons.get(name, ()) if r), "not identified")
        raise InputError(f"kalibr: {what} {why}")
    return float(max(vals))


def kalibr_yaml(
    acc: NoiseParameters, gyr: NoiseParameters, rate: float, rostopic: str = "/imu0"
) -> str:
    """A Kalibr imu.yaml (continuous-time densities) from accelerometer and gyro noise terms.

    The value of each field is the maximum over the axes where the term was identified (the
    conservative choice: one isotropic value must cover the noisiest axis; Kalibr's wiki further
    suggests inflating the Allan-derived values for a moving platform).

    Parameters
    ----------
    acc, gyr : NoiseParameters
        From :func:`fit_noise` on the accelerometer (m/s^2) and gyro (rad/s) Allan deviations.
    rate : float
        IMU update rate in Hz.
    rostopic : str
        The IMU topic Kalibr reads (the bag topic the log came from).

    Returns
    -------
    str
        YAML text.

    Raises
    ------
    InputError
        A white-noise or random-walk term is not identified on any axis.
    """
    if not (math.isfinite(rate) and rate > 0):
        raise InputError(f"rate: expected a positive sample rate in Hz, got {rate}")
    an = _axis_max(acc, "white", "accelerometer noise density:")
    ak = _axis_max(acc, "random_walk", "accelerometer random walk:")
    gn = _axis_max(gyr, "white", "gyroscope noise density:")
    gk = _axis_max(gyr, "random_walk", "gyroscope random walk:")
    return (
        "# Kalibr IMU noise model, written by imulab from the overlapping Allan deviation.\n"
        "# Each value is the MAXIMUM over the identified axes (x, y, z); continuous-time\n"
        "# densities (Kalibr multiplies by sqrt(rate) / divides by sqrt(rate) itself).\n"
        f"accelerometer_noise_density: {an:.6e}  # [ m / s^2 / sqrt(Hz) ] (white noise N)\n"
        f"accelerometer_random_walk: {ak:.6e}  # [ m / s^3 / sqrt(Hz) ] (bias random walk K)\n"
        f"gyroscope_noise_density: {gn:.6e}  # [ rad / s / sqrt(Hz) ] (white noise N)\n"
        f"gyroscope_random_walk: {gk:.6e}  # [ rad / s^2 / sqrt(Hz) ] (bias random walk K)\n"
        f"rostopic: {rostopic}\n"
        f"update_rate: {float(rate):g}  # [ Hz ]\n"
    )
