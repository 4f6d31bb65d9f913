"""Static figures for reports and papers, drawn without a browser (matplotlib, Agg backend).

The Allan figure is drawn from the same summary the dashboard plots
(:func:`imulab.service.allan.allan_summary`): per sensor a log-log panel with, per axis, the
overlapping Allan deviation with markers, its 68 % confidence band, and the fitted noise terms
(white noise dashed, bias instability dotted, random walk dash-dotted) in the axis's colour, as on
the page. The attitude figure draws roll, pitch and yaw over time, estimate against reference,
with a break (not a vertical wall) where an angle wraps between +180 and -180 degrees.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: never open a window or need a display

import matplotlib.pyplot as plt  # noqa: E402 - after the backend is chosen
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from imulab.errors import InputError  # noqa: E402

#: Per-axis colours (x, y, z), the page's AXIS_COLORS.
AXIS_COLORS = ("#d62728", "#2ca02c", "#1f77b4")
SENSOR_LABEL = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}
#: Fitted terms drawn, with their label and line style (the page's dash styles).
TERM_STYLES = (
    ("white", "white noise (slope -1/2)", (0, (5, 3))),
    ("bias_instability", "bias instability (flat)", (0, (1, 2))),
    ("random_walk", "random walk (slope +1/2)", (0, (5, 2, 1, 2))),
)
#: File types a figure can be written as.
FORMATS = (".png", ".svg", ".pdf")
_AXES = ("x", "y", "z")


def _values(seq: Sequence[float | None] | None) -> np.ndarray:
    """A JSON list with None for missing values as a float array with NaN."""
    if seq is None:
        return np.array([], dtype=float)
    return np.array([np.nan if v is None else v for v in seq], dtype=float)


def allan_figure(summary: Mapping[str, Any], title: str | None = None) -> Figure:
    """The Allan deviation figure of ``summary`` (the dashboard's ``/allan`` answer).

    Parameters
    ----------
    summary : {"sensors": {sensor: {"unit", "tau" (s), "adev", "lo", "hi" (per axis lists, in
        the sensor's unit), "model" ({term: per axis list or None})}}}.
    title : figure title (e.g. the file name), or None.

    Returns
    -------
    matplotlib Figure with one log-log Axes per sensor; each Axes' lines carry a ``gid`` of
    ``"adev-<axis>"`` or ``"<term>-<axis>"`` so callers (and tests) can find them.
    """
    sensors = list(summary["sensors"])
    if not sensors:
        raise InputError("plot: the log has no sensor to draw")
    fig, axes = plt.subplots(1, len(sensors), figsize=(5.2 * len(sensors), 4.2), squeeze=False)
    for ax, sensor in zip(axes[0], sensors, strict=True):
        _allan_panel(ax, sensor, summary["sensors"][sensor])
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 7), fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.08, 1, 0.97))
    return fig


def _allan_panel(ax: Any, sensor: str, s: Mapping[str, Any]) -> None:
    tau = _values(s["tau"])
    for i, axis in enumerate(_AXES[: len(s["adev"])]):
        color = AXIS_COLORS[i]
        lo, hi = _values(s["lo"][i]), _values(s["hi"][i])
        ax.fill_between(tau, lo, hi, color=color, alpha=0.15, linewidth=0,
                        label="68 % band" if i == 0 else None)  # fmt: skip
        (line,) = ax.plot(tau, _values(s["adev"][i]), color=color, marker="o", markersize=3,
                          linewidth=1.8, label=axis)  # fmt: skip
        line.set_gid(f"adev-{axis}")
        for term, label, dash in TERM_STYLES:
            curves = s.get("model", {}).get(term)
            curve = curves[i] if curves else None
            if curve is None:
                continue
            (fit,) = ax.plot(tau, _values(curve), color=color, linestyle=dash, linewidth=1,
                             alpha=0.85, label=label if i == 0 else None)  # fmt: skip
            fit.set_gid(f"{term}-{axis}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("τ (s)")
    ax.set_ylabel(f"σ(τ) {s['unit']}")
    ax.set_title(SENSOR_LABEL.get(sensor, sensor), fontsize=10, fontweight="bold")
    ax.grid(True, which="both", alpha=0.25)


def break_at_wraps(t: np.ndarray, angles_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(t, angles_deg)`` ((n,) s, (n,) degrees) with a NaN point inserted after every step
    above 180 degrees, so a line plot breaks at a wrap instead of drawing a wall."""
    wraps = np.flatnonzero(np.abs(np.diff(angles_deg)) > 180.0) + 1
    return np.insert(t.astype(float), wraps, np.nan), np.insert(angles_deg, wraps, np.nan)


def attitude_figure(
    t: np.ndarray,
    series: Mapping[str, np.ndarray],
    title: str | None = None,
) -> Figure:
    """Roll, pitch and yaw over time for each named series.

    Parameters
    ----------
    t : (n,) seconds.
    series : name -> (n, 3) roll, pitch, yaw in degrees (ZYX), e.g. {"imulab (raw)": ...,
        "reference": ...}; the reference, when present, is drawn in black.
    title : figure title, or None.

    Returns
    -------
    Figure with three stacked Axes (roll, pitch, yaw); each line's ``gid`` is
    ``"<name>-<angle>"``, its data broken (NaN) at wraps.
    """
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.4), sharex=True)
    colors = iter(("#7b3294", "#e66101", "#008837", "#5e3c99"))
    for name, euler in series.items():
        color = "black" if name == "reference" else next(colors)
        for k, (ax, angle) in enumerate(zip(axes, ("roll", "pitch", "yaw"), strict=True)):
            tt, yy = break_at_wraps(np.asarray(t), np.asarray(euler)[:, k])
            (line,) = ax.plot(tt, yy, color=color, linewidth=1.0 if name == "reference" else 1.4,
                              label=name if k == 0 else None)  # fmt: skip
            line.set_gid(f"{name}-{angle}")
            ax.set_ylabel(f"{angle} (°)")
            ax.set_ylim(-185, 185)
            ax.grid(True, alpha=0.25)
    axes[-1].set_xlabel("t (s)")
    axes[0].legend(loc="upper right", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as PNG (150 dpi), SVG or PDF by the file's suffix; InputError otherwise."""
    out = Path(path)
    if out.suffix.lower() not in FORMATS:
        raise InputError(f"--plot: {out.name}: use a .png, .svg or .pdf file name")
    try:
        fig.savefig(out, dpi=150)
    except OSError as exc:
        raise InputError(f"--plot: cannot write {out}: {exc.strerror}") from None
    finally:
        plt.close(fig)
    return out
