"""The bad-input corpus: every broken log a device or a user produces, generated on the fly.

Each case is (name, what it is, file name, bytes, expected): expected is "reject" (exit code 2 /
HTTP 4xx with a message containing every word of ``words``, what names the problem: the column,
the line, the limit; from the command line also the file name and ``cli_words``; and none of
``forbid`` nor :data:`INTERNALS`) or "accept" (it is a valid, if odd, log: it loads, with
warnings where due). Used by tests/reliability and scripts/bad_input_table.py.
"""

from __future__ import annotations

import gzip
import io
import json
import zipfile
from dataclasses import dataclass, field

import numpy as np

HEADER = "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z"

#: Wording of library internals that a user's message must never show (case-insensitive).
INTERNALS = (
    "straddl",
    "block boundar",
    "pyarrow",
    "arrow",
    "traceback",
    "field larger than",
    "csv.error",
    "exception",
    "errno",
    "dtype",
    "numpy",
    "codec",
    "internal error",
)


@dataclass(frozen=True)
class Case:
    name: str
    what: str
    filename: str
    data: bytes
    expected: str  # "reject" | "accept"
    words: tuple[str, ...] = field(default=())  # the message holds each (case-insensitive)
    cli_words: tuple[str, ...] = field(default=())  # ... and, from the command line, these
    forbid: tuple[str, ...] = field(default=())  # it holds none of these, nor of INTERNALS


def _corrupt_byte(text: str, line: int) -> bytes:
    """``text`` with a 0xdd byte in the fifth field of its 0-based line ``line``."""
    lines = text.encode().split(b"\n")
    cells = lines[line].split(b",")
    cells[4] = cells[4][:2] + b"\xdd" + cells[4][2:]
    lines[line] = b",".join(cells)
    return b"\n".join(lines)


