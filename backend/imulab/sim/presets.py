"""Named sensor presets: typical parts, their datasheet figures in SI units.

Datasheets give white noise densities, ranges, LSB sizes and turn-on tolerances; they rarely give
bias instability or rate random walk, so those are representative values for the class (marked
"representative" below), chosen so that an Allan plot of a static log shows the three slopes with
crossovers a few seconds and a few hundred seconds apart, as such parts do. Tolerances quoted as
"+-X" (a bound) are taken as 3 sigma; figures quoted as 1 sigma are used as they are.

phone (a Bosch BMI160 / ST LSM6DS-class phone IMU, raw uncalibrated output, with an AK0991x-class
magnetometer)
    gyro: N 0.007 deg/s/sqrt(Hz) (BMI160), B 0.003 deg/s (about 11 deg/h; representative),
    K 2.5e-4 deg/s/sqrt(s) (representative), range +-2000 deg/s, LSB 1/16.4 deg/s,
    turn-on bias +-10 deg/s, scale +-1 %, cross-axis +-1 %.
    accel: N 180 ug/sqrt(Hz) (BMI160), B 0.05 mg (representative), K 4 ug/s/sqrt(Hz)
    (representative), range +-8 g, LSB 1/4096 g, turn-on bias +-40 mg, scale +-1 %,
    cross-axis +-1 %.
    mag: white 0.04 uT/sqrt(Hz) (about 0.4 uT rms at 100 Hz), LSB 0.15 uT, range +-4900 uT,
    hard iron 1 sigma 10 uT, scale (soft iron) 1 sigma 2 %, cross-axis 1 sigma 1 %.

mpu6050 (an InvenSense MPU-6050 breakout with an HMC5883L-class magnetometer, GY-87 style)
    gyro: N 0.005 deg/s/sqrt(Hz) (datasheet rate noise density), B 0.005 deg/s (18 deg/h;
    representative), K 4e-4 deg/s/sqrt(s) (representative), range +-500 deg/s, LSB 1/65.5 deg/s,
    zero-rate output +-20 deg/s, sensitivity tolerance +-3 %, cross-axis +-2 %.
    accel: N 400 ug/sqrt(Hz) (datasheet), B 0.15 mg (representative), K 12 ug/s/sqrt(Hz)
    (representative), range +-4 g, LSB 1/8192 g, zero-g output +-50 mg, tolerance +-3 %,
    cross-axis +-2 %.
    mag (HMC5883L): noise floor 0.2 uT rms at 75 Hz (white 0.023 uT/sqrt(Hz)), LSB 0.092 uT
    (gain 1090 LSB/gauss), range +-130 uT, hard iron 1 sigma 5 uT, scale 1 sigma 2 %, cross-axis
    1 sigma 0.5 %.

adis16405 (Analog Devices ADIS16405, a factory-calibrated tactical-grade MEMS IMU)
    gyro: angle random walk 2.0 deg/sqrt(h) (N = 2 / 60 deg/s/sqrt(Hz)), in-run bias stability
    0.007 deg/s (datasheet, 1 sigma; Analog Devices quotes the Allan deviation minimum, so
    B = 0.007 / 0.6643 deg/s), K 1e-5 rad/s^2/sqrt(Hz) (read from the published Allan deviation
    of a real unit, the Calgary 10,000 s recording (shared data, adis16405), whose minimum is
    0.007 deg/s near 80 s), range +-300 deg/s, LSB 0.05 deg/s, initial bias error 3 deg/s
    (1 sigma), misalignment 0.05 deg, sensitivity 1 sigma 0.1 % (representative).
    accel: velocity random walk 0.2 m/s/sqrt(h) (N = 0.2 / 60 m/s^2/sqrt(Hz)), in-run bias
    stability 0.2 mg (Allan minimum, B = 0.2 mg / 0.6643), K 1e-4 m/s^3/sqrt(Hz) (from the same
    recording), range +-18 g, LSB 3.33 mg, initial bias error 50 mg (1 sigma), misalignment
    0.05 deg, sensitivity 1 sigma 0.1 % (representative).
    mag: output noise 1.25 mgauss rms (0.125 uT, taken at 100 Hz: 0.0125 uT/sqrt(Hz)), LSB
    0.5 mgauss (0.05 uT), range +-2.5 gauss (250 uT), initial bias 1 sigma 4 mgauss (0.4 uT).

ideal: no noise, bias, scale, misalignment, quantization or saturation (the truth itself).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from imulab.core.jsonable import finite_or_none, float_list
from imulab.core.units import GRAVITY
from imulab.errors import InputError
from imulab.sim.field import moving_hard_iron, room_disturbances
from imulab.sim.sensor import BIAS_INSTABILITY_FACTOR, TriadErrors

_DEG = np.pi / 180.0
_G = GRAVITY
_UG = 1e-6 * GRAVITY
_MG = 1e-3 * GRAVITY


@dataclass(frozen=True)
class SensorModel:
    """Error models of the three triads of one IMU part.

    Attributes
    ----------
    name : preset name.
    description : the part it represents.
    acc : accelerometer errors (m/s^2 units).
    gyr : gyroscope errors (rad/s units).
    mag : magnetometer errors (uT units).
    """

    name: str
    description: str
    acc: TriadErrors
    gyr: TriadErrors
    mag: TriadErrors

    def triad(self, sensor: str) -> TriadErrors:
        """The errors of "acc", "gyr" or "mag"."""
        if sensor not in ("acc", "gyr", "mag"):
            raise KeyError(f"unknown sensor {sensor!r}")
        errors: TriadErrors = getattr(self, sensor)
        return errors

    def to_dict(self) -> dict[str, object]:
        """JSON-serializable parameters (SI units, see TriadErrors)."""
        return {
            "name": self.name,
            "description": self.description,
            **{s: _triad_dict(self.triad(s)) for s in ("acc", "gyr", "mag")},
        }


def _triad_dict(errors: TriadErrors) -> dict[str, object]:
    """The triad's error terms as JSON values (tuples as float lists, non-finite as None)."""
    return {
        key: float_list(value) if isinstance(value, tuple) else finite_or_none(value)
        for key, value in asdict(errors).items()
    }


