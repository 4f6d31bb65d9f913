"""The compressions a log's text may come in (gzip, xz, bzip2, zstd), decoded a bounded block
at a time.

Every decoder yields blocks of at most about ``DECOMPRESS_STEP`` bytes from input read
``GUNZIP_INPUT_STEP`` bytes at a time (zstd: ``ZSTD_INPUT_STEP``), so the caller
(:func:`imulab.io.stream.text_blocks`) charges each block to the upload's budget before the
next is made: a bomb stops at the limit after work proportional to it. Every stream or member
of a concatenation is read, up to the first bytes that do not start another; EOFError when the
input ends inside one.
"""

from __future__ import annotations

import bz2
import gzip
import lzma
import types
import zlib
from collections.abc import Callable, Iterator
from typing import Any

import zstandard

from imulab.errors import InputError

Reader = Callable[[int], bytes]

#: Most bytes one decompression step produces (the bomb check runs between steps).
DECOMPRESS_STEP = 1 << 20
GUNZIP_INPUT_STEP = 1 << 16  # compressed bytes fed to zlib at a time
GZIP_MAGIC = b"\x1f\x8b"
ZIP_MAGIC = b"PK\x03\x04"
#: The compressions a text may come in: (name, magic bytes, file suffix).
COMPRESSIONS = (
    ("gzip", GZIP_MAGIC, ".gz"),
    ("xz", b"\xfd7zXZ\x00", ".xz"),
    ("bzip2", b"BZh", ".bz2"),
    ("zstd", b"\x28\xb5\x2f\xfd", ".zst"),
)
_MAGIC = {kind: magic for kind, magic, _ in COMPRESSIONS}
#: File endings of a text log: plain, or compressed by one of COMPRESSIONS.
TEXT_LOG_SUFFIXES = (".csv", ".txt", ".tsv", *(".csv" + suffix for _, _, suffix in COMPRESSIONS))

_inflate: types.ModuleType = zlib
try:  # zlib-ng inflates about twice as fast as zlib, with the same interface and output
    from zlib_ng import zlib_ng

    _inflate = zlib_ng
except ImportError:  # pragma: no cover - a dependency; zlib does the same, slower
    pass
INFLATE_ERRORS: tuple[type[BaseException], ...] = (zlib.error, _inflate.error)
#: What a corrupt xz, bzip2 or zstd stream raises (bz2: OSError "Invalid data stream").
DECODE_ERRORS: tuple[type[BaseException], ...] = (
    *INFLATE_ERRORS,
    lzma.LZMAError,
    OSError,
    zstandard.ZstdError,
)


def raw_inflater() -> Any:
    """A decompressor of raw deflate data (a zip member's), zlib-ng's when installed."""
    return _inflate.decompressobj(wbits=-15)


def crc32(data: bytes, value: int = 0) -> int:
    """CRC-32 of data, continuing from value (zlib-ng's when installed: the same numbers)."""
    return int(_inflate.crc32(data, value))


def gunzip_blocks(read: Reader) -> Iterator[bytes]:
    """The decompressed bytes of the gzip that ``read(n)`` delivers, in blocks of at most
    ``DECOMPRESS_STEP`` bytes; every member of a multi-member gzip, up to the first bytes that
    do not start another member.

    Compressed input goes to zlib ``GUNZIP_INPUT_STEP`` bytes at a time, so its
    ``unconsumed_tail`` (a copy) stays small. EOFError when the input ends inside a member.
    """
    data = read(GUNZIP_INPUT_STEP)
    while data[:2] == GZIP_MAGIC:
        d = _inflate.decompressobj(wbits=31)
        while not d.eof:
            if not data:
                data = read(GUNZIP_INPUT_STEP)
                if not data:
                    raise EOFError
            block = d.decompress(data, DECOMPRESS_STEP)
            data = d.unconsumed_tail
            if block:
                yield block
        data = d.unused_data
        if len(data) < 2:
            data += read(GUNZIP_INPUT_STEP)


def _stream_blocks(read: Reader, magic: bytes, make: Callable[[], Any]) -> Iterator[bytes]:
    """:func:`gunzip_blocks` for xz or bzip2 (``make()`` an lzma / bz2 decompressor, whose
    ``decompress(data, max_length)`` bounds each block): every stream of a concatenation, up
    to the first bytes that do not start another. EOFError when the input ends inside one."""
    data = read(GUNZIP_INPUT_STEP)
    while data[: len(magic)] == magic:
        d = make()
        while not d.eof:
            if d.needs_input:
                if not data:
                    data = read(GUNZIP_INPUT_STEP)
                    if not data:
                        raise EOFError
                block, data = d.decompress(data, DECOMPRESS_STEP), b""
            else:  # output held back by max_length
                block = d.decompress(b"", DECOMPRESS_STEP)
            if block:
                yield block
        data = d.unused_data
        if len(data) < len(magic):
            data += read(GUNZIP_INPUT_STEP)


#: Compressed bytes fed to zstd at a time: its output per call is not bounded (one call may
#: inflate 1 KiB of a run of equal bytes to 32 MiB at most), so the input is, and the budget
#: is charged between calls.
ZSTD_INPUT_STEP = 1 << 10


