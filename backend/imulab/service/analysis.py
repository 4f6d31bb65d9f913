"""Analysis orchestration: what the dashboard computes, built only from the public core.

Every number here comes from ``imulab.core`` / ``imulab.eval`` (Allan deviation and its noise fit,
the Kalman filter presets, the attitude estimators and their error metric); this module only
decides what to run on which samples, shapes the results for JSON, and stores them.

- :func:`allan_summary`: ADEV per sensor and axis with its 68 % bounds, the fitted noise terms, the
  IEEE model curves of each term, and a noise table in continuous and discrete units.
- :func:`run_filter`: one filter run over the whole log (``filter_log``), attitude from raw and
  filtered signals with the default estimator, the errors against the reference and a verdict in
  words; results stored as Parquet.
- :func:`preview`: re-filter only the visible window with given q / r / cutoff, starting a settle
  margin before it so the state has converged by the first visible sample.
- :func:`window`: the visible range of raw / filtered / attitude channels, decimated.
"""

from __future__ import annotations

import dataclasses
import math
import re
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import pyarrow as pa

from imulab.core.log import SENSORS, ImuLog
from imulab.errors import InputError
from imulab.service import window as win
from imulab.service.store import AXES, QUAT, DatasetArrays, RunArrays, Store

PRESETS = ("thesis", "noise-model", "none", "best-for-attitude")
"""Filter presets offered by the dashboard: those of ``imulab.core.kalman.filter_log``, and
"best-for-attitude" (``imulab.eval.tuning.tune_filter_for_attitude``: the per-sensor cutoff
that minimizes the estimator's attitude error against the log's reference; always a job)."""

BEST = "best-for-attitude"

DEFAULT_PRESET = "thesis"
DEFAULT_ESTIMATOR = "imulab"
"""The estimator of ``estimate_attitude`` by default: the thesis's (Watson 2013) EKF."""

ATTITUDE_CHANNELS = ("roll", "pitch", "yaw")
SENSOR_CHANNELS = tuple(f"{s}_{a}" for s in SENSORS for a in AXES)

DEG = 180.0 / math.pi
BIAS_FLOOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
"""ADEV of a bias-instability (flicker) term at its flat floor, per unit B: 0.664 (IEEE 952)."""

SENSOR_UNIT = {"acc": "m/s^2", "gyr": "rad/s"}

Progress = Callable[[float, str], None]


# --------------------------------------------------------------------------- helpers
def _per_axis(value: Any) -> list[float | None]:
    """A noise-fit field (None, float or per-axis array) as 3 floats, None where unknown."""
    if value is None:
        return [None, None, None]
    arr = np.broadcast_to(np.asarray(value, dtype=float), (3,))
    return [float(v) if np.isfinite(v) else None for v in arr]


def _clean(values: np.ndarray) -> list[Any]:
    """An array as JSON lists with NaN/inf as null."""
    arr = np.asarray(values, dtype=float)
    out = np.where(np.isfinite(arr), arr, np.nan)
    return (
        [None if v != v else v for v in out.ravel().tolist()]
        if arr.ndim == 1
        else [_clean(row) for row in out]
    )


def _axes(values: Any, n_tau: int) -> list[Any]:
    """(n_tau,) or (n_tau, k) values as k JSON lists (one per axis)."""
    a2 = np.asarray(values, dtype=float).reshape(n_tau, -1)
    return [_clean(a2[:, i]) for i in range(a2.shape[1])]


def _sensor_unit(log: ImuLog, sensor: str) -> str:
    if sensor == "mag":  # the loader converts a known unit to uT (units[] is the source unit)
        return "unit" if log.units.get("mag") == "unknown" else "uT"
    return SENSOR_UNIT.get(sensor) or log.units.get(sensor, "") or "unit"


