"""A long text log read chunk by chunk gives what the whole text gives.

The oracle is the loader's whole-text path (``CHUNK_BYTES`` larger than the file): the same
arrays bit for bit, the same units and warnings, and for a broken file the same message,
naming the same line, wherever the chunk boundaries fall. Then the stream itself: gzip members,
the budget and the row limit stop it early, and a chunk never ends inside a line.
"""

from __future__ import annotations

import bz2
import gzip
import io
import lzma
import zlib
from collections.abc import Callable, Iterator

import numpy as np
import pyarrow as pa
import pytest
import zstandard
from zipfiles import zip_bytes

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io import archive as archive_module
from imulab.io import compression, numeric_csv, stream
from imulab.io.compression import compression_of
from imulab.io.export import write_csv
from imulab.io.formats import text as text_format
from imulab.io.loader import header_columns, load
from imulab.io.numeric_csv import Chunk
from imulab.sim import simulate

FIELDS = ("t", "acc", "gyr", "mag", "q_ref", "movement")
SMALL_CHUNK = 8192  # bytes: a 30 s log at 100 Hz (about 700 kB of text) is some 90 chunks


def _csv(duration: float = 30.0, sensor: str = "mpu6050") -> bytes:
    buf = io.BytesIO()
    log = simulate(duration=duration, rate=100.0, profile="static", sensor=sensor).log
    write_csv(buf, log)
    return buf.getvalue()


def _lines(data: bytes) -> tuple[list[bytes], int]:
    """The lines of ``data`` and the index of its first data row."""
    lines = data.split(b"\n")
    return lines, next(i for i, line in enumerate(lines) if line[:1].isdigit())


def _both(
    monkeypatch: pytest.MonkeyPatch, read: Callable[[], ImuLog], chunk: int = SMALL_CHUNK
) -> tuple[ImuLog | str, ImuLog | str]:
    """(whole-text result, chunked result): a log or the InputError's message."""
    out: list[ImuLog | str] = []
    for size in (1 << 40, chunk):
        monkeypatch.setattr(stream, "CHUNK_BYTES", size)
        try:
            out.append(read())
        except InputError as exc:
            out.append(str(exc))
    return out[0], out[1]


def _assert_same(whole: ImuLog | str, chunked: ImuLog | str) -> None:
    assert type(whole) is type(chunked), (whole, chunked)
    if isinstance(whole, str):
        assert chunked == whole
        return
    assert isinstance(chunked, ImuLog)
    for field in FIELDS:
        a, b = getattr(whole, field), getattr(chunked, field)
        assert (a is None) == (b is None), field
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=field)
    assert chunked.rate == whole.rate
    assert dict(chunked.units) == dict(whole.units)
    assert dict(chunked.mapping) == dict(whole.mapping)
    assert list(chunked.warnings) == list(whole.warnings)


@pytest.mark.parametrize("max_rows", [None, 3000, 10**6])
def test_chunked_log_is_the_whole_text_log(
    monkeypatch: pytest.MonkeyPatch, max_rows: int | None
) -> None:
    """With a row limit the triads are filled into arrays allocated at the limit, without one
    into arrays that double as they fill (3,000 rows: twice from 1,024): both give the
    whole-text log."""
    data = _csv()
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="x.csv", max_rows=max_rows))
    _assert_same(whole, chunked)
    assert isinstance(chunked, ImuLog) and chunked.n == 3000
    assert chunked.acc is not None and chunked.acc.flags.c_contiguous


def test_stacks_grow_to_the_rows_added() -> None:
    """Without a row limit the arrays start at FIRST_ROWS and double: the rows come out in
    order, cut to the rows added, each array C-contiguous and its own; a chunk's group comes as
    table columns (pyarrow's parse) or as one array (the compiled parse's), alternately here."""
    cols = ("gx", "gy", "gz")
    stacks = text_format.Stacks([cols], None)
    rows = np.arange(3 * 5000, dtype=np.float64).reshape(5000, 3)
    for k, lo in enumerate(range(0, 5000, 700)):  # 8 chunks, the last short
        part = rows[lo : lo + 700]
        if k % 2:
            chunk = Chunk(pa.table({"t": part[:, 0]}), len(part), {cols: part.copy()})
        else:
            columns = {c: part[:, j] for j, c in enumerate(cols)} | {"t": part[:, 0]}
            chunk = Chunk(pa.table(columns), len(part))
        left = stacks.add(chunk)
        assert left.column_names == ["t"]
    out = stacks.finish()[cols]
    np.testing.assert_array_equal(out, rows)
    assert out.flags.c_contiguous and out.flags.owndata


