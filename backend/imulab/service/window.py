"""Decimated windows of long series for plotting (MinMaxLTTB from tsdownsample).

A plot of width w pixels needs about 2 w points. ``decimate`` picks them with MinMaxLTTB
(Van Der Donckt et al. 2023: min-max preselection, then largest-triangle-three-buckets), which
keeps the spikes a plain stride would drop. For very long series, cached min/max overviews
(:class:`Overview`: the min and the max of every bucket of 64 or 1,024 samples, in time order)
are decimated instead of the raw samples whenever the window spans many buckets per output
point: they hold the same extremes, so the picture is the same, and a zoomed-out request on a
10,000,000-sample channel reads ~20,000 points instead of 10,000,000.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from tsdownsample import MinMaxLTTBDownsampler

from imulab.errors import InputError
from imulab.service.channels import ATTITUDE_CHANNELS, SENSOR_CHANNELS
from imulab.service.store import DatasetArrays, RunArrays, Store

OVERVIEW_BUCKETS = (1024, 64)
"""Samples per bucket of the min/max overview levels, coarsest first (2 points per bucket)."""

OVERVIEW_MIN_SAMPLES = 500_000
"""Series shorter than this are always decimated from the raw samples."""

_DOWNSAMPLER = MinMaxLTTBDownsampler()


@dataclass(frozen=True)
class Overview:
    """Min/max overview levels of one series: (bucket, indices, t, y) per level, coarsest first."""

    levels: tuple[tuple[int, np.ndarray, np.ndarray, np.ndarray], ...]

    @classmethod
    def build(cls, t: np.ndarray, y: np.ndarray) -> Overview:
        levels = []
        for bucket in OVERVIEW_BUCKETS:
            idx = overview_indices(y, bucket)
            levels.append((bucket, idx, np.ascontiguousarray(t[idx]), np.ascontiguousarray(y[idx])))
        return cls(tuple(levels))


def overview_indices(y: np.ndarray, bucket: int) -> np.ndarray:
    """Indices of the min and the max of every ``bucket`` consecutive samples, ascending.

    Parameters
    ----------
    y : (n,) float64 series (NaN-free).
    bucket : samples per bucket.

    Returns
    -------
    (m,) int64 indices into ``y``, sorted, unique, first and last sample included.
    """
    n = y.shape[0]
    full = (n // bucket) * bucket
    blocks = y[:full].reshape(-1, bucket)
    base = np.arange(blocks.shape[0], dtype=np.int64) * bucket
    parts = [base + blocks.argmin(axis=1), base + blocks.argmax(axis=1), np.array([0, n - 1])]
    if full < n:
        tail = y[full:]
        parts.append(np.array([full + int(tail.argmin()), full + int(tail.argmax())]))
    return np.unique(np.concatenate(parts))


def decimate(
    t: np.ndarray, y: np.ndarray, i0: int, i1: int, points: int, overview: Overview | None
) -> tuple[np.ndarray, np.ndarray]:
    """About ``points`` (t, y) pairs representing samples ``i0:i1`` of a series.

    Parameters
    ----------
    t : (n,) seconds, increasing.  y : (n,) values.
    i0, i1 : the half-open sample range of the window.
    points : wanted number of output points (>= 4).
    overview : the series' :class:`Overview`, or None.

    Returns
    -------
    (t_out, y_out), each (m,) with m <= max(points, i1 - i0); NaN samples are dropped.
    """
    count = i1 - i0
    if count <= 0:
        return t[:0], y[:0]
    if count <= points:
        idx = np.arange(i0, i1)
    else:
        level = None
        if overview is not None:
            # a level whose buckets still give >= 8 candidates per output point
            level = next((lv for lv in overview.levels if count > 4 * lv[0] * points), None)
        if level is not None:
            _, oidx, ot, oy = level
            j0, j1 = (int(j) for j in np.searchsorted(oidx, [i0, i1]))
            local = _DOWNSAMPLER.downsample(ot[j0:j1], oy[j0:j1], n_out=points)
            return ot[j0:j1][local], oy[j0:j1][local]
        else:
            ts, ys = t[i0:i1], np.ascontiguousarray(y[i0:i1])  # a column may be a strided view
            if np.isnan(ys).any():
                keep = np.flatnonzero(~np.isnan(ys))
                if keep.shape[0] <= points:
                    idx = i0 + keep
                else:
                    local = _DOWNSAMPLER.downsample(
                        np.ascontiguousarray(ts[keep]), np.ascontiguousarray(ys[keep]), n_out=points
                    )
                    idx = i0 + keep[local.astype(np.int64)]
            else:
                local = _DOWNSAMPLER.downsample(ts, ys, n_out=points)
                idx = i0 + local.astype(np.int64)
    yo = y[idx]
    good = ~np.isnan(yo)
    return t[idx][good], yo[good]


def time_range(t: np.ndarray, t0: float | None, t1: float | None) -> tuple[int, int]:
    """The half-open index range of samples with t0 <= t <= t1 (the whole series when None)."""
    i0 = 0 if t0 is None else int(np.searchsorted(t, t0, side="left"))
    i1 = t.shape[0] if t1 is None else int(np.searchsorted(t, t1, side="right"))
    return i0, max(i0, i1)


def _digits(y: np.ndarray) -> int:
    """Decimals keeping ~6 significant digits of the series' largest magnitude."""
    if y.size == 0:
        return 6
    peak = float(np.nanmax(np.abs(y))) if np.isfinite(y).any() else 0.0
    if peak == 0.0 or not math.isfinite(peak):
        return 6
    return int(min(12, max(0, 5 - math.floor(math.log10(peak)))))


def compact(t: np.ndarray, y: np.ndarray, t_decimals: int) -> dict[str, Any]:
    """A series as short JSON lists: times rounded to ``t_decimals``, values to ~6 digits."""
    return {
        "t": np.round(t, t_decimals).tolist(),
        "y": np.round(y, _digits(y)).tolist(),
    }


def time_decimals(rate: float) -> int:
    """Decimals that resolve one sample period (plus one) at ``rate`` Hz."""
    return int(min(9, max(3, math.ceil(math.log10(max(rate, 1.0))) + 2)))


# --------------------------------------------------------------------------- the endpoint
def _overview(
    cache: dict[str, Overview | None], key: str, t: np.ndarray, y: np.ndarray
) -> Overview | None:
    """The cached min/max overview of a long, NaN-free channel (None for short or NaN ones)."""
    if y.shape[0] < OVERVIEW_MIN_SAMPLES:
        return None
    if key not in cache:
        cache[key] = None if np.isnan(y).any() else Overview.build(t, y)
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
    i0, i1 = time_range(t, t0, t1)
    td = time_decimals(data.log.rate)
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
            ts, ys = decimate(t, y, i0, i1, points, ov)
            series[label] = compact(ts, ys, td)
        if series:
            out["channels"][name] = series
    out["server_ms"] = round((time.perf_counter() - started) * 1000.0, 2)
    return out