# --------------------------------------------------------------------------- Allan
def _model_curves(tau: np.ndarray, p: dict[str, list[float | None]]) -> dict[str, list[Any]]:
    """ADEV of each fitted noise term alone on ``tau`` (IEEE Std 952 Annex C), per axis.

    quantization sqrt(3) Q / tau, white N / sqrt(tau), bias instability 0.664 B, random walk
    K sqrt(tau / 3), rate ramp R tau / sqrt(2); ``total`` is the root sum of squares.
    """
    shapes = {
        "quantization": lambda c: math.sqrt(3.0) * c / tau,
        "white": lambda c: c / np.sqrt(tau),
        "bias_instability": lambda c: np.full_like(tau, BIAS_FLOOR * c),
        "random_walk": lambda c: c * np.sqrt(tau / 3.0),
        "rate_ramp": lambda c: c * tau / math.sqrt(2.0),
    }
    curves: dict[str, list[Any]] = {}
    total = np.zeros((tau.shape[0], 3))
    for term, shape in shapes.items():
        axes: list[Any] = []
        for i, c in enumerate(p[term]):
            if c is None:
                axes.append(None)
                continue
            y = shape(c)
            total[:, i] += y**2
            axes.append(_clean(y))
        curves[term] = axes
    curves["total"] = [_clean(np.sqrt(total[:, i])) for i in range(3)]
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

    rows = [
        ("N", "white noise density (continuous)", f"{unit}/sqrt(Hz)", p["white"]),
        ("σ_d", "white noise per sample, N sqrt(fs)", unit, p["white_discrete"]),
        ("B", "bias instability", unit, p["bias_instability"]),
        ("K", "random walk (continuous)", f"{unit}*sqrt(Hz)", p["random_walk"]),
        ("σ_bd", "random walk per sample, K / sqrt(fs)", unit, p["random_walk_discrete"]),
    ]
    if sensor == "gyr":
        rows += [
            ("ARW", "angle random walk (= N)", "deg/sqrt(h)", scaled("white", DEG * 60.0)),
            ("B", "bias instability", "deg/h", scaled("bias_instability", DEG * 3600.0)),
            (
                "RRW",
                "rate random walk (= K)",
                "deg/h/sqrt(h)",
                scaled("random_walk", DEG * 216000.0),
            ),
        ]
    elif sensor == "acc":
        rows += [
            ("VRW", "velocity random walk (= N)", "m/s/sqrt(h)", scaled("white", 60.0)),
            ("B", "bias instability", "mg", scaled("bias_instability", 1000.0 / 9.80665)),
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


def allan_summary(log: ImuLog, taus: str = "octave") -> dict[str, Any]:
    """Allan deviation and noise parameters of every sensor of ``log``, shaped for JSON.

    Returns
    -------
    {"rate": Hz, "n": samples, "sensors": {sensor: {"unit", "tau" (s), "adev", "lo", "hi"
    (per axis lists), "n_terms", "params" (per noise term, per axis; None where not
    identifiable), "model" (curves per term and axis), "table" (rows)}}, "not_identifiable": note}
    """
    from imulab.core.allan import allan_deviation
    from imulab.core.noise import fit_noise, kalibr_yaml, motion_note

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
    # the C core releases the GIL: the sensors run side by side
    with ThreadPoolExecutor(max_workers=max(1, len(sensors))) as pool:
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
            "tau": _clean(tau),
            "adev": _axes(res.adev, tau.shape[0]),
            "lo": _axes(res.lo, tau.shape[0]),
            "hi": _axes(res.hi, tau.shape[0]),
            "n_terms": np.asarray(res.n_terms).astype(int).ravel().tolist(),
            "relative_error": {t: list(v) for t, v in rel.items()},
            "params": params,
            "model": _model_curves(tau, params),
            "table": _noise_table(sensor, unit, params, {t: list(v) for t, v in rel.items()}),
            "note": note,
        }
    kalibr = None
    if fits.get("acc") is not None and fits.get("gyr") is not None:
        try:
            kalibr = kalibr_yaml(fits["acc"], fits["gyr"], log.rate)
        except InputError as exc:
            kalibr = None
            out["kalibr_note"] = str(exc)
    out["kalibr_yaml"] = kalibr
    return out