PHONE = SensorModel(
    name="phone",
    description="consumer phone IMU (BMI160 / LSM6DS class, raw) with an AK0991x magnetometer",
    gyr=TriadErrors(
        white=0.007 * _DEG,
        bias_instability=0.003 * _DEG,
        random_walk=2.5e-4 * _DEG,
        quantization=_DEG / 16.4,
        bias_sigma=10.0 / 3.0 * _DEG,
        scale_sigma=0.01 / 3.0,
        misalignment_sigma=0.01 / 3.0,
        range=2000.0 * _DEG,
    ),
    acc=TriadErrors(
        white=180.0 * _UG,
        bias_instability=0.05 * _MG,
        random_walk=4.0 * _UG,
        quantization=_G / 4096.0,
        bias_sigma=40.0 / 3.0 * _MG,
        scale_sigma=0.01 / 3.0,
        misalignment_sigma=0.01 / 3.0,
        range=8.0 * _G,
    ),
    mag=TriadErrors(
        white=0.04,
        quantization=0.15,
        bias_sigma=10.0,
        scale_sigma=0.02,
        misalignment_sigma=0.01,
        range=4900.0,
    ),
)

MPU6050 = SensorModel(
    name="mpu6050",
    description="MPU-6050 breakout with an HMC5883L-class magnetometer (GY-87 style)",
    gyr=TriadErrors(
        white=0.005 * _DEG,
        bias_instability=0.005 * _DEG,
        random_walk=4e-4 * _DEG,
        quantization=_DEG / 65.5,
        bias_sigma=20.0 / 3.0 * _DEG,
        scale_sigma=0.03 / 3.0,
        misalignment_sigma=0.02 / 3.0,
        range=500.0 * _DEG,
    ),
    acc=TriadErrors(
        white=400.0 * _UG,
        bias_instability=0.15 * _MG,
        random_walk=12.0 * _UG,
        quantization=_G / 8192.0,
        bias_sigma=50.0 / 3.0 * _MG,
        scale_sigma=0.03 / 3.0,
        misalignment_sigma=0.02 / 3.0,
        range=4.0 * _G,
    ),
    mag=TriadErrors(
        white=0.2 / np.sqrt(75.0),
        quantization=0.092,
        bias_sigma=5.0,
        scale_sigma=0.02,
        misalignment_sigma=0.005,
        range=130.0,
    ),
)

