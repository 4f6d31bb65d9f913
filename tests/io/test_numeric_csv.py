"""The compiled parse of numeric CSV bodies (imulab.io.numeric_csv, csrc/src/csvnum.c) against
its oracle, pyarrow's CSV reader: the same columns, types and bits on every body it reads, None
(pyarrow's turn) on every body it does not, and the same logs through the loader either way."""

from __future__ import annotations

import gzip
import io
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pytest

from imulab import _core
from imulab.core.log import ImuLog
from imulab.io import numeric_csv, stream, textread
from imulab.io.export import write_csv
from imulab.io.loader import load
from imulab.io.numeric_csv import compiled_parse
from imulab.sim import simulate

NAMES = ["t", "ax", "ay", "az", "note", "temp"]
INCLUDE = ["t", "ax", "ay", "az", "temp"]
TYPES = {c: pa.float64() for c in INCLUDE[1:]}
GROUP = ("ax", "ay", "az")


def _pyarrow(body: bytes, names: list[str] = NAMES, include: list[str] = INCLUDE) -> pa.Table:
    """The oracle: pyarrow's parse with the loader's options (no quoting, float64 sensors, the
    time inferred)."""
    return pacsv.read_csv(
        io.BytesIO(body),
        read_options=pacsv.ReadOptions(column_names=names, use_threads=False),
        parse_options=pacsv.ParseOptions(delimiter=",", quote_char=False),
        convert_options=pacsv.ConvertOptions(
            include_columns=include,
            column_types={c: t for c, t in TYPES.items() if c in include},
            null_values=list(textread._NULLS),
            strings_can_be_null=False,
        ),
    )


def _compiled(body: bytes, *args: Any, breaks: int | None = None, **kw: Any) -> Any:
    """:func:`compiled_parse` of ``body`` with its line breaks counted here unless given."""
    delimiter, names, include, types, *rest = args
    count = body.count(b"\n") if breaks is None else breaks
    return compiled_parse(body, delimiter, names, include, types, count, *rest, **kw)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.int64)


def _assert_as_pyarrow(body: bytes, groups: tuple[tuple[str, ...], ...] = ()) -> None:
    want = _pyarrow(body)
    got = _compiled(body, ",", NAMES, INCLUDE, TYPES, groups)
    assert got is not None
    assert got.num_rows == want.num_rows
    for name in INCLUDE:
        in_group = [g for g in groups if name in g]
        if in_group:
            values = got.groups[in_group[0]][:, in_group[0].index(name)]
        else:
            assert got.table.schema.field(name).type == want.schema.field(name).type, name
            values = got.table.column(name).to_numpy()
        # chunk by chunk, as the loader's fill_columns reads a column (a null is NaN there)
        chunks = want.column(name).chunks
        expected = np.concatenate([c.to_numpy(zero_copy_only=False) for c in chunks])
        assert values.dtype == expected.dtype, name
        np.testing.assert_array_equal(_bits(values), _bits(expected), err_msg=name)
    assert [c for c in got.table.column_names] == [
        c for c in INCLUDE if not any(c in g for g in groups)
    ]


def _decimal(rng: np.random.Generator) -> str:
    """A decimal as loggers write them: the shortest round trip of a double, fixed digits, or
    an exponent; 1 to 19 significant digits; within the compiled parse's range."""
    kind = rng.integers(4)
    x = float(rng.normal() * 10.0 ** rng.integers(-4, 6))
    if kind == 0:
        return repr(x)
    if kind == 1:
        return f"{x:.{rng.integers(0, 12)}f}"
    if kind == 2:
        return f"{x:.{rng.integers(1, 17)}e}"
    digits = "".join(str(d) for d in rng.integers(0, 10, rng.integers(1, 20)))
    cut = int(rng.integers(1, len(digits) + 1))
    frac = f".{digits[cut:]}" if cut < len(digits) else ""
    return ("-" if rng.random() < 0.5 else "") + digits[:cut] + frac


