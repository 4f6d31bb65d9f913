"""``simulate``: a complete IMU log with its truth, and the built-in demo log."""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from imulab.core import quaternion as quat
from imulab.core.jsonable import finite_or_none
from imulab.core.log import ImuLog
from imulab.core.units import GRAVITY
from imulab.errors import InputError
from imulab.sim.field import MagneticDisturbance, earth_field
from imulab.sim.presets import SensorModel, get_preset
from imulab.sim.sensor import (
    BIAS_INSTABILITY_FACTOR,
    TriadErrors,
    TriadOutput,
    gauss_markov_design,
    simulate_triad,
)
from imulab.sim.trajectory import PROFILES, make_trajectory

#: Units of the simulated channels (ImuLog.units).
UNITS = {"t": "s", "acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}

#: Seed of the built-in demo log.
DEMO_SEED = 20170601

#: Continuous IEEE units of the noise parameters, per sensor.
PARAM_UNITS = {
    "acc": {
        "white": "m/s^2/sqrt(Hz)",
        "bias_instability": "m/s^2",
        "random_walk": "m/s^3/sqrt(Hz)",
        "quantization_step": "m/s^2",
        "value": "m/s^2",
    },
    "gyr": {
        "white": "rad/s/sqrt(Hz)",
        "bias_instability": "rad/s",
        "random_walk": "rad/s^2/sqrt(Hz)",
        "quantization_step": "rad/s",
        "value": "rad/s",
    },
    "mag": {
        "white": "uT/sqrt(Hz)",
        "bias_instability": "uT",
        "random_walk": "uT/s/sqrt(Hz)",
        "quantization_step": "uT",
        "value": "uT",
    },
}


@dataclass(frozen=True)
class Truth:
    """What the simulated sensor really experienced, per sample.

    Attributes
    ----------
    q : (n, 4) true orientation, wxyz, sensor to ENU (also ``log.q_ref``).
    gyr : (n, 3) true body angular rate, rad/s (constant over each step; integrating it with
        q_k = q_{k-1} exp(gyr_k dt / 2) reproduces ``q``).
    acc : (n, 3) true specific force in the body frame, m/s^2.
    mag : (n, 3) earth magnetic field in the body frame, uT (no disturbance).
    mag_disturbance : (n, 3) added field of the disturbances in the body frame, uT.
    gyr_bias, acc_bias, mag_bias : (n, 3) true additive bias of each triad (constant + bias
        instability + random walk), in the sensor's unit.
    velocity : (n, 3) ENU velocity, m/s.
    position : (n, 3) ENU position from the start, m.
    """

    q: np.ndarray
    gyr: np.ndarray
    acc: np.ndarray
    mag: np.ndarray
    mag_disturbance: np.ndarray
    gyr_bias: np.ndarray
    acc_bias: np.ndarray
    mag_bias: np.ndarray
    velocity: np.ndarray
    position: np.ndarray


@dataclass(frozen=True)
class Simulation:
    """A simulated log with its truth.

    Attributes
    ----------
    log : the ImuLog (acc m/s^2, gyr rad/s, mag uT, q_ref = true orientation, movement mask).
    truth : the true signals and biases.
    params : JSON-serializable description: profile, sensor, seed, rate, field, disturbances
        and, per sensor ("acc", "gyr", "mag"), the injected noise parameters in continuous IEEE
        units (white N, bias_instability B, random_walk K, white_effective with quantization,
        their discrete equivalents) and the drawn device constants (bias, scale, misalignment).
    """

    log: ImuLog
    truth: Truth
    params: dict[str, Any]


def simulate(
    duration: float = 60.0,
    rate: float = 200.0,
    profile: str = "static",
    sensor: str | SensorModel = "mpu6050",
    seed: int = 0,
    field_ut: float = 50.0,
    dip_deg: float = 60.0,
    disturbance: MagneticDisturbance | Sequence[MagneticDisturbance] | None = None,
) -> Simulation:
    """Simulate an IMU log with known truth.

    Parameters
    ----------
    duration : seconds (> 0); round(duration * rate) samples at t_k = k / rate.
    rate : sample rate in Hz (> 0).
    profile : motion profile: "static", "slow-rotation", "fast-rotation", "vehicle", "auv".
    sensor : preset name ("phone", "mpu6050", "adis16405", "ideal") or a SensorModel.
    seed : non-negative integer; the same seed gives the same arrays byte for byte.
    field_ut : earth field strength in uT.
    dip_deg : field dip (inclination) in degrees, positive downward (northern hemisphere).
    disturbance : magnetic disturbances (nearby magnets) added to the magnetometer input.

    Returns
    -------
    Simulation with ``log`` (source "simulated:<profile>/<sensor>/seed=<n>"), ``truth`` and
    ``params``.

    Raises
    ------
    InputError : bad duration, rate, profile, sensor, seed, field or disturbance.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    model = sensor if isinstance(sensor, SensorModel) else get_preset(sensor)
    if profile not in PROFILES:
        raise InputError(f"unknown profile {profile!r}; expected one of {', '.join(PROFILES)}")
    disturbances = _disturbances(disturbance)
    m_earth = earth_field(field_ut, dip_deg)
    traj = make_trajectory(profile, duration, rate)
    n, fs = traj.t.shape[0], float(rate)

    mag_true = quat.qrotate_inv(traj.q, np.broadcast_to(m_earth, (n, 3)))
    mag_dist = np.zeros((n, 3))
    for dist in disturbances:
        mag_dist += dist.in_sensor_frame(traj.t, traj.q)

    streams = dict(
        zip(("acc", "gyr", "mag"), np.random.SeedSequence(int(seed)).spawn(3), strict=True)
    )
    inputs = {"acc": traj.acc, "gyr": traj.gyr, "mag": mag_true + mag_dist}
    out: dict[str, TriadOutput] = {
        s: simulate_triad(inputs[s], fs, model.triad(s), streams[s]) for s in ("acc", "gyr", "mag")
    }

    source = f"simulated:{profile}/{model.name}/seed={int(seed)}"
    log = ImuLog(
        t=traj.t,
        acc=out["acc"].measured,
        gyr=out["gyr"].measured,
        mag=out["mag"].measured,
        q_ref=traj.q,
        rate=fs,
        movement=traj.movement,
        units=dict(UNITS),
        source=source,
    )
    truth = Truth(
        q=traj.q,
        gyr=traj.gyr,
        acc=traj.acc,
        mag=mag_true,
        mag_disturbance=mag_dist,
        gyr_bias=out["gyr"].bias,
        acc_bias=out["acc"].bias,
        mag_bias=out["mag"].bias,
        velocity=traj.vel,
        position=traj.pos,
    )
    params = {
        "source": source,
        "profile": profile,
        "sensor": model.name,
        "sensor_description": model.description,
        "seed": int(seed),
        "rate_hz": fs,
        "duration_s": n / fs,
        "n": n,
        "gravity_m_s2": GRAVITY,
        "field": {
            "strength_ut": float(field_ut),
            "dip_deg": float(dip_deg),
            "earth_enu_ut": [float(v) for v in m_earth],
        },
        "disturbances": [d.to_dict() for d in disturbances],
        **{s: _sensor_params(model, s, out[s], fs) for s in ("acc", "gyr", "mag")},
    }
    return Simulation(log=log, truth=truth, params=params)


def _disturbances(
    disturbance: MagneticDisturbance | Sequence[MagneticDisturbance] | None,
) -> tuple[MagneticDisturbance, ...]:
    if disturbance is None:
        return ()
    if isinstance(disturbance, MagneticDisturbance):
        return (disturbance,)
    items = tuple(disturbance)
    for item in items:
        if not isinstance(item, MagneticDisturbance):
            raise InputError(f"disturbance must be MagneticDisturbance objects, got {item!r}")
    return items


def _sensor_params(model: SensorModel, name: str, out: TriadOutput, fs: float) -> dict[str, Any]:
    """Injected parameters of one triad, continuous IEEE units plus discrete equivalents."""
    e = model.triad(name)
    return {
        "units": PARAM_UNITS[name],
        "white": e.white,
        "white_effective": e.white_effective(fs),
        "white_discrete": e.white * float(np.sqrt(fs)),
        "bias_instability": e.bias_instability,
        "bias_instability_adev_floor": e.bias_instability * BIAS_INSTABILITY_FACTOR,
        "bias_instability_tau_max_s": e.bias_instability_tau_max,
        "bias_instability_processes": _gauss_markov_dict(e, fs),
        "random_walk": e.random_walk,
        "random_walk_discrete": e.random_walk / float(np.sqrt(fs)),
        "quantization_step": e.quantization,
        "range": finite_or_none(e.range),
        "bias": [float(v) for v in out.device.bias],
        "scale": [float(v) for v in out.device.scale],
        "misalignment": [[float(v) for v in row] for row in out.device.misalignment],
    }


def _gauss_markov_dict(e: TriadErrors, fs: float) -> dict[str, list[float]]:
    """The Gauss-Markov ladder that realizes B at fs: correlation times (s) and sigmas (u)."""
    if e.bias_instability == 0.0:
        return {"corr_time_s": [], "sigma": []}
    times, sigmas = gauss_markov_design(e.bias_instability, fs, e.bias_instability_tau_max)
    return {"corr_time_s": [float(v) for v in times], "sigma": [float(v) for v in sigmas]}


@functools.lru_cache(maxsize=1)
def demo_log() -> ImuLog:
    """The built-in demo: 180 s at 100 Hz of the "auv" profile, "mpu6050" sensor, fixed seed.

    With reference attitude and movement mask, generated in well under a second and cached; the
    arrays are read-only because every caller shares them.
    """
    log = simulate(duration=180.0, rate=100.0, profile="auv", sensor="mpu6050", seed=DEMO_SEED).log
    for arr in (log.t, log.acc, log.gyr, log.mag, log.q_ref, log.movement):
        if arr is not None:
            arr.flags.writeable = False
    return log


@functools.lru_cache(maxsize=1)
def demo_static_log() -> ImuLog:
    """The demo's noise recording: 4 h at 20 Hz of the same "mpu6050" sensor at rest.

    A static log is what an Allan deviation characterizes (a moving one shows the motion): this
    one is long enough to show the white-noise slope, the bias-instability floor and the rate
    random walk, so the noise table and the Kalibr file are filled (288,000 samples, generated
    in under a second). Same seed as :func:`demo_log`, so the device constants match.
    Read-only arrays, cached.
    """
    log = simulate(
        duration=14400.0, rate=20.0, profile="static", sensor="mpu6050", seed=DEMO_SEED
    ).log
    for arr in (log.t, log.acc, log.gyr, log.mag, log.q_ref, log.movement):
        if arr is not None:
            arr.flags.writeable = False
    return log