@pytest.mark.parametrize("chunk", [4096, 5000, 65536])
def test_gzip_chunked_at_any_size_is_the_same(monkeypatch: pytest.MonkeyPatch, chunk: int) -> None:
    data = gzip.compress(_csv(20.0))
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="x.csv.gz"), chunk)
    _assert_same(whole, chunked)


@pytest.mark.parametrize("ahead", [1, 2, 3])
def test_any_parse_depth_gives_the_whole_text_log(
    monkeypatch: pytest.MonkeyPatch, ahead: int
) -> None:
    """However many chunks are parsed side by side, every chunk is read once, in order."""
    monkeypatch.setattr(text_format, "PARSE_AHEAD", ahead)
    data = gzip.compress(_csv(20.0))
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="x.csv.gz"))
    _assert_same(whole, chunked)
    assert isinstance(chunked, ImuLog) and chunked.n == 2000


def test_comments_blank_lines_and_integer_time(monkeypatch: pytest.MonkeyPatch) -> None:
    """Comment and blank lines in later chunks, nanosecond integer time: same log, and a later
    error still names its line in the file."""
    lines, first = _lines(_csv(20.0))
    header = lines[first - 1].split(b",")
    assert header[0] == b"t"
    rows = []
    for k, line in enumerate(lines[first:]):
        if not line:
            continue
        cells = line.split(b",")
        cells[0] = str(1_700_000_000_000_000_000 + 10_000_000 * k).encode()
        rows.append(b",".join(cells))
        if k % 400 == 7:
            rows += [b"# a note in the middle", b""]
    text = b"\n".join([b"t_ns," + b",".join(header[1:]), *rows]) + b"\n"
    whole, chunked = _both(monkeypatch, lambda: load(text, filename="ns.csv"))
    _assert_same(whole, chunked)
    broken = text.replace(rows[-30], rows[-30].replace(b",", b",x", 1))
    whole, chunked = _both(monkeypatch, lambda: load(broken, filename="ns.csv"))
    _assert_same(whole, chunked)
    assert isinstance(chunked, str) and "holds text" in chunked and "line" in chunked


@pytest.mark.parametrize(
    "damage",
    [
        "nan",
        "backwards",
        "fields",
        "incomplete_last",
        "quaternion",
        "text_time",
        "not_utf8",
        "not_utf8_extra_field",
    ],
)
def test_a_fault_late_in_the_file_gets_the_same_message(
    monkeypatch: pytest.MonkeyPatch, damage: str
) -> None:
    lines, first = _lines(_csv(20.0))
    k = first + 1700  # well past the first chunk
    cells = lines[k].split(b",")
    if damage == "nan":
        cells[2] = b"nan"
    elif damage == "backwards":
        cells[0] = b"1.0"
    elif damage == "fields":
        cells = cells[:-2]
    elif damage == "quaternion":
        cells[10] = b"3.0"
    elif damage == "text_time":
        cells[0] = b"noon"
    elif damage == "not_utf8":  # a corrupted byte (an SD card's), in a sensor cell
        cells[3] = cells[3][:3] + b"\xdd" + cells[3][3:]
    elif damage == "not_utf8_extra_field":  # pyarrow cannot even show this row
        cells.append(b"\xfb")
    if damage == "incomplete_last":
        while not lines[-1]:
            lines.pop()
        lines[-1] = b",".join(lines[-1].split(b",")[:4])
    else:
        lines[k] = b",".join(cells)
    data = b"\n".join(lines)
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="late.csv"))
    _assert_same(whole, chunked)
    if damage != "incomplete_last":
        assert isinstance(chunked, str) and f"line {k + 1}" in chunked, chunked
    if damage.startswith("not_utf8"):
        assert "bytes that are not text" in chunked, chunked


