"""Out-of-core Allan deviation and the C facade: the chunked stream equals the in-memory result
bit for bit, the C noise identification and edf equal their numpy twins, Parquet input of
``imulab allan``, the "all" tau grid and its limit."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from imulab import _core
from imulab.cli.allan import analyse_parquet, open_parquet
from imulab.core.allan import ALL_TAUS_MAX_SAMPLES, AllanResult, allan_deviation, tau_grid
from imulab.core.allan_ci import edf_c, edf_greenhall, identify_noise, identify_noise_c
from imulab.core.allan_stream import ChunkSource, allan_deviation_chunked
from imulab.errors import InputError

FIELDS = ("m", "n_terms", "adev", "lo", "hi", "edf", "alpha")


def chunks_of(y: np.ndarray, size: int) -> ChunkSource:
    """A ChunkSource over the 1-d y in chunks of `size` samples (the last one shorter)."""

    def gen() -> Iterator[np.ndarray]:
        for i in range(0, y.size, size):
            yield y[i : i + size]

    return gen


def static_signal(n: int, k: int, seed: int) -> np.ndarray:
    """(n, k): white noise plus a rate random walk on a 9.81 offset (an accelerometer axis)."""
    rng = np.random.default_rng(seed)
    return 9.81 + rng.standard_normal((n, k)) + np.cumsum(0.01 * rng.standard_normal((n, k)), 0)


CASES = [
    (n, taus)
    for n in (3, 4, 5, 63, 64, 65, 1000, 4099, 30_001)
    for taus in ("octave", "dense", "all")
    if not (taus == "all" and n > 5000)  # the all-tau grid is checked on the shorter logs
]


@pytest.mark.parametrize(("n", "taus"), CASES)
def test_chunked_equals_in_memory_bit_for_bit(n: int, taus: str) -> None:
    y = static_signal(n, 2, seed=n)
    ref = allan_deviation(y, 100.0, taus)
    sizes = [1, 7, 64, 1000, 4096, n] if n <= 5000 else [977, 4096, 65_536]
    if taus == "all" and n > 1000:
        sizes = [64, 1000, n]  # thousands of taus: a chunk of one sample is checked above
    for size in sizes:
        got = allan_deviation_chunked(
            [chunks_of(np.ascontiguousarray(y[:, c]), size) for c in range(2)], n, 100.0, taus
        )
        for f in FIELDS:
            assert np.array_equal(getattr(got, f), getattr(ref, f)), (size, f)
        assert got.notes == ref.notes


def test_chunked_single_channel_long_taus_through_the_ring() -> None:
    # n far above the ring (2 m_max + 4096 for explicit short taus), so the ring wraps many times
    n = 300_000
    y = static_signal(n, 1, seed=9)[:, 0]
    taus = np.array([1, 3, 100, 1000, 5000]) / 10.0
    ref = allan_deviation(y, 10.0, taus)
    got = allan_deviation_chunked([chunks_of(y, 12_345)], n, 10.0, taus)
    assert _core.allan_stream_ring_len(n, 5000) < n // 10
    for f in FIELDS:
        assert np.array_equal(getattr(got, f), getattr(ref, f)), f


def test_chunked_reports_progress_and_refuses_bad_chunks() -> None:
    y = static_signal(10_000, 1, seed=1)[:, 0].copy()
    seen: list[tuple[int, int]] = []
    allan_deviation_chunked(
        [chunks_of(y, 3000)], y.size, 1.0, progress=lambda d, t: seen.append((d, t))
    )
    assert seen[-1] == (20_000, 20_000) and [d for d, _ in seen] == sorted(d for d, _ in seen)
    with pytest.raises(InputError, match="9,000 samples, 10,000 announced"):
        allan_deviation_chunked([chunks_of(y[:9000], 3000)], y.size, 1.0)
    y[7777] = np.nan
    with pytest.raises(InputError, match="row 7777"):
        allan_deviation_chunked([chunks_of(y, 3000)], y.size, 1.0)


def test_stream_binding_refuses_a_foreign_state() -> None:
    m = np.array([1.0, 2.0])
    state = np.zeros(_core.ALLAN_STREAM_WORDS)
    ring = np.empty(_core.allan_stream_ring_len(100, 2))
    sums = np.empty((2, 2))
    _core.allan_stream_init(state, 100, m, ring, sums)
    with pytest.raises(ValueError, match="allan_stream_begin_phase"):
        _core.allan_stream_begin_phase(state, ring)  # pass 1 has seen 0 of 100 samples
    with pytest.raises(ValueError, match="ring"):
        _core.allan_stream_begin_phase(state, np.empty(ring.size - 1))
    bogus = state.copy()
    bogus[3] = 1e300  # the ring period
    with pytest.raises(ValueError, match="state"):
        _core.allan_stream_feed(bogus, m, ring, sums, np.zeros(3))
    with pytest.raises(ValueError, match="ring"):
        _core.allan_stream_init(state, 100, m, np.empty(10), sums)


# --- the C noise identification and edf against their numpy twins ---------------------------


@pytest.mark.parametrize("kind", ["white_pm", "white_fm", "rw_fm", "flicker_fm"])
def test_c_noise_id_equals_the_numpy_twin(kind: str) -> None:
    rng = np.random.default_rng(5)
    n = 200_001
    w = rng.standard_normal(n)
    if kind == "white_pm":
        y = np.diff(np.r_[0.0, w])
    elif kind == "white_fm":
        y = w
    elif kind == "rw_fm":
        y = np.cumsum(w)
    else:  # flicker FM by spectral shaping: |H(f)|^2 ~ 1 / f
        f = np.fft.rfftfreq(n)
        f[0] = f[1]
        y = np.fft.irfft(np.fft.rfft(w) / np.sqrt(f), n)
    m = tau_grid(n, 1.0, "dense")
    phase = np.empty((1, n + 1))
    _core.allan_overlapping(y, m.astype(np.float64), np.empty(m.size), out_phase=phase)
    a_py, notes_py = identify_noise(phase[0], m)
    a_c, notes_c = identify_noise_c(phase[0], m)
    assert np.array_equal(a_py, a_c) and notes_py == notes_c


@pytest.mark.parametrize("n_phase", [1001, 190_002, 10_000_001])
@pytest.mark.parametrize("alpha", [-2, -1, 0, 1, 2])
def test_c_edf_equals_the_numpy_twin(n_phase: int, alpha: int) -> None:
    m = tau_grid(n_phase - 1, 1.0, "dense")
    ref = np.array([edf_greenhall(alpha, int(mj), n_phase) for mj in m])
    # 1e-12: for the short taus (J <= 100) the C code evaluates sw on the grid k / m once (a
    # table), the twin at j / m + i +- 1 / m as the paper writes it; the arguments round
    # differently and the sixth-order differences in sz magnify that to ~2e-13 of the edf
    # (measured over m = 1..33 and alpha = -2..1). Elsewhere the two agree within 4e-15.
    got = edf_c(np.full(m.size, alpha), m, n_phase)
    short = 3 * m <= 100
    np.testing.assert_allclose(got[short], ref[short], rtol=1e-12)
    np.testing.assert_allclose(got[~short], ref[~short], rtol=4e-15)


def test_all_taus_grid_and_its_limit() -> None:
    y = static_signal(2001, 1, seed=2)[:, 0]
    every = allan_deviation(y, 1.0, "all")
    assert np.array_equal(every.m, np.arange(1, 1001))
    explicit = allan_deviation(y, 1.0, np.arange(1, 1001, dtype=np.float64))
    assert np.array_equal(every.adev, explicit.adev) and np.array_equal(every.hi, explicit.hi)
    with pytest.raises(InputError, match=r"limited to 1,000,000 samples.*dense"):
        tau_grid(ALL_TAUS_MAX_SAMPLES + 1, 1.0, "all")


# --- Parquet input of `imulab allan` ----------------------------------------------------------


def write_parquet(path: Path, cols: dict[str, np.ndarray], row_group: int, rate: float | None
                  ) -> None:  # fmt: skip
    table = pa.table(cols)
    if rate is not None:
        table = table.replace_schema_metadata({"rate": str(rate)})
    pq.write_table(table, path, row_group_size=row_group)


def test_cli_parquet_equals_the_in_memory_result(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from imulab.cli import allan_parquet, main

    monkeypatch.setattr(allan_parquet, "HEAD_ROWS", 10_000)  # streamed past its first rows
    n, fs = 50_000, 200.0
    acc = static_signal(n, 3, seed=11)
    gyr = static_signal(n, 3, seed=12) - 9.81
    cols = {"t": np.arange(n) / fs}
    for i, a in enumerate("xyz"):
        cols[f"acc_{a}"] = acc[:, i]
        cols[f"gyr_{a}"] = gyr[:, i]
    path = tmp_path / "log.parquet"
    write_parquet(path, cols, row_group=7_000, rate=None)
    assert allan_parquet.stream_plan(path, None) is not None
    assert main(["allan", str(path), "--json", "--taus", "dense"]) == 0
    captured = capsys.readouterr()
    lines = captured.err.splitlines()  # --json: no progress bar, the loader's warnings
    assert all(line.startswith("imulab allan: warning: ") for line in lines), lines
    doc = json.loads(captured.out)
    assert doc["n"] == n and doc["rate"] == pytest.approx(fs, rel=1e-12)
    for name, arr in (("acc", acc), ("gyr", gyr)):
        ref = allan_deviation(arr, doc["rate"], "dense")
        got = doc["sensors"][name]
        assert np.array_equal(np.array(got["adev"]).T, ref.adev)
        assert np.array_equal(np.array(got["lo"]).T, ref.lo)
        assert np.array_equal(np.array(got["edf"]).T, ref.edf)


def test_cli_parquet_single_channel_rate_sources_and_messages(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from imulab.cli import main

    y = static_signal(20_000, 1, seed=3)[:, 0] - 9.81
    with_meta = tmp_path / "meta.parquet"
    write_parquet(with_meta, {"gyr_x": y}, row_group=3_000, rate=50.0)
    log = open_parquet(with_meta, None)
    assert log.rate == 50.0 and log.columns == {"gyr": ["gyr_x"]}
    bare = tmp_path / "bare.parquet"
    write_parquet(bare, {"gyr_x": y}, row_group=3_000, rate=None)
    assert main(["allan", str(bare), "--json"]) == 2
    assert "give --rate HZ" in capsys.readouterr().err
    assert main(["allan", str(bare), "--json", "--rate", "50"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert np.array_equal(np.array(doc["sensors"]["gyr"]["adev"][0]), allan_deviation(y, 50.0).adev)
    other = tmp_path / "other.parquet"
    write_parquet(other, {"wx": y}, row_group=3_000, rate=50.0)
    assert main(["allan", str(other)]) == 2  # not imulab's columns: the loader's reading
    assert "found one column ('wx', line 1)" in capsys.readouterr().err
    named = tmp_path / "named.parquet"  # as a CSV header names them: read as that CSV is
    deg = np.stack([y, 0.5 * y, 2.0 * y], axis=1)
    cols = {"t": np.arange(y.size) / 50.0}
    cols |= {f"Gyroscope {a} (deg/s)": deg[:, i] for i, a in enumerate("XYZ")}
    write_parquet(named, cols, 3_000, None)
    assert main(["allan", str(named), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    want = allan_deviation(np.deg2rad(deg), doc["rate"]).adev
    np.testing.assert_allclose(np.array(doc["sensors"]["gyr"]["adev"]).T, want, rtol=1e-12)


def test_cli_parquet_with_a_damaged_page_names_the_column(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A data page overwritten (a failing disk) past the first row group: the streamed read
    stops with exit 2 and one line naming the column and the rows read before the failing batch,
    not pyarrow's OSError (a traceback before)."""
    from imulab.cli import main

    y = static_signal(20_000, 1, seed=5)[:, 0] - 9.81
    path = tmp_path / "damaged.parquet"
    pq.write_table(
        pa.table({"gyr_x": y}).replace_schema_metadata({"rate": "100"}),
        path,
        row_group_size=5_000,
        compression="none",
    )
    page = pq.ParquetFile(path).metadata.row_group(2).column(0).data_page_offset
    data = bytearray(path.read_bytes())
    data[page : page + 16] = b"\xff" * 16  # the page header
    path.write_bytes(bytes(data))
    assert main(["allan", str(path), "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert "column gyr_x cannot be read after row " in err and "damaged" in err, err
    assert "\n" not in err and "Traceback" not in err


def test_parquet_without_progress_equals_in_memory(tmp_path: Path) -> None:
    y = static_signal(5_000, 1, seed=4)[:, 0]
    path = tmp_path / "p.parquet"
    write_parquet(path, {"acc_z": y}, row_group=1_000, rate=10.0)
    out = analyse_parquet(open_parquet(path, None), "octave", show_progress=False)
    assert np.array_equal(np.array(out["acc"]["adev"][0]), allan_deviation(y, 10.0).adev)


def test_noise_id_binding_checks_its_scratch() -> None:
    phase = np.cumsum(np.random.default_rng(0).standard_normal(1001))
    out = np.empty(2)
    with pytest.raises(ValueError, match="work: expected at least max_points"):
        _core.allan_noise_id(phase, [1, 2], out, 1000, 30, work=np.empty(999))
    _core.allan_noise_id(phase, [1, 2], out, 1000, 30, work=np.empty(1000))
    assert np.array_equal(out, identify_noise(phase, np.array([1, 2]))[0].astype(float))


# --- scripts/peak_rss.py ------------------------------------------------------------------------

PEAK_RSS = Path(__file__).resolve().parents[2] / "scripts" / "peak_rss.py"


def test_peak_rss_of_a_command_and_of_a_running_process() -> None:
    import subprocess
    import sys

    grab = "import numpy as np, time; a = np.ones(40_000_000); time.sleep(0.3)"  # 320 MB touched
    done = subprocess.run(
        [sys.executable, str(PEAK_RSS), "--json", "--", sys.executable, "-c", grab],
        capture_output=True,
        text=True,
        check=True,
    )
    peak = json.loads(done.stdout)["peak_rss_bytes"]
    assert 320e6 <= peak < 1.5e9
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.5); " + grab])
    try:
        done = subprocess.run(
            [sys.executable, str(PEAK_RSS), "--json", "--pid", str(child.pid), "--until-exit"],
            capture_output=True,
            text=True,
            check=True,
        )
    finally:
        child.wait()
    watched = json.loads(done.stdout)
    assert 320e6 <= watched["peak_rss_bytes"] < 1.5e9 and watched["method"] in ("VmHWM", "poll")


def test_per_thread_scratch_keeps_concurrent_calls_apart() -> None:
    import threading

    logs = [static_signal(n, 2, seed=n) for n in (5_000, 20_001, 60_000, 150_000)]
    serial = [allan_deviation(y, 10.0, "dense") for y in logs]
    first = serial[0].adev.copy()
    got: dict[int, list[AllanResult]] = {}

    def work(i: int) -> None:
        got[i] = [allan_deviation(logs[j % 4], 10.0, "dense") for j in range(i, i + 8)]

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, results in got.items():
        for j, res in zip(range(i, i + 8), results, strict=True):
            ref = serial[j % 4]
            assert np.array_equal(res.adev, ref.adev) and np.array_equal(res.alpha, ref.alpha)
    assert np.array_equal(serial[0].adev, first)  # results never alias the scratch buffers
