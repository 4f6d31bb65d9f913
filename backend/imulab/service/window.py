"""Decimated windows of long series for plotting (MinMaxLTTB from tsdownsample).

A plot of width w pixels needs about 2 w points. ``decimate`` picks them with MinMaxLTTB
(Van Der Donckt et al. 2023: min-max preselection, then largest-triangle-three-buckets), which
keeps the spikes a plain stride would drop. For very long series, cached min/max overviews
(:class:`Overview`: the min and the max of every bucket of 64 or 1,024 samples, in time order)
are decimated instead of the raw samples whenever the window spans many buckets per output
point: they hold the same extremes, so the picture is the same, and a zoomed-out request on a
10,000,000-sample channel reads ~20,000 points instead of 10,000,000.

A dataset whose decoded log is in the store's LRU is windowed from it. Otherwise (after a
restart or an eviction) from its row groups (service/rowgroups.py): the index range from the
``t`` of at most two groups, an overview streamed a group at a time (cached with the reader),
and raw samples read only over the window when no overview level applies. The answer is the
same either way.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from tsdownsample import MinMaxLTTBDownsampler

from imulab.errors import InputError
from imulab.service.channels import ATTITUDE_CHANNELS, SENSOR_CHANNELS
from imulab.service.overview import OVERVIEW_BUCKETS, Overview
from imulab.service.rowgroups import RowGroups, Span
from imulab.service.store import DatasetArrays, RunArrays, Store

OVERVIEW_MIN_SAMPLES = 500_000
"""Series shorter than this are always decimated from the raw samples."""

_DOWNSAMPLER = MinMaxLTTBDownsampler()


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
        level = overview_level(overview, count, points)
        if level is not None:
            return from_level(level, i0, i1, points)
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


def overview_level(
    overview: Overview | None, count: int, points: int
) -> tuple[int, np.ndarray, np.ndarray, np.ndarray] | None:
    """The coarsest level of ``overview`` whose buckets still give >= 8 candidates per output
    point for a window of ``count`` samples, or None (then the raw samples are decimated)."""
    if overview is None or count <= points:
        return None
    return next((lv for lv in overview.levels if count > 4 * lv[0] * points), None)


def needs_overview(n: int, count: int, points: int) -> bool:
    """Whether a window of ``count`` of a series' ``n`` samples would use an overview level."""
    return n >= OVERVIEW_MIN_SAMPLES and any(count > 4 * b * points for b in OVERVIEW_BUCKETS)


