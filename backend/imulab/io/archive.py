"""Zip archives: one zipped log, or a phone export that a registered format claims.

A format claims a zip through ``extra["claims_zip"](archive, members)`` and reads it with
``extra["read_zip"](archive, members, name, max_rows, limit)`` (Sensor Logger:
:mod:`imulab.io.formats.sensor_logger`; phyphox: :mod:`imulab.io.formats.phyphox`). Any other
zip must hold exactly one log.
"""

from __future__ import annotations

import contextlib
import io
import struct
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import PurePosixPath
from typing import IO, Any

from imulab.core.log import ImuLog
from imulab.errors import InputError, OverLimit
from imulab.io import formats
from imulab.io.compression import (
    DECOMPRESS_STEP,
    GUNZIP_INPUT_STEP,
    INFLATE_ERRORS,
    TEXT_LOG_SUFFIXES,
    compression_of,
    crc32,
    raw_inflater,
)
from imulab.io.loader import _decompress, load_csv
from imulab.io.stream import WHOLE_TEXT_BYTES, Budget, LineGuard, TextSource

#: Most members a zip may list (a Sensor Logger export has about 15).
MAX_MEMBERS = 1000
#: File names listed in a message at most.
_LISTED = 10
#: What a member that cannot be extracted raises while it is read (a corrupt deflate stream:
#: zlib.error; a bad CRC: BadZipFile; an unsupported method or an encrypted member:
#: NotImplementedError / RuntimeError).
_EXTRACT_ERRORS: tuple[type[BaseException], ...] = (
    zipfile.BadZipFile,
    *INFLATE_ERRORS,
    EOFError,
    OSError,
    NotImplementedError,
    RuntimeError,
)


def load_zip(
    data: bytes | IO[bytes],
    name: str,
    mapping: Mapping[str, Any] | None,
    max_rows: int | None,
    limit: int | Budget,
) -> ImuLog:
    """Read a zip holding one log, or a Sensor Logger export (see the module docstring).

    A single log is streamed from its member as a CSV file is (decompressed and parsed in
    chunks: its length is bounded by the budget alone); the members of a phone export are read
    whole, at most ``WHOLE_TEXT_BYTES`` together.

    Parameters
    ----------
    data:
        The archive's bytes, or a seekable binary file of them.
    name:
        Its name, for messages.
    mapping, max_rows:
        As for :func:`imulab.io.loader.load` (a mapping applies to a single zipped log only).
    limit:
        Largest decompressed size of all members together in bytes, or the budget left by the
        outer layers (InputError 413 beyond it).
    """
    budget = limit if isinstance(limit, Budget) else Budget(limit)
    fp = io.BytesIO(data) if isinstance(data, bytes) else data
    try:
        archive = zipfile.ZipFile(fp)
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
        if path.name.lower().endswith(TEXT_LOG_SUFFIXES):
            if info.flag_bits & 0x1:
                raise InputError(
                    f"{name}/{info.filename[:120]}: the member is encrypted (a password-"
                    "protected zip); unpack it first, or zip the log without a password"
                )
            members[path.name.lower()] = info
    for fmt in formats.formats():  # phone exports: one CSV per sensor
        claims = fmt.extra.get("claims_zip")
        if claims is not None and _claims(claims, archive, members, name):
            if mapping:
                raise InputError(f"{name}: a mapping cannot be applied to a {fmt.label}")
            whole = Budget(min(budget.left, WHOLE_TEXT_BYTES))  # its members are held whole
            log: ImuLog = fmt.extra["read_zip"](archive, members, name, max_rows, whole)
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
    return _stream_member(archive, fp, info, name, mapping, max_rows, budget)


def _claims(
    claims: Any, archive: zipfile.ZipFile, members: dict[str, zipfile.ZipInfo], name: str
) -> bool:
    """A format's ``claims_zip`` (which may read the members' first bytes); InputError when a
    member it reads cannot be extracted."""
    try:
        return bool(claims(archive, members))
    except _EXTRACT_ERRORS as exc:
        raise InputError(f"{name}: a member cannot be extracted ({exc})") from None


