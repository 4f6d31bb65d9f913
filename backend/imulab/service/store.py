"""The embedded dataset store: a SQLite catalog plus Parquet files in one data directory.

Layout of ``data_dir``::

    catalog.sqlite3          datasets, column mappings, runs with their parameters, jobs
    datasets/<id>.parquet    raw samples of one dataset (SI units, one column per channel)
    runs/<run_id>.parquet    filtered samples and attitude of one filter run
    uploads/<upload_id>      uploaded files waiting for their mapping to be confirmed
    tmp/                     files being written; emptied at startup

Every file is written under ``tmp/`` and moved into place with ``os.replace`` before its catalog
row is committed, so a crash mid-write leaves no half dataset: at startup ``tmp/`` is emptied and
Parquet files without a catalog row are deleted. Jobs that were queued or running when the process
stopped are marked failed.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import secrets
import sqlite3
import threading
import time
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from imulab.core.log import SENSORS, ImuLog
from imulab.core.log import channel_names as _column_names
from imulab.errors import InputError
from imulab.io.normalize import held_updates
from imulab.service.rowgroups import RowGroups

ID_RE = re.compile(r"[0-9a-f]{16}|demo|demo-static")
"""Dataset, run, job and upload ids: 16 lowercase hex digits (``demo`` and ``demo-static`` for
the demo datasets). Matched with ``fullmatch`` (``$`` would let ``demo\n`` pass)."""

UPLOAD_TTL_S = 3600.0
MAX_NAME_CHARS = 200
MAX_WARNINGS = 20
MAX_WARNING_CHARS = 300
MAX_MAPPING_CHARS = 200
"""Limits on the strings a dataset's catalog row keeps (and every listing returns)."""

_SCHEMA = """
CREATE TABLE IF NOT EXISTS datasets (
    id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    created REAL NOT NULL,
    n INTEGER NOT NULL,
    rate REAL NOT NULL,
    duration REAL NOT NULL,
    channels TEXT NOT NULL,
    units TEXT NOT NULL,
    warnings TEXT NOT NULL,
    has_reference INTEGER NOT NULL,
    has_movement INTEGER NOT NULL,
    file TEXT NOT NULL,
    allan TEXT
);
CREATE TABLE IF NOT EXISTS mappings (
    dataset_id TEXT PRIMARY KEY REFERENCES datasets(id) ON DELETE CASCADE,
    mapping TEXT NOT NULL,
    explicit INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
    id TEXT PRIMARY KEY,
    dataset_id TEXT NOT NULL REFERENCES datasets(id) ON DELETE CASCADE,
    created REAL NOT NULL,
    status TEXT NOT NULL,
    request TEXT NOT NULL,
    params TEXT,
    summary TEXT,
    error TEXT,
    file TEXT,
    job_id TEXT
);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    dataset_id TEXT,
    run_id TEXT,
    status TEXT NOT NULL,
    progress REAL NOT NULL,
    message TEXT NOT NULL,
    error TEXT,
    created REAL NOT NULL,
    updated REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_by_dataset ON runs(dataset_id, created);
"""


def new_id() -> str:
    """A fresh random id (16 hex digits, 64 bits from ``secrets``)."""
    return secrets.token_hex(8)


def check_id(value: str, what: str = "id") -> str:
    """``value`` if it is a well-formed id, else InputError (404: no such thing can exist)."""
    if not isinstance(value, str) or not ID_RE.fullmatch(value):
        raise InputError(f"no {what} {value[:40]!r}", status_code=404)
    return value


