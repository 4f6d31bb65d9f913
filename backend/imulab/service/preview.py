"""The window preview: re-filter only the visible samples with the requested tuning, at once.

The tuning comes from :func:`imulab.core.kalman.resolve_tuning`, the same resolution the full
run's ``filter_log`` uses, with the presets' own (q, r, p0) cached per dataset
(:class:`TuningCache`); a settle margin before the window makes its samples equal those of the
full run (tests/api/test_preview.py).

A dataset whose decoded log is not in the store's LRU is previewed from its row groups: the
window's rows plus ``MAX_MARGIN`` on each side, of the sensors shown only. The presets' own
tuning is a characterization of every sample of a sensor: when the cache lacks it for the
request's (dataset, preset, sensor), computing it reads that sensor's columns (and t) whole,
once, without keeping them (:meth:`Store.sensor_log`), not the whole dataset.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from imulab.core.jsonable import float_list
from imulab.core.kalman import (
    DEFAULT_PRESET,
    BaseTuning,
    SensorTuning,
    kalman_filter,
    log_preset_base,
    resolve_tuning,
    rts_smooth,
)
from imulab.core.log import AXES, ImuLog, channel_names
from imulab.service import window as win
from imulab.service.channels import SENSOR_CHANNELS
from imulab.service.rowgroups import RowGroups
from imulab.service.runs import request_overrides
from imulab.service.store import DatasetArrays, Store


class TuningCache:
    """Per dataset, preset and sensor: the preset's own (q, r, p0) (``preset_base``).

    ``thesis_tuning`` is a pass over the samples and ``noise_model_tuning`` an Allan analysis:
    both run once per dataset, so a preview only costs the filter over the visible window.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cache: dict[tuple[str, str, str], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def base(self, key: str, sensor_log: Callable[[str], ImuLog]) -> BaseTuning:
        """``base(sensor, preset) -> (q, r, p0)`` for :func:`resolve_tuning`, cached under key;
        ``sensor_log(sensor)`` (a log holding every sample of that sensor) is called only for
        an entry not cached."""

        def lookup(sensor: str, preset: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            ck = (key, preset, sensor)
            with self._lock:
                hit = self._cache.get(ck)
            if hit is not None:
                return hit
            value = log_preset_base(sensor_log(sensor), sensor, preset)
            with self._lock:
                self._cache[ck] = value
            return value

        return lookup

    def forget(self, key: str) -> None:
        with self._lock:
            for ck in [c for c in self._cache if c[0] == key]:
                del self._cache[ck]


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


def _filter_window(
    samples: np.ndarray,
    fs: float,
    tun: SensorTuning | None,
    i0: int,
    i1: int,
    smooth: bool,
) -> tuple[int, np.ndarray, dict[str, Any]]:
    """One sensor's (n, 3) samples filtered over [i0, i1) from a settle margin before it.

    Returns the first sample filtered (s0 <= i0), the filtered rows s0 .. i1 - 1 and the
    sensor's JSON entry (its q, r, steady state and margin; ``enabled`` False: raw rows).
    """
    if tun is None or i1 <= i0:
        return i0, samples[i0:i1], {"enabled": False}
    m = _margin(np.asarray(tun.k_ss))
    s0 = max(0, i0 - m)
    s1 = min(samples.shape[0], i1 + m) if smooth else i1
    y = np.ascontiguousarray(samples[s0:s1])
    fn = rts_smooth if smooth else kalman_filter
    res = fn(y, fs, tun.q, tun.r, x0=y[0].copy(), p0=np.asarray(tun.k_ss) * tun.r)
    info = {
        "enabled": True,
        "q": tun.q.tolist(),
        "r": tun.r.tolist(),
        "k_ss": float_list(tun.k_ss),
        "cutoff_hz": float_list(tun.cutoff_hz),
        "lag_samples": float_list(tun.lag_samples),
        "margin_samples": int(i0 - s0),
    }
    return s0, np.asarray(res.x)[: i1 - s0], info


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
    equal those of the full run with the same tuning. The samples come from the decoded log
    when the store's LRU holds it, else from the dataset's row groups (:meth:`Store.source`):
    the same filtered values either way.
    """

    started = time.perf_counter()
    source = store.source(dataset_id)
    channels = [c for c in (request.get("channels") or []) if c in SENSOR_CHANNELS]
    if isinstance(source, DatasetArrays):
        log = source.log
        i0, i1 = win.time_range(source.t, request.get("t0"), request.get("t1"))
    else:
        log, i0, i1 = _rows_around(source, request, channels)
    base = tunings.base(dataset_id, lambda sensor: store.sensor_log(dataset_id, sensor))
    out = _filtered_window(log, i0, i1, request, channels, base)
    out["server_ms"] = round((time.perf_counter() - started) * 1000.0, 2)
    return out


def _rows_around(
    groups: RowGroups, request: dict[str, Any], channels: list[str]
) -> tuple[ImuLog, int, int]:
    """The rows of the visible window [t0, t1] and ``MAX_MARGIN`` (the most a settle margin
    takes) on each side, of the sensors whose channels are asked for, as a log; and the
    window's half-open row range in it."""
    sensors = [s for s in groups.meta["sensors"] if any(c.startswith(f"{s}_") for c in channels)]
    i0, i1, span = groups.read_time(
        request.get("t0"), request.get("t1"), channel_names(tuple(sensors)), margin=MAX_MARGIN
    )
    log = ImuLog.from_columns({"t": span.t, **span.columns}, float(groups.meta["rate"]))
    return log, i0 - span.start, i1 - span.start


def _filtered_window(
    log: ImuLog,
    i0: int,
    i1: int,
    request: dict[str, Any],
    channels: list[str],
    base: BaseTuning,
) -> dict[str, Any]:
    """The preview's answer over rows i0:i1 of ``log`` (the whole log, or the rows read around
    the window: rows before i0 and after i1 serve as the filter's settle margin)."""
    t = log.t
    points = int(request.get("points") or 2000)
    preset = request.get("preset") or DEFAULT_PRESET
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
    tunings_now = resolve_tuning(
        log,
        preset,
        request_overrides(request),
        request.get("cutoff_hz"),
        sensors=tuple(wanted),
        base=base,
    )
    for sensor in wanted:
        samples = log.sensor(sensor)
        if samples is None:
            continue
        s0, seg, info = _filter_window(samples, log.rate, tunings_now[sensor], i0, i1, smooth)
        out["sensors"][sensor] = info
        tt = t[s0:i1]
        for i, axis in enumerate(AXES):
            name = f"{sensor}_{axis}"
            if name not in channels:
                continue
            yy = np.ascontiguousarray(seg[:, i])
            ts, ys = win.decimate(tt, yy, i0 - s0, i1 - s0, points, None)
            out["channels"][name] = {"filtered": win.compact(ts, ys, td)}
    return out
