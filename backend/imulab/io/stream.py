"""A log file's decompressed text as a stream of bounded, line-aligned chunks.

A long log (10 million rows is over a GB of CSV) is never held as one text: :func:`open_text`
reads the file (or buffer) in small blocks, gunzips it on the fly (every member of a
multi-member gzip) and hands out chunks of about ``CHUNK_BYTES`` that end at a line break.
Every decompressed block is charged to the upload's :class:`Budget` and scanned by a
:class:`LineGuard` as it is produced, so a decompression bomb stops at the budget, and a file
of one endless line at ``MAX_LINE_BYTES``, after work proportional to the limit, not the bomb.
"""

from __future__ import annotations

import bz2
import io
import lzma
import queue
import threading
import types
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

import numpy as np
import zstandard

from imulab.errors import InputError

#: Longest line accepted (bytes): a header of 200 000 columns fits, a one-line bomb does not.
MAX_LINE_BYTES = 16 << 20
#: Most bytes one decompression step produces (the bomb check runs between steps).
DECOMPRESS_STEP = 1 << 20
GUNZIP_INPUT_STEP = 1 << 16  # compressed bytes fed to zlib at a time
#: Size of the line-aligned text chunks a long log is parsed in (bytes). Small enough that a
#: chunk is built and parsed in the CPU's L3 cache, and that its allocation (below glibc's
#: mmap threshold) reuses freed heap pages instead of faulting fresh ones in: on the 2-core VM,
#: 32 MiB chunks cost twice the page faults (790k against 350k for 5 M rows) and ~1 s of
#: system time more.
CHUNK_BYTES = 8 << 20
#: Largest text held whole (bytes): a phone export's members, the formats that parse all at
#: once. A CSV (plain, gzipped or the one log of a zip) is streamed and has only the budget as
#: its limit.
WHOLE_TEXT_BYTES = 1 << 30
GZIP_MAGIC = b"\x1f\x8b"
ZIP_MAGIC = b"PK\x03\x04"
#: The compressions a text may come in: (name, magic bytes, file suffix).
COMPRESSIONS = (
    ("gzip", GZIP_MAGIC, ".gz"),
    ("xz", b"\xfd7zXZ\x00", ".xz"),
    ("bzip2", b"BZh", ".bz2"),
    ("zstd", b"\x28\xb5\x2f\xfd", ".zst"),
)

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


class Budget:
    """How many decompressed bytes are left for one upload, over every layer of it.

    A gzip inside a zip inside a gzip draws on one budget: each layer's output is charged, so
    the whole file can never expand past the limit it started with (bytes).
    """

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.left = limit

    def charge(self, n: int, name: str) -> None:
        """Take ``n`` bytes; InputError 413 once more than ``limit`` bytes were taken."""
        self.left -= n
        if self.left < 0:
            raise InputError(
                f"{name}: decompresses to more than {self.limit} bytes (the limit)",
                status_code=413,
            )


class LineGuard:
    """Refuses a line longer than ``MAX_LINE_BYTES`` while the text is produced block by block
    (a one-line file would otherwise be decompressed in full and then scanned for a header)."""

    def __init__(self, name: str, line: Callable[[bool], int] | None = None) -> None:
        self.name = name
        self.run = 0  # bytes since the last line break
        self.breaks = 0  # line breaks seen so far: the current line is number breaks + 1
        # The long line's number, asked only for the message (no counting per block):
        # line(True) counts the breaks of the block being fed, line(False) those before it.
        self.line = line

    def feed(self, chunk: bytes | memoryview) -> None:
        chunk = bytes(chunk) if isinstance(chunk, memoryview) else chunk
        mark = line_mark(chunk)
        first = chunk.find(mark)
        if first < 0:
            self.run += len(chunk)
        else:
            self.run += first
            self._check(False)  # the line that ends in this block started before it
            if self.line is None:
                self.breaks += chunk.count(mark)
            self.run = len(chunk) - 1 - chunk.rfind(mark)
        self._check(True)

    def _check(self, this_block: bool) -> None:
        if self.run > MAX_LINE_BYTES:
            number = self.breaks + 1 if self.line is None else self.line(this_block)
            raise InputError(
                f"{self.name}: line {number} is longer than {MAX_LINE_BYTES >> 20} MiB, "
                "the line length limit; no IMU log has lines this long (is it one line without "
                "line breaks?)",
                status_code=413,
            )


