"""Fleet characterization: the Allan noise terms of many logs, one row per log x sensor x axis.

Each log is one task: the worker that runs it reads the file itself (a path every worker can
reach; the client never ships log bytes), hashes its content, loads it, computes the overlapping
Allan deviation and the IEEE noise fit of every sensor exactly as ``imulab allan`` does (same
taus, same fit, so the numbers are those of one log), checks whether the log moves, and scores
the imulab estimator against the reference when the log has one. A log that fails becomes one row
with its error; it never ends the batch.

Tasks run on Dask (``dask.distributed``): by default a local cluster of one single-threaded worker
process per core, or an existing scheduler given by address. Results are written to Parquet as
they finish (row group by row group, into a temporary file renamed at the end), and a rerun skips
the logs whose content hash already has an ``ok`` row in the results file, so a batch can be
resumed or extended. Failed logs are tried again on a rerun.
"""

from __future__ import annotations

import glob
import hashlib
import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from imulab.core.allan import allan_deviation
from imulab.core.attitude import estimate_attitude
from imulab.core.jsonable import finite_or_none
from imulab.core.log import ImuLog
from imulab.core.noise import TERMS, fit_noise
from imulab.core.noise_floor import MOTION_INDEX_LIMIT, motion_index
from imulab.core.spec import Limit, load_spec, parse_spec
from imulab.cpus import usable_cpus
from imulab.errors import InputError
from imulab.eval.metrics import attitude_errors
from imulab.io.compression import TEXT_LOG_SUFFIXES
from imulab.io.loader import load

if TYPE_CHECKING:  # pandas (40 MB) is imported where a frame is made, not at start-up
    import pandas as pd