def from_level(
    level: tuple[int, np.ndarray, np.ndarray, np.ndarray], i0: int, i1: int, points: int
) -> tuple[np.ndarray, np.ndarray]:
    """About ``points`` (t, y) pairs of samples ``i0:i1`` decimated from an overview level."""
    _, oidx, ot, oy = level
    j0, j1 = (int(j) for j in np.searchsorted(oidx, [i0, i1]))
    local = _DOWNSAMPLER.downsample(ot[j0:j1], oy[j0:j1], n_out=points)
    return ot[j0:j1][local], oy[j0:j1][local]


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
    in degrees: raw and filtered estimates from the run, the reference from the log). From the
    decoded log when the store's LRU holds it, else from the dataset's row groups
    (:meth:`Store.source`); the answer is the same.
    """
    started = time.perf_counter()
    source = store.source(dataset_id)
    run: RunArrays | None = None
    if run_id is not None:
        info = store.run(run_id)
        if info["dataset_id"] != dataset_id:
            raise InputError(f"run {run_id!r} belongs to another dataset", 400)
        run = store.run_columns(run_id)
    unknown = [c for c in channels if c not in SENSOR_CHANNELS and c not in ATTITUDE_CHANNELS]
    if unknown:
        raise InputError(
            f"unknown channel {unknown[0]!r}; expected acc_x..mag_z or roll, pitch, yaw", 400
        )
    if isinstance(source, DatasetArrays):
        out = _decoded_window(source, run, channels, t0, t1, points)
    else:
        out = _row_group_window(source, run, channels, t0, t1, points)
    out["server_ms"] = round((time.perf_counter() - started) * 1000.0, 2)
    return out


def _series_of(name: str, run: RunArrays | None) -> list[tuple[str, str | None]]:
    """The series a channel shows: (label, the run's column, or None for the dataset's own)."""
    if name in SENSOR_CHANNELS:
        return [("raw", None)] + ([("filtered", name)] if run is not None else [])
    if run is None:
        return []
    return [(label, f"{name}_{label}") for label in ("raw", "filtered", "reference")]


#: A series decimated for the plot: (t, y), each (m,).
Decimated = tuple[np.ndarray, np.ndarray]


def _answer(
    bounds: tuple[float | None, float | None],
    count: int,
    points: int,
    channels: Sequence[str],
    run: RunArrays | None,
    series: Callable[[str, str, str | None], Decimated | None],
    t_decimals: int,
) -> dict[str, Any]:
    """The answer: the first and last time of the window (None when empty), s, and every
    series of ``channels`` that ``series(name, label, run column or None)`` finds."""
    out: dict[str, Any] = {
        "t0": bounds[0], "t1": bounds[1], "samples": count, "points": points, "channels": {}
    }  # fmt: skip
    for name in channels:
        found = {}
        for label, run_column in _series_of(name, run):
            pair = series(name, label, run_column)
            if pair is not None:
                found[label] = compact(*pair, t_decimals)
        if found:
            out["channels"][name] = found
    return out


def _decoded_window(
    data: DatasetArrays,
    run: RunArrays | None,
    channels: Sequence[str],
    t0: float | None,
    t1: float | None,
    points: int,
) -> dict[str, Any]:
    """The window from a decoded log (and run): the fast path right after an upload."""
    t = data.t
    i0, i1 = time_range(t, t0, t1)
    td = time_decimals(data.log.rate)
    bounds = (float(t[i0]), float(t[i1 - 1])) if i1 > i0 else (None, None)

    def series(name: str, label: str, run_column: str | None) -> Decimated | None:
        if run_column is None:
            y, cache = data.columns.get(name), data.overviews
        else:
            assert run is not None
            y, cache = run.columns.get(run_column), run.overviews
        if y is None:
            return None
        return decimate(t, y, i0, i1, points, _overview(cache, f"{label}:{name}", t, y))

    return _answer(bounds, i1 - i0, points, channels, run, series, td)


def _row_group_window(
    groups: RowGroups,
    run: RunArrays | None,
    channels: Sequence[str],
    t0: float | None,
    t1: float | None,
    points: int,
) -> dict[str, Any]:
    """The window from the dataset's row groups: the index range from the ``t`` of two groups,
    each series from its overview (streamed once, cached) when a level applies, else from its
    samples over the window only. Holds at most a window's (or a group's) samples per series."""
    i0, i1 = groups.time_range(t0, t1)
    td = time_decimals(float(groups.meta["rate"]))
    bounds = (groups.t_at(i0), groups.t_at(i1 - 1)) if i1 > i0 else (None, None)

    def series(name: str, label: str, run_column: str | None) -> Decimated | None:
        if run_column is None and name not in groups.names:
            return None
        if run_column is not None and (run is None or run_column not in run.columns):
            return None
        return _series_window(groups, run, name, label, run_column, i0, i1, points)

    return _answer(bounds, i1 - i0, points, channels, run, series, td)


def _series_window(
    groups: RowGroups,
    run: RunArrays | None,
    name: str,
    label: str,
    run_column: str | None,
    i0: int,
    i1: int,
    points: int,
) -> tuple[np.ndarray, np.ndarray]:
    """One series decimated over samples i0:i1 of a dataset read by row groups: the dataset's
    column ``name`` (``run_column`` None) or the run's (n,) column ``run_column``."""
    if run_column is None:
        cache, columns = groups.overviews, [name]

        def y_of(span: Span) -> np.ndarray:
            return span.columns[name]
    else:
        assert run is not None
        cache, columns, values = run.overviews, [], run.columns[run_column]

        def y_of(span: Span) -> np.ndarray:
            return values[span.start : span.stop]

    count = i1 - i0
    if needs_overview(groups.n, count, points):
        ov = _streamed_overview(groups, cache, f"{label}:{name}", columns, y_of)
        level = overview_level(ov, count, points)
        if level is not None:
            return from_level(level, i0, i1, points)
    span = groups.read(i0, i1, columns)  # t and the series over the window only
    return decimate(span.t, y_of(span), 0, count, points, None)


def _streamed_overview(
    groups: RowGroups,
    cache: dict[str, Any],
    key: str,
    columns: list[str],
    y_of: Callable[[Span], np.ndarray],
) -> Overview | None:
    """The overview cached under ``key``, else built by streaming the dataset's row groups
    (``columns`` of one group held at a time, the series' values ``y_of`` each); equal to
    :meth:`Overview.build` on the whole series (None for a NaN one)."""
    with groups.lock:
        if key not in cache:
            cache[key] = Overview.stream((s.t, y_of(s)) for s in groups.chunks(columns))
        return cache[key]  # type: ignore[no-any-return]