Reader = Callable[[int], bytes]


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
    magic = COMPRESSIONS[3][1]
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
    """(name, suffix) of the compression whose magic ``first`` starts with, or None."""
    for kind, magic, suffix in COMPRESSIONS:
        if first[: len(magic)] == magic:
            return kind, suffix
    return None


def _decoded(read: Reader, kind: str) -> Iterator[bytes]:
    if kind == "gzip":
        return gunzip_blocks(read)
    if kind == "zstd":
        return _zstd_blocks(read)
    magic = next(m for k, m, _ in COMPRESSIONS if k == kind)
    make = lzma.LZMADecompressor if kind == "xz" else bz2.BZ2Decompressor
    return _stream_blocks(read, magic, make)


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
        for block in _decoded(bounded, found[0]):
            out.append(block)
            size += len(block)
            if size >= limit:
                break
    except EOFError:
        pass  # the head ends inside the stream
    except DECODE_ERRORS:
        return None
    return b"".join(out)[:limit]


def text_blocks(
    read: Reader, name: str, budget: Budget, first: bytes, guard: bool = True
) -> Iterator[bytes]:
    """The text of a source whose first bytes are ``first`` (then ``read`` for the rest):
    decompressed when it starts with the magic of one of ``COMPRESSIONS`` (gzip, xz, bzip2,
    zstd); every block charged to ``budget`` and (with ``guard``; :func:`line_chunks` checks
    them itself) scanned for over-long lines. InputError for truncated or corrupt data and for
    a name whose suffix (``.gz``, ``.xz``, ...) its content does not match."""
    lines = LineGuard(name) if guard else None
    pending = [first]

    def again(n: int) -> bytes:
        return pending.pop() if pending else read(n)

    found = compression_of(first)
    if found is None:
        refuse_compressed_name(name)
        blocks: Iterator[bytes] = iter(lambda: again(DECOMPRESS_STEP), b"")
        kind = "text"
    else:
        kind = found[0]
        blocks = _decoded(again, kind)
    errors = DECODE_ERRORS if found is not None else ()  # a plain file's read errors pass
    try:
        for block in blocks:
            budget.charge(len(block), name)
            if lines is not None:
                lines.feed(block)
            yield block
    except EOFError:
        raise InputError(f"{name}: {kind} data is truncated") from None
    except errors as exc:
        raise InputError(f"{name}: {kind} data is corrupt ({exc})") from None


def line_chunks(
    blocks: Iterator[bytes], size: int = CHUNK_BYTES, name: str = "<text>"
) -> Iterator[tuple[bytes, int]]:
    """(chunk, its line breaks) for the concatenated ``blocks`` cut into chunks of about
    ``size`` bytes, each ending just after a line break (LF; CR for a text without LF); the
    last chunk holds the rest. Only the blocks of the chunk being filled are held, each byte is
    copied once and counted once; a line longer than ``MAX_LINE_BYTES`` is refused as it
    grows (:class:`LineGuard`, its number counted only then)."""
    held: list[bytes] = []
    count = 0
    before = 0  # line breaks in the chunks handed out

    def line(this_block: bool) -> int:
        blocks = held if this_block else held[:-1]
        return before + sum(_breaks(b) for b in blocks) + 1

    guard = LineGuard(name, line)
    for block in blocks:
        held.append(block)
        count += len(block)
        guard.feed(block)
        while count >= size:
            cut = _line_end(block, size - (count - len(block)))
            if cut < 0:  # no line break in this block: the chunk grows by the next one
                break
            chunk = b"".join([*held[:-1], block[:cut]])
            block = block[cut:]
            held, count = [block], len(block)
            breaks = _breaks(chunk)
            before += breaks
            yield chunk, breaks
    if count:
        chunk = b"".join(held)
        yield chunk, _breaks(chunk)