# --------------------------------------------------------------------------- tuning
class TuningCache:
    """Per dataset, preset and sensor: the preset's own (q, r) from the core's tuning functions.

    ``thesis_tuning`` is a pass over the samples and ``noise_model_tuning`` an Allan analysis:
    both run once per dataset, so a preview only costs the filter over the visible window.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cache: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray]] = {}

    def base(
        self, key: str, log: ImuLog, preset: str, sensor: str
    ) -> tuple[np.ndarray, np.ndarray]:
        """(q, r) per axis of ``preset`` for ``sensor`` (noise-model: q at the default cutoff)."""
        from imulab.core.kalman import noise_model_tuning, thesis_tuning

        ck = (key, preset, sensor)
        with self._lock:
            hit = self._cache.get(ck)
        if hit is not None:
            return hit
        samples = np.ascontiguousarray(log.sensor(sensor), dtype=np.float64)
        if preset == "thesis":
            tun = thesis_tuning(samples, log.rate, sensor)
        else:
            tun = noise_model_tuning(samples, log.rate)
        value = (np.ascontiguousarray(np.diag(tun.q)), np.ascontiguousarray(np.diag(tun.r)))
        with self._lock:
            self._cache[ck] = value
        return value

    def forget(self, key: str) -> None:
        with self._lock:
            for ck in [c for c in self._cache if c[0] == key]:
                del self._cache[ck]


def _axes3(value: Any, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64).ravel()
    if arr.size == 1:
        arr = np.full(3, float(arr[0]))
    if arr.shape != (3,):
        raise InputError(f"{what}: expected one number or 3 (one per axis), got {arr.size}")
    return arr


def resolve_tuning(
    tunings: TuningCache,
    key: str,
    log: ImuLog,
    sensor: str,
    preset: str,
    cutoff_hz: float | None,
    override: dict[str, Any],
) -> tuple[np.ndarray, np.ndarray] | None:
    """(q, r) per axis for one sensor, exactly as ``filter_log`` chooses them; None: unfiltered.

    Mirrors :func:`imulab.core.kalman.filter_log`: the preset's r unless overridden; q from the
    override, else lambda(cutoff) r when a cutoff applies (the override's, the request's, or for
    "noise-model" the default), else the preset's q; "none" filters only sensors given r.
    """
    from imulab.core.kalman import default_cutoff_hz, lambda_for_cutoff

    if override.get("enabled") is False:
        return None
    if override.get("q") is not None and override.get("cutoff_hz") is not None:
        raise InputError(f"sensors.{sensor}: give q or cutoff_hz, not both")
    fc = override.get("cutoff_hz", cutoff_hz)
    if preset == "none":
        if override.get("r") is None:
            return None
        if override.get("q") is None and fc is None:
            raise InputError(f"sensors.{sensor}: preset 'none' needs q or cutoff_hz with r")
        q, r = np.zeros(3), _axes3(override["r"], f"sensors.{sensor}.r")
    else:
        q, r = tunings.base(key, log, preset, sensor)
        if override.get("r") is not None:
            r = _axes3(override["r"], f"sensors.{sensor}.r")
        if preset == "noise-model" and fc is None:
            fc = default_cutoff_hz(log.rate)
    if override.get("q") is not None:
        q = _axes3(override["q"], f"sensors.{sensor}.q")
    elif fc is not None:
        q = lambda_for_cutoff(float(fc), log.rate) * r
    return np.ascontiguousarray(q, dtype=np.float64), np.ascontiguousarray(r, dtype=np.float64)


# --------------------------------------------------------------------------- filter runs
ERROR_FIELDS = (
    "total_rmse_deg",
    "heading_rmse_deg",
    "inclination_rmse_deg",
    "roll_rmse_deg",
    "pitch_rmse_deg",
    "yaw_rmse_deg",
)


def _errors(q_est: np.ndarray, log: ImuLog) -> dict[str, float | None] | None:
    """BROAD's RMSE figures of ``q_est`` against the log's reference (None: no reference).

    6-axis estimates (no magnetometer) have an arbitrary heading: it is aligned first.
    """
    from imulab.eval.metrics import attitude_errors

    if log.q_ref is None:
        return None
    e = attitude_errors(q_est, log.q_ref, movement=log.movement, align_heading=log.mag is None)
    out: dict[str, float | None] = {}
    for name in ERROR_FIELDS:
        v = float(getattr(e, name))
        out[name] = v if math.isfinite(v) else None
    return out


def verdict(
    raw: dict[str, float | None] | None, filtered: dict[str, float | None] | None, nine_axis: bool
) -> str:
    """The honest sentence on what filtering did to attitude, from the two error summaries."""
    if raw is None or filtered is None:
        return "no reference orientation in this log, so the attitude error cannot be measured"
    key, what = (
        ("total_rmse_deg", "total") if nine_axis else ("inclination_rmse_deg", "inclination")
    )
    a, b = raw.get(key), filtered.get(key)
    if a is None or b is None:
        return "the attitude error could not be computed (no valid reference samples)"
    numbers = f"({a:.2f} deg -> {b:.2f} deg {what} RMSE)"
    if b > a * 1.02 + 0.01:
        return f"filtering makes attitude worse here {numbers}"
    if b < a * 0.98 - 0.01:
        return f"filtering improves attitude here {numbers}"
    return f"filtering makes no real difference to attitude here {numbers}"


def _attitude(log: ImuLog, estimator: str, label: str) -> Any:
    """The estimator on ``log`` as given (already filtered for the filtered run)."""
    from imulab.core.attitude import estimate_attitude

    result = estimate_attitude(log, estimator=estimator)
    return dataclasses.replace(result, input=label)


def sensor_presets(log: ImuLog, request: dict[str, Any]) -> dict[str, str]:
    """The preset of each sensor: its own ``sensors.<s>.preset`` or the request's."""
    default = request.get("preset") or DEFAULT_PRESET
    per = request.get("sensors") or {}
    return {s: (per.get(s) or {}).get("preset") or default for s in log.sensors()}


