"""The dashboard's Allan analysis: ADEV per sensor and axis, the noise fit, its table.

Every number comes from :mod:`imulab.core.allan` and :mod:`imulab.core.noise` (the deviation, its
68 % bounds, the fitted IEEE terms, their model curves and unit conversions); this module shapes
them for JSON.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from imulab.core.allan import allan_deviation
from imulab.core.jsonable import float_list
from imulab.core.kalibr import kalibr_yaml
from imulab.core.log import ImuLog
from imulab.core.noise import (
    TERMS,
    NoiseParameters,
    arw_deg_per_sqrt_h,
    bias_deg_per_h,
    fit_noise,
    rrw_deg_per_h_sqrt_h,
)
from imulab.core.noise_floor import motion_note
from imulab.core.units import GRAVITY
from imulab.errors import InputError

SENSOR_UNIT = {"acc": "m/s^2", "gyr": "rad/s"}
#: Scratch the sensors computed side by side may hold at once (bytes): all three for a log of
#: up to 7 M samples, one at a time beyond 22 M.
PARALLEL_BYTES = 512 << 20


def _per_axis(value: Any) -> list[float | None]:
    """A noise-fit field (None, float or per-axis array) as 3 floats, None where unknown."""
    if value is None:
        return [None, None, None]
    return float_list(np.broadcast_to(np.asarray(value, dtype=float), (3,)))


def _axes(values: Any, n_tau: int) -> list[Any]:
    """(n_tau,) or (n_tau, k) values as k JSON lists (one per axis)."""
    a2 = np.asarray(values, dtype=float).reshape(n_tau, -1)
    return [float_list(a2[:, i]) for i in range(a2.shape[1])]


def _sensor_unit(log: ImuLog, sensor: str) -> str:
    if sensor == "mag":  # the loader converts a known unit to uT (units[] is the source unit)
        return "unit" if log.units.get("mag") == "unknown" else "uT"
    return SENSOR_UNIT.get(sensor) or log.units.get(sensor, "") or "unit"


def _model_curves(tau: np.ndarray, fit: NoiseParameters | None) -> dict[str, list[Any]]:
    """ADEV of each fitted noise term alone on ``tau`` (``NoiseParameters.term_adev``), per axis;
    ``total`` is the root sum of squares. Terms the fit did not find (or no fit) are None."""
    curves: dict[str, list[Any]] = {}
    total = np.zeros((tau.shape[0], 3))
    for term in TERMS:
        axes: list[Any] = []
        for i in range(3):
            y = None if fit is None else fit.term_adev(term, tau, i)
            if y is not None:
                total[:, i] += y**2
            axes.append(None if y is None else float_list(y))
        curves[term] = axes
    curves["total"] = [float_list(np.sqrt(total[:, i])) for i in range(3)]
    return curves


def _noise_table(
    sensor: str,
    unit: str,
    p: dict[str, list[float | None]],
    rel: dict[str, list[float | None]] | None = None,
) -> list[Any]:
    """Rows of the noise table: symbol, what it is, unit, the value per axis (None: n/a) and the
    value's 1-sigma relative uncertainty per axis (``rel``: fit_noise's relative_error).

    The white noise, bias instability and random walk rows are always there (None reads "not
    identifiable from this log"); quantization and rate ramp only where the fit found them.
    """

    def scaled(key: str, factor: float) -> list[float | None]:
        return [None if v is None else v * factor for v in p[key]]

    def gyro(convert: Any, key: str) -> list[float | None]:
        return list(convert(tuple(p[key])))

    rows = [
        ("N", "white noise density (continuous)", f"{unit}/sqrt(Hz)", p["white"]),
        ("σ_d", "white noise per sample, N sqrt(fs)", unit, p["white_discrete"]),
        ("B", "bias instability", unit, p["bias_instability"]),
        ("K", "random walk (continuous)", f"{unit}*sqrt(Hz)", p["random_walk"]),
        ("σ_bd", "random walk per sample, K / sqrt(fs)", unit, p["random_walk_discrete"]),
    ]
    if sensor == "gyr":
        rows += [
            ("ARW", "angle random walk (= N)", "deg/sqrt(h)", gyro(arw_deg_per_sqrt_h, "white")),
            ("B", "bias instability", "deg/h", gyro(bias_deg_per_h, "bias_instability")),
            (
                "RRW",
                "rate random walk (= K)",
                "deg/h/sqrt(h)",
                gyro(rrw_deg_per_h_sqrt_h, "random_walk"),
            ),
        ]
    elif sensor == "acc":
        rows += [
            ("VRW", "velocity random walk (= N)", "m/s/sqrt(h)", scaled("white", 60.0)),
            ("B", "bias instability", "mg", scaled("bias_instability", 1000.0 / GRAVITY)),
        ]
    for symbol, what, u, key in (
        ("Q", "quantization", f"{unit}*s", "quantization"),
        ("R", "rate ramp", f"{unit}/s", "rate_ramp"),
    ):
        if any(v is not None for v in p[key]):
            rows.append((symbol, what, u, p[key]))
    term_of = {
        "N": "white",
        "σ_d": "white",
        "ARW": "white",
        "VRW": "white",
        "B": "bias_instability",
        "K": "random_walk",
        "σ_bd": "random_walk",
        "RRW": "random_walk",
        "Q": "quantization",
        "R": "rate_ramp",
    }
    rel = rel or {}

    def uncertainty(symbol: str, values: list[float | None]) -> list[float | None]:
        r = rel.get(term_of.get(symbol, ""), [])
        return [r[i] if i < len(r) and v is not None else None for i, v in enumerate(values)]

    return [
        {"symbol": s, "quantity": q, "unit": u, "values": v, "rel": uncertainty(s, v)}
        for s, q, u, v in rows
    ]


def allan_summary(log: ImuLog, taus: str | np.ndarray = "octave") -> dict[str, Any]:
    """Allan deviation and noise parameters of every sensor of ``log``, shaped for JSON.

    Returns
    -------
    {"rate": Hz, "n": samples, "sensors": {sensor: {"unit", "tau" (s), "adev", "lo", "hi"
    (per axis lists), "n_terms", "params" (per noise term, per axis; None where not
    identifiable), "model" (curves per term and axis), "table" (rows)}}, "not_identifiable": note}
    """
    out: dict[str, Any] = {"rate": log.rate, "n": log.n, "sensors": {}}
    fits: dict[str, Any] = {}

    def one(sensor: str) -> tuple[Any, Any, str | None]:
        own, rate = log.own_samples(sensor)  # a held channel: its own updates and rate
        samples = np.ascontiguousarray(own, dtype=np.float64)
        res = allan_deviation(samples, rate, taus=taus)
        moving = motion_note(samples)
        try:
            return res, fit_noise(res), moving
        except InputError as exc:  # too short for any slope: say so, keep the curves
            return res, None, "; ".join(n for n in (moving, str(exc)) if n)

    sensors = log.sensors()
    # the C core releases the GIL: the sensors run side by side, as many as PARALLEL_BYTES of
    # scratch allow (each holds a copy of its (n, 3) samples while the kernel runs)
    workers = max(1, min(len(sensors), PARALLEL_BYTES // max(1, 24 * log.n)))
    with ThreadPoolExecutor(max_workers=workers) as pool:
        results = dict(zip(sensors, pool.map(one, sensors), strict=True))
    for sensor, (res, fit, note) in results.items():
        fits[sensor] = fit
        terms = ("quantization", "white", "bias_instability", "random_walk", "rate_ramp")
        params = {k: _per_axis(getattr(fit, k, None)) for k in terms}
        params["white_discrete"] = _per_axis(getattr(fit, "white_discrete", None))
        params["random_walk_discrete"] = _per_axis(getattr(fit, "random_walk_discrete", None))
        rel = getattr(fit, "relative_error", {}) if fit is not None else {}
        tau = np.asarray(res.tau, dtype=float)
        unit = _sensor_unit(log, sensor)

        out["sensors"][sensor] = {
            "unit": unit,
            "tau": float_list(tau),
            "adev": _axes(res.adev, tau.shape[0]),
            "lo": _axes(res.lo, tau.shape[0]),
            "hi": _axes(res.hi, tau.shape[0]),
            "n_terms": np.asarray(res.n_terms).astype(int).ravel().tolist(),
            "relative_error": {t: list(v) for t, v in rel.items()},
            "params": params,
            "model": _model_curves(tau, fit),
            "table": _noise_table(sensor, unit, params, {t: list(v) for t, v in rel.items()}),
            "note": note,
        }
    kalibr = None
    if fits.get("acc") is not None and fits.get("gyr") is not None:
        try:
            topic = log.mapping.get("rostopic", "/imu0")
            kalibr = kalibr_yaml(fits["acc"], fits["gyr"], log.rate, rostopic=topic)
        except InputError as exc:
            kalibr = None
            out["kalibr_note"] = str(exc)
    out["kalibr_yaml"] = kalibr
    return out