def _rows(n: int = 200, fs: float = 100.0, seed: int = 0) -> np.ndarray:
    """(n, 7) a valid static log: t, acc (m/s^2), gyr (rad/s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    acc = np.array([0.0, 0.0, 9.81]) + 0.02 * rng.standard_normal((n, 3))
    gyr = 0.001 * rng.standard_normal((n, 3))
    return np.column_stack([t, acc, gyr])


def _csv(table: np.ndarray, header: str = HEADER, sep: str = ",") -> str:
    lines = [header.replace(",", sep)]
    lines += [sep.join(f"{v:.9g}" for v in row) for row in table]
    return "\n".join(lines) + "\n"


def _with_cell(row: int, col: int, text: str) -> bytes:
    lines = _csv(_rows()).splitlines()
    cells = lines[row].split(",")
    cells[col] = text
    lines[row] = ",".join(cells)
    return ("\n".join(lines) + "\n").encode()


def _quat_log(q: np.ndarray) -> bytes:
    table = _rows(len(q))
    return _csv(np.column_stack([table, q]), HEADER + ",qw,qx,qy,qz").encode()


def _gzip_bomb(decompressed_bytes: int) -> bytes:
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", compresslevel=9) as gz:
        gz.write((HEADER + "\n").encode())
        chunk = b"0," * (1 << 19)
        for _ in range(decompressed_bytes // len(chunk)):
            gz.write(chunk)
    return buf.getvalue()


def _zip(text: str) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        z.writestr("Accelerometer.csv", text)
    return buf.getvalue()


def cases(bomb_bytes: int = 64 << 20) -> list[Case]:
    """The corpus (at least 30 cases). ``bomb_bytes``: decompressed size of the gzip bomb."""
    valid = _csv(_rows())
    n = 200
    t_dup = _rows()
    t_dup[50, 0] = t_dup[49, 0]
    t_dec = _rows()
    t_dec[80, 0] = t_dec[70, 0]
    t_gap = _rows()
    t_gap[100:, 0] += 5.0
    nan_run = _rows()
    nan_run[20:40, 4] = np.nan
    inf_val = _rows()
    inf_val[7, 2] = np.inf
    q_zero = np.zeros((n, 4))
    q_some_zero = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    q_some_zero[10:20] = 0.0
    q_norm2 = np.tile([2.0, 0.0, 0.0, 0.0], (n, 1))
    nan_time = _rows()
    nan_time[30, 0] = np.nan
    t0_ns = 1_700_000_000_000_000_000
    ns_rows = [
        f"{t0_ns + i * 10_000_000}," + ",".join(f"{v:.9g}" for v in r[1:])
        for i, r in enumerate(_rows())
    ]
    ns_epoch = ("\n".join(["t [ns],acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z", *ns_rows]) + "\n").encode()
    long_line = valid.splitlines()
    long_line[5] = long_line[5] + "," + "9" * 2_000_000
    mixed_comma = valid.replace(",", ";").splitlines()
    for i in range(1, 40):
        mixed_comma[i] = mixed_comma[i].replace(".", ",")
    truncated = gzip.compress(valid.encode())[:-40]
    garbage = np.random.default_rng(1).integers(0, 256, 4096, dtype=np.uint8).tobytes()
    ten_cols = (
        ",".join(f"col{i}" for i in range(10))
        + "\n"
        + "\n".join(",".join(str(i * j) for j in range(10)) for i in range(50))
    )
    return [
        Case("empty", "a file of 0 bytes", "empty.csv", b"", "reject", ("empty",)),
        Case("blank", "only blank lines", "blank.csv", b"\n\n  \n", "reject", ("empty",)),
        Case(
            "header-only",
            "a header and no rows",
            "h.csv",
            (HEADER + "\n").encode(),
            "reject",
            ("no data", "line 1"),
        ),
        Case(
            "binary",
            "random binary bytes",
            "garbage.csv",
            garbage,
            "reject",
            ("binary", "nul byte", "offset"),
            forbid=("delimiter",),
        ),
        Case(
            "nul-bytes",
            "a file of NUL bytes",
            "zeros.csv",
            b"\0" * 10000,
            "reject",
            ("binary", "offset 0"),
            forbid=("delimiter",),
        ),
        Case(
            "pipe-delimiter",
            "fields separated by '|'",
            "pipe.csv",
            _csv(_rows(), sep="|").encode(),
            "accept",
        ),
        Case(
            "semicolon-decimal-comma",
            "';' separated with decimal commas",
            "dc.csv",
            valid.replace(",", ";").replace(".", ",").encode(),
            "accept",
        ),
        Case(
            "mixed-decimal-commas",
            "';' separated, decimal commas on some rows only "
            "(each value is unambiguous: loads with a warning)",
            "mixed.csv",
            ("\n".join(mixed_comma) + "\n").encode(),
            "accept",
        ),
        Case(
            "text-in-number",
            "the word 'abc' in acc_x, data row 5",
            "text.csv",
            _with_cell(5, 1, "abc"),
            "reject",
            ("acc_x", "'abc'", "line 6"),
        ),
        Case(
            "nan-run",
            "a run of NaN in gyr_x",
            "nan.csv",
            _csv(nan_run).encode(),
            "reject",
            ("gyr_x", "nan", "line 22"),
        ),
        Case(
            "inf-value",
            "inf in acc_y",
            "inf.csv",
            _csv(inf_val).encode(),
            "reject",
            ("acc_y", "infinite", "line 9"),
        ),
        Case(
            "huge-value",
            "1e308 g overflows on conversion",
            "huge.csv",
            _csv(_rows(), "t,acc_x (g),acc_y (g),acc_z (g),gyr_x,gyr_y,gyr_z")
            .replace("9.8", "1e308", 1)
            .encode(),
            "reject",
            ("acc_z", "infinite", "line 2"),
        ),
        Case(
            "duplicate-time",
            "two rows with the same timestamp",
            "dup.csv",
            _csv(t_dup).encode(),
            "reject",
            ("time", "repeats", "line 52"),
        ),
        Case(
            "decreasing-time",
            "time goes backwards at one row",
            "dec.csv",
            _csv(t_dec).encode(),
            "reject",
            ("time", "backwards", "line 82"),
        ),
        Case(
            "constant-time",
            "every timestamp equal",
            "const.csv",
            _csv(np.column_stack([np.zeros(n), _rows()[:, 1:]])).encode(),
            "reject",
            ("time", "repeats", "line 3"),
        ),
        Case("gap", "a 5 s gap in a 100 Hz log", "gap.csv", _csv(t_gap).encode(), "accept"),
        Case(
            "single-column",
            "one column of numbers",
            "one.csv",
            ("x\n" + "\n".join(str(i) for i in range(100))).encode(),
            "reject",
            ("one column", "acc_x", "gyr_x"),
            forbid=("delimiter",),
        ),
        Case(
            "ten-unknown-columns",
            "10 columns, none an IMU channel",
            "ten.csv",
            ten_cols.encode(),
            "reject",
            ("col0", "acc_x"),
        ),
        Case(
            "time-only",
            "a time column and nothing else",
            "t.csv",
            ("t\n" + "\n".join(str(i / 100) for i in range(100))).encode(),
            "reject",
            ("one column", "acc_x", "gyr_x"),
            forbid=("delimiter",),
        ),
        Case(
            "long-line",
            "a 2 MB line",
            "long.csv",
            ("\n".join(long_line) + "\n").encode(),
            "reject",
            ("line 6", "limit"),
        ),
        Case(
            "ragged-rows",
            "a row with fewer fields",
            "ragged.csv",
            valid.replace(valid.splitlines()[9], "0.08,1,2").encode(),
            "reject",
            ("line 10", "3 fields", "7"),
        ),
        Case(
            "gzip-bomb",
            f"gzip that inflates to {bomb_bytes >> 20} MiB of '0,'",
            "bomb.csv.gz",
            _gzip_bomb(bomb_bytes),
            "reject",
            ("limit",),
            cli_words=("line 2", "line length limit"),
        ),
        Case(
            "truncated-gzip",
            "a gzip cut short",
            "cut.csv.gz",
            truncated,
            "reject",
            ("gzip", "truncated"),
        ),
        Case(
            "fake-gzip",
            "a .gz name on plain text",
            "fake.csv.gz",
            b"not gzip at all\n1,2,3\n",
            "reject",
            (".gz", "not gzip"),
        ),
        Case(
            "three-samples",
            "a valid log of 3 samples",
            "three.csv",
            _csv(_rows(3)).encode(),
            "reject",
            ("3 samples", "10"),
        ),
        Case(
            "quaternion-zeros",
            "a reference quaternion of zeros on every row",
            "qz.csv",
            _quat_log(q_zero),
            "reject",
            ("quaternion", "zero"),
        ),
        Case(
            "quaternion-some-zeros",
            "10 zero quaternion rows (lost tracking)",
            "qsz.csv",
            _quat_log(q_some_zero),
            "accept",
        ),
        Case(
            "quaternion-not-unit",
            "a reference quaternion of norm 2",
            "q2.csv",
            _quat_log(q_norm2),
            "reject",
            ("quaternion", "unit norm", "line 2"),
        ),
        Case(
            "html",
            "a web page saved as .csv",
            "page.csv",
            b"<!doctype html><html><body><table><tr><td>1</td></tr></table></body></html>\n",
            "reject",
            ("no accelerometer", "acc_x"),
        ),
        Case(
            "json",
            "a JSON document",
            "data.csv",
            json.dumps({"acc": [[0, 0, 9.81]] * 20}).encode(),
            "reject",
            ("no accelerometer", "acc_x"),
        ),
        Case(
            "zip",
            "a zip archive holding one CSV (loads like that CSV)",
            "export.zip",
            _zip(valid),
            "accept",
        ),
        Case(
            "bom-crlf",
            "UTF-8 BOM and Windows line endings",
            "bom.csv",
            b"\xef\xbb\xbf" + valid.replace("\n", "\r\n").encode(),
            "accept",
        ),
        Case(
            "latin1-header",
            "a Latin-1 micro sign in the header",
            "l1.csv",
            _csv(
                _rows(), "t,acc_x,acc_y,acc_z,gyr_x (\u00b0/s),gyr_y (\u00b0/s),gyr_z (\u00b0/s)"
            ).encode("latin-1"),
            "accept",
        ),
        Case("valid", "a plain valid log (control)", "ok.csv", valid.encode(), "accept"),
        # appended (reliability helper): more shapes devices and users produce
        Case(
            "nan-time",
            "NaN in the time column",
            "nant.csv",
            _csv(nan_time).encode(),
            "reject",
            ("time", "line 32"),
        ),
        Case(
            "utf-16",
            "UTF-16 LE with BOM (Windows tools)",
            "u16.csv",
            ("\ufeff" + valid).encode("utf-16-le"),
            "accept",
        ),
        Case(
            "formula-header",
            "spreadsheet formulas as column names",
            "f.csv",
            ("=cmd|' /C calc'!A0,+1,@A1\n" + "1,2,3\n" * 50).encode(),
            "reject",
            ("no accelerometer", "acc_x"),
        ),
        Case("ns-epoch", "integer epoch nanoseconds (EuRoC style)", "ns.csv", ns_epoch, "accept"),
        Case(
            "repeated-header",
            "two logs concatenated (header again mid-file)",
            "cat.csv",
            ("\n".join(valid.splitlines() + valid.splitlines()) + "\n").encode(),
            "reject",
            ("'t'", "line 202"),
        ),
        Case(
            "corrupt-byte",
            "a byte that is not UTF-8 text in gyr_x, data row 41 (a failing card)",
            "card.csv",
            _corrupt_byte(valid, 41),
            "reject",
            ("line 42", "not text"),
        ),
        Case(
            "quoted-headerless",
            "no header, a quoted number in the first row",
            "q.csv",
            b'0.0 0.0 "2"\n1.0 2.0 3.0\n',
            "reject",
            ("no header", "--columns"),
        ),
    ]