@pytest.mark.parametrize("seed", range(6))
def test_random_bodies_have_pyarrows_bits(seed: int) -> None:
    rng = np.random.default_rng(seed)
    lines = []
    for i in range(3000):
        t = str(i * 10_000_000 + 1_700_000_000_000_000_000) if seed % 2 else f"{i * 0.01:.2f}"
        cells = [t, *(_decimal(rng) for _ in range(3)), "free text;x", _decimal(rng)]
        lines.append(",".join(cells))
        if rng.random() < 0.01:
            lines.append("")  # empty lines are skipped by both
    end = "\r\n" if seed == 3 else "\n"
    body = end.join(lines).encode() + (end.encode() if seed != 4 else b"")
    _assert_as_pyarrow(body)
    _assert_as_pyarrow(body, (GROUP,))


def test_nanosecond_times_stay_exact_integers() -> None:
    body = b"1700000000123456789,1,2,3,x,4\n1700000000133456789,1,2,3,x,4\n"
    got = _compiled(body, ",", NAMES, INCLUDE, TYPES)
    assert got is not None and got.table.schema.field("t").type == pa.int64()
    assert got.table.column("t").to_pylist() == [1700000000123456789, 1700000000133456789]
    _assert_as_pyarrow(body)


@pytest.mark.parametrize(
    "text",
    [
        "9007199254740993",  # 2^53 + 1: a tie between two doubles, to even
        "9007199254740995",
        "4503599627370496.5",
        "18014398509481985",
        "0.30000000000000004",
        "-0.0",
        "1e-27",
        "9999999999999999999e8",
        "000000000000000000000000000012.5",
        "1.2345678901234567e-11",
    ],
)
def test_hard_decimals_round_as_pyarrow(text: str) -> None:
    _assert_as_pyarrow(f"1,{text},{text},{text},x,{text}\n".encode())


@pytest.mark.parametrize(
    "times",
    [
        (b"9223372036854775808", b"1"),  # one past int64: float64 for pyarrow too
        (b"-9223372036854775808", b"9223372036854775807"),  # int64's ends
        (b"0", b"1"),  # not booleans
        (b"007", b"-0"),
    ],
)
def test_integer_times_are_inferred_as_pyarrow_does(times: tuple[bytes, bytes]) -> None:
    _assert_as_pyarrow(b"".join(t + b",1,2,3,x,4\n" for t in times))


def test_mixed_integer_and_decimal_times_are_float64() -> None:
    body = b"0,1,2,3,x,4\n0.01,1,2,3,x,4\n2,1,2,3,x,4\n"
    got = _compiled(body, ",", NAMES, INCLUDE, TYPES)
    assert got is not None and got.table.schema.field("t").type == pa.float64()
    _assert_as_pyarrow(body)


@pytest.mark.parametrize(
    "row",
    [
        "1,nan,2,3,x,4",  # a null token
        "1,,2,3,x,4",  # an empty field
        "1, 2,2,3,x,4",  # a space
        "1,+2,2,3,x,4",  # a plus sign
        "1,.5,2,3,x,4",
        "1,5.,2,3,x,4",
        "1,inf,2,3,x,4",
        "1,2,3,x,4",  # a field too few
        "1,2,3,4,x,5,6",  # a field too many
        "1,1e400,2,3,x,4",  # out of range
        "1,12345678901234567890,2,3,x,4",  # 20 significant digits
        "1,2\r3,4,x,5",  # a lone CR
        "1,0x10,2,3,x,4",
    ],
)
def test_other_rows_are_left_to_pyarrow(row: str) -> None:
    body = f"0,1,2,3,x,4\n{row}\n".encode()
    assert _compiled(body, ",", NAMES, INCLUDE, TYPES) is None


