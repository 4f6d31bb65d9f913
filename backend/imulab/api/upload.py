"""Streaming upload bodies to disk with the size limit enforced while the bytes arrive.

FastAPI's ``UploadFile`` spools the whole body before a route runs; here ``request.stream()`` is
read chunk by chunk, so an oversized upload is refused (413) after ``max_upload_bytes`` bytes and
never fills the disk. A ``multipart/form-data`` body is parsed on the fly (python-multipart's
streaming parser): the part named ``file`` goes to the file, small text fields (``mapping``,
``filename``, ``name``) are kept in memory. Any other body is the file itself (``?filename=``).
"""

from __future__ import annotations

import asyncio
import re
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path

from fastapi import Request
from python_multipart.multipart import MultipartParser, parse_options_header

from imulab.errors import InputError
from imulab.io.loader import header_columns

MAX_FIELD_BYTES = 64 * 1024
SAFE_NAME = re.compile(r"[^A-Za-z0-9._ ()+-]")
MAX_COLUMNS_LISTED = 200
MAX_COLUMN_CHARS = 100


@dataclass(frozen=True)
class BodyDeadline:
    """How slowly a body may arrive: ``idle_s`` without a byte, or an average below
    ``min_rate`` bytes/s once ``grace_s`` seconds have passed, ends it with 408."""

    idle_s: float = 30.0
    min_rate: float = 16 * 1024
    grace_s: float = 20.0


async def _chunks(request: Request, deadline: BodyDeadline) -> AsyncIterator[bytes]:
    """The body's chunks as they arrive, with ``deadline`` enforced (InputError 408)."""
    stream = request.stream().__aiter__()
    start = time.monotonic()
    total = 0
    while True:
        try:
            chunk = await asyncio.wait_for(stream.__anext__(), deadline.idle_s)
        except StopAsyncIteration:
            return
        except asyncio.TimeoutError:
            raise InputError(
                f"upload stalled: no data for {deadline.idle_s:g} s", status_code=408
            ) from None
        total += len(chunk)
        elapsed = time.monotonic() - start
        if elapsed > deadline.grace_s and total < deadline.min_rate * elapsed:
            raise InputError(
                f"upload too slow: {total} bytes in {elapsed:.0f} s, below the "
                f"{deadline.min_rate:g} bytes/s this server needs",
                status_code=408,
            )
        yield chunk


@dataclass
class Received:
    """What a streamed upload produced: its byte count, file name and small form fields."""

    size: int = 0
    filename: str | None = None
    fields: dict[str, str] = field(default_factory=dict)


@dataclass
class _Part:
    """The multipart part being parsed: its field name and (small fields) its bytes."""

    name: str | None = None
    buf: bytearray = field(default_factory=bytearray)


def clean_filename(name: str | None) -> str | None:
    """The base name of a client-sent file name, stripped of path parts and odd characters."""
    if not name:
        return None
    base = re.split(r"[\\/]", name)[-1].strip()
    base = SAFE_NAME.sub("_", base)[:120]
    return base or None


def _too_large(limit: int) -> InputError:
    return InputError(
        f"upload larger than the limit of {limit} bytes ({limit / 2**20:.0f} MiB; the server's "
        "imulab serve --max-upload-mb, or IMULAB_MAX_UPLOAD_MB)",
        413,
    )


async def receive_to_file(
    request: Request, target: Path, limit: int, deadline: BodyDeadline | None = None
) -> Received:
    """Stream the request body (raw or multipart) into ``target``; InputError 413/400 on misuse,
    408 when it arrives slower than ``deadline`` allows.

    A multipart body must hold exactly one ``file`` part and end with its closing boundary (a
    truncated upload is refused, not stored)."""
    deadline = deadline or BodyDeadline()
    declared = request.headers.get("content-length")
    if declared and declared.isdigit() and int(declared) > limit + MAX_FIELD_BYTES * 4:
        raise _too_large(limit)
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    out = Received()
    total = 0
    with open(target, "wb") as fh:
        if ctype == b"multipart/form-data":
            boundary = params.get(b"boundary")
            if not boundary:
                raise InputError("multipart upload without a boundary in its Content-Type")
            state = _Part()
            headers: dict[bytes, bytes] = {}
            cur: dict[str, bytes] = {"field": b"", "value": b""}
            seen_file = False
            finished = False

            def on_header_field(data: bytes, start: int, end: int) -> None:
                cur["field"] += data[start:end]

            def on_header_value(data: bytes, start: int, end: int) -> None:
                cur["value"] += data[start:end]

            def on_header_end() -> None:
                headers[cur["field"].lower()] = cur["value"]
                cur["field"], cur["value"] = b"", b""

            def on_headers_finished() -> None:
                nonlocal seen_file
                _, opts = parse_options_header(headers.get(b"content-disposition", b""))
                name = opts.get(b"name", b"").decode("utf-8", "replace")
                state.name = name
                if name == "file":
                    if seen_file:
                        raise InputError('multipart upload with more than one "file" part')
                    seen_file = True
                    fname = opts.get(b"filename")
                    out.filename = fname.decode("utf-8", "replace") if fname else None
                state.buf = bytearray()
                headers.clear()

            def on_part_data(data: bytes, start: int, end: int) -> None:
                if state.name == "file":
                    out.size += end - start
                    fh.write(data[start:end])
                else:
                    state.buf += data[start:end]
                    if len(state.buf) > MAX_FIELD_BYTES:
                        raise InputError(f"form field {state.name!r} longer than 64 KiB")

            def on_part_end() -> None:
                if state.name is not None and state.name != "file":
                    out.fields[state.name] = bytes(state.buf).decode("utf-8", "replace")

            def on_end() -> None:
                nonlocal finished
                finished = True

            parser = MultipartParser(
                boundary,
                {
                    "on_header_field": on_header_field,
                    "on_header_value": on_header_value,
                    "on_header_end": on_header_end,
                    "on_headers_finished": on_headers_finished,
                    "on_part_data": on_part_data,
                    "on_part_end": on_part_end,
                    "on_end": on_end,
                },
            )
            async for chunk in _chunks(request, deadline):
                total += len(chunk)
                if total > limit + MAX_FIELD_BYTES * 4 or out.size > limit:
                    raise _too_large(limit)
                try:
                    parser.write(chunk)
                except InputError:
                    raise
                except Exception as exc:  # malformed multipart framing
                    raise InputError(f"malformed multipart upload: {exc}") from None
            if out.size > limit:
                raise _too_large(limit)
            if not seen_file:
                raise InputError('multipart upload without a "file" field')
            if not finished:
                raise InputError(
                    "multipart upload without its closing boundary: the body was cut short"
                )
        else:
            async for chunk in _chunks(request, deadline):
                total += len(chunk)
                if total > limit:
                    raise _too_large(limit)
                fh.write(chunk)
            out.size = total
    if out.size == 0:
        raise InputError("empty upload: the file has no bytes")
    return out


def sniff_columns(path: Path, limit: int = 65536) -> list[str]:
    """The header cells of a text log (gzip or plain), for the mapping editor: the loader's
    own header reader (:func:`imulab.io.loader.header_columns`) on the first ``limit`` bytes.
    Returns [] for a zip or when nothing looks like a header."""
    return [c[:MAX_COLUMN_CHARS] for c in header_columns(path, limit)[:MAX_COLUMNS_LISTED]]
