"""The text path's copy-free steps give the same log as the copying ones.

A plain body is parsed from a memoryview of the decompressed text, and gzip output grows in one
buffer; the oracles are the rewritten-body path (a comment line in the body forces it) and the
standard library's ``gzip.decompress``.
"""

from __future__ import annotations

import gzip
import io

import numpy as np

from imulab.io.export import write_csv
from imulab.io.loader import _decompress, load
from imulab.sim import simulate


def _csv_bytes() -> bytes:
    buf = io.BytesIO()
    write_csv(buf, simulate(duration=20.0, rate=100.0, profile="static", sensor="mpu6050").log)
    return buf.getvalue()


def test_plain_body_equals_rewritten_body() -> None:
    data = _csv_bytes()
    lines = data.split(b"\n")
    first_row = next(i for i, line in enumerate(lines) if line[:1].isdigit())
    # a comment line after the first data row makes the body a rewritten copy (bytes)
    commented = b"\n".join(lines[: first_row + 1] + [b"# a note"] + lines[first_row + 1 :])
    plain = load(data, filename="plain.csv")
    copied = load(commented, filename="commented.csv")
    for field in ("t", "acc", "gyr", "mag", "q_ref"):
        np.testing.assert_array_equal(getattr(plain, field), getattr(copied, field))
    assert plain.units == copied.units
    assert plain.rate == copied.rate


def test_gzip_growing_buffer_equals_gzip_decompress() -> None:
    data = _csv_bytes()
    two_members = gzip.compress(data[:5000]) + gzip.compress(data[5000:])
    out = _decompress(two_members, "x.csv.gz", 10 * len(data))
    assert out == gzip.decompress(two_members) == data
    np.testing.assert_array_equal(load(two_members, filename="x.csv.gz").acc, load(data).acc)
