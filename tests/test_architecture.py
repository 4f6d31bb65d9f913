"""scripts/check_architecture.py: the architecture rules, measured on this tree.

The rules (docs/design.md, "Rules and how they are measured"): no backend module over 500 lines,
no Python function over 60 lines of code, no C function over 100 lines, no upward import, no
import cycle. ALLOWED names every finding that stands today, with its reason: the test fails on
any new violation, on an entry whose finding is gone, and on a checker that stops seeing
violations at all (a synthetic tree with one of each).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location(
    "check_architecture", ROOT / "scripts" / "check_architecture.py"
)
assert _spec is not None and _spec.loader is not None
arch = importlib.util.module_from_spec(_spec)
sys.modules["check_architecture"] = arch
_spec.loader.exec_module(arch)

_FORMATS = "io/ (formats branch, issue 11): the loader's steps and the format modules"
_CYCLE = (
    "the loader dispatches to the format registry and the text formats call back into the "
    "loader's text path (function-level imports, each commented); a split of the text path out "
    "of loader.py removes it"
)
_HARDEN = "api/ and app.py (harden branch, issue 15): route groups and the app factory"
_BENCH = "bench/ modules: benchmark tables, one row builder per area"
_STORE = "service/store.py (harden branch): SQLite catalog + Parquet, one class"

ALLOWED: dict[tuple[str, str], str] = {
    ("module-lines", "backend/imulab/api/datasets.py"): _HARDEN + " (the dataset routes)",
    ("module-lines", "backend/imulab/io/formats/rosbag.py"): (
        "one format module (bag discovery, the fast decoder, topic choice, the log): the robotics "
        "branch's; a rosbag/ package split is left"
    ),
    ("module-lines", "backend/imulab/io/textread.py"): _FORMATS
    + " (526 lines with the no-copy CSV body path of the streaming work, issue 13)",
    ("module-lines", "backend/imulab/service/store.py"): _STORE,
    ("py-function-lines", "backend/imulab/api/upload.py:receive_to_file"): _HARDEN,
    ("py-function-lines", "backend/imulab/api/viser_routes.py:create_router"): _HARDEN,
    ("py-function-lines", "backend/imulab/app.py:create_app"): _HARDEN,
    ("py-function-lines", "backend/imulab/bench/attitude.py:_speed_rows"): _BENCH,
    ("py-function-lines", "backend/imulab/bench/attitude.py:_accuracy_rows"): _BENCH,
    ("py-function-lines", "backend/imulab/cli/attitude.py:run"): "a CLI command's run (64 lines)",
    ("py-function-lines", "backend/imulab/io/channels.py:choose_columns"): _FORMATS,
    ("py-function-lines", "backend/imulab/io/formats/phyphox.py:read_zip"): _FORMATS,
    ("py-function-lines", "backend/imulab/io/formats/sensor_logger.py:read_zip"): _FORMATS,
    ("py-function-lines", "backend/imulab/io/textread.py:locate"): _FORMATS,
    ("py-function-lines", "backend/imulab/sim/simulation.py:simulate"): (
        "the simulator's entry point, with the estimator branch's disturbance models (issue 14)"
    ),
    (
        "import-cycle",
        "imulab.io.archive <-> imulab.io.formats.phyphox <-> imulab.io.formats.px4csv <-> "
        "imulab.io.formats.sensor_logger <-> imulab.io.formats.text <-> imulab.io.frame_io <-> "
        "imulab.io.loader",
    ): _CYCLE,
    ("import-cycle", "imulab.io.layouts <-> imulab.io.textread"): (
        "textread falls back to the headerless layouts, which split lines with textread "
        "(one function-level import)"
    ),
    ("c-function-lines", "csrc/tests/test_quat.c:main"): "a C test's main (C test files)",
}


def test_no_new_violation_on_this_tree() -> None:
    found = {(f.rule, f.where): f.value for f in arch.measure(ROOT)}
    new = {k: v for k, v in found.items() if k not in ALLOWED}
    assert not new, f"new architecture violations (docs/design.md): {new}"
    assert not any(rule == "upward-import" for rule, _ in found)


def test_every_allowed_finding_still_stands() -> None:
    """A finding fixed leaves the list with it, so ALLOWED is what remains to do."""
    found = {(f.rule, f.where) for f in arch.measure(ROOT)}
    stale = sorted(k for k in ALLOWED if k not in found)
    assert not stale, f"fixed, remove from ALLOWED: {stale}"


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")


def test_the_checker_sees_each_kind_of_violation(tmp_path: Path) -> None:
    pkg = tmp_path / "backend" / "imulab"
    _write(pkg / "__init__.py", "")
    _write(pkg / "core" / "__init__.py", "")
    _write(pkg / "service" / "__init__.py", "")
    # core importing service: upward; service.a <-> service.b: a cycle
    _write(pkg / "core" / "up.py", "from imulab.service import a\n")
    _write(pkg / "service" / "a.py", "def f():\n    from imulab.service import b\n")
    _write(pkg / "service" / "b.py", "import imulab.service.a\n")
    body = "\n".join(f"    x{i} = {i}" for i in range(61))
    doc = '    """' + "\n".join(["doc"] * 30) + '"""\n'
    _write(
        pkg / "service" / "long.py",
        f"def long():\n{doc}{body}\n\n\ndef short():\n{doc}    return 1\n",
    )
    _write(pkg / "service" / "big.py", "x = 1\n" * 501)
    c_body = "\n".join(f"    a += {i};" for i in range(100))
    _write(tmp_path / "csrc" / "src" / "k.c", f"int big(int a)\n{{\n{c_body}\n    return a;\n}}\n")
    found = {(f.rule, f.where): f.value for f in arch.measure(tmp_path)}
    assert found[("upward-import", "backend/imulab/core/up.py")] == "imulab.service.a"
    assert found[("import-cycle", "imulab.service.a <-> imulab.service.b")] == 2
    assert found[("py-function-lines", "backend/imulab/service/long.py:long")] == 62
    assert ("py-function-lines", "backend/imulab/service/long.py:short") not in found
    assert found[("module-lines", "backend/imulab/service/big.py")] == 501
    assert found[("c-function-lines", "csrc/src/k.c:big")] == 104
