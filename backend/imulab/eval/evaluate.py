"""Evaluate attitude estimators on a log with a reference: every estimator x input.

``evaluate_log(log)`` runs each estimator on the raw signals and on the signals filtered and
smoothed by a preset (:func:`imulab.core.kalman.filter_log`), measures each estimate against
``log.q_ref`` with BROAD's metric (:func:`imulab.eval.metrics.attitude_errors`), and adds the
statistics: the per-block comparison of absolute errors of :mod:`imulab.eval.stats` when it is
available, and plain-language verdicts on what filtering did to each estimator.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imulab.core.attitude import ESTIMATORS, INPUTS, AttitudeResult, estimate_attitude
from imulab.core.jsonable import jsonable
from imulab.core.kalman import filter_log
from imulab.core.log import ImuLog
from imulab.errors import InputError, MissingDependency
from imulab.eval.metrics import AttitudeErrors, attitude_errors, clean_quaternions, euler_deg
from imulab.eval.stats import error_block_analysis, thesis_analysis, verdict
from imulab.eval.verdicts import input_verdicts

DEFAULT_ESTIMATORS = ("thesis-ekf", "imulab", "vqf", "madgwick")

RMSE_FIELDS = (
    "total_rmse_deg",
    "heading_rmse_deg",
    "inclination_rmse_deg",
    "roll_rmse_deg",
    "pitch_rmse_deg",
    "yaw_rmse_deg",
)


@dataclass(frozen=True)
class Evaluation:
    """Attitude errors of several estimators and inputs against one reference.

    Attributes:
        rows: one dict per (estimator, input) that ran, with the keys of ``imulab evaluate
            --json``: "estimator", "input" and the RMSE_FIELDS in degrees, plus "n_used",
            "heading_aligned", "heading_offset_deg" and "mag".
        statistics: JSON-ready {"verdicts": [str] (RMSE comparisons), "per_block": the
            :func:`imulab.eval.stats.error_block_analysis` of the total errors or None,
            "per_block_verdicts": [str], "thesis_style": the thesis's Friedman + Nemenyi on 40
            samples of roll and pitch (reference / thesis-ekf filtered / raw) or None, "note",
            "metric", "skipped"}.
        errors: {(estimator, input): AttitudeErrors}.
        results: {(estimator, input): AttitudeResult}.
        skipped: {estimator: reason} for estimators that could not run (missing package).
        filter_params: {input: FilterRun.params} for the filtered inputs.
    """

    rows: list[dict[str, Any]]
    statistics: dict[str, Any]
    errors: dict[tuple[str, str], AttitudeErrors] = field(default_factory=dict)
    results: dict[tuple[str, str], AttitudeResult] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    filter_params: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The CONTRACT shape: {"results": [...], "statistics": {...}}."""
        return {"results": self.rows, "statistics": self.statistics}


def _per_block(
    errors: dict[tuple[str, str], AttitudeErrors],
) -> tuple[Any, list[str], str]:
    """The per-block analysis of imulab.eval.stats on the absolute total errors."""
    series = {
        f"{est}/{inp}": np.where(e.used, e.total_deg, np.nan) for (est, inp), e in errors.items()
    }
    if len(series) < 2:
        return None, [], "the per-block test needs at least two estimator x input combinations"
    try:
        result = error_block_analysis(series)
        sentences = verdict(result, baseline=next(iter(series)), quantity="total error")
    except InputError as exc:
        return None, [], f"per-block test not run: {exc}"
    note = (
        "per_block: the sound test. Absolute total errors of every estimator x input, averaged "
        "over blocks longer than the errors' autocorrelation time, then Friedman, Nemenyi and "
        "Wilcoxon signed-rank (Holm) on the block means. thesis_style: the thesis's test "
        "(Friedman + Nemenyi on reference / EKF-filtered / EKF-raw angle columns), which asks "
        "whether the columns differ, not which estimate is closer to the reference."
    )
    return jsonable(result), list(sentences), note


def _thesis_style(
    results: dict[tuple[str, str], AttitudeResult], q_ref: np.ndarray, used: np.ndarray
) -> dict[str, Any] | None:
    """The thesis's Friedman + Nemenyi on 40 evenly spaced samples of roll and pitch.

    Columns: reference, thesis-ekf on filtered input, thesis-ekf on raw input (its Tables 4-5).
    """
    if ("thesis-ekf", "raw") not in results or ("thesis-ekf", "filtered") not in results:
        return None
    idx = np.nonzero(used)[0]
    if idx.size < 40:
        return None
    pick = idx[np.linspace(0, idx.size - 1, 40).round().astype(int)]
    ref = euler_deg(q_ref[pick])
    filt = results[("thesis-ekf", "filtered")].euler_deg[pick]
    raw = results[("thesis-ekf", "raw")].euler_deg[pick]
    out: dict[str, Any] = {"samples": [int(i) for i in pick]}
    for j, angle in enumerate(("roll", "pitch")):
        table = np.column_stack((ref[:, j], filt[:, j], raw[:, j]))
        try:
            an = thesis_analysis(table, names=("reference", "ekf_filtered", "ekf_raw"))
            out[angle] = {"analysis": jsonable(an), "verdicts": list(verdict(an))}
        except InputError as exc:
            out[angle] = {"analysis": None, "verdicts": [f"not run: {exc}"]}
    return out