def filter_grouped(log: ImuLog, request: dict[str, Any], progress: Callable[[float], Any]) -> Any:
    """``filter_log`` with a preset per sensor: one call per distinct preset, merged.

    Each call filters only its sensors (the others are disabled in its overrides), so every
    sensor is filtered once, by exactly the code path of ``filter_log``.
    """
    from imulab.core.kalman import FilterRun, filter_log

    presets = sensor_presets(log, request)
    per = request.get("sensors") or {}
    groups = sorted(set(presets.values()))
    merged: dict[str, np.ndarray] = {}
    params: dict[str, Any] = {}
    for gi, preset in enumerate(groups):
        overrides: dict[str, dict[str, Any]] = {}
        for sensor in log.sensors():
            ov = {
                k: v for k, v in (per.get(sensor) or {}).items() if k != "preset" and v is not None
            }
            if presets[sensor] != preset:
                ov = {"enabled": False}
            if ov:
                overrides[sensor] = ov

        def sub(f: float, gi: int = gi) -> Any:
            return progress((gi + f) / len(groups))

        fr = filter_log(
            log,
            preset=preset,
            cutoff_hz=request.get("cutoff_hz"),
            smooth=bool(request.get("smooth")),
            overrides=overrides or None,
            progress=sub,
        )
        for sensor in log.sensors():
            if presets[sensor] == preset:
                params[sensor] = fr.params[sensor]
                arr = fr.log.sensor(sensor)
                if arr is not None:
                    merged[sensor] = arr
    return FilterRun(log=dataclasses.replace(log, **merged), params=params)  # type: ignore[arg-type]


def _best_for_attitude(log: ImuLog, estimator: str, progress: Progress) -> tuple[Any, Any]:
    """The cutoff search of ``tune_filter_for_attitude``, then ``filter_log`` with its result.

    Returns the FilterRun (params labelled "best-for-attitude") and the search's JSON summary
    (setting, scores on the tuning and held-out halves, its own verdict; the grid is dropped).
    """
    from imulab.core.kalman import FilterRun, filter_log
    from imulab.eval.tuning import tune_filter_for_attitude

    if log.q_ref is None:
        raise InputError("best-for-attitude needs a reference orientation (qw..qz) in the log")
    progress(0.02, "searching the cutoff that minimizes the attitude error")
    result = tune_filter_for_attitude(
        log,
        estimator=estimator,
        progress=lambda f: progress(0.02 + 0.5 * f, "searching the best cutoff per sensor"),
    )
    progress(0.53, "filtering with the best setting")
    fr = filter_log(log, preset="noise-model", overrides=result.overrides)
    params = {s: {**p, "preset": BEST} for s, p in fr.params.items()}
    summary = result.to_json()
    summary.pop("grid", None)
    return FilterRun(log=fr.log, params=params), summary