def test_the_first_of_two_faulty_chunks_is_the_one_named(monkeypatch: pytest.MonkeyPatch) -> None:
    """Chunks are parsed one ahead in a helper thread: a fault in a later chunk, parsed first,
    must not hide the earlier one (taken in file order, as a sequential read)."""
    lines, first = _lines(_csv(20.0))
    early, late = first + 1500, first + 1900
    for k in (early, late):
        lines[k] = b",".join(lines[k].split(b",")[:-2])
    whole, chunked = _both(monkeypatch, lambda: load(b"\n".join(lines), filename="two.csv"))
    _assert_same(whole, chunked)
    assert isinstance(chunked, str) and f"line {early + 1} " in chunked, chunked


def test_percent_comments_everywhere_are_counted_once(monkeypatch: pytest.MonkeyPatch) -> None:
    lines, first = _lines(_csv(20.0))
    body = [ln for ln in lines[first:] if ln]
    mixed = [*lines[:first]]
    for k, line in enumerate(body):
        mixed.append(line)
        if k % 300 == 5:
            mixed.append(b"% a MATLAB-style comment")
    data = b"\n".join(mixed) + b"\n"
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="pct.csv"))
    _assert_same(whole, chunked)
    assert isinstance(chunked, ImuLog)
    assert any(w.startswith("7 comment lines") for w in chunked.warnings), chunked.warnings


@pytest.mark.parametrize(
    "quirk",
    [b"   ", b"\t", b"// a C-style comment", b"% a MATLAB-style comment", b"# a note"],
)
def test_a_quirk_only_in_later_chunks_is_read_as_in_the_whole_text(
    monkeypatch: pytest.MonkeyPatch, quirk: bytes
) -> None:
    """A later chunk's layout quirks are looked for from its census (which marks it holds):
    a whitespace-only line, a comment or a quoted number past the first chunk gives the
    whole text's log and warnings, and the chunks without them are read as before."""
    lines, first = _lines(_csv(20.0))
    body = [ln for ln in lines[first:] if ln]
    late = len(body) * 3 // 4  # far past the first chunk of SMALL_CHUNK bytes
    cells = body[late + 1].split(b",")
    body[late + 1] = b",".join([cells[0], b'"' + cells[1] + b'"', *cells[2:]])
    data = b"\n".join([*lines[:first], *body[:late], quirk, *body[late:]]) + b"\n"
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="late.csv"))
    _assert_same(whole, chunked)
    assert isinstance(chunked, ImuLog) and chunked.n == len(body)


def test_trailing_note_rows_in_the_last_chunk(monkeypatch: pytest.MonkeyPatch) -> None:
    data = _csv(20.0).rstrip(b"\n") + b"\n,,,,,,,,,,,,,,\nStep: 0.01 = 1/100,,,,,,,,,,,,,,\n"
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="notes.csv"))
    _assert_same(whole, chunked)
    assert isinstance(chunked, ImuLog)
    assert any("note rows" in w for w in chunked.warnings)


def test_row_limit_stops_the_stream_early(monkeypatch: pytest.MonkeyPatch) -> None:
    """A file over the row limit is refused after about the limit's rows, not all of them."""
    data = gzip.compress(_csv(60.0))
    seen = []
    real = stream.line_chunks

    def counting(
        blocks: Iterator[bytes], size: int, name: str
    ) -> Iterator[tuple[bytes, int, frozenset[bytes]]]:
        for chunk, breaks, marks in real(blocks, size, name):
            seen.append(len(chunk))
            yield chunk, breaks, marks

    monkeypatch.setattr(stream, "CHUNK_BYTES", SMALL_CHUNK)
    monkeypatch.setattr(stream, "line_chunks", counting)
    with pytest.raises(InputError, match="more than 2000 rows") as exc:
        load(data, filename="long.csv.gz", max_rows=2000)  # of 6000
    assert exc.value.status_code == 413
    assert sum(seen) < len(gzip.decompress(data)) / 2


def test_budget_stops_the_gunzip_at_the_limit() -> None:
    bomb = gzip.compress(b"t,acc_x,acc_y,acc_z\n" + b"0,0,0,0\n" * 4_000_000)  # 32 MB of text
    source = stream.open_text(bomb, "bomb.csv.gz", stream.Budget(1 << 20))
    with pytest.raises(InputError, match="decompresses to more than 1048576 bytes"):
        source.read_all()