@pytest.mark.parametrize("null", textread._NULLS)  # the loader's list: csvnum.c's must match it
def test_nulls_in_a_group_are_pyarrows_nans(null: str) -> None:
    """A null token in a triad's column: NaN, the bits pyarrow's null becomes in numpy; a null
    outside a group, or a group's non-null text that is not a number, is pyarrow's."""
    assert null in textread._NULLS
    body = f"0,1.5,{null},3,x,4\n1,{null},2,{null},x,5\n".encode()
    _assert_as_pyarrow(body, (GROUP,))
    assert _compiled(body, ",", NAMES, INCLUDE, TYPES) is None  # no group: a single column
    assert _compiled(f"0,1,2,3,x,{null}\n".encode(), ",", NAMES, INCLUDE, TYPES, (GROUP,)) is None


def test_other_text_in_a_group_is_left_to_pyarrow() -> None:
    for cell in ("Nan", "none", " nan", "inf", "nan5"):
        body = f"0,1.5,{cell},3,x,4\n".encode()
        assert _compiled(body, ",", NAMES, INCLUDE, TYPES, (GROUP,)) is None


def test_movement_flags_are_pyarrows_strings() -> None:
    names, include = ["t", "ax", "movement"], ["t", "ax", "movement"]
    types = {"ax": pa.float64(), "movement": pa.string()}
    body = b"0,1.5,0\n1,2.5,1\n2,3.5,1\n"
    got = _compiled(body, ",", names, include, types, flags=["movement"])
    want = pacsv.read_csv(
        io.BytesIO(body),
        read_options=pacsv.ReadOptions(column_names=names),
        convert_options=pacsv.ConvertOptions(column_types=types),
    )
    assert got is not None and got.table.equals(want)
    for other in (b"0,1.5,0\n1,2.5,1.0\n", b"0,1.5,true\n", b"0,1.5,01\n", b"0,1.5,\n"):
        assert _compiled(other, ",", names, include, types, flags=["movement"]) is None
    assert _compiled(body, ",", names, include, types) is None  # a string, not a flag


def test_a_known_line_count_bounds_the_rows() -> None:
    body = b"0,1,2,3,x,4\n1,1,2,3,x,4\n2,1,2,3,x,4"
    got = _compiled(body, ",", NAMES, INCLUDE, TYPES, breaks=2)
    assert got is not None and got.num_rows == 3
    assert _compiled(body, ",", NAMES, INCLUDE, TYPES, breaks=1) is None  # a miscount


def test_other_column_types_are_left_to_pyarrow() -> None:
    body = b"0,1,2,3,x,4\n"
    assert _compiled(body, ",", NAMES, INCLUDE, {**TYPES, "temp": pa.string()}) is None
    two_untyped = {c: t for c, t in TYPES.items() if c != "temp"}
    assert _compiled(body, ",", NAMES, INCLUDE, two_untyped) is None
    assert _compiled(body, ",,", NAMES, INCLUDE, TYPES) is None


def test_binding_is_strict() -> None:
    a = np.empty(4)
    with pytest.raises(TypeError, match="float64"):
        _core.csv_numbers(b"1\n", b",", ((np.empty(4, dtype=np.float32), 0),))
    with pytest.raises(ValueError, match="rows"):
        _core.csv_numbers(b"1,2\n", b",", ((a, 0), (np.empty(5), 0)))
    with pytest.raises(ValueError, match="column 3"):
        _core.csv_numbers(b"1\n", b",", ((np.empty((4, 3)), 3),))
    with pytest.raises(ValueError, match="every field is skipped"):
        _core.csv_numbers(b"1\n", b",", (None,))
    with pytest.raises(ValueError, match="int_field"):
        _core.csv_numbers(b"1\n", b",", ((a, 0),), 0, None)
    with pytest.raises(ValueError, match="more rows"):
        _core.csv_numbers(b"1\n2\n3\n4\n5\n", b",", ((a, 0),))
    with pytest.raises(ValueError, match="delimiter"):
        _core.csv_numbers(b"1\n", b";;", ((a, 0),))
    rows, _, stop, complete = _core.csv_numbers(b"1\n2.5\n", b",", ((a, 0),))
    assert (rows, stop, complete) == (2, 6, True)
    assert a[:2].tolist() == [1.0, 2.5]