def run_filter(
    store: Store, dataset_id: str, run_id: str, request: dict[str, Any], progress: Progress
) -> None:
    """Filter the whole log, estimate attitude raw and filtered, store the run (Parquet + row).

    ``progress(fraction, message)`` may raise (a cancelled job) at any step, also from inside
    the filter's chunk loop.
    """
    from imulab.eval.metrics import euler_deg

    started = time.perf_counter()
    store.set_run_status(run_id, "running")
    data = store.arrays(dataset_id)
    log = data.log
    estimator = request.get("estimator") or DEFAULT_ESTIMATOR
    progress(0.02, "filtering")
    tuning_json: dict[str, Any] | None = None
    if (request.get("preset") or DEFAULT_PRESET) == BEST:
        fr, tuning_json = _best_for_attitude(log, estimator, progress)
        attitude_from = 0.6
    else:
        fr = filter_grouped(log, request, lambda f: progress(0.02 + 0.4 * f, "filtering"))
        attitude_from = 0.45
    flog: ImuLog = fr.log
    cols: dict[str, np.ndarray] = {}
    for sensor in flog.sensors():
        arr = flog.sensor(sensor)
        if arr is None:
            continue
        for i, axis in enumerate(AXES):
            cols[f"{sensor}_{axis}"] = np.ascontiguousarray(arr[:, i], dtype=np.float64)
    summary: dict[str, Any] = {"estimator": None, "errors": None, "verdict": None}
    if log.acc is not None and log.gyr is not None:
        progress(attitude_from, f"attitude ({estimator}) from raw signals")
        att_raw = _attitude(log, estimator, "raw")
        progress((attitude_from + 0.9) / 2, f"attitude ({estimator}) from filtered signals")
        att_f = _attitude(flog, estimator, "filtered")
        summary["estimator"] = att_raw.estimator
        summary["nine_axis"] = bool(att_raw.params.get("mag", log.mag is not None))
        for label, att in (("raw", att_raw), ("filtered", att_f)):
            q = np.asarray(att.q, dtype=np.float64)
            e = np.asarray(att.euler_deg, dtype=np.float64)
            for i, name in enumerate(QUAT):
                cols[f"att_{label}_{name}"] = np.ascontiguousarray(q[:, i])
            for i, name in enumerate(ATTITUDE_CHANNELS):
                cols[f"{name}_{label}"] = np.ascontiguousarray(e[:, i])
        if log.q_ref is not None:
            e = euler_deg(log.q_ref)
            for i, name in enumerate(ATTITUDE_CHANNELS):
                cols[f"{name}_reference"] = np.ascontiguousarray(e[:, i])
        progress(0.9, "attitude errors")
        err_raw = _errors(np.asarray(att_raw.q), log)
        err_f = _errors(np.asarray(att_f.q), log)
        summary["errors"] = None if err_raw is None else {"raw": err_raw, "filtered": err_f}
        summary["verdict"] = verdict(err_raw, err_f, summary["nine_axis"])
    else:
        summary["verdict"] = "attitude needs both an accelerometer and a gyroscope"
    if tuning_json is not None:
        summary["tuning"] = tuning_json
    progress(0.95, "saving")
    summary["seconds"] = round(time.perf_counter() - started, 3)
    summary["n"] = log.n
    store.finish_run(run_id, pa.table(cols), fr.params, summary)


# --------------------------------------------------------------------------- preview
SETTLE = 1e-4
"""Residue of the initial error, relative, left at the first visible sample of a preview."""

MAX_MARGIN = 200_000
"""Most samples filtered before (and, smoothing, after) the visible window."""