def clip(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, saying how many were cut."""
    if len(text) <= limit:
        return text
    return f"{text[: limit - 30]} ... ({len(text) - limit + 30} more characters)"


def capped_warnings(warnings: tuple[str, ...] | list[str]) -> list[str]:
    """At most ``MAX_WARNINGS`` warnings of at most ``MAX_WARNING_CHARS`` characters each, the
    last one summarizing those left out."""
    kept = [clip(w, MAX_WARNING_CHARS) for w in warnings[:MAX_WARNINGS]]
    if len(warnings) > MAX_WARNINGS:
        kept[-1] = f"... and {len(warnings) - MAX_WARNINGS + 1} more warnings"
    return kept


def capped_mapping(mapping: dict[str, Any]) -> dict[str, Any]:
    """The column mapping with every source column name cut to ``MAX_MAPPING_CHARS``."""
    return {k: clip(v, MAX_MAPPING_CHARS) if isinstance(v, str) else v for k, v in mapping.items()}


def channel_names(log: ImuLog) -> list[str]:
    """Sample channels of ``log`` in storage order: acc_x..mag_z for the sensors present."""
    return _column_names(log.sensors())


@dataclass
class RunArrays:
    """The stored columns of one finished run and the overview cache of its long channels."""

    columns: dict[str, np.ndarray]
    overviews: dict[str, Any] = field(default_factory=dict)


@dataclass
class DatasetArrays:
    """The decoded samples of one dataset: its ``log`` and ``columns``, a channel name to a
    (n,) array (views of the log's arrays, nothing copied). ``overviews`` caches the min/max
    overviews of long channels."""

    log: ImuLog
    meta: dict[str, Any]
    overviews: dict[str, Any] = field(default_factory=dict)
    columns: dict[str, np.ndarray] = field(init=False)

    def __post_init__(self) -> None:
        self.columns = self.log.to_columns(contiguous=False)

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]


#: Prefix of a stored dataset's column marking, for a sensor that holds its value between
#: updates (``ImuLog.updates``), the rows where a new value arrived (uint8, 1 = updated).
UPDATES_PREFIX = "_updates_"


def _dataset_columns(log: ImuLog) -> dict[str, np.ndarray]:
    """The columns a dataset is stored as: ``log.to_columns`` (views) and one
    UPDATES_PREFIX column per held sensor, so a log read back has the same updates (its Allan
    deviation and noise model use them)."""
    cols = log.to_columns(contiguous=False)
    for sensor, idx in log.updates.items():
        mark = np.zeros(log.n, dtype=np.uint8)
        mark[idx] = 1
        cols[UPDATES_PREFIX + sensor] = mark
    return cols


def _log_from_columns(meta: dict[str, Any], cols: Mapping[str, np.ndarray]) -> ImuLog:
    """The ImuLog of a dataset from its stored columns and catalog metadata, with the updates
    of its held sensors: as stored, else found again in the values as the loader finds them
    (``held_updates``: a file stored before the marks; a sensor the loader found none in gets
    none again, its values being the same)."""
    log = ImuLog.from_columns(
        cols,
        float(meta["rate"]),
        units=dict(meta["units"]),
        mapping=dict(meta["mapping"]),
        warnings=tuple(meta["warnings"]),
        source=meta["name"],
    )
    updates = {}
    for sensor in log.sensors():
        if UPDATES_PREFIX + sensor in cols:
            updates[sensor] = np.flatnonzero(np.asarray(cols[UPDATES_PREFIX + sensor]))
        else:
            found = held_updates(log.sensor(sensor))  # type: ignore[arg-type]
            if found is not None:
                updates[sensor] = found
    return dataclasses.replace(log, updates=updates) if updates else log


def _nbytes(value: Any) -> int:
    """Bytes held by the arrays of a cached DatasetArrays / RunArrays (a view of another
    array counts once, with the array it views)."""
    arrays = list(value.columns.values())
    log = getattr(value, "log", None)
    if log is not None:
        arrays += [a for a in (log.t, log.acc, log.gyr, log.mag, log.q_ref) if a is not None]
    roots = {id(root): root for root in map(_root, arrays)}
    total = sum(int(a.nbytes) for a in roots.values())
    for ov in value.overviews.values():
        if ov is not None:
            total += sum(int(x.nbytes) for level in ov.levels for x in level[1:])
    return total


def _root(array: np.ndarray) -> np.ndarray:
    while isinstance(array.base, np.ndarray):
        array = array.base
    return array


ROW_GROUP_ROWS = 1 << 18
"""Rows per Parquet row group: a write holds one group's contiguous copy, a read can skip."""


def write_parquet_atomic(
    table: pa.Table | dict[str, np.ndarray], final: Path, tmp_dir: Path
) -> None:
    """Write ``table`` (or equal-length (n,) columns, views allowed) to ``final`` through a
    temporary file and ``os.replace``.

    Uncompressed, in row groups of ``ROW_GROUP_ROWS``: each group of columns is made
    contiguous and written in turn, so the write holds one group beyond the data.
    """
    tmp = tmp_dir / f"{final.name}.{secrets.token_hex(4)}.tmp"
    try:
        if isinstance(table, dict):
            _write_columns(table, tmp)
        else:
            pq.write_table(
                table, tmp, compression="none", use_dictionary=False, row_group_size=ROW_GROUP_ROWS
            )
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)


def _write_columns(columns: dict[str, np.ndarray], path: Path) -> None:
    """Equal-length (n,) columns to a Parquet file, one row group at a time.

    Two stages overlap: a helper thread makes the next group's columns contiguous while this
    one writes the current group, and each written group's pages are handed to the disk at
    once (``_start_writeback``), so the caller's fsync waits for the last group only.
    """
    # Not nullable (the columns are numpy arrays: a missing value is NaN, never null): no
    # definition levels are written or read, 40 % less CPU to encode a float64 page.
    schema = pa.schema(
        [pa.field(k, pa.from_numpy_dtype(v.dtype), nullable=False) for k, v in columns.items()]
    )
    n = len(next(iter(columns.values()))) if columns else 0
    starts = range(0, max(n, 1), ROW_GROUP_ROWS)
    with (
        pa.OSFile(str(path), "wb") as sink,
        pq.ParquetWriter(
            sink, schema, compression="none", use_dictionary=False, write_statistics=["t"]
        ) as writer,  # statistics of t only: a time range finds its row groups
        ThreadPoolExecutor(max_workers=1, thread_name_prefix="imulab-store") as pool,
    ):
        following = pool.submit(_row_group, columns, starts[0], schema)
        written = 0
        for i in range(len(starts)):
            group = following.result()
            if i + 1 < len(starts):
                following = pool.submit(_row_group, columns, starts[i + 1], schema)
            writer.write_table(group)
            del group
            written = _start_writeback(sink, written)


def _row_group(columns: dict[str, np.ndarray], start: int, schema: pa.Schema) -> pa.Table:
    """Rows [start, start + ROW_GROUP_ROWS) of the columns as a table of contiguous copies."""
    stop = start + ROW_GROUP_ROWS
    return pa.table(
        {k: np.ascontiguousarray(v[start:stop]) for k, v in columns.items()}, schema=schema
    )


def _start_writeback(sink: pa.NativeFile, done: int) -> int:
    """Start the disk write of the bytes written to ``sink`` since offset ``done`` (Linux:
    fadvise DONTNEED begins the writeback of dirty pages without waiting for it); the new
    offset."""
    end = int(sink.tell())
    if end > done and hasattr(os, "posix_fadvise"):
        os.posix_fadvise(sink.fileno(), done, end - done, os.POSIX_FADV_DONTNEED)
    return end


def read_parquet_columns(path: Path) -> dict[str, np.ndarray]:
    """Every column of a Parquet file as a contiguous (n,) numpy array (memory-mapped read)."""
    table = pq.read_table(path, memory_map=True)
    out: dict[str, np.ndarray] = {}
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        out[name] = np.ascontiguousarray(col.to_numpy(zero_copy_only=False))
    return out


class ParquetColumns(Mapping[str, np.ndarray]):
    """The columns of a Parquet file as a mapping that reads a column when it is asked for:
    :meth:`ImuLog.from_columns` over it stacks a sensor from its three columns, so reading a
    dataset back holds the log plus one triad's columns, not every column at once."""

    def __init__(self, path: Path, only: set[str] | None = None) -> None:
        self._file = pq.ParquetFile(path, memory_map=True)
        self._names = [n for n in self._file.schema_arrow.names if only is None or n in only]

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self._names:
            raise KeyError(name)
        return np.asarray(self._file.read(columns=[name]).column(0).to_numpy())

    def __contains__(self, name: object) -> bool:  # from the schema (Mapping's would read it)
        return name in self._names

    def __iter__(self) -> Iterator[str]:
        return iter(self._names)

    def __len__(self) -> int:
        return len(self._names)


class Store:
    """The catalog and the files of one data directory.

    Thread-safe: one SQLite connection behind a lock (the catalog is small; the heavy data lives in
    Parquet), and an LRU of decoded datasets and runs so window requests never touch the disk.
    A dataset not in the LRU is read by row groups for windows and previews (:meth:`source`);
    its reader (layout and streamed overviews, small) stays in a cache of its own.
    """

    def __init__(self, data_dir: Path, cache_size: int = 4, cache_bytes: int = 4 * 1024**3) -> None:
        self.data_dir = Path(data_dir)
        self.datasets_dir = self.data_dir / "datasets"
        self.runs_dir = self.data_dir / "runs"
        self.uploads_dir = self.data_dir / "uploads"
        self.tmp_dir = self.data_dir / "tmp"
        for d in (self.datasets_dir, self.runs_dir, self.uploads_dir, self.tmp_dir):
            d.mkdir(parents=True, exist_ok=True)
        self._lock = threading.RLock()
        self._db = sqlite3.connect(
            self.data_dir / "catalog.sqlite3", check_same_thread=False, isolation_level=None
        )
        self._db.row_factory = sqlite3.Row
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA foreign_keys=ON")
        self._db.executescript(_SCHEMA)
        self._cache: OrderedDict[str, Any] = OrderedDict()
        self._cache_size = cache_size
        self._cache_bytes = cache_bytes
        self._readers: OrderedDict[str, RowGroups] = OrderedDict()
        self._recover()

    # ------------------------------------------------------------------ lifecycle
    def close(self) -> None:
        with self._lock:
            self._db.close()
            self._cache.clear()
            self._readers.clear()

    def _recover(self) -> None:
        """Empty tmp/, drop orphan files and expired uploads, fail interrupted jobs and runs."""
        for f in self.tmp_dir.iterdir():
            f.unlink(missing_ok=True)
        with self._lock:
            known = {r["file"] for r in self._db.execute("SELECT file FROM datasets")}
            known |= {r["file"] for r in self._db.execute("SELECT file FROM runs") if r["file"]}
        for folder, prefix in ((self.datasets_dir, "datasets"), (self.runs_dir, "runs")):
            for f in folder.glob("*.parquet"):
                if f"{prefix}/{f.name}" not in known:
                    f.unlink(missing_ok=True)
        self.expire_uploads()
        now = time.time()
        msg = "interrupted by a server restart"
        with self._tx() as db:
            db.execute(
                "UPDATE jobs SET status='failed', error=?, message=?, updated=? "
                "WHERE status IN ('queued', 'running')",
                (msg, msg, now),
            )
            db.execute(
                "UPDATE runs SET status='failed', error=? WHERE status IN ('queued', 'running')",
                (msg,),
            )

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            self._db.execute("COMMIT")

    def _query(self, sql: str, args: tuple[Any, ...] = ()) -> list[sqlite3.Row]:
        with self._lock:
            return list(self._db.execute(sql, args))

    # ------------------------------------------------------------------ uploads
    def new_upload_path(self) -> tuple[str, Path]:
        """A fresh upload id and the temporary path to stream its body into."""
        upload_id = new_id()
        return upload_id, self.tmp_dir / f"upload-{upload_id}.part"

    def keep_upload(self, upload_id: str, part: Path, filename: str) -> None:
        """Move a streamed upload into uploads/ to wait for its mapping to be confirmed."""
        meta = {"filename": filename, "created": time.time(), "size": part.stat().st_size}
        target = self.uploads_dir / upload_id
        os.replace(part, target)
        tmp = self.tmp_dir / f"{upload_id}.json.tmp"
        tmp.write_text(json.dumps(meta))
        os.replace(tmp, self.uploads_dir / f"{upload_id}.json")

    def upload(self, upload_id: str, ttl_s: float = UPLOAD_TTL_S) -> tuple[Path, dict[str, Any]]:
        """The kept file of ``upload_id`` and its metadata (404 when unknown, expired after
        ``ttl_s`` seconds, or already stored)."""
        check_id(upload_id, "upload")
        path = self.uploads_dir / upload_id
        meta_path = self.uploads_dir / f"{upload_id}.json"
        try:
            meta = json.loads(meta_path.read_text())
        except (OSError, ValueError):
            meta = None
        if meta is None or not path.exists() or time.time() - meta["created"] > ttl_s:
            raise InputError(f"no upload {upload_id!r} (expired or already stored)", 404)
        return path, meta

    def pending_uploads(self) -> list[dict[str, Any]]:
        """Every dry-run upload waiting for its confirmation: id, filename, created, size."""
        out = []
        for meta_path in self.uploads_dir.glob("*.json"):
            upload_id = meta_path.name.removesuffix(".json")
            try:
                meta = json.loads(meta_path.read_text())
            except (OSError, ValueError):
                continue
            if (self.uploads_dir / upload_id).exists():
                out.append({"upload_id": upload_id, **meta})
        return sorted(out, key=lambda m: m["created"])

    def drop_upload(self, upload_id: str) -> None:
        check_id(upload_id, "upload")
        (self.uploads_dir / upload_id).unlink(missing_ok=True)
        (self.uploads_dir / f"{upload_id}.json").unlink(missing_ok=True)
        (self.uploads_dir / f"{upload_id}.done").unlink(missing_ok=True)

    def confirmed(self, upload_id: str) -> str | None:
        """The dataset an upload was stored as (a repeated confirm returns it), or None."""
        check_id(upload_id, "upload")
        try:
            return str(json.loads((self.uploads_dir / f"{upload_id}.done").read_text())["id"])
        except (OSError, ValueError, KeyError):
            return None

    def mark_confirmed(self, upload_id: str, dataset_id: str) -> None:
        """Record that ``upload_id`` was stored as ``dataset_id`` and drop its kept file."""
        check_id(upload_id, "upload")
        tmp = self.tmp_dir / f"{upload_id}.done.tmp"
        tmp.write_text(json.dumps({"id": dataset_id, "created": time.time()}))
        os.replace(tmp, self.uploads_dir / f"{upload_id}.done")
        (self.uploads_dir / upload_id).unlink(missing_ok=True)
        (self.uploads_dir / f"{upload_id}.json").unlink(missing_ok=True)

    def expire_uploads(self, ttl_s: float = UPLOAD_TTL_S) -> None:
        """Delete kept uploads (and confirmation records) older than ``ttl_s`` seconds."""
        cutoff = time.time() - ttl_s
        for f in self.uploads_dir.iterdir():
            try:
                if f.stat().st_mtime < cutoff:
                    f.unlink(missing_ok=True)
            except FileNotFoundError:  # removed meanwhile (a confirm, a discard)
                continue

    # ------------------------------------------------------------------ datasets
    def add_dataset(
        self, log: ImuLog, name: str, dataset_id: str | None = None, explicit_mapping: bool = False
    ) -> dict[str, Any]:
        """Store ``log`` (Parquet, then the catalog row) and return its metadata."""
        dataset_id = check_id(dataset_id or new_id(), "dataset")
        rel = f"datasets/{dataset_id}.parquet"
        write_parquet_atomic(_dataset_columns(log), self.data_dir / rel, self.tmp_dir)
        channels = channel_names(log)
        try:
            with self._tx() as db:
                db.execute(
                    "INSERT INTO datasets (id, name, created, n, rate, duration, channels,"
                    " units, warnings, has_reference, has_movement, file)"
                    " VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                    (
                        dataset_id,
                        clip(name, MAX_NAME_CHARS),
                        time.time(),
                        log.n,
                        float(log.rate),
                        log.duration,
                        json.dumps(channels),
                        json.dumps(dict(log.units)),
                        json.dumps(capped_warnings(log.warnings)),
                        int(log.q_ref is not None),
                        int(log.movement is not None),
                        rel,
                    ),
                )
                db.execute(
                    "INSERT INTO mappings (dataset_id, mapping, explicit) VALUES (?,?,?)",
                    (
                        dataset_id,
                        json.dumps(capped_mapping(dict(log.mapping))),
                        int(explicit_mapping),
                    ),
                )
        except sqlite3.IntegrityError as exc:
            (self.data_dir / rel).unlink(missing_ok=True)
            if "UNIQUE" in str(exc):
                raise InputError(f"dataset {dataset_id!r} already exists", 400) from None
            raise InputError(f"the log cannot be stored: {exc}", 400) from None
        meta = self.dataset(dataset_id)
        # the log as a read-back gives it: the loader's arrays (C-contiguous float64 triads)
        same = dataclasses.replace(
            log,
            acc=None if log.acc is None else np.ascontiguousarray(log.acc, dtype=np.float64),
            gyr=None if log.gyr is None else np.ascontiguousarray(log.gyr, dtype=np.float64),
            mag=None if log.mag is None else np.ascontiguousarray(log.mag, dtype=np.float64),
            q_ref=None if log.q_ref is None else np.ascontiguousarray(log.q_ref, dtype=np.float64),
            t=np.ascontiguousarray(log.t, dtype=np.float64),
            source=meta["name"],
        )
        self._remember(f"d:{dataset_id}", self._decoded(meta, same))
        return meta

    def is_empty(self) -> bool:
        return not self._query("SELECT 1 FROM datasets LIMIT 1")

    def _dataset_row(self, dataset_id: str) -> sqlite3.Row:
        check_id(dataset_id, "dataset")
        rows = self._query(
            "SELECT d.*, m.mapping, m.explicit FROM datasets d "
            "LEFT JOIN mappings m ON m.dataset_id = d.id WHERE d.id = ?",
            (dataset_id,),
        )
        if not rows:
            raise InputError(f"no dataset {dataset_id!r}", 404)
        return rows[0]

    @staticmethod
    def _dataset_meta(row: sqlite3.Row) -> dict[str, Any]:
        return {
            "id": row["id"],
            "name": row["name"],
            "created": row["created"],
            "n": row["n"],
            "rate": row["rate"],
            "duration": row["duration"],
            "channels": json.loads(row["channels"]),
            "sensors": sorted(
                {c.split("_")[0] for c in json.loads(row["channels"])}, key=SENSORS.index
            ),
            "units": json.loads(row["units"]),
            "mapping": json.loads(row["mapping"] or "{}"),
            "mapping_explicit": bool(row["explicit"]),
            "warnings": json.loads(row["warnings"]),
            "has_reference": bool(row["has_reference"]),
            "has_movement": bool(row["has_movement"]),
        }

    def dataset(self, dataset_id: str) -> dict[str, Any]:
        """Metadata of one dataset (InputError 404 when unknown)."""
        return self._dataset_meta(self._dataset_row(dataset_id))

    def datasets(self) -> list[dict[str, Any]]:
        """Metadata of every dataset, newest first."""
        rows = self._query(
            "SELECT d.*, m.mapping, m.explicit FROM datasets d "
            "LEFT JOIN mappings m ON m.dataset_id = d.id ORDER BY d.created DESC"
        )
        return [self._dataset_meta(r) for r in rows]

    def delete_dataset(self, dataset_id: str) -> None:
        row = self._dataset_row(dataset_id)
        runs = self._query("SELECT id, file FROM runs WHERE dataset_id = ?", (dataset_id,))
        with self._tx() as db:
            db.execute("DELETE FROM runs WHERE dataset_id = ?", (dataset_id,))
            db.execute("DELETE FROM mappings WHERE dataset_id = ?", (dataset_id,))
            db.execute("DELETE FROM datasets WHERE id = ?", (dataset_id,))
        with self._lock:
            self._cache.pop(f"d:{dataset_id}", None)
            self._readers.pop(dataset_id, None)
            for r in runs:
                self._cache.pop(f"r:{r['id']}", None)
        (self.data_dir / row["file"]).unlink(missing_ok=True)
        for r in runs:
            if r["file"]:
                (self.data_dir / r["file"]).unlink(missing_ok=True)

    def arrays(self, dataset_id: str) -> DatasetArrays:
        """The dataset's samples, decoded once and kept in the LRU."""
        key = f"d:{dataset_id}"
        hit = self._cached(key)
        if hit is not None:
            return hit  # type: ignore[no-any-return]
        meta, log = self._read_log(dataset_id)
        value = self._decoded(meta, log)
        self._remember(key, value)
        return value

    def _read_log(
        self, dataset_id: str, only: set[str] | None = None
    ) -> tuple[dict[str, Any], ImuLog]:
        """The dataset's metadata and its log read from its Parquet file (the columns ``only``
        when given), not kept."""
        row = self._dataset_row(dataset_id)
        meta = self._dataset_meta(row)
        return meta, _log_from_columns(meta, ParquetColumns(self.data_dir / row["file"], only))

    def sensor_log(self, dataset_id: str, sensor: str) -> ImuLog:
        """A log of the dataset holding ``sensor`` (every row): the decoded log when the LRU
        holds it, else t and that sensor's columns (and its update marks) read from the
        Parquet file and not kept, so a tuning that characterizes one sensor reads that sensor
        only, not the whole dataset."""
        hit = self._cached(f"d:{dataset_id}")
        if hit is not None:
            return hit.log  # type: ignore[no-any-return]
        only = {"t", UPDATES_PREFIX + sensor, *_column_names((sensor,))}
        return self._read_log(dataset_id, only)[1]

    def source(self, dataset_id: str) -> DatasetArrays | RowGroups:
        """Where a window or a preview reads a dataset from: its decoded arrays when the LRU
        holds them (right after the upload, or after a whole-log request), else its row-group
        reader, which decodes only the rows and columns a request asks for."""
        hit = self._cached(f"d:{dataset_id}")
        return hit if hit is not None else self.row_groups(dataset_id)

    def row_groups(self, dataset_id: str) -> RowGroups:
        """The dataset's row-group reader, kept (for ``cache_size`` datasets, beyond the LRU
        of decoded logs) with the overviews streamed into it; dropped when it is deleted."""
        row = self._dataset_row(dataset_id)
        with self._lock:
            hit = self._readers.get(dataset_id)
            if hit is not None:
                self._readers.move_to_end(dataset_id)
                return hit
        reader = RowGroups(self.data_dir / row["file"], self._dataset_meta(row))
        with self._lock:
            self._readers[dataset_id] = reader
            while len(self._readers) > max(1, self._cache_size):
                self._readers.popitem(last=False)
        return reader

    def _cached(self, key: str) -> Any:
        """The LRU's entry under ``key`` (marked most recent), or None."""
        with self._lock:
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
            return hit

    @staticmethod
    def _decoded(meta: dict[str, Any], log: ImuLog) -> DatasetArrays:
        """A dataset's log and its columns (views of the log's arrays) for the LRU."""
        return DatasetArrays(log=log, meta=meta)

    def _remember(self, key: str, value: Any) -> None:
        """Keep ``value`` in the LRU; evict the oldest beyond ``cache_size`` datasets (and as
        many runs) or ``cache_bytes`` of arrays, always keeping the newest entry."""
        with self._lock:
            self._cache[key] = value
            self._cache.move_to_end(key)
            while len(self._cache) > 1 and (
                len(self._cache) > self._cache_size * 2
                or sum(_nbytes(v) for v in self._cache.values()) > self._cache_bytes
            ):
                self._cache.popitem(last=False)

    def allan_cache(self, dataset_id: str) -> dict[str, Any] | None:
        row = self._dataset_row(dataset_id)
        return json.loads(row["allan"]) if row["allan"] else None

    def set_allan_cache(self, dataset_id: str, result: dict[str, Any]) -> None:
        with self._tx() as db:
            db.execute(
                "UPDATE datasets SET allan = ? WHERE id = ?", (json.dumps(result), dataset_id)
            )

    # ------------------------------------------------------------------ runs
    def add_run(self, dataset_id: str, request: dict[str, Any], job_id: str | None) -> str:
        self._dataset_row(dataset_id)
        run_id = new_id()
        with self._tx() as db:
            db.execute(
                "INSERT INTO runs (id, dataset_id, created, status, request, job_id)"
                " VALUES (?,?,?,?,?,?)",
                (run_id, dataset_id, time.time(), "queued", json.dumps(request), job_id),
            )
        return run_id

    def finish_run(
        self, run_id: str, table: pa.Table, params: dict[str, Any], summary: dict[str, Any]
    ) -> None:
        rel = f"runs/{run_id}.parquet"
        write_parquet_atomic(table, self.data_dir / rel, self.tmp_dir)
        with self._tx() as db:
            cur = db.execute(
                "UPDATE runs SET status='done', params=?, summary=?, file=? WHERE id=?",
                (json.dumps(params), json.dumps(summary), rel, run_id),
            )
            deleted = cur.rowcount == 0
        if deleted:  # the dataset (and this run's row) was deleted while it was computed
            (self.data_dir / rel).unlink(missing_ok=True)
            raise InputError(f"run {run_id!r}: its dataset was deleted while it ran", 410)

    def set_run_status(self, run_id: str, status: str, error: str | None = None) -> None:
        error = None if error is None else clip(error, 1000)
        with self._tx() as db:
            db.execute("UPDATE runs SET status=?, error=? WHERE id=?", (status, error, run_id))

    def delete_run(self, run_id: str) -> None:
        """Remove a run that never produced anything (its request was refused)."""
        with self._tx() as db:
            db.execute("DELETE FROM runs WHERE id = ?", (run_id,))

    def run(self, run_id: str) -> dict[str, Any]:
        check_id(run_id, "run")
        rows = self._query("SELECT * FROM runs WHERE id = ?", (run_id,))
        if not rows:
            raise InputError(f"no run {run_id!r}", 404)
        r = rows[0]
        return {
            "id": r["id"],
            "dataset_id": r["dataset_id"],
            "created": r["created"],
            "status": r["status"],
            "request": json.loads(r["request"]),
            "params": json.loads(r["params"]) if r["params"] else None,
            "summary": json.loads(r["summary"]) if r["summary"] else None,
            "error": r["error"],
            "job_id": r["job_id"],
            "file": r["file"],
        }

    def runs(self, dataset_id: str) -> list[dict[str, Any]]:
        self._dataset_row(dataset_id)
        rows = self._query(
            "SELECT id FROM runs WHERE dataset_id = ? ORDER BY created DESC", (dataset_id,)
        )
        return [self.run(r["id"]) for r in rows]

    def run_columns(self, run_id: str) -> RunArrays:
        """The stored columns of a finished run (filtered channels, attitude), LRU-cached."""
        key = f"r:{run_id}"
        hit = self._cached(key)
        if hit is not None:
            return hit  # type: ignore[no-any-return]
        info = self.run(run_id)
        if info["status"] != "done" or not info["file"]:
            raise InputError(f"run {run_id!r} is {info['status']}, not done", 400)
        value = RunArrays(read_parquet_columns(self.data_dir / info["file"]))
        self._remember(key, value)
        return value

    # ------------------------------------------------------------------ jobs
    def add_job(self, job_id: str, kind: str, dataset_id: str | None, run_id: str | None) -> None:
        now = time.time()
        with self._tx() as db:
            db.execute(
                "INSERT INTO jobs (id, kind, dataset_id, run_id, status, progress, message,"
                " created, updated) VALUES (?,?,?,?,?,?,?,?,?)",
                (job_id, kind, dataset_id, run_id, "queued", 0.0, "queued", now, now),
            )

    def update_job(
        self,
        job_id: str,
        status: str | None = None,
        progress: float | None = None,
        message: str | None = None,
        error: str | None = None,
    ) -> None:
        sets: list[str] = ["updated = ?"]
        args: list[object] = [time.time()]
        for col, val in (("status", status), ("progress", progress), ("message", message)):
            if val is not None:
                sets.append(f"{col} = ?")
                args.append(val)
        if error is not None:
            sets.append("error = ?")
            args.append(error)
        with self._tx() as db:
            db.execute(f"UPDATE jobs SET {', '.join(sets)} WHERE id = ?", (*args, job_id))

    def job(self, job_id: str) -> dict[str, Any]:
        check_id(job_id, "job")
        rows = self._query("SELECT * FROM jobs WHERE id = ?", (job_id,))
        if not rows:
            raise InputError(f"no job {job_id!r}", 404)
        return dict(rows[0])
