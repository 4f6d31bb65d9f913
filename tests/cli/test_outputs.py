"""What `-o` writes: CSV compressed as its name says (read back to the same log), never under a
name of a format that is not text, and never over the input log."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import imulab
from imulab.cli import main


@pytest.fixture(scope="module")
def plain(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("out") / "s.csv"
    assert main(["simulate", "--duration", "4", "--rate", "50", "-o", str(path), "--json"]) == 0
    return path


@pytest.mark.parametrize("suffix", [".csv.gz", ".csv.xz", ".csv.bz2", ".csv.zst"])
def test_each_compression_is_written_as_named_and_reads_back_the_same_log(
    tmp_path: Path, plain: Path, suffix: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / f"s{suffix}"
    assert main(["simulate", "--duration", "4", "--rate", "50", "-o", str(out), "--json"]) == 0
    assert (tmp_path / "s.truth.json").exists()  # OUT.csv.xz -> OUT.truth.json
    a, b = imulab.load(plain), imulab.load(out)
    for name in ("t", "acc", "gyr", "mag"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    filtered = tmp_path / f"f{suffix}"
    assert main(["filter", str(out), "-o", str(filtered), "--json"]) == 0
    assert imulab.load(filtered).n == a.n
    capsys.readouterr()


@pytest.mark.parametrize("command", ["simulate", "filter", "attitude"])
def test_a_name_of_a_format_that_is_not_text_is_refused_before_any_work(
    tmp_path: Path, plain: Path, command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out.parquet"
    args = ["simulate", "--duration", "4"] if command == "simulate" else [command, str(plain)]
    assert main([*args, "-o", str(out)]) == 2
    assert "the output is CSV text" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("command", ["filter", "attitude"])
def test_the_input_log_is_never_overwritten(
    tmp_path: Path, plain: Path, command: str, capsys: pytest.CaptureFixture[str]
) -> None:
    victim = tmp_path / "victim.csv"
    victim.write_bytes(plain.read_bytes())
    for spelling in (str(victim), str(tmp_path / "." / "victim.csv")):
        assert main([command, str(victim), "-o", spelling]) == 2
        assert "that is the input log" in capsys.readouterr().err
    assert victim.read_bytes() == plain.read_bytes()
