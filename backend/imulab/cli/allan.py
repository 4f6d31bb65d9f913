"""``imulab allan FILE``: overlapping Allan deviation and IEEE noise terms of a static log.

For each sensor (accelerometer, gyroscope) and axis: the ADEV table with its 68.3 % bounds, then
the fitted noise terms in continuous units (densities, as Kalibr wants them), in discrete
per-sample units, and for gyros in deg/sqrt(h) and deg/h. ``--json`` prints one object;
``--kalibr OUT.yaml`` writes a Kalibr imu.yaml.

A Parquet file (columns acc_x .. gyr_z, as the dashboard's store writes them) is read column by
column in batches and streamed through the C core twice, so a log larger than memory works; its
sample rate comes from --rate, the schema metadata key ``rate`` or the ``t`` column [s]. Long
runs show a progress bar on stderr (:mod:`imulab.cli.progress`: off with --quiet, --json, or
when stderr is not a tty).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from imulab.cli.loadopts import add_load_options, load_log, mapping_from_args
from imulab.cli.progress import Phases, add_progress_option, wanted
from imulab.core.allan import AllanResult, allan_deviation
from imulab.core.allan_stream import ChunkSource, allan_deviation_chunked
from imulab.core.jsonable import finite_or_none
from imulab.core.kalibr import kalibr_yaml
from imulab.core.noise import arw_deg_per_sqrt_h, bias_deg_per_h, fit_noise
from imulab.core.noise_floor import motion_note
from imulab.errors import InputError, one_line

#: Sensors analysed, with the SI unit of their samples.
SENSOR_UNITS = {"acc": "m/s^2", "gyr": "rad/s"}
_AXES = ("x", "y", "z")
#: Units of every noise field per sensor (continuous densities, discrete per-sample values).
UNITS = {
    "gyr": {"quantization": "rad", "white": "rad/s/sqrt(Hz)", "white_discrete": "rad/s",
            "bias_instability": "rad/s", "random_walk": "rad/s^2/sqrt(Hz)",
            "random_walk_discrete": "rad/s per sample", "rate_ramp": "rad/s^2"},
    "acc": {"quantization": "m/s", "white": "m/s^2/sqrt(Hz)", "white_discrete": "m/s^2",
            "bias_instability": "m/s^2", "random_walk": "m/s^3/sqrt(Hz)",
            "random_walk_discrete": "m/s^2 per sample", "rate_ramp": "m/s^3"},
}  # fmt: skip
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
        description="Overlapping Allan deviation (68.3 %% chi-squared bounds, Greenhall-Riley "
        "edf) of the accelerometer and gyroscope of a static log, and the five IEEE noise "
        "terms fitted to it (quantization, white noise N, bias instability B, rate random walk "
        "K, rate ramp R) in continuous and discrete units.",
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
            f"--taus: expected octave, decade, dense or comma-separated seconds, got {text!r}"
        ) from None
    if values.size == 0:
        raise InputError("--taus: no averaging times given")
    return values


def _per_axis(value: Any, k: int) -> list[float | None]:
    vals = value if isinstance(value, tuple) else (value,)
    return [finite_or_none(v) for v in vals][:k]


def sensor_entry(name: str, result: AllanResult, motion: str | None) -> dict[str, Any]:
    """The JSON-ready entry of one sensor: ADEV table, noise fit, notes (and ``_params``)."""
    params = fit_noise(result)
    k = result.n_axes
    noise: dict[str, Any] = {
        term: _per_axis(getattr(params, term), k)
        for term in (
            "quantization",
            "white",
            "bias_instability",
            "random_walk",
            "rate_ramp",
            "white_discrete",
            "random_walk_discrete",
        )
    }
    if name == "gyr":
        noise["arw_deg_sqrt_h"] = _per_axis(arw_deg_per_sqrt_h(params.white), k)
        noise["bias_deg_h"] = _per_axis(bias_deg_per_h(params.bias_instability), k)
    noise["reasons"] = {t: list(r) for t, r in params.reasons.items()}
    noise["relative_error"] = {t: list(r) for t, r in params.relative_error.items()}
    adev2 = result.adev[:, None] if result.adev.ndim == 1 else result.adev

    def axes(a: np.ndarray) -> list[list[Any]]:
        return (a[:, None] if a.ndim == 1 else a).T.tolist()

    return {
        "unit": SENSOR_UNITS[name],
        "tau": result.tau.tolist(),
        "adev": adev2.T.tolist(),
        "lo": axes(result.lo),
        "hi": axes(result.hi),
        "n_terms": result.n_terms.tolist(),
        "edf": axes(result.edf),
        "alpha": axes(result.alpha),
        "noise": noise,
        "notes": [n for n in (motion,) if n] + list(result.notes) + list(params.notes),
        "_params": params,
    }


def analyse(log: Any, taus: str | np.ndarray, phases: Phases | None = None) -> dict[str, Any]:
    """Allan deviation and noise fit of every sensor of ``log``; plain-Python JSON-ready dict.
    ``phases`` (optional) is advanced once per sensor."""
    sensors: dict[str, Any] = {}
    for name in SENSOR_UNITS:
        if phases is not None:
            phases.step(f"Allan {name}")
        samples, rate = log.own_samples(name)  # a held channel: its own updates and rate
        if samples is None:
            continue
        result = allan_deviation(samples, rate, taus=taus)
        sensors[name] = sensor_entry(name, result, motion_note(samples))
    if not sensors:
        raise InputError("allan: the log has no accelerometer or gyroscope columns")
    return sensors


# --- Parquet, streamed ------------------------------------------------------------------------

#: Rows per batch read from a Parquet column (8 MiB of float64).
BATCH_ROWS = 1 << 20


@dataclass(frozen=True)
class ParquetLog:
    """What `imulab allan` needs of a Parquet log: its size, rate and sensor columns."""

    path: Path
    n: int
    rate: float
    columns: dict[str, list[str]]  # sensor -> its column names, in axis order
    warnings: tuple[str, ...] = ()
    mapping: dict[str, str] = field(default_factory=dict)  # as ImuLog's (a Parquet log: none)

    @property
    def duration(self) -> float:
        """Seconds covered by the samples, n / rate."""
        return self.n / self.rate


def is_parquet(path: str | Path) -> bool:
    """True when the file starts with the Parquet magic ``PAR1``."""
    try:
        with open(path, "rb") as fh:
            return fh.read(4) == b"PAR1"
    except OSError:
        return False


def _open(path: Path) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(path, buffer_size=BATCH_ROWS * 8, pre_buffer=False)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable Parquet file ({exc})") from None


def _batches(path: Path, column: str) -> Iterator[np.ndarray]:
    """The float64 values of one column, BATCH_ROWS at a time (only that column is read);
    InputError naming the column and where, if a page of it is damaged or not numbers."""
    pf = _open(path)
    done = 0
    try:
        for batch in pf.iter_batches(batch_size=BATCH_ROWS, columns=[column], use_threads=False):
            col = batch.column(0)
            if col.null_count:
                raise InputError(f"{path}: column {column} has {col.null_count} missing values")
            values = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
            yield values
            done += values.size
    except InputError:
        raise
    except (OSError, ValueError, TypeError, pa.ArrowException) as exc:
        raise InputError(
            f"{path}: column {column} cannot be read after row {done:,} ({one_line(exc, 200)}): "
            "the file is damaged or the column is not numbers"
        ) from None


def _rate_from_t(path: Path, pf: pq.ParquetFile, n: int) -> float:
    """(n - 1) / (t_last - t_first) from the row-group statistics of t (or a pass over t)."""
    meta = pf.metadata
    j = pf.schema_arrow.get_field_index("t")
    first = meta.row_group(0).column(j).statistics
    last = meta.row_group(meta.num_row_groups - 1).column(j).statistics
    if first is not None and last is not None and first.has_min_max and last.has_min_max:
        t0, t1 = float(first.min), float(last.max)
    else:
        t0 = t1 = math.nan
        for chunk in _batches(path, "t"):
            if math.isnan(t0):
                t0 = float(chunk[0])
            t1 = float(chunk[-1])
    span = t1 - t0
    if not math.isfinite(span) or span <= 0.0:
        raise InputError(f"{path}: column t does not increase (t from {t0} to {t1} s)")
    return (n - 1) / span


def open_parquet(path: str | Path, rate: float | None) -> ParquetLog:
    """Size, sample rate and sensor columns of a Parquet log (its metadata only, and t's
    statistics); InputError naming what is missing."""
    p = Path(path)
    pf = _open(p)
    names = pf.schema_arrow.names
    n = int(pf.metadata.num_rows)
    columns = {
        sensor: [f"{sensor}_{a}" for a in _AXES if f"{sensor}_{a}" in names]
        for sensor in SENSOR_UNITS
    }
    columns = {s: c for s, c in columns.items() if c}
    if not columns:
        raise InputError(
            f"{p}: no accelerometer or gyroscope columns (expected acc_x..acc_z, gyr_x..gyr_z; "
            f"found {', '.join(names[:12])})"
        )
    if rate is None:
        meta = pf.schema_arrow.metadata or {}
        if b"rate" in meta:
            try:
                rate = float(meta[b"rate"])
            except ValueError:
                raise InputError(f"{p}: metadata rate {meta[b'rate']!r} is not a number") from None
        elif "t" in names and n >= 2:
            rate = _rate_from_t(p, pf, n)
        else:
            raise InputError(f"{p}: no t column and no rate metadata: give --rate HZ")
    return ParquetLog(path=p, n=n, rate=float(rate), columns=columns)


def analyse_parquet(log: ParquetLog, taus: str | np.ndarray, show_progress: bool) -> dict[str, Any]:
    """:func:`analyse` of a Parquet log, streamed column by column in bounded memory; with
    ``show_progress``, a bar per sensor counting the samples of both passes."""
    sensors: dict[str, Any] = {}
    for name, cols in log.columns.items():

        def source(col: str) -> ChunkSource:
            return lambda: _batches(log.path, col)

        with Phases(f"allan {name}", 1, show_progress, unit="sample") as bar:
            result = allan_deviation_chunked(
                [source(c) for c in cols], log.n, log.rate, taus, progress=bar.counter("passes")
            )
        sensors[name] = sensor_entry(name, result, None)
    return sensors


def _fmt(v: float | None) -> str:
    return "-" if v is None else f"{v:.4e}"


def _print_sensor(name: str, s: dict[str, Any]) -> None:
    unit = s["unit"]
    k = len(s["adev"])
    axes = _AXES[:k]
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
    rows = [(label, UNITS[name][key], key) for label, key in _ROWS]
    if name == "gyr":
        rows.insert(3, ("white N (ARW)", "deg/sqrt(h)", "arw_deg_sqrt_h"))
        rows.insert(5, ("bias instability B", "deg/h", "bias_deg_h"))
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


def _streamed(args: argparse.Namespace) -> bool:
    """True for a Parquet log read column by column in bounded memory: SI columns named
    ``acc_x`` .. ``gyr_z`` (what imulab writes), no mapping or unit options (``--rate`` is
    the stream's own) and no plot. Any
    other Parquet log goes through the loader, as its CSV would (in memory)."""
    options = {k: v for k, v in (mapping_from_args(args) or {}).items() if k != "rate"}
    if not is_parquet(args.file) or args.plot or options:
        return False
    try:
        names = pq.ParquetFile(args.file).schema_arrow.names
    except (OSError, ValueError):
        return True  # open_parquet names the problem
    return any(f"{s}_{a}" in names for s in ("acc", "gyr") for a in _AXES)


def run(args: argparse.Namespace) -> int:
    """Load the log, print the tables (or JSON), write the Kalibr file when asked."""
    taus = parse_taus(args.taus)
    log: Any
    if _streamed(args):
        log = open_parquet(args.file, float(args.rate) if args.rate else None)
        sensors = analyse_parquet(log, taus, wanted(args))
    else:
        with Phases("allan", 1 + len(SENSOR_UNITS), wanted(args)) as phases:
            phases.step("load")
            log = load_log(args, "allan")
            sensors = analyse(log, taus, phases)
    if args.kalibr:
        if "acc" not in sensors or "gyr" not in sensors:
            raise InputError("--kalibr: needs both accelerometer and gyroscope columns")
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