def _zstd_blocks(read: Reader) -> Iterator[bytes]:
    """:func:`gunzip_blocks` for zstd: every frame, blocks of about ``DECOMPRESS_STEP`` bytes
    (the outputs of ``ZSTD_INPUT_STEP`` input bytes at a time gathered). EOFError when the
    input ends inside a frame (zstandard's readers end there without a word)."""
    magic = _MAGIC["zstd"]
    data = read(GUNZIP_INPUT_STEP)
    while data[:4] == magic:
        d = zstandard.ZstdDecompressor().decompressobj()
        held: list[bytes] = []
        size = at = 0  # at: the first byte of data not fed yet
        while not d.eof:
            if at >= len(data):
                data, at = read(GUNZIP_INPUT_STEP), 0
                if not data:
                    raise EOFError
            out = d.decompress(memoryview(data)[at : at + ZSTD_INPUT_STEP])
            at += ZSTD_INPUT_STEP
            if out:
                held.append(out)
                size += len(out)
            if size >= DECOMPRESS_STEP:
                yield b"".join(held)
                held, size = [], 0
        if held:
            yield b"".join(held)
        data = d.unused_data + data[at:]
        if len(data) < 4:
            data += read(GUNZIP_INPUT_STEP)


def compression_of(first: bytes) -> tuple[str, str] | None:
    """(name, suffix) of the compression whose magic ``first`` starts with, or None (bzip2's
    three letters must be followed by its block size, a digit 1 to 9: a text may start "BZh")."""
    for kind, magic, suffix in COMPRESSIONS:
        if first[: len(magic)] == magic:
            if kind == "bzip2" and not (len(first) > 3 and 0x31 <= first[3] <= 0x39):
                continue
            return kind, suffix
    return None


def decoded(read: Reader, kind: str) -> Iterator[bytes]:
    """The decoded blocks of the ``kind`` stream (a name of ``COMPRESSIONS``) ``read`` delivers."""
    if kind == "gzip":
        return gunzip_blocks(read)
    if kind == "zstd":
        return _zstd_blocks(read)
    magic = _MAGIC[kind]
    make = lzma.LZMADecompressor if kind == "xz" else bz2.BZ2Decompressor
    return _stream_blocks(read, magic, make)


#: Output names of formats imulab reads but does not write as text (a CSV under such a name
#: could not be read back).
NOT_TEXT_SUFFIXES = (".parquet", ".pq", ".ulg", ".bag", ".mcap", ".db3", ".zip", ".xlsx")


def refuse_not_text_name(name: str) -> None:
    """InputError when the output name ``name`` is one of a format that is not text (a CSV
    written under it would not be read back as CSV)."""
    lower = name.lower()
    for suffix in NOT_TEXT_SUFFIXES:
        if lower.endswith(suffix):
            raise InputError(
                f"{name}: the output is CSV text, which a {suffix} name would not read back as; "
                "name it .csv, or .csv.gz, .csv.xz, .csv.bz2, .csv.zst to compress it"
            )


def compressed_as_named(name: str, data: bytes) -> bytes:
    """The text ``data`` compressed as the file name ``name`` says (``.gz``, ``.xz``, ``.bz2``,
    ``.zst``: what the loader reads back), or unchanged (``.csv``, any other text name);
    InputError for a name of a format that is not text (``.parquet``, ``.ulg``, ``.zip``...)."""
    refuse_not_text_name(name)
    lower = name.lower()
    if lower.endswith(".gz"):
        return gzip.compress(data, compresslevel=1, mtime=0)
    if lower.endswith(".xz"):
        return lzma.compress(data, preset=1)
    if lower.endswith(".bz2"):
        return bz2.compress(data, compresslevel=9)
    if lower.endswith(".zst"):
        return zstandard.ZstdCompressor(level=3).compress(data)
    return data


def refuse_compressed_name(name: str) -> None:
    """InputError for a file whose content is not compressed although its name ends in a
    compression's suffix (``.gz``, ``.xz``, ``.bz2``, ``.zst``)."""
    for kind, _, suffix in COMPRESSIONS:
        if name.lower().endswith(suffix):
            raise InputError(f"{name}: the name ends in {suffix} but the content is not {kind}")


#: Compressed bytes read at most for a file's head (a bzip2 block is up to 900 kB).
HEAD_RAW_BYTES = 4 << 20


def decompressed_head(read: Reader, limit: int) -> bytes | None:
    """At most ``limit`` bytes of the text of the file that ``read(n)`` delivers: decompressed
    when it is compressed by one of ``COMPRESSIONS`` (reading up to ``HEAD_RAW_BYTES`` of it:
    block compressors give nothing before a whole block), plain as it is; None when it does not
    decompress. The head only: the rest is not read."""
    first = read(GUNZIP_INPUT_STEP)
    found = compression_of(first)
    if found is None:
        return (first + read(max(0, limit - len(first))))[:limit]
    pending = [first]
    taken = len(first)

    def bounded(n: int) -> bytes:
        nonlocal taken
        if pending:
            return pending.pop()
        data = read(min(n, max(0, HEAD_RAW_BYTES - taken)))
        taken += len(data)
        return data

    out: list[bytes] = []
    size = 0
    try:
        for block in decoded(bounded, found[0]):
            out.append(block)
            size += len(block)
            if size >= limit:
                break
    except EOFError:
        pass  # the head ends inside the stream
    except DECODE_ERRORS:
        return None
    return b"".join(out)[:limit]