#: File endings a directory is searched for.
LOG_SUFFIXES = (*TEXT_LOG_SUFFIXES, ".zip", ".bag", ".mcap", ".ulg")
#: Sensors characterized, with the SI unit of their samples.
SENSOR_UNITS = {"acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}
_AXES = ("x", "y", "z")
#: Estimator scored against the reference where a log has one.
ESTIMATOR = "imulab"

#: Columns of a results table (a failed log has only path, hash, status and error filled).
SCHEMA = pa.schema(
    [
        ("path", pa.string()),
        ("hash", pa.string()),
        ("status", pa.string()),
        ("error", pa.string()),
        ("sensor", pa.string()),
        ("axis", pa.string()),
        ("unit", pa.string()),
        ("rate_hz", pa.float64()),
        ("duration_s", pa.float64()),
        ("n", pa.int64()),
        ("moving", pa.bool_()),
        ("motion_index", pa.float64()),
        *((term, pa.float64()) for term in TERMS),
        *((f"{term}_sigma", pa.float64()) for term in TERMS),
        ("attitude_total_rmse_deg", pa.float64()),
    ]
)


def expand_paths(patterns: Iterable[str | Path]) -> list[Path]:
    """Files named by ``patterns``: files as given, directories searched recursively for
    :data:`LOG_SUFFIXES`, and glob patterns (``**`` recursive); sorted, without repeats.

    A pattern that names nothing is an InputError (a typo must not look like an empty fleet).
    """
    found: dict[str, Path] = {}
    for pattern in patterns:
        text = str(pattern)
        matches = [Path(p) for p in glob.glob(text, recursive=True)] if _is_glob(text) else []
        if not matches and Path(text).exists():
            matches = [Path(text)]
        if not matches:
            raise InputError(f"batch: {text}: no such file, directory or matching path")
        for path in matches:
            for file in _log_files(path):
                found.setdefault(str(file.resolve()), file)
    return sorted(found.values(), key=str)


def _is_glob(text: str) -> bool:
    return any(ch in text for ch in "*?[")


def _log_files(path: Path) -> list[Path]:
    if not path.is_dir():
        return [path]
    return sorted(
        p for p in path.rglob("*") if p.is_file() and p.name.lower().endswith(LOG_SUFFIXES)
    )


def content_hash(path: str | Path) -> str:
    """SHA-256 of the file's bytes (hex), read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _axis_value(value: Any, axis: int) -> float | None:
    values = value if isinstance(value, tuple) else (value,)
    return finite_or_none(values[axis]) if axis < len(values) else None


def _sensor_rows(name: str, samples: np.ndarray, rate: float, taus: Any) -> list[dict[str, Any]]:
    """One row per axis of ``samples`` ((n, 3) SI): noise terms and 1-sigma uncertainties."""
    params = fit_noise(allan_deviation(samples, rate, taus=taus))
    index = motion_index(samples)
    rows = []
    for axis in range(samples.shape[1]):
        row: dict[str, Any] = {
            "sensor": name,
            "axis": _AXES[axis],
            "unit": SENSOR_UNITS[name],
            "moving": bool(index > MOTION_INDEX_LIMIT),
            "motion_index": finite_or_none(index),
        }
        for term in TERMS:
            value = _axis_value(getattr(params, term), axis)
            rel = params.relative_error.get(term, ())
            rel_v = finite_or_none(rel[axis]) if axis < len(rel) and rel[axis] is not None else None
            row[term] = value
            row[f"{term}_sigma"] = None if value is None or rel_v is None else value * rel_v
        rows.append(row)
    return rows


def _attitude_rmse(log: Any) -> float | None:
    """Total attitude RMSE (deg) of the imulab estimator against the log's reference, or None."""
    if log.q_ref is None or log.acc is None or log.gyr is None:
        return None
    result = estimate_attitude(log, estimator=ESTIMATOR)
    return finite_or_none(
        attitude_errors(result.q, log.q_ref, movement=log.movement).total_rmse_deg
    )


def _error_row(path: str, digest: str | None, message: str) -> dict[str, Any]:
    return {"path": path, "hash": digest, "status": "error", "error": message}


def log_rows(
    log: ImuLog, path: str, digest: str | None, taus: Any = "octave"
) -> list[dict[str, Any]]:
    """Rows of one loaded log (see :data:`SCHEMA`): one per sensor x axis, each with the log's
    ``path`` and ``digest`` (content hash, or any id naming the log); an error row when the log
    has no sensor to characterize. Exceptions propagate (:func:`characterize` turns them into
    rows)."""
    common = {
        "path": path,
        "hash": digest,
        "status": "ok",
        "error": None,
        "rate_hz": float(log.rate),
        "duration_s": float(log.duration),
        "n": int(log.n),
        "attitude_total_rmse_deg": _attitude_rmse(log),
    }
    rows = []
    for name in SENSOR_UNITS:
        samples = log.sensor(name)
        if samples is not None and (name != "mag" or log.units.get("mag") != "unknown"):
            rows += [common | r for r in _sensor_rows(name, samples, log.rate, taus)]
    if not rows:
        return [_error_row(path, digest, "no accelerometer, gyroscope or magnetometer")]
    return rows


def characterize(
    source: str | ImuLog,
    skip: frozenset[str] = frozenset(),
    taus: Any = "octave",
    name: str | None = None,
) -> list[dict[str, Any]]:
    """Rows of one log (see :data:`SCHEMA`); [] when its hash is in ``skip``.

    ``source`` is a path (read on the worker itself, hashed by content) or an already loaded
    :class:`ImuLog` (then ``name`` is its ``path`` column and the hash is None unless ``name``
    is in ``skip``). Bad input (InputError) and unreadable files give one ``status == "error"``
    row naming the problem; any other exception too, with its type, so one broken log never
    ends a batch.
    """
    path = (name or "log") if isinstance(source, ImuLog) else str(source)
    digest = None
    try:
        if isinstance(source, ImuLog):
            return [] if path in skip else log_rows(source, path, None, taus)
        digest = content_hash(path)
        if digest in skip:
            return []
        return log_rows(load(path), path, digest, taus)
    except InputError as exc:
        return [_error_row(path, digest, str(exc))]
    except OSError as exc:
        return [_error_row(path, digest, f"cannot read: {exc.strerror or exc}")]
    except Exception as exc:  # noqa: BLE001 - a batch reports every failure as a row
        return [_error_row(path, digest, f"{type(exc).__name__}: {exc}")]


def apply_spec(frame: pd.DataFrame, limits: Sequence[Limit]) -> pd.DataFrame:
    """Add ``pass_<sensor>_<term>`` columns (True / False / None per row) and ``pass``.

    ``pass`` per row: False when any limit that applies to the row's sensor fails, True when all
    that apply are met, None when none could be judged (terms not identified, or no limit).
    """
    out = frame.copy()
    verdicts = []
    for limit in limits:
        col = f"pass_{limit.sensor}_{limit.term}"
        applies = out["sensor"] == limit.sensor
        out[col] = [
            limit.verdict(v) if a else None for v, a in zip(out[limit.term], applies, strict=True)
        ]
        verdicts.append(col)
    out["pass"] = [_overall(out.loc[i, verdicts].tolist()) for i in out.index]
    return out


def _overall(values: list[bool | None]) -> bool | None:
    known = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    if not known:
        return None
    return all(bool(v) for v in known)


def rows_table(rows: list[dict[str, Any]]) -> pa.Table:
    """Rows of :func:`characterize` as an Arrow table of :data:`SCHEMA` (missing keys null)."""
    return pa.Table.from_pylist([{k: r.get(k) for k in SCHEMA.names} for r in rows], SCHEMA)


def _check_out(out: Path) -> None:
    """InputError unless the results file ``out`` can be written: a file name in a folder that
    exists (checked before any log is characterized)."""
    if out.is_dir():
        raise InputError(f"batch: -o {out} is a folder; give a file, e.g. {out / 'fleet.parquet'}")
    if not out.parent.is_dir():
        raise InputError(f"batch: cannot write {out}: the folder {out.parent} does not exist")
    if not os.access(out.parent, os.W_OK):
        raise InputError(f"batch: cannot write {out}: the folder {out.parent} is not writable")


def _with_verdicts(out: Path, frame: pd.DataFrame) -> None:
    """Rewrite the results file ``out`` as ``frame`` (its rows and the spec's pass / fail
    columns), through a temporary file and ``os.replace``."""
    tmp = out.with_name(out.name + ".partial")
    pq.write_table(pa.Table.from_pandas(frame, preserve_index=False), tmp)
    os.replace(tmp, out)


def _previous(out: Path | None) -> pa.Table | None:
    if out is None or not out.exists():
        return None
    try:
        table = pq.read_table(out)
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(f"batch: {out} exists but is not a results file: {exc}") from None
    if not set(SCHEMA.names) <= set(table.column_names):
        raise InputError(f"batch: {out} exists but lacks the results columns")
    return table.select(SCHEMA.names).cast(SCHEMA)


def _client(scheduler: str | None, workers: int | None) -> Any:
    """A Dask client: on ``scheduler`` (tcp://HOST:PORT), else on a new local cluster of
    ``workers`` (default: the CPUs this process may use) single-threaded processes sharing
    80 % of RAM."""
    from dask.distributed import Client, LocalCluster  # heavy: imported only for a batch

    if scheduler:
        return Client(scheduler, timeout="30s")
    n = workers or usable_cpus()
    total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        memory_limit=int(0.8 * total / n),
        dashboard_address=":0",  # a free port: never clash with a running cluster
    )
    return Client(cluster)


