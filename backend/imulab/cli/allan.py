"""``imulab allan FILE``: overlapping Allan deviation and IEEE noise terms of a static log.

For each sensor (accelerometer, gyroscope, magnetometer: a held one on its own updates) and
axis: the ADEV table with its 68.3 % bounds, then the fitted noise terms in continuous units
(densities, as Kalibr wants them), in discrete per-sample units, and for gyros in deg/sqrt(h)
and deg/h. ``--json`` prints one object;
``--kalibr OUT.yaml`` writes a Kalibr imu.yaml.

A long Parquet log in imulab's layout (acc_x .. gyr_z in SI units, checked by the loader on its
first rows) is streamed through the C core column by column, so a log larger than memory works;
any other log is read by the loader, as its CSV would be (:mod:`imulab.cli.allan_parquet`). Long
runs show a progress bar on stderr (:mod:`imulab.cli.progress`: off with --quiet, --json, or
when stderr is not a tty).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from imulab.cli.allan_parquet import (  # noqa: F401  (open_parquet: the stream's reading)
    AXES,
    SENSOR_UNITS,
    ParquetLog,
    check_time,
    is_parquet,
    open_parquet,
    stream_plan,
    stream_sensor,
)
from imulab.cli.loadopts import add_load_options, load_log, mapping_from_args
from imulab.cli.progress import Phases, add_progress_option, wanted
from imulab.core.allan import AllanResult, allan_deviation
from imulab.core.jsonable import finite_or_none
from imulab.core.kalibr import kalibr_yaml
from imulab.core.noise import arw_deg_per_sqrt_h, bias_deg_per_h, fit_noise
from imulab.core.noise_floor import motion_note
from imulab.errors import InputError

#: Units of every noise field per sensor (continuous densities, discrete per-sample values).
UNITS = {
    "gyr": {"quantization": "rad", "white": "rad/s/sqrt(Hz)", "white_discrete": "rad/s",
            "bias_instability": "rad/s", "random_walk": "rad/s^2/sqrt(Hz)",
            "random_walk_discrete": "rad/s per sample", "rate_ramp": "rad/s^2"},
    "acc": {"quantization": "m/s", "white": "m/s^2/sqrt(Hz)", "white_discrete": "m/s^2",
            "bias_instability": "m/s^2", "random_walk": "m/s^3/sqrt(Hz)",
            "random_walk_discrete": "m/s^2 per sample", "rate_ramp": "m/s^3"},
    "mag": {"quantization": "uT s", "white": "uT/sqrt(Hz)", "white_discrete": "uT",
            "bias_instability": "uT", "random_walk": "uT/s/sqrt(Hz)",
            "random_walk_discrete": "uT per sample", "rate_ramp": "uT/s"},
}  # fmt: skip
#: Sensors analysed (the streamed ones, and the magnetometer from the loader), with the unit
#: of their samples (a magnetometer of unknown unit: as the source wrote it).
ANALYSED_UNITS = {**SENSOR_UNITS, "mag": "uT"}
SOURCE_UNIT = "source unit"
_ROWS = (
    ("quantization Q", "quantization"),
    ("white N (density)", "white"),
    ("white N discrete", "white_discrete"),
    ("bias instability B", "bias_instability"),
    ("random walk K (density)", "random_walk"),
    ("random walk K discrete", "random_walk_discrete"),
    ("rate ramp R", "rate_ramp"),
)


def register(sub: Any) -> None:
    """Add the ``allan`` sub-command."""
    p = sub.add_parser(
        "allan",
        help="overlapping Allan deviation and IEEE noise terms of a static log",
        description="Overlapping Allan deviation (68.3 % chi-squared bounds, Greenhall-Riley "
        "edf) of the accelerometer, gyroscope and magnetometer of a static log, and the five "
        "IEEE noise terms fitted to it (quantization, white noise N, bias instability B, rate "
        "random walk K, rate ramp R) in continuous and discrete units.",
    )
    p.add_argument(
        "file", help="IMU log (CSV or CSV.gz, see `imulab.io.loader`; or Parquet, streamed)"
    )
    add_load_options(p)
    p.add_argument(
        "--taus",
        default="octave",
        help="octave (default), decade, dense, all (logs up to 1e6 samples), or "
        "comma-separated averaging times in s",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_progress_option(p)
    p.add_argument("--kalibr", metavar="OUT.yaml", help="write a Kalibr imu.yaml here")
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="write the Allan figure (the dashboard's curves, bands and fitted terms) as .png, "
        ".svg or .pdf",
    )
    p.set_defaults(func=run)


def parse_taus(text: str) -> str | np.ndarray:
    """'octave' | 'decade' | 'dense' or an array of seconds from '0.1,1,10'."""
    key = text.strip().lower()
    if key in ("octave", "decade", "dense", "all"):
        return key
    try:
        values = np.array([float(v) for v in text.split(",") if v.strip()], dtype=np.float64)
    except ValueError:
        raise InputError(
            f"--taus: expected octave, decade, dense, all or comma-separated seconds, got {text!r}"
        ) from None
    if values.size == 0:
        raise InputError("--taus: no averaging times given")
    return values


def _per_axis(value: Any, k: int) -> list[float | None]:
    vals = value if isinstance(value, tuple) else (value,)
    return [finite_or_none(v) for v in vals][:k]


#: The noise terms fitted to the ADEV, then their discrete forms.
FITTED = ("quantization", "white", "bias_instability", "random_walk", "rate_ramp")
NOISE_TERMS = (*FITTED, "white_discrete", "random_walk_discrete")
#: Fewest taus the noise fit takes (:func:`imulab.core.noise.fit_noise`); with fewer (--taus
#: with one or two values) the ADEV is reported without noise terms.
MIN_FIT_TAUS = 3


def _noise_entry(name: str, params: Any, k: int) -> dict[str, Any]:
    """The JSON-ready noise terms of k axes from ``params`` (NoiseParameters), or all None
    when it is None; for a gyro also ARW in deg/sqrt(h) and B in deg/h."""
    noise: dict[str, Any] = {
        t: _per_axis(getattr(params, t), k) if params else [None] * k for t in NOISE_TERMS
    }
    if name == "gyr" and params is not None:
        noise["arw_deg_sqrt_h"] = _per_axis(arw_deg_per_sqrt_h(params.white), k)
        noise["bias_deg_h"] = _per_axis(bias_deg_per_h(params.bias_instability), k)
    elif name == "gyr":
        noise["arw_deg_sqrt_h"] = noise["bias_deg_h"] = [None] * k
    noise["reasons"] = {t: list(r) for t, r in params.reasons.items()} if params else {}
    noise["relative_error"] = (
        {t: list(r) for t, r in params.relative_error.items()} if params else {}
    )
    return noise


def sensor_entry(
    name: str, result: AllanResult, motion: str | None, unit: str | None = None
) -> dict[str, Any]:
    """The JSON-ready entry of one sensor: ADEV table, noise fit, notes (and ``_params``);
    ``unit`` of its samples (default: its SI unit, ANALYSED_UNITS)."""
    k = result.n_axes
    params = fit_noise(result) if result.tau.size >= MIN_FIT_TAUS else None
    noise = _noise_entry(name, params, k)
    unfitted = []
    if params is None:
        many = f"{result.tau.size} tau{'s' if result.tau.size != 1 else ''}"
        unfitted = [f"noise terms not fitted: {many} (the fit needs at least {MIN_FIT_TAUS})"]
    adev2 = result.adev[:, None] if result.adev.ndim == 1 else result.adev

    def axes(a: np.ndarray) -> list[list[Any]]:
        return (a[:, None] if a.ndim == 1 else a).T.tolist()

    return {
        "unit": unit or ANALYSED_UNITS[name],
        "tau": result.tau.tolist(),
        "adev": adev2.T.tolist(),
        "lo": axes(result.lo),
        "hi": axes(result.hi),
        "n_terms": result.n_terms.tolist(),
        "edf": axes(result.edf),
        "alpha": axes(result.alpha),
        "noise": noise,
        "fitted": params is not None,
        "notes": [n for n in (motion,) if n]
        + list(result.notes)
        + (list(params.notes) if params is not None else unfitted),
        "_params": params,
    }


def rounding_note(taus: str | np.ndarray, result: AllanResult) -> str | None:
    """A note naming the asked averaging times ``taus`` (s, when an array) that the grid moved
    to whole samples (m = round(tau fs)), or None when every one is in ``result.tau``."""
    if isinstance(taus, str):
        return None
    moved = []
    for tau in np.unique(taus):
        near = result.tau[np.argmin(np.abs(result.tau - tau))]
        if abs(near - tau) > 1e-9 * tau:
            moved.append(f"{tau:g} -> {near:g} s")
    if not moved:
        return None
    shown = ", ".join(moved[:4]) + (", ..." if len(moved) > 4 else "")
    return (
        f"averaging times rounded to whole samples at {result.fs:g} Hz (taus that meet are "
        f"shown once): {shown}"
    )


def analyse(log: Any, taus: str | np.ndarray, phases: Phases | None = None) -> dict[str, Any]:
    """Allan deviation and noise fit of every sensor of ``log``; plain-Python JSON-ready dict.
    ``phases`` (optional) is advanced once per sensor."""
    sensors: dict[str, Any] = {}
    for name in ANALYSED_UNITS:
        if phases is not None:
            phases.step(f"Allan {name}")
        samples, rate = log.own_samples(name)  # a held channel: its own updates and rate
        if samples is None:
            continue
        result = allan_deviation(samples, rate, taus=taus)
        unit = SOURCE_UNIT if name == "mag" and log.units.get("mag") == "unknown" else None
        sensors[name] = sensor_entry(name, result, motion_note(samples), unit)
        sensors[name]["notes"] += [n for n in (rounding_note(taus, result),) if n]
    if not sensors:
        raise InputError("allan: the log has no accelerometer, gyroscope or magnetometer columns")
    return sensors


# --- Parquet, streamed (imulab.cli.allan_parquet) ---------------------------------------------


def analyse_parquet(log: ParquetLog, taus: str | np.ndarray, show_progress: bool) -> dict[str, Any]:
    """:func:`analyse` of a streamed Parquet log, column by column in bounded memory (its t
    checked first); with ``show_progress``, a bar per sensor counting the samples of both
    passes."""
    if log.has_time:
        check_time(log.path)
    sensors: dict[str, Any] = {}
    for name in log.columns:
        with Phases(f"allan {name}", 1, show_progress, unit="sample") as bar:
            result = stream_sensor(log, name, taus, progress=bar.counter("passes"))
        sensors[name] = sensor_entry(name, result, None)
        sensors[name]["notes"] += [n for n in (rounding_note(taus, result),) if n]
    return sensors


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.4e}"


def _print_sensor(name: str, s: dict[str, Any]) -> None:
    unit = s["unit"]
    k = len(s["adev"])
    axes = AXES[:k]
    print(f"\n== {name} [{unit}] overlapping Allan deviation (68.3 % bounds) ==")
    head = f"{'tau [s]':>11} {'terms':>9}" + "".join(
        f"  {a + ' adev':>10} {'[lo, hi]':>23}" for a in axes
    )
    print(head)
    for i, tau in enumerate(s["tau"]):
        row = f"{tau:>11.4g} {s['n_terms'][i]:>9d}"
        for c in range(k):
            row += f"  {s['adev'][c][i]:>10.4e} [{s['lo'][c][i]:.4e}, {s['hi'][c][i]:.4e}]"
        print(row)
    n = s["noise"]
    rows = [(label, UNITS[name][key].replace("uT", unit), key) for label, key in _ROWS]
    if name == "gyr":
        rows.insert(3, ("white N (ARW)", "deg/sqrt(h)", "arw_deg_sqrt_h"))
        rows.insert(5, ("bias instability B", "deg/h", "bias_deg_h"))
    if not s["fitted"]:  # too few taus: the ADEV alone (the notes say why)
        for note in s["notes"]:
            print(f"  note: {note}")
        return
    print(f"\n-- {name} noise terms (IEEE Std 952; '-' = not identified, see below) --")
    print(f"{'term':<24} {'unit':<18}" + "".join(f" {a:>11}" for a in axes))
    for label, u, key in rows:
        print(f"{label:<24} {u:<18}" + "".join(f" {_fmt(v):>11}" for v in n[key]))
    print(f"{'1-sigma uncertainty':<24} {'%':<18}")
    for term, rel in n["relative_error"].items():
        if any(r is not None for r in rel):
            cells = "".join(f" {'-' if r is None else f'{100 * r:.2g}':>11}" for r in rel)
            print(f"  {term:<41}" + cells)
    for term, reasons in n["reasons"].items():
        for c, r in enumerate(reasons):
            if r:
                print(f"  {term} {axes[c]}: {r}")
    for note in s["notes"]:
        print(f"  note: {note}")


def plot_allan(log: Any, taus: str | np.ndarray, path: str, title: str) -> None:
    """Write the dashboard's Allan figure of ``log`` to ``path`` (.png, .svg or .pdf)."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.service.allan import allan_summary
    from imulab.viz.figures import allan_figure, save_figure

    save_figure(allan_figure(allan_summary(log, taus), title=title), path)