def _stream_member(
    archive: zipfile.ZipFile,
    fp: IO[bytes],
    info: zipfile.ZipInfo,
    name: str,
    mapping: Mapping[str, Any] | None,
    max_rows: int | None,
    budget: Budget,
) -> ImuLog:
    """The log of one member of the archive read from fp, streamed
    (:func:`imulab.io.loader.load_csv`): inflated in blocks charged to ``budget`` (a deflated
    member by :class:`Inflated`, any other by zipfile; a gzipped member gunzipped on the way),
    cut into chunks and parsed as they come."""
    where = f"{name}/{info.filename[:120]}"
    _check_declared_size(info, where, budget)
    with contextlib.ExitStack() as stack:
        read: Callable[[int], bytes]
        with _extracting(where):
            if info.compress_type == zipfile.ZIP_DEFLATED:
                read = Inflated(fp, info).read
            else:
                read = stack.enter_context(archive.open(info)).read

        def extract(n: int) -> bytes:
            with _extracting(where):
                return read(n)

        member = f"{name}/{PurePosixPath(info.filename).name}"
        source = stack.enter_context(TextSource(extract, member, budget))
        return load_csv(source, mapping, max_rows)


@contextlib.contextmanager
def _extracting(where: str) -> Iterator[None]:
    """What reading a member raises (``_EXTRACT_ERRORS``) as an InputError naming it; the
    parse's own errors pass."""
    try:
        yield
    except _EXTRACT_ERRORS as exc:
        raise InputError(f"{where}: cannot be extracted ({exc})") from None


#: The fixed part of a zip's local file header: signature, version, flags, method, time, date,
#: CRC-32, sizes, and the lengths of the name and extra field that follow it.
_LOCAL_HEADER = struct.Struct("<4s5H3L2H")


class Inflated:
    """``read(n)`` over a deflated member of the zip in fp: its data located from the local
    header, inflated by zlib-ng (about twice zipfile's zlib on this machine), in blocks of at
    most ``DECOMPRESS_STEP`` bytes, its CRC-32 and length checked at the end (BadZipFile, as
    zipfile). b"" once the member is done. fp must not be read by anything else meanwhile."""

    def __init__(self, fp: IO[bytes], info: zipfile.ZipInfo) -> None:
        fp.seek(info.header_offset)
        fields = _LOCAL_HEADER.unpack(_read_exactly(fp, _LOCAL_HEADER.size))
        if fields[0] != b"PK\x03\x04":
            raise zipfile.BadZipFile(f"bad local header of {info.filename!r}")
        fp.seek(info.header_offset + _LOCAL_HEADER.size + fields[-2] + fields[-1])
        self._fp, self._info = fp, info
        self._left = info.compress_size  # compressed bytes not yet read
        self._inflate = raw_inflater()
        self._crc = self._size = 0

    def read(self, n: int = DECOMPRESS_STEP) -> bytes:
        while not self._inflate.eof:
            data = self._inflate.unconsumed_tail
            if not data:
                data = self._fp.read(min(GUNZIP_INPUT_STEP, self._left))
                self._left -= len(data)
                if not data:
                    raise EOFError(f"{self._info.filename!r} ends inside its deflated data")
            out = self._inflate.decompress(data, min(n, DECOMPRESS_STEP))
            if out:
                self._crc = crc32(out, self._crc)
                self._size += len(out)
                return bytes(out)
        self._check()
        return b""

    def _check(self) -> None:
        if self._size != self._info.file_size or self._crc != self._info.CRC:
            raise zipfile.BadZipFile(f"Bad CRC-32 or size for file {self._info.filename!r}")


def _read_exactly(fp: IO[bytes], n: int) -> bytes:
    data = fp.read(n)
    if len(data) != n:
        raise EOFError("the zip ends inside a local header")
    return data


def _check_declared_size(info: zipfile.ZipInfo, member: str, budget: Budget) -> None:
    """InputError 413 when the member says it is larger than the budget left (before any
    work; a member that lies about its size is stopped by the budget as it is read)."""
    if info.file_size > budget.left:
        raise OverLimit(
            f"{member}: decompresses to more than {budget.limit} bytes (the limit, over the "
            f"file's every layer): {info.file_size} bytes"
        )


def _read_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, budget: Budget
) -> bytes:
    """One member's text, read in steps charged to ``budget`` (a compressed member, gzip or
    another of ``COMPRESSIONS``, is unpacked on the same budget), with the line-length limit
    checked while it is read."""
    member = f"{name}/{info.filename[:120]}"
    _check_declared_size(info, member, budget)
    parts: list[bytes] = []
    guard = LineGuard(member)
    gzipped = False
    try:
        with archive.open(info) as fh:
            while chunk := fh.read(DECOMPRESS_STEP):
                budget.charge(len(chunk), member)
                gzipped = gzipped or (not parts and compression_of(chunk) is not None)
                if not gzipped:
                    guard.feed(chunk)
                parts.append(chunk)
    except _EXTRACT_ERRORS as exc:
        raise InputError(f"{member}: cannot be extracted ({exc})") from None
    raw = b"".join(parts)
    if not gzipped:
        return raw
    budget.charge(-len(raw), member)  # the compressed bytes are not text: charge the output
    return _decompress(raw, member, budget)