def run_batch(
    paths: Sequence[str | Path],
    out: str | Path | None = None,
    scheduler: str | None = None,
    limits: Sequence[Limit] = (),
    workers: int | None = None,
    taus: Any = "octave",
    progress: Callable[[int, int], None] | None = None,
    client: Any = None,
) -> pd.DataFrame:
    """Characterize every log of ``paths`` on Dask; returns the full results table.

    Parameters
    ----------
    paths : files, directories or glob patterns (see :func:`expand_paths`).
    out : Parquet results file: read first (its ``ok`` hashes are skipped), then rewritten with
        the old rows and the new ones, the new ones flushed as each log finishes; with
        ``limits``, their pass / fail columns added at the end.
    scheduler : ``tcp://HOST:PORT`` of an existing Dask scheduler, or None for a local cluster.
    limits : datasheet limits (:func:`imulab.core.spec.parse_spec`) for pass/fail columns.
    workers : local cluster size (default: the core count); ignored with ``scheduler``.
    taus : Allan tau set, as for :func:`imulab.core.allan.allan_deviation`.
    progress : called as ``progress(done, total)`` after each log.
    client : a ``dask.distributed.Client`` to run on (then ``scheduler`` and ``workers`` are
        ignored and the client is left open).

    Returns
    -------
    pandas.DataFrame, one row per log x sensor x axis (columns :data:`SCHEMA`, plus the pass/fail
    columns of ``limits``).
    """
    out_path = Path(out) if out is not None else None
    if out_path is not None:
        _check_out(out_path)
    files = [str(p) for p in expand_paths(paths)]
    previous = _previous(out_path)
    kept = previous.filter(pa.compute.equal(previous["status"], "ok")) if previous else None
    skip = frozenset(kept["hash"].to_pylist()) if kept is not None else frozenset()
    if client is not None:
        new_rows = _run_tasks(client, files, skip, taus, out_path, kept, progress)
    else:
        with _client(scheduler, workers) as own:
            new_rows = _run_tasks(own, files, skip, taus, out_path, kept, progress)
    tables = [t for t in (kept, rows_table(new_rows)) if t is not None]
    frame = pa.concat_tables(tables).to_pandas()
    if not limits:
        return frame
    judged = apply_spec(frame, limits)
    if out_path is not None:
        _with_verdicts(out_path, judged)
    return judged