def _margin(k_ss: np.ndarray) -> int:
    """Samples for the error of a steady-state filter with gains ``k_ss`` to fall to SETTLE."""
    kmin = float(np.min(k_ss))
    if not kmin > 0.0:
        return MAX_MARGIN
    if kmin >= 1.0:
        return 1
    return int(min(MAX_MARGIN, max(1, math.ceil(math.log(SETTLE) / math.log1p(-kmin)))))


def preview(
    store: Store,
    tunings: TuningCache,
    dataset_id: str,
    request: dict[str, Any],
) -> dict[str, Any]:
    """Re-filter only the visible window [t0, t1] with the requested tuning, decimated.

    The filter starts ``m`` samples before t0 from x0 = that sample and P0 = K_ss r (the
    steady-state posterior variance), so the start-up error has shrunk by (1 - K_ss)^m <= SETTLE
    at t0; the smoother gets the same margin after t1. Within that residue the visible samples
    equal those of the full run with the same tuning.
    """
    from imulab.core.kalman import kalman_filter, rts_smooth, steady_state

    started = time.perf_counter()
    data = store.arrays(dataset_id)
    log = data.log
    t = data.t
    i0, i1 = win.time_range(t, request.get("t0"), request.get("t1"))
    points = int(request.get("points") or 2000)
    preset = request.get("preset") or DEFAULT_PRESET
    overrides = request.get("sensors") or {}
    channels = [c for c in (request.get("channels") or []) if c in SENSOR_CHANNELS]
    wanted = [s for s in log.sensors() if any(c.startswith(f"{s}_") for c in channels)]
    smooth = bool(request.get("smooth"))
    out: dict[str, Any] = {
        "t0": float(t[i0]) if i1 > i0 else None,
        "t1": float(t[i1 - 1]) if i1 > i0 else None,
        "samples": i1 - i0,
        "channels": {},
        "sensors": {},
    }
    td = win.time_decimals(log.rate)
    for sensor in wanted:
        samples = log.sensor(sensor)
        if samples is None:
            continue
        ov = {k: v for k, v in (overrides.get(sensor) or {}).items() if v is not None}
        qr = resolve_tuning(
            tunings,
            dataset_id,
            log,
            sensor,
            ov.pop("preset", None) or preset,
            request.get("cutoff_hz"),
            ov,
        )
        if qr is None or i1 <= i0:
            s0, seg = i0, samples[i0:i1]
            out["sensors"][sensor] = {"enabled": False}
        else:
            q, r = qr
            k_ss, lag, cutoff = steady_state(q, r, log.rate)
            m = _margin(np.asarray(k_ss))
            s0 = max(0, i0 - m)
            s1 = min(log.n, i1 + m) if smooth else i1
            y = np.ascontiguousarray(samples[s0:s1])
            fn = rts_smooth if smooth else kalman_filter
            res = fn(y, log.rate, q, r, x0=y[0].copy(), p0=np.asarray(k_ss) * r)
            seg = np.asarray(res.x)[: i1 - s0]
            out["sensors"][sensor] = {
                "enabled": True,
                "q": q.tolist(),
                "r": r.tolist(),
                "k_ss": _clean(np.asarray(k_ss)),
                "cutoff_hz": _clean(np.asarray(cutoff)),
                "lag_samples": _clean(np.asarray(lag)),
                "margin_samples": int(i0 - s0),
            }
        tt = t[s0:i1]
        for i, axis in enumerate(AXES):
            name = f"{sensor}_{axis}"
            if name not in channels:
                continue
            yy = np.ascontiguousarray(seg[:, i])
            ts, ys = win.decimate(tt, yy, i0 - s0, i1 - s0, points, None)
            out["channels"][name] = {"filtered": win.compact(ts, ys, td)}
    out["server_ms"] = round((time.perf_counter() - started) * 1000.0, 2)
    return out