def line_mark(data: bytes) -> bytes:
    """The byte that ends ``data``'s lines: LF, or CR in data without LF (old Mac text)."""
    return b"\n" if b"\n" in data else b"\r"


def _breaks(chunk: bytes) -> int:
    """Line breaks in ``chunk`` (numpy's count: 2.5x bytes.count, and without the GIL)."""
    mark = line_mark(chunk)[0]
    return int(np.count_nonzero(np.frombuffer(chunk, dtype=np.uint8) == mark))


def _line_end(block: bytes, at: int) -> int:
    """Where to cut ``block``: just after its last line break before ``at`` (else the first
    after it); -1 when it has none."""
    mark = line_mark(block)
    cut = block.rfind(mark, 0, max(at, 0))
    if cut < 0:
        cut = block.find(mark, max(at, 0))
    return cut + 1 if cut >= 0 else -1


class Prefetch:
    """The items of an iterator produced by a background thread, one ahead of the consumer.

    File reads and zlib release the GIL, so a text is decompressed while the previous chunk
    is parsed. An exception in the thread is raised where the consumer takes the item it
    failed on; :meth:`close` stops the thread (and waits for it) when the consumer stops early.
    """

    _DONE = object()

    def __init__(self, items: Iterator[Any]) -> None:
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=1)
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._work, args=(items,), name="imulab-text", daemon=True
        )
        self._thread.start()

    def _put(self, item: Any) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _work(self, items: Iterator[Any]) -> None:
        try:
            for item in items:
                if not self._put(item):
                    return
            self._put(self._DONE)
        except BaseException as exc:  # handed to the consumer, raised there
            self._put(exc)

    def __iter__(self) -> Iterator[Any]:
        return self

    def __next__(self) -> Any:
        item = self._queue.get()
        if item is self._DONE:
            self._queue.put(item)  # later calls end too
            raise StopIteration
        if isinstance(item, BaseException):
            raise item
        return item

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