def _stream_plan(args: argparse.Namespace) -> ParquetLog | None:
    """The streamed reading of a Parquet log (:func:`~imulab.cli.allan_parquet.stream_plan`:
    imulab's SI layout, checked by the loader on its first rows), or None for the loader's
    reading: any other file, a mapping or unit option (``--rate`` is the stream's own), a plot.
    """
    options = {k: v for k, v in (mapping_from_args(args) or {}).items() if k != "rate"}
    if not is_parquet(args.file) or args.plot or options:
        return None
    return stream_plan(args.file, float(args.rate) if args.rate else None)


def run(args: argparse.Namespace) -> int:
    """Load the log, print the tables (or JSON), write the Kalibr file when asked."""
    taus = parse_taus(args.taus)
    log: Any = _stream_plan(args)
    if log is not None:
        for w in log.warnings:
            print(f"imulab allan: warning: {w}", file=sys.stderr)
        sensors = analyse_parquet(log, taus, wanted(args))
    else:
        with Phases("allan", 1 + len(ANALYSED_UNITS), wanted(args)) as phases:
            phases.step("load")
            log = load_log(args, "allan")
            sensors = analyse(log, taus, phases)
    if args.kalibr:
        if "acc" not in sensors or "gyr" not in sensors:
            raise InputError("--kalibr: needs both accelerometer and gyroscope columns")
        if sensors["acc"]["_params"] is None or sensors["gyr"]["_params"] is None:
            raise InputError(
                f"--kalibr: needs the noise terms, which need at least {MIN_FIT_TAUS} taus"
            )
        topic = log.mapping.get("rostopic", "/imu0")  # a bag's IMU topic
        text = kalibr_yaml(sensors["acc"]["_params"], sensors["gyr"]["_params"], log.rate, topic)
        try:
            Path(args.kalibr).write_text(text)
        except OSError as exc:
            raise InputError(f"--kalibr: cannot write {args.kalibr}: {exc.strerror}") from None
    for s in sensors.values():
        del s["_params"]
    if args.plot:
        plot_allan(log, taus, args.plot, title=Path(args.file).name)
    if args.json:
        out = {
            "file": str(args.file),
            "rate": log.rate,
            "n": log.n,
            "duration": log.duration,
            "warnings": list(log.warnings),
            "sensors": sensors,
        }
        if args.kalibr:
            out["kalibr"] = str(args.kalibr)
        if args.plot:
            out["plot"] = str(args.plot)
        print(json.dumps(out))
        return 0
    print(f"{args.file}: {log.n} samples at {log.rate:g} Hz ({log.duration:.6g} s)")
    for w in log.warnings:
        print(f"  warning: {w}")
    for name, s in sensors.items():
        _print_sensor(name, s)
    if args.kalibr:
        print(f"\nKalibr imu.yaml written to {args.kalibr} (max over axes)")
    if args.plot:
        print(f"Allan figure written to {args.plot}")
    return 0