# --------------------------------------------------------------------------- window
def _overview(
    cache: dict[str, win.Overview | None], key: str, t: np.ndarray, y: np.ndarray
) -> win.Overview | None:
    """The cached min/max overview of a long, NaN-free channel (None for short or NaN ones)."""
    if y.shape[0] < win.OVERVIEW_MIN_SAMPLES:
        return None
    if key not in cache:
        cache[key] = None if np.isnan(y).any() else win.Overview.build(t, y)
    return cache[key]


def window(
    store: Store,
    dataset_id: str,
    channels: Sequence[str],
    t0: float | None,
    t1: float | None,
    points: int,
    run_id: str | None,
) -> dict[str, Any]:
    """Decimated raw (and, with ``run_id``, filtered and attitude) series over [t0, t1].

    ``channels`` are sample channels (acc_x .. mag_z) and/or attitude angles (roll, pitch, yaw,
    in degrees: raw and filtered estimates from the run, the reference from the log).
    """
    started = time.perf_counter()
    data: DatasetArrays = store.arrays(dataset_id)
    t = data.t
    run: RunArrays | None = None
    if run_id is not None:
        info = store.run(run_id)
        if info["dataset_id"] != dataset_id:
            raise InputError(f"run {run_id!r} belongs to another dataset", 400)
        run = store.run_columns(run_id)
    run_cols = run.columns if run is not None else None
    unknown = [c for c in channels if c not in SENSOR_CHANNELS and c not in ATTITUDE_CHANNELS]
    if unknown:
        raise InputError(
            f"unknown channel {unknown[0]!r}; expected acc_x..mag_z or roll, pitch, yaw", 400
        )
    i0, i1 = win.time_range(t, t0, t1)
    td = win.time_decimals(data.log.rate)
    out: dict[str, Any] = {
        "t0": float(t[i0]) if i1 > i0 else None,
        "t1": float(t[i1 - 1]) if i1 > i0 else None,
        "samples": i1 - i0,
        "points": points,
        "channels": {},
    }
    ov_raw = data.overviews
    ov_run = run.overviews if run is not None else {}
    for name in channels:
        series: dict[str, Any] = {}
        sources: list[tuple[str, np.ndarray | None, dict[str, Any]]] = []
        if name in SENSOR_CHANNELS:
            sources.append(("raw", data.columns.get(name), ov_raw))
            if run_cols is not None:
                sources.append(("filtered", run_cols.get(name), ov_run))
        else:
            if run_cols is not None:
                sources.append(("raw", run_cols.get(f"{name}_raw"), ov_run))
                sources.append(("filtered", run_cols.get(f"{name}_filtered"), ov_run))
                sources.append(("reference", run_cols.get(f"{name}_reference"), ov_run))
        for label, y, cache in sources:
            if y is None:
                continue
            ov = _overview(cache, f"{label}:{name}", t, y)
            ts, ys = win.decimate(t, y, i0, i1, points, ov)
            series[label] = win.compact(ts, ys, td)
        if series:
            out["channels"][name] = series
    out["server_ms"] = round((time.perf_counter() - started) * 1000.0, 2)
    return out