def test_gunzip_blocks_read_every_member_and_stop_at_garbage() -> None:
    parts = [b"a,b\n" * 1000, b"1,2\n" * 70000, b"3,4\n"]
    blob = b"".join(gzip.compress(p) for p in parts) + b"trailing"
    pos = 0

    def read(n: int) -> bytes:
        nonlocal pos
        out = blob[pos : pos + n]
        pos += len(out)
        return out

    blocks = list(compression.gunzip_blocks(read))
    assert b"".join(blocks) == b"".join(parts)
    assert max(len(b) for b in blocks) <= stream.DECOMPRESS_STEP
    truncated = gzip.compress(parts[1])[:-20]
    with pytest.raises(InputError, match="truncated"):
        stream.open_text(truncated, "t.csv.gz", stream.Budget(1 << 30)).read_all()
    corrupt = bytearray(gzip.compress(parts[1]))
    corrupt[40:60] = b"\xff" * 20
    with pytest.raises(InputError, match="corrupt"):
        stream.open_text(bytes(corrupt), "c.csv.gz", stream.Budget(1 << 30)).read_all()
    assert zlib  # the module the stream decompresses with


def test_line_chunks_end_at_line_breaks() -> None:
    text = b"".join(b"%d,%d\n" % (i, i * i) for i in range(20000))
    blocks = (text[i : i + 777] for i in range(0, len(text), 777))
    pieces = list(stream.line_chunks(blocks, 4000))
    chunks = [c for c, _, _ in pieces]
    assert b"".join(chunks) == text
    assert all(c.endswith(b"\n") for c in chunks)
    assert [n for _, n, _ in pieces] == [c.count(b"\n") for c in chunks]
    assert len(chunks) > 20
    assert all(marks == frozenset() for _, _, marks in pieces)


@pytest.mark.parametrize("mark", [bytes([b]) for b in numeric_csv.MARKS])
def test_census_counts_line_breaks_and_finds_each_mark(mark: bytes) -> None:
    """The one pass over a chunk against the scans it replaces (bytes.count, ``in``): every
    mark at every place of a 16-byte block, alone and beside the others."""
    rng = np.random.default_rng(mark[0])
    base = bytes(rng.choice(list(b"0123456789,.-e\n"), size=5003).astype(np.uint8))
    for at in (0, 1, 15, 16, 17, 4095, 4096, 5000, 5002):
        text = base[:at] + mark + base[at + 1 :]
        breaks, marks = numeric_csv.census(text)
        assert marks == frozenset({mark})
        assert breaks == (text.count(b"\n") or (text.count(b"\r") if b"\r" in marks else 0))
    breaks, marks = numeric_csv.census(base)
    assert (breaks, marks) == (base.count(b"\n"), frozenset())
    everything = base + numeric_csv.MARKS
    assert numeric_csv.census(everything)[1] == frozenset(bytes([b]) for b in numeric_csv.MARKS)


def test_census_of_old_mac_text_counts_its_carriage_returns() -> None:
    text = b"t,acc_x\r0,1\r1,2\r" * 50
    assert numeric_csv.census(text) == (150, frozenset({b"\r"}))
    assert numeric_csv.census(b"") == (0, frozenset())
    # more line feeds than a byte lane holds before its sums are taken (255 blocks of 16)
    assert numeric_csv.census(b"\n" * 100_000)[0] == 100_000


def test_a_long_line_is_refused_with_its_line_number(monkeypatch: pytest.MonkeyPatch) -> None:
    """The chunker's own line check (the stream counts lines once, per chunk) names the line
    the whole-text check names."""
    long = b"9" * (stream.MAX_LINE_BYTES + 1000)
    text = b"t,acc_x,acc_y,acc_z\n" + b"0,1,2,3\n" * 30_000 + long + b"\n1,2,3,4\n"
    for size in (4096, 1 << 30):
        monkeypatch.setattr(stream, "CHUNK_BYTES", size)
        with pytest.raises(InputError, match="line 30002 is longer than") as exc:
            load(gzip.compress(text), filename="long-line.csv.gz")
        assert exc.value.status_code == 413


def test_a_path_is_streamed_from_the_file(
    monkeypatch: pytest.MonkeyPatch, tmp_path: pytest.TempPathFactory
) -> None:
    data = _csv(20.0)
    path = tmp_path / "x.csv.gz"  # type: ignore[operator]
    path.write_bytes(gzip.compress(data))
    whole, chunked = _both(monkeypatch, lambda: load(path))
    _assert_same(whole, chunked)
    _assert_same(load(data, filename="x.csv"), chunked)