class TextSource:
    """The decompressed text of a path, bytes or binary file object, chunk by chunk.

    ``head()`` gives the first chunk (reading only as much as it needs); ``single`` tells
    whether it is the whole text; ``rest()`` iterates the chunks after it with whether each
    is the last; ``read_all()`` joins everything (for formats that need the whole text at
    once); ``blocks()`` gives the text as decompressed, unchunked. At most three chunks are
    held at a time: the one being parsed, the next, and the one being decompressed.
    """

    def __init__(
        self,
        read: Reader,
        name: str,
        budget: Budget,
        closer: Any = None,
        reopen: Callable[[], IO[bytes]] | None = None,
    ) -> None:
        self.name = name
        self._close = closer
        self._reopen = reopen
        first = read(GUNZIP_INPUT_STEP)
        self._read, self._budget, self._first = read, budget, first
        self._blocks: Iterator[bytes] | None = None
        self._chunks: Prefetch | None = None
        self._head: bytes | None = None
        self._next: tuple[bytes, int] | None = None

    def blocks(self) -> Iterator[bytes]:
        """The text as the blocks it is decompressed in, line-checked (instead of
        :meth:`head` and :meth:`rest`: one way of reading a source)."""
        return text_blocks(self._read, self.name, self._budget, self._first)

    def head(self) -> bytes:
        """The first chunk of text (b"" for an empty file)."""
        if self._head is None:
            blocks = text_blocks(self._read, self.name, self._budget, self._first, guard=False)
            self._chunks = Prefetch(line_chunks(blocks, CHUNK_BYTES, self.name))
            first = next(self._chunks, None)
            self._head = b"" if first is None else first[0]
            self._next = next(self._chunks, None)
        return self._head

    @property
    def single(self) -> bool:
        """True when the first chunk is the whole text."""
        self.head()
        return self._next is None

    def rest(self) -> Iterator[tuple[bytes, int, bool]]:
        """(chunk, its line breaks, is it the last) for the chunks after :meth:`head`."""
        self.head()
        while self._next is not None:
            chunk, breaks = self._next
            self._next = None  # held by the caller now, not twice
            assert self._chunks is not None
            self._next = next(self._chunks, None)
            yield chunk, breaks, self._next is None

    @property
    def zipped(self) -> bool:
        """True when the text is a zip archive (as it is, or gzipped)."""
        return self._first[:4] == ZIP_MAGIC or self.head()[:4] == ZIP_MAGIC

    def archive(self) -> IO[bytes]:
        """The zip this source is, as a seekable binary file: the file or buffer itself when it
        is not gzipped and can be opened again (a path, bytes: nothing is read whole, and its
        compressed bytes are not charged as text), else the whole decompressed text in memory
        (:meth:`read_all`)."""
        if self._first[:4] == ZIP_MAGIC and self._reopen is not None:
            return self._reopen()
        return io.BytesIO(self.read_all())

    def read_all(self) -> bytes:
        """The whole text as one bytes object; InputError 413 beyond ``WHOLE_TEXT_BYTES``."""
        head = self.head()
        if self._next is None:
            return head
        out = bytearray(head)
        for chunk, _, _ in self.rest():
            out += chunk
            if len(out) > WHOLE_TEXT_BYTES:
                raise InputError(
                    f"{self.name}: decompresses to more than {WHOLE_TEXT_BYTES} bytes, the "
                    "limit for a file read whole (a zip or an app export); a plain or gzipped "
                    "CSV has no such limit",
                    status_code=413,
                )
        return bytes(out)

    def close(self) -> None:
        if self._chunks is not None:
            self._chunks.close()
        if self._close is not None:
            self._close()

    def __enter__(self) -> TextSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_log_file(path: Path) -> IO[bytes]:
    """``path`` opened for reading bytes; InputError (404 when it does not exist) naming it."""
    try:
        return open(path, "rb")  # noqa: SIM115 - the caller closes it
    except FileNotFoundError:
        raise InputError(f"{path}: no such file", status_code=404) from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a log file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror})") from None


def open_text(source: Any, filename: str | None, budget: Budget) -> TextSource:
    """A :class:`TextSource` over a path, bytes or a binary file object; ``filename`` names it
    in messages (default: the path's name, ``<bytes>`` or the file object's name)."""
    if isinstance(source, (str, Path)):
        path = Path(source)
        fh = open_log_file(path)
        return TextSource(
            fh.read, filename or path.name, budget, fh.close, lambda: open(path, "rb")
        )
    if isinstance(source, (bytes, bytearray, memoryview)):
        view = memoryview(source)
        pos = 0

        def read_view(n: int) -> bytes:
            nonlocal pos
            out = bytes(view[pos : pos + n])
            pos += len(out)
            return out

        def reopen() -> IO[bytes]:  # a zip reads bytes in place (BytesIO shares them)
            return io.BytesIO(source if isinstance(source, bytes) else bytes(view))

        return TextSource(read_view, filename or "<bytes>", budget, reopen=reopen)
    read = getattr(source, "read", None)
    if read is None:
        raise InputError(f"cannot read a log from a {type(source).__name__}")
    name = filename or str(getattr(source, "name", "") or "<buffer>")
    name = Path(name).name if name and not name.startswith("<") else name

    def read_file(n: int) -> bytes:
        out = read(n)
        return out.encode("utf-8") if isinstance(out, str) else bytes(out)

    return TextSource(read_file, name, budget)
