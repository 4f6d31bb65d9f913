"""Zip archives: one zipped log, or a phone export that a registered format claims.

A format claims a zip through ``extra["claims_zip"](archive, members)`` and reads it with
``extra["read_zip"](archive, members, name, max_rows, limit)`` (Sensor Logger:
:mod:`imulab.io.formats.sensor_logger`; phyphox: :mod:`imulab.io.formats.phyphox`). Any other
zip must hold exactly one log.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Mapping
from pathlib import PurePosixPath
from typing import Any

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io import formats
from imulab.io.loader import _decompress, load_text

_LOG_SUFFIXES = (".csv", ".csv.gz", ".txt", ".tsv")


def load_zip(
    data: bytes,
    name: str,
    mapping: Mapping[str, Any] | None,
    max_rows: int | None,
    limit: int,
) -> ImuLog:
    """Read a zip holding one log, or a Sensor Logger export (see the module docstring).

    Parameters
    ----------
    data:
        The archive's bytes.
    name:
        Its name, for messages.
    mapping, max_rows:
        As for :func:`imulab.io.loader.load` (a mapping applies to a single zipped log only).
    limit:
        Largest decompressed size of one member in bytes (InputError 413 beyond it).
    """
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise InputError(f"{name}: not a valid zip archive") from None
    members = {}
    for info in archive.infolist():
        path = PurePosixPath(info.filename)
        if info.is_dir() or "__MACOSX" in path.parts or path.name.startswith("."):
            continue
        if path.name.lower().endswith(_LOG_SUFFIXES):
            members[path.name.lower()] = info
    for fmt in formats.formats():  # phone exports: one CSV per sensor
        claims = fmt.extra.get("claims_zip")
        if claims is not None and claims(archive, members):
            if mapping:
                raise InputError(f"{name}: a mapping cannot be applied to a {fmt.label}")
            log: ImuLog = fmt.extra["read_zip"](archive, members, name, max_rows, limit)
            return log
    if len(members) != 1:
        found = ", ".join(sorted(i.filename for i in members.values())) or "none"
        raise InputError(
            f"{name}: a zip must hold one log or a Sensor Logger export; CSV files found: {found}"
        )
    (info,) = members.values()
    text = _read_member(archive, info, name, limit)
    return load_text(text, f"{name}/{PurePosixPath(info.filename).name}", mapping, max_rows)[0]


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, limit: int) -> bytes:
    member = f"{name}/{info.filename}"
    if info.file_size > limit:
        raise InputError(f"{member}: {info.file_size} bytes, more than the limit", status_code=413)
    try:
        with archive.open(info) as fh:
            raw = fh.read(limit + 1)
    except (zipfile.BadZipFile, EOFError, OSError, NotImplementedError) as exc:
        raise InputError(f"{member}: cannot be extracted ({exc})") from None
    if len(raw) > limit:
        raise InputError(f"{member}: decompresses to more than {limit} bytes", status_code=413)
    return _decompress(raw, member, limit)
