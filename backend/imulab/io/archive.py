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
from imulab.io.stream import DECOMPRESS_STEP, Budget, LineGuard

_LOG_SUFFIXES = (".csv", ".csv.gz", ".txt", ".tsv")
#: Most members a zip may list (a Sensor Logger export has about 15).
MAX_MEMBERS = 1000
#: File names listed in a message at most.
_LISTED = 10


def load_zip(
    data: bytes,
    name: str,
    mapping: Mapping[str, Any] | None,
    max_rows: int | None,
    limit: int | Budget,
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
        Largest decompressed size of all members together in bytes, or the budget left by the
        outer layers (InputError 413 beyond it).
    """
    budget = limit if isinstance(limit, Budget) else Budget(limit)
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise InputError(f"{name}: not a valid zip archive") from None
    infos = archive.infolist()
    if len(infos) > MAX_MEMBERS:
        raise InputError(
            f"{name}: the zip lists {len(infos)} members, more than {MAX_MEMBERS}; "
            "a zip must hold one log or a Sensor Logger export"
        )
    members = {}
    for info in infos:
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
            log: ImuLog = fmt.extra["read_zip"](archive, members, name, max_rows, budget)
            return log
    if len(members) != 1:
        names = sorted(i.filename[:80] for i in members.values())
        found = ", ".join(names[:_LISTED]) or "none"
        if len(names) > _LISTED:
            found += f", ... ({len(names)} files)"
        raise InputError(
            f"{name}: a zip must hold one log or a Sensor Logger export; CSV files found: {found}"
        )
    (info,) = members.values()
    text = _read_member(archive, info, name, budget)
    return load_text(text, f"{name}/{PurePosixPath(info.filename).name}", mapping, max_rows)[0]


def _read_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, budget: Budget
) -> bytes:
    """One member's text, read in steps charged to ``budget`` (a gzip member is unpacked on
    the same budget), with the line-length limit checked while it is read."""
    member = f"{name}/{info.filename[:120]}"
    if info.file_size > budget.left:
        raise InputError(
            f"{member}: decompresses to more than {budget.limit} bytes (the limit, over the "
            f"file's every layer): {info.file_size} bytes",
            status_code=413,
        )
    parts: list[bytes] = []
    guard = LineGuard(member)
    gzipped = False
    try:
        with archive.open(info) as fh:
            while chunk := fh.read(DECOMPRESS_STEP):
                budget.charge(len(chunk), member)
                gzipped = gzipped or (not parts and chunk[:2] == b"\x1f\x8b")
                if not gzipped:
                    guard.feed(chunk)
                parts.append(chunk)
    except (zipfile.BadZipFile, EOFError, OSError, NotImplementedError) as exc:
        raise InputError(f"{member}: cannot be extracted ({exc})") from None
    raw = b"".join(parts)
    if not gzipped:
        return raw
    budget.charge(-len(raw), member)  # the compressed bytes are not text: charge the output
    return _decompress(raw, member, budget)
