"""A log file's decompressed text as a stream of bounded, line-aligned chunks.

A long log (10 million rows is over a GB of CSV) is never held as one text: :func:`open_text`
reads the file (or buffer) in small blocks, decompresses it on the fly (gzip, xz, bzip2, zstd:
:mod:`imulab.io.compression`, every member of a concatenation) and hands out chunks of about
``CHUNK_BYTES`` that end at a line break.
Every decompressed block is charged to the upload's :class:`Budget` and scanned by a
:class:`LineGuard` as it is produced, so a decompression bomb stops at the budget, and a file
of one endless line at ``MAX_LINE_BYTES``, after work proportional to the limit, not the bomb.
"""

from __future__ import annotations

import io
import queue
import threading
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

from imulab.errors import InputError, OverLimit
from imulab.io.compression import (  # noqa: F401  (the step sizes re-exported: the loader's limits)
    DECODE_ERRORS,
    DECOMPRESS_STEP,
    GUNZIP_INPUT_STEP,
    GZIP_MAGIC,
    ZIP_MAGIC,
    Reader,
    compression_of,
    decoded,
    refuse_compressed_name,
)
from imulab.io.numeric_csv import census

#: Longest line accepted (bytes): a header of 200 000 columns fits, a one-line bomb does not.
MAX_LINE_BYTES = 16 << 20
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
            raise OverLimit(f"{name}: decompresses to more than {self.limit} bytes (the limit)")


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
        blocks = decoded(again, kind)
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
) -> Iterator[tuple[bytes, int, frozenset[bytes]]]:
    """(chunk, its line breaks, which of ``numeric_csv.MARKS`` it holds) for the concatenated
    ``blocks`` cut into chunks of about ``size`` bytes, each ending just after a line break (LF;
    CR for a text without LF); the last chunk holds the rest. Only the blocks of the chunk being
    filled are held, each byte is copied once and read once more (:func:`census`); a line longer
    than ``MAX_LINE_BYTES`` is refused as it grows (:class:`LineGuard`, its number counted only
    then)."""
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
            breaks, marks = census(chunk)
            before += breaks
            yield chunk, breaks, marks
    if count:
        chunk = b"".join(held)
        yield chunk, *census(chunk)


def line_mark(data: bytes) -> bytes:
    """The byte that ends ``data``'s lines: LF, or CR in data without LF (old Mac text)."""
    return b"\n" if b"\n" in data else b"\r"


def _breaks(chunk: bytes) -> int:
    """Line breaks in ``chunk`` (LF, or CR without LF)."""
    return census(chunk)[0]


def _line_end(block: bytes, at: int) -> int:
    """Where to cut ``block``: just after its last line break before ``at`` (else the first
    after it); -1 when it has none."""
    mark = line_mark(block)
    cut = block.rfind(mark, 0, max(at, 0))
    if cut < 0:
        cut = block.find(mark, max(at, 0))
    return cut + 1 if cut >= 0 else -1


#: A chunk of text after a source's head (:meth:`TextSource.rest`): its bytes, its line breaks,
#: whether it is the last, and which of ``numeric_csv.MARKS`` it holds.
Piece = tuple[bytes, int, bool, frozenset[bytes]]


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
        self._next: tuple[bytes, int, frozenset[bytes]] | None = None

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

    def rest(self) -> Iterator[Piece]:
        """(chunk, its line breaks, is it the last, which of ``numeric_csv.MARKS`` it holds)
        for the chunks after :meth:`head`."""
        self.head()
        while self._next is not None:
            chunk, breaks, marks = self._next
            self._next = None  # held by the caller now, not twice
            assert self._chunks is not None
            self._next = next(self._chunks, None)
            yield chunk, breaks, self._next is None, marks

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
        for chunk, *_ in self.rest():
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
