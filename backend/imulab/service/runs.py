"""Filter runs: the whole log filtered, attitude from raw and filtered signals, stored.

:func:`run_filter` runs ``filter_log`` with the request's tuning (or the best-for-attitude
search), the default (or requested) estimator on raw and on filtered signals, their errors
against the reference with a verdict in words, and stores the columns as Parquet.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pyarrow as pa

from imulab.core.attitude import estimate_attitude
from imulab.core.estimators import DEFAULT_ESTIMATOR
from imulab.core.jsonable import finite_or_none
from imulab.core.kalman import DEFAULT_PRESET, FILTER_PRESETS, FilterRun, filter_log
from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.eval.evaluate import RMSE_FIELDS
from imulab.eval.metrics import attitude_errors, euler_deg
from imulab.eval.tuning import tune_filter_for_attitude
from imulab.eval.verdicts import filtering_verdict
from imulab.service.channels import (
    ATTITUDE_CHANNELS,
    SENSOR_CHANNELS,
    attitude_quaternion_columns,
)
from imulab.service.store import Store

PRESETS = tuple(p.name for p in FILTER_PRESETS)
"""Filter presets offered by the dashboard (``imulab.core.kalman.FILTER_PRESETS``);
"best-for-attitude" (``imulab.eval.tuning.tune_filter_for_attitude``: the per-sensor cutoff
that minimizes the estimator's attitude error against the log's reference) is always a job."""

BEST = next(p.name for p in FILTER_PRESETS if p.search)

Progress = Callable[[float, str], None]


def _errors(q_est: np.ndarray, log: ImuLog) -> dict[str, float | None] | None:
    """BROAD's RMSE figures of ``q_est`` against the log's reference (None: no reference).

    6-axis estimates (no magnetometer) have an arbitrary heading: it is aligned first.
    """
    if log.q_ref is None:
        return None
    e = attitude_errors(q_est, log.q_ref, movement=log.movement, align_heading=log.mag is None)
    return {name: finite_or_none(getattr(e, name)) for name in RMSE_FIELDS}


def _attitude(log: ImuLog, estimator: str, label: str) -> Any:
    """The estimator on ``log`` as given (already filtered for the filtered run)."""
    result = estimate_attitude(log, estimator=estimator)
    return dataclasses.replace(result, input=label)


def request_overrides(request: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The request's per-sensor settings ({sensor: {preset, q, r, cutoff_hz, enabled}})."""
    return {s: dict(v) for s, v in (request.get("sensors") or {}).items() if v}


def filter_request(log: ImuLog, request: dict[str, Any], progress: Callable[[float], Any]) -> Any:
    """``filter_log`` of the request: its preset, per-sensor settings, cutoff and smoothing.

    Returns the FilterRun; ``progress(fraction)`` may raise (a cancelled job)."""
    return filter_log(
        log,
        preset=request.get("preset") or DEFAULT_PRESET,
        cutoff_hz=request.get("cutoff_hz"),
        smooth=bool(request.get("smooth")),
        overrides=request_overrides(request) or None,
        progress=progress,
    )


def _best_for_attitude(log: ImuLog, estimator: str, progress: Progress) -> tuple[Any, Any]:
    """The cutoff search of ``tune_filter_for_attitude``, then ``filter_log`` with its result.

    Returns the FilterRun (params labelled "best-for-attitude") and the search's JSON summary
    (setting, scores on the tuning and held-out halves, its own verdict; the grid is dropped).
    """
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


def _filter_whole_log(
    log: ImuLog, request: dict[str, Any], estimator: str, progress: Progress
) -> tuple[FilterRun, dict[str, Any] | None, float]:
    """The FilterRun of the request (or of the best-for-attitude search), the search's summary
    (None without a search) and the progress fraction where the attitude steps start."""
    if (request.get("preset") or DEFAULT_PRESET) == BEST:
        fr, tuning_json = _best_for_attitude(log, estimator, progress)
        return fr, tuning_json, 0.6
    fr = filter_request(log, request, lambda f: progress(0.02 + 0.4 * f, "filtering"))
    return fr, None, 0.45


def _angle_columns(label: str, q: np.ndarray, euler: np.ndarray) -> dict[str, np.ndarray]:
    """An estimate's stored columns: att_<label>_qw..qz and roll/pitch/yaw_<label> (deg)."""
    cols = {
        name: np.ascontiguousarray(q[:, i], dtype=np.float64)
        for i, name in enumerate(attitude_quaternion_columns(label))
    }
    for i, name in enumerate(ATTITUDE_CHANNELS):
        cols[f"{name}_{label}"] = np.ascontiguousarray(euler[:, i], dtype=np.float64)
    return cols


def _attitude_part(
    log: ImuLog, flog: ImuLog, estimator: str, progress: Progress, start: float
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Attitude from raw and filtered signals: their stored columns and the run summary
    (estimator, 9-axis or not, errors against the reference, verdict)."""
    summary: dict[str, Any] = {"estimator": None, "errors": None, "verdict": None}
    if log.acc is None or log.gyr is None:
        summary["verdict"] = "attitude needs both an accelerometer and a gyroscope"
        return {}, summary
    progress(start, f"attitude ({estimator}) from raw signals")
    att_raw = _attitude(log, estimator, "raw")
    progress((start + 0.9) / 2, f"attitude ({estimator}) from filtered signals")
    att_f = _attitude(flog, estimator, "filtered")
    summary["estimator"] = att_raw.estimator
    summary["nine_axis"] = bool(att_raw.params.get("mag", log.mag is not None))
    cols = {
        **_angle_columns("raw", att_raw.q, att_raw.euler_deg),
        **_angle_columns("filtered", att_f.q, att_f.euler_deg),
    }
    if log.q_ref is not None:
        e = euler_deg(log.q_ref)
        for i, name in enumerate(ATTITUDE_CHANNELS):
            cols[f"{name}_reference"] = np.ascontiguousarray(e[:, i])
    progress(0.9, "attitude errors")
    err_raw = _errors(np.asarray(att_raw.q), log)
    err_f = _errors(np.asarray(att_f.q), log)
    summary["errors"] = None if err_raw is None else {"raw": err_raw, "filtered": err_f}
    summary["verdict"] = filtering_verdict(err_raw, err_f, summary["nine_axis"])
    return cols, summary


def run_filter(
    store: Store, dataset_id: str, run_id: str, request: dict[str, Any], progress: Progress
) -> None:
    """Filter the whole log, estimate attitude raw and filtered, store the run (Parquet + row).

    ``progress(fraction, message)`` may raise (a cancelled job) at any step, also from inside
    the filter's chunk loop.
    """
    started = time.perf_counter()
    store.set_run_status(run_id, "running")
    log = store.arrays(dataset_id).log
    estimator = request.get("estimator") or DEFAULT_ESTIMATOR
    progress(0.02, "filtering")
    fr, tuning_json, attitude_from = _filter_whole_log(log, request, estimator, progress)
    cols = {c: v for c, v in fr.log.to_columns().items() if c in SENSOR_CHANNELS}
    att_cols, summary = _attitude_part(log, fr.log, estimator, progress, attitude_from)
    cols.update(att_cols)
    if tuning_json is not None:
        summary["tuning"] = tuning_json
    progress(0.95, "saving")
    summary["seconds"] = round(time.perf_counter() - started, 3)
    summary["n"] = log.n
    store.finish_run(run_id, pa.table(cols), fr.params, summary)