def _log_csv(sensor: str) -> bytes:
    buf = io.BytesIO()
    write_csv(buf, simulate(duration=40.0, rate=100.0, profile="static", sensor=sensor).log)
    return buf.getvalue()


def _assert_logs_equal(a: ImuLog, b: ImuLog) -> None:
    for name in ("t", "acc", "gyr", "mag", "q_ref", "movement"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(_bits(x), _bits(y), err_msg=name)
    assert list(a.warnings) == list(b.warnings)
    assert dict(a.units) == dict(b.units) and dict(a.mapping) == dict(b.mapping)


def _load_both(
    monkeypatch: pytest.MonkeyPatch, raw: bytes, name: str
) -> tuple[ImuLog, ImuLog, list[bool]]:
    """``raw`` loaded with the compiled parse and with pyarrow alone, and for each chunk of the
    first load whether the compiled parse read it."""
    read: list[bool] = []

    def counted(*args: Any, **kw: Any) -> Any:
        out = compiled_parse(*args, **kw)
        read.append(out is not None)
        return out

    monkeypatch.setattr(textread, "compiled_parse", counted)
    monkeypatch.setattr(numeric_csv, "ENABLED", False)
    slow = load(raw, filename=name)
    monkeypatch.setattr(numeric_csv, "ENABLED", True)
    read.clear()
    fast = load(raw, filename=name)
    return fast, slow, read


@pytest.mark.parametrize("sensor", ["mpu6050", "phone"])
@pytest.mark.parametrize("chunk", [1 << 40, 32768])
def test_loads_equal_pyarrows(monkeypatch: pytest.MonkeyPatch, sensor: str, chunk: int) -> None:
    """A simulated log, whole and in chunks, plain and gzipped: the same arrays, warnings,
    units and mapping with the compiled parse as with pyarrow alone."""
    monkeypatch.setattr(stream, "CHUNK_BYTES", chunk)
    data = _log_csv(sensor)
    for raw, name in ((data, "x.csv"), (gzip.compress(data), "x.csv.gz")):
        fast, slow, read = _load_both(monkeypatch, raw, name)
        assert read and all(read)  # every chunk the compiled parse's
        _assert_logs_equal(fast, slow)


def test_missing_reference_rows_load_as_pyarrows(monkeypatch: pytest.MonkeyPatch) -> None:
    """A log whose reference quaternion is nan for a stretch (as BROAD's optical gaps): every
    chunk is still the compiled parse's, and the log equals pyarrow's path's."""
    monkeypatch.setattr(stream, "CHUNK_BYTES", 32768)
    lines = _log_csv("mpu6050").split(b"\n")
    first = next(i for i, line in enumerate(lines) if line[:1].isdigit())
    for i in range(first + 500, first + 900):
        cells = lines[i].split(b",")
        cells[-5:-1] = [b"nan"] * 4
        lines[i] = b",".join(cells)
    fast, slow, read = _load_both(monkeypatch, b"\n".join(lines), "x.csv")
    assert read and all(read)
    assert fast.q_ref is not None and np.isnan(fast.q_ref).any()  # the gap kept as NaN
    _assert_logs_equal(fast, slow)


def test_a_bad_row_gets_pyarrows_message(monkeypatch: pytest.MonkeyPatch) -> None:
    """A chunk with a row the compiled parse does not read goes to pyarrow: the message names
    the line as before."""
    monkeypatch.setattr(stream, "CHUNK_BYTES", 32768)
    lines = _log_csv("mpu6050").split(b"\n")
    first = next(i for i, line in enumerate(lines) if line[:1].isdigit())
    lines[first + 900] = lines[first + 900] + b",1"
    raw = b"\n".join(lines)
    messages = []
    for enabled in (False, True):
        monkeypatch.setattr(numeric_csv, "ENABLED", enabled)
        with pytest.raises(Exception) as err:
            load(raw, filename="x.csv")
        messages.append(str(err.value))
    assert messages[0] == messages[1] and f"line {first + 901}" in messages[0]