ADIS16405 = SensorModel(
    name="adis16405",
    description="Analog Devices ADIS16405 tactical-grade MEMS IMU (factory calibrated)",
    gyr=TriadErrors(
        white=2.0 / 60.0 * _DEG,
        bias_instability=0.007 * _DEG / BIAS_INSTABILITY_FACTOR,
        random_walk=1e-5,
        quantization=0.05 * _DEG,
        bias_sigma=3.0 * _DEG,
        scale_sigma=0.001,
        misalignment_sigma=0.05 * _DEG,
        range=300.0 * _DEG,
    ),
    acc=TriadErrors(
        white=0.2 / 60.0,
        bias_instability=0.2 * _MG / BIAS_INSTABILITY_FACTOR,
        random_walk=1e-4,
        quantization=3.33 * _MG,
        bias_sigma=50.0 * _MG,
        scale_sigma=0.001,
        misalignment_sigma=0.05 * _DEG,
        range=18.0 * _G,
    ),
    mag=TriadErrors(
        white=0.125 / np.sqrt(100.0),
        quantization=0.05,
        bias_sigma=0.4,
        range=250.0,
    ),
)

IDEAL = SensorModel(
    name="ideal",
    description="ideal sensor: the truth, no errors",
    gyr=TriadErrors(),
    acc=TriadErrors(),
    mag=TriadErrors(),
)

#: Preset name -> model.
PRESETS: dict[str, SensorModel] = {m.name: m for m in (PHONE, MPU6050, ADIS16405, IDEAL)}


def get_preset(name: str) -> SensorModel:
    """The preset called ``name``; InputError naming the choices when unknown."""
    model = PRESETS.get(name)
    if model is None:
        raise InputError(f"unknown sensor preset {name!r}; expected one of {', '.join(PRESETS)}")
    return model


#: The MPU-6050 preset with its magnetometer calibrated for hard and soft iron (as the BROAD
#: recordings are): the disturbance scenarios below add the disturbances on top of it.
MPU6050_MAG_CALIBRATED = replace(
    MPU6050,
    name="mpu6050-magcal",
    description=MPU6050.description + ", magnetometer calibrated (no hard or soft iron)",
    mag=replace(MPU6050.mag, bias_sigma=0.0, scale_sigma=0.0, misalignment_sigma=0.0),
)

#: Disturbed scenario name -> what it exercises (see :func:`disturbed_scenario`).
DISTURBED_SCENARIOS = {
    "room": "slow rotation past 4 room disturbances of 8 to 30 uT lasting 3 to 15 s",
    "hard-iron": "slow rotation; a 32 uT magnet attached to the sensor from 40 s on",
    "vibration": "slow rotation with a 45 Hz buzz (0.3 rad/s, 3 m/s^2)",
    "tapping": "slow rotation with a 20 ms tap (40 m/s^2, 2 rad/s) every 2.5 s",
    "breaks": "fast rotation (up to 260 deg/s) with a 3 s rest every 10 s",
}


def disturbed_scenario(kind: str, seed: int = 0, duration: float = 120.0) -> dict[str, object]:
    """Keyword arguments of ``imulab.sim.simulate`` for a disturbed scenario at 200 Hz.

    Parameters
    ----------
    kind : one of ``DISTURBED_SCENARIOS``.
    seed : the noise (and, for "room", the disturbances') seed.
    duration : s, >= 100 (the hard iron is attached at 40 s).

    Raises
    ------
    InputError : unknown kind or too short a duration.
    """
    if kind not in DISTURBED_SCENARIOS:
        raise InputError(
            f"unknown scenario {kind!r}; expected one of {', '.join(DISTURBED_SCENARIOS)}"
        )
    if not duration >= 100.0:
        raise InputError(f"disturbed scenarios need duration >= 100 s, got {duration}")
    profile = {"vibration": "vibration", "tapping": "tapping", "breaks": "fast-rotation-breaks"}
    kw: dict[str, object] = dict(
        duration=float(duration),
        rate=200.0,
        profile=profile.get(kind, "slow-rotation"),
        sensor=MPU6050_MAG_CALIBRATED,
        seed=int(seed),
    )
    if kind == "room":
        kw["disturbance"] = room_disturbances(duration, seed)
    elif kind == "hard-iron":
        kw["disturbance"] = moving_hard_iron(40.0, (25.0, -15.0, 12.0))
    return kw