@pytest.mark.parametrize("member", ["log.csv", "dir/log.csv.gz"])
def test_a_zipped_log_is_streamed_like_a_csv(
    monkeypatch: pytest.MonkeyPatch, tmp_path: pytest.TempPathFactory, member: str
) -> None:
    """One log in a zip (as bytes or a path, plain or gzipped inside) is inflated and parsed
    chunk by chunk: the plain CSV's log, with no limit but the budget on its text."""
    data = _csv(20.0)
    content = gzip.compress(data) if member.endswith(".gz") else data
    archive = zip_bytes({member: content})
    path = tmp_path / "up.zip"  # type: ignore[operator]
    path.write_bytes(archive)
    plain = load(data, filename="log.csv")
    for source in (archive, path):
        whole, chunked = _both(monkeypatch, lambda s=source: load(s, filename="up.zip"))
        _assert_same(whole, chunked)
        _assert_same(plain, chunked)
        assert isinstance(chunked, ImuLog) and chunked.source.startswith("up.zip/log.csv")
    # longer than a text read whole may be: a single log is streamed, a phone export is not
    monkeypatch.setattr(stream, "WHOLE_TEXT_BYTES", 64 << 10)
    monkeypatch.setattr(archive_module, "WHOLE_TEXT_BYTES", 64 << 10)
    _assert_same(plain, load(path, filename="up.zip"))
    export = zip_bytes({"Gyroscope.csv": b"time,seconds_elapsed,z,y,x\n" + b"1,0.0,0,0,0\n" * 9000})
    with pytest.raises(InputError, match="more than 65536 bytes") as info:
        load(export, filename="phone.zip")
    assert info.value.status_code == 413