def _run_tasks(
    client: Any,
    files: list[str],
    skip: frozenset[str],
    taus: Any,
    out: Path | None,
    kept: pa.Table | None,
    progress: Callable[[int, int], None] | None,
) -> list[dict[str, Any]]:
    """Submit one task per file, gather rows as tasks finish, stream them into ``out``."""
    from dask.distributed import as_completed  # heavy: imported only for a batch

    rows: list[dict[str, Any]] = []
    tmp = out.with_name(out.name + ".partial") if out is not None else None
    writer = pq.ParquetWriter(tmp, SCHEMA) if tmp is not None else None
    try:
        if writer is not None and kept is not None and kept.num_rows:
            writer.write_table(kept)
        futures = [
            client.submit(characterize, f, skip, taus, key=f"imulab-{i}-{f}", pure=False)
            for i, f in enumerate(files)
        ]
        for done, future in enumerate(as_completed(futures), start=1):
            result = future.result()
            rows += result
            if writer is not None and result:
                writer.write_table(rows_table(result))
            if progress is not None:
                progress(done, len(files))
    finally:
        if writer is not None:
            writer.close()
    if tmp is not None and out is not None:
        os.replace(tmp, out)
    return rows


def batch(
    paths: Sequence[str | Path],
    scheduler: str | None = None,
    spec: str | Path | Mapping[str, Any] | None = None,
    out: str | Path | None = None,
    workers: int | None = None,
) -> pd.DataFrame:
    """The Python face of ``imulab batch``: one row per log x sensor x axis (see :func:`run_batch`).

    ``spec`` is a YAML file path or the mapping it would hold (:mod:`imulab.core.spec`).
    """
    if spec is None:
        limits: tuple[Limit, ...] = ()
    elif isinstance(spec, Mapping):
        limits = parse_spec(spec)
    else:
        limits = load_spec(spec)
    return run_batch(paths, out=out, scheduler=scheduler, limits=limits, workers=workers)


def report(frame: pd.DataFrame) -> str:
    """A plain-text summary: logs ok / failed, pass / fail per log, the worst logs per limit,
    and the spread (median, min, max) of each term per sensor and axis."""
    ok = frame[frame["status"] == "ok"]
    failed = frame[frame["status"] != "ok"]
    lines = [
        f"{ok['path'].nunique()} logs characterized, {failed['path'].nunique()} failed",
    ]
    if "pass" in frame.columns and len(ok):
        per_log = ok.groupby("path")["pass"].agg(lambda s: _overall(s.tolist()))
        lines.append(
            f"spec: {int((per_log == True).sum())} pass, "  # noqa: E712 - None is a third value
            f"{int((per_log == False).sum())} fail, "  # noqa: E712
            f"{int(per_log.isna().sum())} not judged"
        )
        for path in per_log[per_log == False].index:  # noqa: E712
            lines.append(f"  FAIL {path}")
    lines.append("")
    lines.append(f"{'sensor':<6} {'axis':<4} {'term':<17} {'median':>11} {'min':>11} {'max':>11}")
    for (sensor, axis), group in ok.groupby(["sensor", "axis"], sort=False):
        for term in TERMS:
            values = group[term].dropna()
            if len(values):
                lines.append(
                    f"{sensor:<6} {axis:<4} {term:<17} {values.median():>11.4e} "
                    f"{values.min():>11.4e} {values.max():>11.4e}"
                )
    for path, group in failed.groupby("path"):
        lines.append(f"  error {path}: {group['error'].iloc[0]}")
    return "\n".join(lines)
