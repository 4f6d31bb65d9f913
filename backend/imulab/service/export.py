"""The CSV export of a run: the filtered log over a range, attitude columns, header comments."""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.service import window as win
from imulab.service.channels import ATTITUDE_CHANNELS, SENSOR_CHANNELS
from imulab.service.store import Store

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
    # the run's filtered channels where it has them, the raw ones (and t, q, movement) elsewhere
    merged = {**log.to_columns(), **{c: cols[c] for c in SENSOR_CHANNELS if c in cols}}
    merged = {c: v[sl] for c, v in merged.items()}
    # absolute time (the log's own t, so a range lines up with the full export), rounded to 1 ns
    # so that 11.06 prints as 11.06 and not as its float-sum neighbour 11.060000000000002
    merged["t"] = np.round(merged["t"], 9)
    flog = ImuLog.from_columns(
        merged,
        log.rate,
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
            f"range: samples {i0}..{i1 - 1} (t = {t_a:.6f} .. {t_b:.6f} s, the log's own time)"
        )
    return flog, extra, comments