def test_a_zipped_log_stops_at_the_budget_and_names_a_broken_member() -> None:
    text = b"t,acc_x,acc_y,acc_z\n" + b"0.01,0,0,9.8\n" * 300_000  # 4.2 MB, 0.02 MB deflated
    with pytest.raises(InputError, match="more than 1000000 bytes") as info:
        load(zip_bytes({"log.csv": text}), filename="bomb.zip", max_bytes=1_000_000)
    assert info.value.status_code == 413
    good = zip_bytes({"log.csv": _csv(5.0)})
    corrupt = bytearray(good)
    corrupt[len(good) // 3] ^= 0xFF  # inside the deflated member
    with pytest.raises(InputError, match="cannot be extracted"):
        load(bytes(corrupt), filename="up.zip")
    wrong_crc = bytearray(good)
    at = wrong_crc.find(b"PK\x01\x02")
    wrong_crc[at + 16] ^= 1  # the central directory's CRC-32
    with pytest.raises(InputError, match="up.zip/log.csv: cannot be extracted .*CRC"):
        load(bytes(wrong_crc), filename="up.zip")
    locked = bytearray(good)
    locked[at + 8] |= 1  # the encrypted flag
    with pytest.raises(InputError, match="encrypted"):
        load(bytes(locked), filename="up.zip")


def test_quietest_window_search_stops_once_quiet_enough() -> None:
    """The never-rests check stops at the first quiet group of windows; without a bound it is
    the smallest window std over the whole log (the numpy reshape's oracle)."""
    from imulab.io import motion

    rng = np.random.default_rng(3)
    values = rng.normal(0.0, 1.0, (500_000, 3))
    values[400_000:400_050] *= 1e-3  # one quiet window, in the second group of windows
    w = int(round(motion.WINDOW_S * 100.0))
    k = values.shape[0] // w
    oracle = float(values[: k * w].reshape(k, w, 3).std(axis=1).max(axis=1).min())
    assert motion.quietest_std(values, 100.0) == oracle
    early = motion.quietest_std(values, 100.0, enough=10.0)
    assert oracle < early <= 10.0  # the first group's smallest: already "quiet enough"


COMPRESSORS: dict[str, Callable[[bytes], bytes]] = {
    ".gz": gzip.compress,
    ".xz": lzma.compress,
    ".bz2": bz2.compress,
    ".zst": zstandard.ZstdCompressor().compress,
}


@pytest.mark.parametrize("suffix", list(COMPRESSORS))
def test_every_compression_is_streamed_like_gzip(
    monkeypatch: pytest.MonkeyPatch, tmp_path: pytest.TempPathFactory, suffix: str
) -> None:
    """xz, bzip2 and zstd logs (one stream or several end to end, inside a zip too) give the
    plain CSV's log chunk by chunk; the file's head gives the mapping editor its columns."""
    data = _csv(20.0)
    pack = COMPRESSORS[suffix]
    plain = load(data, filename="x.csv")
    cut = len(data) // 3
    for packed in (pack(data), pack(data[:cut]) + pack(data[cut:])):
        whole, chunked = _both(monkeypatch, lambda p=packed: load(p, filename="x.csv" + suffix))
        _assert_same(whole, chunked)
        _assert_same(plain, chunked)
    zipped = zip_bytes({"dir/log.csv" + suffix: pack(data)})
    _assert_same(plain, load(zipped, filename="up.zip"))
    path = tmp_path / ("x.csv" + suffix)  # type: ignore[operator]
    path.write_bytes(pack(data))
    assert header_columns(path, limit=4096) == header_columns(_write(tmp_path, data), 4096)
    assert "acc_x" in header_columns(path, limit=4096)


def _write(tmp_path: pytest.TempPathFactory, data: bytes) -> object:
    path = tmp_path / "plain.csv"  # type: ignore[operator]
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("suffix", list(COMPRESSORS))
def test_a_broken_compressed_log_is_named_and_a_bomb_stops_at_the_budget(suffix: str) -> None:
    kind = {".gz": "gzip", ".xz": "xz", ".bz2": "bzip2", ".zst": "zstd"}[suffix]
    packed = COMPRESSORS[suffix](_csv(5.0))
    with pytest.raises(InputError, match=f"x.csv{suffix}: {kind} data is truncated"):
        load(packed[:-40], filename="x.csv" + suffix)
    with pytest.raises(InputError, match=rf"the name ends in \{suffix} but the content is not"):
        load(_csv(5.0), filename="x.csv" + suffix)
    bomb = COMPRESSORS[suffix](b"t,acc_x,acc_y,acc_z\n" + b"0,0,0,0\n" * 3_000_000)  # 24 MB
    with pytest.raises(InputError, match="more than 2000000 bytes") as info:
        load(bomb, filename="bomb.csv" + suffix, max_bytes=2_000_000)
    assert info.value.status_code == 413


def test_a_text_that_starts_like_a_magic_is_text() -> None:
    data = b"BZh_x,t,acc_x,acc_y,acc_z\n" + b"".join(
        b"1,%g,0,0,9.8\n" % (i / 100) for i in range(50)
    )
    assert compression_of(data) is None and compression_of(bz2.compress(data)) == ("bzip2", ".bz2")
    log = load(data, filename="x.csv", mapping={"t": "t"})
    assert log.n == 50


@pytest.mark.parametrize("suffix", [".xz", ".bz2"])
def test_corrupt_xz_and_bzip2_data_is_named(suffix: str) -> None:
    packed = bytearray(COMPRESSORS[suffix](_csv(5.0)))
    packed[len(packed) // 2 : len(packed) // 2 + 16] = b"\x00" * 16
    with pytest.raises(InputError, match="data is corrupt"):
        load(bytes(packed), filename="x.csv" + suffix)


def test_quoted_decimal_commas_read_as_the_dotted_text_whole_and_chunked(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A comma-decimal spreadsheet's CSV ("0,0012" quoted in a comma-delimited file) gives the
    log of the same text with decimal points, whole and chunked, with one counted note."""
    import re

    dotted = _csv(20.0)
    lines, first = _lines(dotted)
    quoted = [
        re.sub(rb"(-?\d+)\.(\d+(?:e[-+]?\d+)?)", rb'"\1,\2"', ln) for ln in lines[first:] if ln
    ]
    data = b"\n".join([*lines[:first], *quoted]) + b"\n"
    whole, chunked = _both(monkeypatch, lambda: load(data, filename="de.csv"))
    _assert_same(whole, chunked)
    plain = load(dotted, filename="de.csv")
    assert isinstance(chunked, ImuLog)
    for field in FIELDS:  # the same values as the text with decimal points
        a, b = getattr(plain, field), getattr(chunked, field)
        assert (a is None and b is None) or np.array_equal(a, b, equal_nan=True), field
    notes = [w for w in chunked.warnings if "decimal comma" in w]
    count = sum(ln.count(b'"') // 2 for ln in quoted)
    assert notes == [notes[0]] and notes[0].startswith(f"{count} quoted numbers"), notes
