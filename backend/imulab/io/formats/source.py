"""Which registered format claims a source (a path, a ROS 2 bag folder or a buffer), as a path.

:func:`claimed_path` is what ``imulab.io.loader.load`` asks first: a binary format (ROS bag,
MCAP, PX4 ULog) reads from a path, so a buffer it claims is written to a temporary file named
like the upload (removed afterwards). Sources no format claims yield None and are read as text.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from imulab.errors import InputError
from imulab.io.formats import LogFormat, detect, formats

#: Bytes of the file's start given to the formats' ``sniff`` (zip local headers need more than 64).
HEAD_BYTES = 65536

Source = str | Path | bytes | bytearray | memoryview | IO[bytes]


def _head(path: Path) -> tuple[bytes, str]:
    """The first bytes and the name ``detect`` sees; a folder shows its ``metadata.yaml``."""
    if path.is_dir():
        meta = path / "metadata.yaml"
        if not meta.is_file():
            return b"", path.name
        path = meta
    with path.open("rb") as f:
        return f.read(HEAD_BYTES), path.name


def _claim(head: bytes, name: str) -> LogFormat | None:
    """The format claiming the file; InputError when only its name says binary format."""
    fmt = detect(head, name)
    if fmt is not None or not name:
        return fmt
    suffix = Path(name).suffix.lower()
    for known in formats():
        if suffix in known.suffixes and suffix != ".zip":
            raise InputError(
                f"{name}: named like a {known.label} file but its content is not one "
                f"(it starts with {head[:16]!r})"
            )
    return None


@contextmanager
def claimed_path(source: Source, filename: str | None) -> Iterator[tuple[LogFormat, Path] | None]:
    """(format, path to read) when a registered format claims ``source``, else None."""
    if isinstance(source, (str, Path)):
        path = Path(source)
        try:
            head, name = _head(path)
        except OSError:
            yield None  # the loader names the problem (no such file, unreadable)
            return
        shown = Path(filename).name if filename and path.is_file() else name
        fmt = _claim(head, shown)
        if fmt is None:
            yield None
        elif shown == path.name or path.is_dir():
            yield fmt, path
        else:  # a stored upload: the readers go by the suffix of the name the user gave
            with tempfile.TemporaryDirectory(prefix="imulab-log-") as tmp:
                link = Path(tmp) / shown
                link.symlink_to(path.resolve())
                yield fmt, link
        return
    if isinstance(source, (bytes, bytearray, memoryview)):
        head = bytes(source[:HEAD_BYTES])
    elif callable(getattr(source, "seek", None)) and callable(getattr(source, "read", None)):
        head = source.read(HEAD_BYTES)
        source.seek(0)
        head = head.encode("utf-8") if isinstance(head, str) else head
    else:
        yield None
        return
    name = Path(filename or "upload").name
    fmt = _claim(head, name)
    if fmt is None:
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="imulab-log-") as tmp:
        path = Path(tmp) / name
        with path.open("wb") as out:
            if isinstance(source, (bytes, bytearray, memoryview)):
                out.write(source)
            else:
                shutil.copyfileobj(source, out)
        yield fmt, path