# --------------------------------------------------------------------------- 3D view
def attitude_tracks(store: Store, dataset_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Orientation tracks for the 3D view: {name: (t (n,) s, q (n, 4) wxyz sensor -> ENU)}.

    The reference (when the log has one) and, from the newest finished run, the estimates from
    raw and filtered signals; with no finished run yet, the raw estimate of the default
    estimator is computed here. Raises InputError 404 for an unknown dataset.
    """
    from imulab.core.attitude import estimate_attitude

    data = store.arrays(dataset_id)
    log = data.log
    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if log.q_ref is not None:
        tracks["reference"] = (log.t, log.q_ref)
    done = [r for r in store.runs(dataset_id) if r["status"] == "done"]
    if done:
        cols = store.run_columns(done[0]["id"]).columns
        for label in ("raw", "filtered"):
            names = [f"att_{label}_{q}" for q in QUAT]
            if all(n in cols for n in names):
                q = np.ascontiguousarray(np.column_stack([cols[n] for n in names]))
                tracks[label] = (log.t, q)
    if "raw" not in tracks and log.acc is not None and log.gyr is not None:
        tracks["raw"] = (log.t, np.asarray(estimate_attitude(log, estimator=DEFAULT_ESTIMATOR).q))
    if not tracks:
        raise InputError(f"dataset {dataset_id!r} has no orientation to show (no acc + gyr)", 404)
    return tracks


# --------------------------------------------------------------------------- export
_CELL_BREAK = re.compile(r"[,;\t\r\n\"]+")


def comment_text(value: object, limit: int = 300) -> str:
    """Text for a ``# `` comment line of the CSV export that a spreadsheet cannot split.

    Spreadsheets read comment lines as rows too: no delimiter (comma, semicolon, tab), quote or
    line break may start a new cell there, so every such run becomes one space (a cell that
    could start with "=" never exists).
    """
    return " ".join(_CELL_BREAK.sub(" ", str(value)).split())[:limit]


def _tokens(value: Any) -> str:
    """A dict as ``key=value`` words, lists as ``[a b c]``: readable, with no commas."""
    if isinstance(value, dict):
        return " ".join(f"{k}={_tokens(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return "[" + " ".join(_tokens(v) for v in value) + "]"
    if isinstance(value, float):
        return f"{value:.9g}"
    return (
        "null" if value is None else str(value).lower() if isinstance(value, bool) else str(value)
    )


def export_log(
    store: Store, run_id: str, t0: float | None, t1: float | None
) -> tuple[ImuLog, dict[str, np.ndarray], list[str]]:
    """The filtered log, extra attitude columns and header comments of a run over [t0, t1]."""

    info = store.run(run_id)
    data = store.arrays(info["dataset_id"])
    cols = store.run_columns(run_id).columns
    log = data.log
    i0, i1 = win.time_range(data.t, t0, t1)
    if i1 <= i0:
        raise InputError(f"no samples between t0={t0} and t1={t1}", 400)
    sl = slice(i0, i1)

    def triad(sensor: str) -> np.ndarray | None:
        names = [f"{sensor}_{a}" for a in AXES]
        if names[0] not in cols:
            src = log.sensor(sensor)
            return None if src is None else np.ascontiguousarray(src[sl])
        return np.ascontiguousarray(np.column_stack([cols[c][sl] for c in names]))

    t = data.t[sl] - data.t[i0] if i0 else data.t[sl]
    flog = ImuLog(
        t=np.ascontiguousarray(t),
        acc=triad("acc"),
        gyr=triad("gyr"),
        mag=triad("mag"),
        q_ref=None if log.q_ref is None else np.ascontiguousarray(log.q_ref[sl]),
        rate=log.rate,
        movement=None if log.movement is None else log.movement[sl],
        units={"t": "s", "acc": "m/s^2", "gyr": "rad/s", "mag": log.units.get("mag", "uT")},
    )
    extra: dict[str, np.ndarray] = {}
    for label in ("raw", "filtered"):
        for name in ATTITUDE_CHANNELS:
            key = f"{name}_{label}"
            if key in cols:
                extra[f"{name}_{label}_deg"] = cols[key][sl]
    meta = store.dataset(info["dataset_id"])
    summary = info["summary"] or {}

    name, rate = comment_text(meta["name"]), meta["rate"]
    comments = [
        "imulab filtered log (SI units: s | m/s^2 | rad/s | magnetometer as stored)",
        f"dataset: {name} ({meta['id']}) | {meta['n']} samples at {rate:.6g} Hz",
        f"run: {run_id} | request: {comment_text(_tokens(info['request']), 2000)}",
    ]
    for sensor, p in (info["params"] or {}).items():
        comments.append(f"parameters {sensor}: {comment_text(_tokens(p), 2000)}")
    comments += [
        f"attitude estimator: {comment_text(summary.get('estimator'))}",
        f"verdict: {comment_text(summary.get('verdict'))}",
    ]
    if i0 or i1 < data.t.shape[0]:
        t_a, t_b = data.t[i0], data.t[i1 - 1]
        comments.append(
            f"range: samples {i0}..{i1 - 1} (t = {t_a:.6f} .. {t_b:.6f} s) | t restarts at 0"
        )
    return flog, extra, comments
