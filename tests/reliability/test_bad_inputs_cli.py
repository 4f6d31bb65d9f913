"""Every case of the bad-input corpus through the command line: exit code 2 and one clear line."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import corpus  # noqa: E402

from imulab.cli import main  # noqa: E402

CASES = corpus.cases()


def test_corpus_is_large_enough() -> None:
    assert len(CASES) >= 30
    assert len({c.name for c in CASES}) == len(CASES)


def test_every_reject_case_names_what_its_message_must_hold() -> None:
    for case in CASES:
        assert (case.expected == "reject") == bool(case.words), case.name


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_allan_cli(case: corpus.Case, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / case.filename
    path.write_bytes(case.data)
    code = main(["allan", str(path), "--json"])
    out, err = capsys.readouterr()
    if case.expected == "accept":
        assert code == 0, err
        assert out.strip().startswith("{")
        return
    assert code == 2, f"exit {code}; stdout {out[:200]!r}"
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert len(lines[0]) < 400
    prefix = "imulab allan: error: "
    assert lines[0].startswith(prefix), lines[0]
    message = lines[0][len(prefix) :].lower()
    assert message.startswith(f"{case.filename.lower()}: "), lines[0]  # names the file first
    for word in (*case.words, *case.cli_words):
        assert word.lower() in message, lines[0]
    for word in (*case.forbid, *corpus.INTERNALS):
        assert word.lower() not in message, lines[0]
