"""Plant known bugs one at a time in a temporary copy of the tree and run the tests that should
catch each: a check that the suite fails when the product breaks.

    python scripts/mutate.py [NAME ...]        (default: every mutation; --list to list them)

For each mutation the copy is made fresh (tracked files of the git checkout plus the built C
extension), the tests are run once unchanged (they must pass, else the result means nothing),
then the bug is planted by an exact text replacement (the script stops if the text is not found
exactly once) and the same tests are run again. "caught" means they failed. The checkout itself
is never modified. Exit status 1 if any mutation is not caught or any baseline fails.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Mutation:
    """One planted bug: replace ``old`` by ``new`` in ``path``, then run ``command``."""

    name: str
    what: str
    path: str
    old: str
    new: str
    command: tuple[str, ...]  # "{python}" is the interpreter running this script


PYTEST = ("{python}", "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider")
C_TEST = (
    "sh",
    "-c",
    "cc -O1 -std=c99 -Icsrc/include csrc/tests/test_kf.c csrc/src/*.c -lm -o test_kf_bin"
    " && ./test_kf_bin",
)

MUTATIONS = (
    Mutation(
        "noise-sigma-doubled",
        "the noise fit's reported 1-sigma uncertainty doubled",
        "backend/imulab/core/noise.py",
        "rel = 0.5 * np.sqrt(2.0 / edf[ok] + eps**2) / share",
        "rel = 2.0 * 0.5 * np.sqrt(2.0 / edf[ok] + eps**2) / share",
        (*PYTEST, "tests/core/test_noise_calibration.py"),
    ),
    Mutation(
        "noise-sigma-halved",
        "the noise fit's reported 1-sigma uncertainty halved (the band's other side)",
        "backend/imulab/core/noise.py",
        "rel = 0.5 * np.sqrt(2.0 / edf[ok] + eps**2) / share",
        "rel = 0.25 * np.sqrt(2.0 / edf[ok] + eps**2) / share",
        (*PYTEST, "tests/core/test_noise_calibration.py"),
    ),
    Mutation(
        "edf-alpha2-coefficient",
        "edf_greenhall, alpha = +2 (K > d) branch: the a1 coefficient doubled",
        "backend/imulab/core/allan_ci.py",
        "a1 = d / 2.0",
        "a1 = 2.0 * (d / 2.0)",
        (*PYTEST, "tests/core/test_edf_greenhall.py"),
    ),
    Mutation(
        "export-filtered-is-raw",
        "the export's *_filtered_deg attitude columns filled with the raw attitude",
        "backend/imulab/service/export.py",
        'extra[f"{name}_{label}_deg"] = cols[key][sl]',
        'extra[f"{name}_{label}_deg"] = cols[f"{name}_raw"][sl]',
        (*PYTEST, "tests/api/test_runs.py", "-k", "export"),
    ),
    Mutation(
        "loader-binary-detection-off",
        "the loader's binary-data detection turned off",
        "backend/imulab/io/loader.py",
        "    _check_text(data, name)\n",
        "",
        (*PYTEST, "tests/reliability/test_bad_inputs_cli.py"),
    ),
    Mutation(
        "c-rts-gain-halved",
        "the C random-walk RTS smoother's gain halved",
        "csrc/src/kf.c",
        "double g = pp > 0.0 ? pf / pp : 0.0;",
        "double g = pp > 0.0 ? 0.5 * pf / pp : 0.0;",
        C_TEST,
    ),
)


def copy_tree(dest: Path) -> None:
    """The tracked files of the checkout, plus the built extension, into ``dest``."""
    files = subprocess.run(
        ["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True
    ).stdout.split(b"\0")
    extra = [p.relative_to(ROOT) for p in (ROOT / "backend" / "imulab").glob("_core*.so")]
    for rel in [Path(f.decode()) for f in files if f] + extra:
        src = ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def plant(tree: Path, m: Mutation) -> None:
    """Apply the mutation's exact replacement (exactly one occurrence)."""
    path = tree / m.path
    text = path.read_text(encoding="utf-8")
    count = text.count(m.old)
    if count != 1:
        raise SystemExit(f"mutate: {m.name}: {m.old!r} occurs {count} times in {m.path}")
    path.write_text(text.replace(m.old, m.new), encoding="utf-8")


def run_tests(tree: Path, m: Mutation) -> tuple[bool, float, str]:
    """(passed, seconds, last output lines) of the mutation's tests in ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree / "backend")}
    cmd = [part.replace("{python}", sys.executable) for part in m.command]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    tail = (done.stdout + done.stderr).strip().splitlines()[-3:]
    return done.returncode == 0, time.perf_counter() - t0, " | ".join(tail)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="mutations to run (default: all)")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    args = parser.parse_args(argv)
    if args.list:
        for m in MUTATIONS:
            print(f"{m.name:<30} {m.what}")
        return 0
    chosen = [m for m in MUTATIONS if not args.names or m.name in args.names]
    rows, bad = [], 0
    for m in chosen:
        with tempfile.TemporaryDirectory(prefix=f"imulab-mutate-{m.name}-") as tmp:
            tree = Path(tmp)
            copy_tree(tree)
            base_ok, base_s, base_tail = run_tests(tree, m)
            plant(tree, m)
            mut_ok, mut_s, mut_tail = run_tests(tree, m)
        caught = base_ok and not mut_ok
        bad += not caught
        verdict = "caught" if caught else ("BASELINE FAILS" if not base_ok else "NOT CAUGHT")
        print(f"{m.name}: {verdict} (baseline {base_s:.0f} s, mutated {mut_s:.0f} s)", flush=True)
        if not caught:
            print(f"  baseline: {base_tail}\n  mutated: {mut_tail}", flush=True)
        rows.append((m, verdict))
    print()
    print("| planted bug | tests run | result |\n|---|---|---|")
    for m, verdict in rows:
        pytest = m.command[: len(PYTEST)] == PYTEST
        shown = " ".join(m.command[len(PYTEST) :]) if pytest else "csrc/tests/test_kf.c"
        print(f"| {m.what} | `{shown}` | {verdict} |")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