def _check_request(log: ImuLog, estimators: Sequence[str], inputs: Sequence[str]) -> np.ndarray:
    """The log's reference, cleaned ((n, 4) unit quaternions, NaN rows where lost); InputError
    for no reference or gyroscope, an unknown estimator or input, or none of either."""
    if log.q_ref is None:
        raise InputError(
            "this log has no reference orientation (qw, qx, qy, qz): nothing to evaluate against"
        )
    for e in estimators:
        if e not in ESTIMATORS:
            raise InputError(f"unknown estimator {e!r}; choose from {', '.join(ESTIMATORS)}")
    for i in inputs:
        if i not in INPUTS:
            raise InputError(f"unknown input {i!r}; choose from {', '.join(INPUTS)}")
    if not estimators or not inputs:
        raise InputError("evaluate needs at least one estimator and one input")
    q_ref = clean_quaternions(log.q_ref, "q_ref", n=log.n)
    if log.gyr is None:
        raise InputError(
            "this log has no gyroscope: attitude estimation needs gyr_x, gyr_y, gyr_z (rad/s)"
        )
    return q_ref


def _inputs(
    log: ImuLog, inputs: Sequence[str], filter_preset: str
) -> tuple[dict[str, ImuLog], dict[str, Any]]:
    """The log each input runs on (raw, filtered, smoothed) and the filter runs' parameters."""
    sources: dict[str, ImuLog] = {}
    filter_params: dict[str, Any] = {}
    for inp in inputs:
        if inp == "raw":
            sources[inp] = log
        else:
            run = filter_log(log, preset=filter_preset, smooth=(inp == "smoothed"))
            sources[inp] = run.log
            filter_params[inp] = run.params
    return sources, filter_params


def _row(est: str, inp: str, err: AttitudeErrors, mag: bool) -> dict[str, Any]:
    """One ``imulab evaluate`` row: estimator, input, the RMSE fields (deg) and how they were
    measured."""
    row: dict[str, Any] = {"estimator": est, "input": inp}
    for f in RMSE_FIELDS:
        row[f] = getattr(err, f)
    row.update(
        n_used=err.n_used,
        heading_aligned=err.heading_aligned,
        heading_offset_deg=err.heading_offset_deg,
        mag=mag,
    )
    return row


def evaluate_log(
    log: ImuLog,
    estimators: Sequence[str] = DEFAULT_ESTIMATORS,
    inputs: Sequence[str] = INPUTS,
    filter_preset: str = "thesis",
    align_heading: bool | None = None,
    skip_missing: bool = True,
    progress: Callable[[str], None] | None = None,
) -> Evaluation:
    """Run every estimator on every input of a log and measure it against the log's reference.

    Parameters
    ----------
    log : ImuLog
        Needs acc, gyr and q_ref (mag for 9-axis estimates; movement is used when present).
    estimators : sequence of str
        Among :data:`imulab.core.attitude.ESTIMATORS`.
    inputs : sequence of str
        Among "raw", "filtered", "smoothed".
    filter_preset : str
        The :func:`imulab.core.kalman.filter_log` preset of the filtered / smoothed inputs.
    align_heading : bool, optional
        Remove a constant heading offset before measuring. Default (None): only for 6-axis
        estimates (no magnetometer), whose heading is arbitrary.
    skip_missing : bool
        Skip (and list in ``skipped``) estimators whose optional package is missing, instead of
        raising.
    progress : callable, optional
        Called with each estimator's name before it runs (a progress bar's phases).

    Raises
    ------
    InputError
        No reference, no gyroscope, an unknown estimator or input, or a bad reference.
    """
    q_ref = _check_request(log, estimators, inputs)
    sources, filter_params = _inputs(log, inputs, filter_preset)
    rows: list[dict[str, Any]] = []
    errors: dict[tuple[str, str], AttitudeErrors] = {}
    results: dict[tuple[str, str], AttitudeResult] = {}
    skipped: dict[str, str] = {}
    for est in estimators:
        if progress is not None:
            progress(est)
        for inp in inputs:
            try:
                res = estimate_attitude(sources[inp], est, "raw")
            except MissingDependency as exc:
                if not skip_missing:
                    raise
                skipped[est] = str(exc)
                break
            params = dict(res.params)
            if inp != "raw":
                params["filter"] = {"preset": filter_preset, "params": filter_params[inp]}
            res = dataclasses.replace(res, input=inp, params=params, t=log.t)
            align = (not res.params.get("mag", False)) if align_heading is None else align_heading
            err = attitude_errors(res.q, q_ref, log.movement, align_heading=align)
            results[(est, inp)] = res
            errors[(est, inp)] = err
            rows.append(_row(est, inp, err, bool(res.params.get("mag", False))))

    per_block, block_verdicts, note = _per_block(errors)
    any_err = next(iter(errors.values()), None)
    thesis = _thesis_style(results, q_ref, any_err.used) if any_err is not None else None
    statistics: dict[str, Any] = {
        "verdicts": input_verdicts(rows),
        "per_block": per_block,
        "per_block_verdicts": block_verdicts,
        "thesis_style": thesis,
        "note": note,
        "metric": "BROAD: q_err = q_est * conj(q_ref); RMSE over samples with a valid reference"
        + (" and movement" if log.movement is not None else ""),
        "skipped": skipped,
    }
    return Evaluation(
        rows=[jsonable(r) for r in rows],
        statistics=jsonable(statistics),
        errors=errors,
        results=results,
        skipped=skipped,
        filter_params=filter_params,
    )
