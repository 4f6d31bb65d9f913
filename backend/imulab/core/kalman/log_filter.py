"""``filter_log``: the random-walk Kalman filter over every sensor triad of an ImuLog."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from imulab.core.jsonable import float_list
from imulab.core.kalman.checks import ProgressCallback, _check_fs, _samples_2d
from imulab.core.kalman.filters import kalman_filter, rts_smooth
from imulab.core.kalman.presets import PRESETS, resolve_tuning, sensor_preset
from imulab.core.log import ImuLog
from imulab.errors import InputError


@dataclass(frozen=True)
class FilterRun:
    """The result of :func:`filter_log`.

    Attributes:
        log: the filtered log (same t, q_ref, movement; unfiltered sensors unchanged).
        params: {sensor: {"preset", "enabled", "model", "smoothed", "q", "r", "p0", "k_ss",
            "cutoff_hz", "lag_samples"}}, JSON-serialisable (lists of k floats, None where a value
            does not apply or is infinite).
    """

    log: ImuLog
    params: dict[str, dict[str, Any]]


def filter_log(
    log: ImuLog,
    preset: str = "thesis",
    cutoff_hz: float | None = None,
    smooth: bool = False,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    progress: ProgressCallback | None = None,
) -> FilterRun:
    """Filter every sensor triad of a log with the random-walk Kalman filter.

    Parameters
    ----------
    log : ImuLog
    preset : "thesis", "noise-model" or "none"
        "thesis": :func:`thesis_tuning`; "noise-model": :func:`noise_model_tuning`; "none":
        only sensors whose overrides give r (and q or cutoff_hz) are filtered.
    cutoff_hz : float, optional
        -3 dB frequency, Hz, for every sensor: sets q = lambda(cutoff) r on top of the preset's r
        (for "noise-model" it is the preset's own cutoff).
    smooth : bool
        Run the RTS smoother (zero lag) instead of the forward filter only.
    overrides : {sensor: {"preset": str, "q": float | [k], "r": float | [k], "cutoff_hz": float,
        "enabled": bool}}, optional
        Per-sensor changes applied after the preset ("q" and "cutoff_hz" exclude each other);
        the tuning is :func:`imulab.core.kalman.presets.resolve_tuning`'s.
    progress : callable, optional
        Fraction done over all sensors; returning False raises :class:`Cancelled`.

    Returns
    -------
    FilterRun
    """
    if not isinstance(log, ImuLog):
        raise InputError(f"log: expected an ImuLog, got {type(log).__name__}")
    if preset not in PRESETS:
        raise InputError(f"preset: expected one of {PRESETS}, got {preset!r}")
    fs = _check_fs(log.rate)
    present = log.sensors()
    if not present:
        raise InputError("log: no acc, gyr or mag samples to filter")
    overrides = dict(overrides or {})
    tunings = resolve_tuning(log, preset, overrides, cutoff_hz)
    params: dict[str, dict[str, Any]] = {}
    replaced: dict[str, Any] = {}
    run = rts_smooth if smooth else kalman_filter
    for idx, sensor in enumerate(present):
        tun = tunings[sensor]
        entry: dict[str, Any] = {
            "preset": sensor_preset(preset, overrides.get(sensor)),
            "enabled": tun is not None,
            "model": "random-walk",
            "smoothed": bool(smooth and tun is not None),
        }
        params[sensor] = entry
        if tun is None:
            entry.update(dict.fromkeys(("q", "r", "p0", "k_ss", "cutoff_hz", "lag_samples")))
            continue
        span = (idx / len(present), (idx + 1) / len(present))

        def sub(fraction: float, span: tuple[float, float] = span) -> Any:
            return progress(span[0] + (span[1] - span[0]) * fraction) if progress else None

        samples = _samples_2d(log.sensor(sensor), name=sensor)
        result = run(samples, fs, tun.q, tun.r, p0=tun.p0, progress=sub if progress else None)
        replaced[sensor] = result.x
        entry.update(
            q=float_list(tun.q),
            r=float_list(tun.r),
            p0=float_list(tun.p0),
            k_ss=float_list(result.k_ss),
            cutoff_hz=float_list(result.cutoff_hz),
            lag_samples=float_list(result.lag_samples),
        )
    return FilterRun(log=dataclasses.replace(log, **replaced), params=params)
