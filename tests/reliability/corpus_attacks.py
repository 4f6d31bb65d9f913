"""Bad inputs an attacker or a careless client sends (issue 15), in the same ``Case`` form as
corpus.py: generated on the fly, each "reject" (4xx with one short line containing every word
of ``words``) or "accept" (stored, with a warning containing every word of ``words``).

Sizes are kept small enough for a test run; the bombs are checked at full size in
test_attacks.py.
"""

from __future__ import annotations

import gzip
import io
import lzma
import zipfile

import numpy as np
import zstandard
from corpus import HEADER, Case, _csv, _rows


def _zip(members: dict[str, bytes], stored: bool = False) -> bytes:
    buf = io.BytesIO()
    method = zipfile.ZIP_STORED if stored else zipfile.ZIP_DEFLATED
    with zipfile.ZipFile(buf, "w", method) as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def many_members(n: int) -> bytes:
    """A zip of ``n`` tiny CSV members."""
    return _zip({f"part{i:06d}.csv": b"t,acc_x\n" for i in range(n)})


def duplicate_columns(n: int, rows: int = 12) -> bytes:
    """A valid log whose header repeats ``acc_x`` ``n`` more times (every copy ignored)."""
    header = "t,acc_x,acc_y,acc_z" + ",acc_x" * n
    tail = ",0" * n
    lines = [header] + [f"{i / 100:.2f},0.01,0.02,9.81{tail}" for i in range(rows)]
    return ("\n".join(lines) + "\n").encode()


def lookalike_header(name: str) -> bytes:
    """A log with gyr columns and accelerometer columns spelled ``name`` (x, y, z)."""
    header = HEADER.replace("acc_x", f"{name}_x").replace("acc_y", f"{name}_y")
    return _csv(_rows(), header.replace("acc_z", f"{name}_z")).encode()


def tiny_time_steps() -> bytes:
    """t = i * 1e-310 s: subnormal steps, a rate that overflows to infinity."""
    table = _rows(50)
    lines = [HEADER] + [
        ",".join([repr(i * 1e-310)] + [f"{v:.6g}" for v in row[1:]]) for i, row in enumerate(table)
    ]
    return ("\n".join(lines) + "\n").encode()


def cr_only() -> bytes:
    """A valid log with old Mac line ends (CR only)."""
    return _csv(_rows()).replace("\n", "\r").encode()


def nested_zip_gzip(text: bytes) -> bytes:
    """gzip(zip(stored member ``log.csv`` = text)): two layers that each hold the whole text."""
    return gzip.compress(_zip({"log.csv": text}, stored=True))


def corrupt_zip_member(text: bytes) -> bytes:
    """A zip whose deflated member has 16 bytes overwritten in its middle."""
    data = bytearray(_zip({"log.csv": text}))
    mid = len(data) // 3
    data[mid : mid + 16] = b"\xff" * 16
    return bytes(data)


def encrypted_zip(text: bytes) -> bytes:
    """A zip whose member claims to be encrypted (flag bit 0, local and central headers)."""
    data = bytearray(_zip({"log.csv": text}))
    data[6] |= 1
    central = data.find(b"PK\x01\x02")
    data[central + 8] |= 1
    return bytes(data)


def cases() -> list[Case]:
    """The attack cases (see the module docstring)."""
    valid = _csv(_rows()).encode()
    return [
        Case(
            "zip-many-members",
            "a zip listing 20 000 members",
            "many.zip",
            many_members(20_000),
            "reject",
            ("20000 members", "more than 1000"),
        ),
        Case(
            "duplicate-columns",
            "200 000 columns named acc_x",
            "dups.csv",
            duplicate_columns(200_000),
            "accept",
            ("ignored duplicate columns",),
        ),
        Case(
            "cyrillic-a",
            "accelerometer columns spelled with a Cyrillic a",
            "cyrillic.csv",
            lookalike_header("\u0430cc"),
            "accept",
            ("\u0430cc_x", "CYRILLIC", "acc_x"),
        ),
        Case(
            "fullwidth-acc",
            "accelerometer columns spelled in fullwidth letters",
            "fullwidth.csv",
            lookalike_header("\uff41\uff43\uff43"),
            "accept",
            ("\uff41\uff43\uff43_x", "fullwidth", "read as 'acc_x'"),
        ),
        Case(
            "subnormal-time",
            "t = i * 1e-310 s",
            "tiny.csv",
            tiny_time_steps(),
            "reject",
            ("sample rate",),
        ),
        Case("cr-only", "CR-only line ends", "mac.csv", cr_only(), "accept", ()),
        Case(
            "one-line-gzip",
            "gzip of one 40 MiB line",
            "line.csv.gz",
            gzip.compress(b"9" * (40 << 20), compresslevel=1),
            "reject",
            ("is longer than", "line length limit"),
        ),
        Case(
            "gzip-zip-layers",
            "gzip(zip(log)) with the log stored: two layers",
            "layers.csv.gz",
            nested_zip_gzip(valid),
            "accept",
            (),
        ),
        Case(
            "corrupt-zip-member",
            "a zip whose deflated log is corrupt",
            "broken.zip",
            corrupt_zip_member(valid * 20),
            "reject",
            ("cannot be extracted",),
        ),
        Case(
            "encrypted-zip",
            "a password-protected zip",
            "locked.zip",
            encrypted_zip(valid),
            "reject",
            ("encrypted",),
        ),
        Case(
            "truncated-xz",
            "an xz log cut short",
            "cut.csv.xz",
            lzma.compress(valid * 20)[:-64],
            "reject",
            ("xz data is truncated",),
        ),
        Case(
            "truncated-zstd",
            "a zstd log cut short (zstd's readers end there silently)",
            "cut.csv.zst",
            zstandard.ZstdCompressor().compress(valid * 20)[:-64],
            "reject",
            ("zstd data is truncated",),
        ),
        Case(
            "broken-parquet",
            "the Parquet magic and nothing readable",
            "bad.parquet",
            b"PAR1" + b"\x00" * 200 + b"PAR1",
            "reject",
            ("not a readable Parquet file",),
        ),
        Case(
            "nan-row-times",
            "a time column of NaN after the header",
            "nant.csv",
            _csv(np.column_stack([np.full(50, np.nan), _rows(50)[:, 1:]])).encode(),
            "reject",
            (),
        ),
    ]
