"""scripts/check_architecture.py: the architecture rules, measured on this tree.

The rules (docs/design.md, "Rules and how they are measured"): no backend module over 500 lines,
no Python function over 60 lines of code, no C function over 100 lines, no upward import, no
import cycle. ALLOWED names every finding that stands today in files this branch does not own,
with the branch that splits it: the test fails on any new violation, and on a checker that
stops seeing violations at all (a synthetic tree with one of each).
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

_LOADER = "io/ is split into io/formats/ modules by the formats branch (issue 11)"
_ESTIMATOR = "the estimator branch splits ahrs_step into named steps (issue 10 item 8)"
_HARDEN = "api/ and app.py belong to the harden branch (issue 15)"
_ALLAN = "core/allan.py, core/noise.py and bench/allan.py belong to the allan branch (issue 13)"
_BENCH = "bench/ modules: benchmark tables, owned with the bench areas (tests, estimator branches)"

ALLOWED: dict[tuple[str, str], str] = {
    ("module-lines", "backend/imulab/core/allan.py"): _ALLAN,
    ("module-lines", "backend/imulab/core/noise.py"): _ALLAN,
    ("module-lines", "backend/imulab/io/loader.py"): _LOADER,
    ("module-lines", "backend/imulab/service/store.py"): _HARDEN + " (store.py)",
    ("py-function-lines", "backend/imulab/api/upload.py:receive_to_file"): _HARDEN,
    ("py-function-lines", "backend/imulab/api/viser_routes.py:create_router"): _HARDEN,
    ("py-function-lines", "backend/imulab/app.py:create_app"): _HARDEN,
    ("py-function-lines", "backend/imulab/bench/allan.py:_rows_for"): _ALLAN,
    ("py-function-lines", "backend/imulab/bench/attitude.py:_speed_rows"): _BENCH,
    ("py-function-lines", "backend/imulab/bench/attitude.py:_accuracy_rows"): _BENCH,
    ("py-function-lines", "backend/imulab/io/archive.py:_sensor_logger"): _LOADER,
    ("py-function-lines", "backend/imulab/io/loader.py:_choose_columns"): _LOADER,
    ("py-function-lines", "backend/imulab/io/loader.py:_build"): _LOADER,
    ("py-function-lines", "backend/imulab/sim/simulation.py:simulate"): (
        "the simulator's entry point, with the estimator branch's disturbance models (issue 14)"
    ),
    ("import-cycle", "imulab.io.archive <-> imulab.io.loader"): _LOADER,
    ("c-function-lines", "csrc/src/ahrs.c:ahrs_step"): _ESTIMATOR,
    ("c-function-lines", "csrc/python/bind_allan.c:py_allan_overlapping"): _ALLAN,
    ("c-function-lines", "csrc/tests/test_quat.c:main"): "a C test's main (C test files)",
}


def test_no_new_violation_on_this_tree() -> None:
    found = {(f.rule, f.where): f.value for f in arch.measure(ROOT)}
    new = {k: v for k, v in found.items() if k not in ALLOWED}
    assert not new, f"new architecture violations (docs/design.md): {new}"
    assert not any(rule == "upward-import" for rule, _ in found)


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
