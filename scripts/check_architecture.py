#!/usr/bin/env python3
"""Measure the architecture rules of docs/design.md on the source tree and print what breaks them.

- Python modules over 500 lines (backend/imulab);
- Python functions over 60 lines of code (docstring, blank and comment-only lines excluded);
- C functions over 100 lines (csrc/src, from the opening to the closing brace);
- upward imports: a module importing a layer above its own (C <- core <- (io, sim, eval) <-
  service <- (api, viz) <- (app, cli, bench));
- import cycles among the package's modules (module-level and function-level imports alike).

``--json`` prints one JSON object; the exit code is 0 either way (tests/test_architecture.py
compares the findings with its allow-list).
"""

from __future__ import annotations

import argparse
import ast
import json
import re
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = "imulab"
MAX_MODULE_LINES = 500
MAX_PY_FUNCTION_LINES = 60
MAX_C_FUNCTION_LINES = 100

#: Layer of each top-level part of the package; a module may import its own layer or lower ones.
LAYERS = {
    "_core": 0,
    "errors": 0,
    "resources": 0,
    "cpus": 0,
    "core": 1,
    "io": 2,
    "sim": 2,
    "eval": 2,
    "service": 3,
    "api": 4,
    "viz": 4,
    "app": 5,
    "cli": 5,
    "bench": 5,
    "__main__": 5,
}
#: The package root holds the version and names its public API lazily (by module name, through
#: importlib): importing ``imulab.__version__`` pulls in nothing, so the root sits at the bottom.
ROOT_LAYER = 0


@dataclass(frozen=True)
class Finding:
    """One violation: which rule, where (path or path:function), and the measure."""

    rule: str
    where: str
    value: int | str


def module_name(path: Path, src: Path) -> str:
    parts = list(path.relative_to(src).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def layer_of(module: str) -> int | None:
    """The layer of ``imulab.<part>...`` (None for modules outside the table)."""
    parts = module.split(".")
    if parts[0] != PACKAGE:
        return None
    if len(parts) == 1:
        return ROOT_LAYER
    return LAYERS.get(parts[1])


def code_lines(node: ast.AST, lines: list[str]) -> int:
    """Lines of code of a function: its span minus docstring, blank and comment-only lines."""
    start, end = node.lineno, node.end_lineno or node.lineno  # type: ignore[attr-defined]
    body = getattr(node, "body", [])
    skip: set[int] = set()
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
        if isinstance(body[0].value.value, str):
            skip = set(range(body[0].lineno, (body[0].end_lineno or body[0].lineno) + 1))
    count = 0
    for i in range(start, end + 1):
        text = lines[i - 1].strip()
        if i in skip or not text or text.startswith("#"):
            continue
        count += 1
    return count


def imports_of(tree: ast.Module, module: str, is_package: bool, modules: set[str]) -> set[str]:
    """The package's own modules ``module`` imports (absolute names), at any depth."""
    out: set[str] = set()
    base = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.split(".")[0] == PACKAGE)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parent = base[: len(base) - node.level + 1]
                name = ".".join(parent + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.split(".")[0] != PACKAGE:
                continue
            subs = {f"{name}.{a.name}" for a in node.names}
            out.update(s for s in subs if s in modules)
            if any(s not in modules for s in subs):
                out.add(name)  # a name defined in the module ``name`` itself
    return out


def python_findings(src: Path, root: Path = ROOT) -> tuple[list[Finding], dict[str, set[str]]]:
    """Module and function sizes, upward imports; and the import graph for the cycle check."""
    findings: list[Finding] = []
    graph: dict[str, set[str]] = {}
    files = sorted((src / PACKAGE).rglob("*.py"))
    modules = {module_name(p, src) for p in files} | {f"{PACKAGE}._core"}  # the C extension
    for path in files:
        rel = str(path.relative_to(root))
        text = path.read_text(encoding="utf-8")
        lines = text.splitlines()
        if len(lines) > MAX_MODULE_LINES:
            findings.append(Finding("module-lines", rel, len(lines)))
        tree = ast.parse(text, filename=rel)
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = code_lines(node, lines)
                if n > MAX_PY_FUNCTION_LINES:
                    findings.append(Finding("py-function-lines", f"{rel}:{node.name}", n))
        module = module_name(path, src)
        is_package = path.name == "__init__.py"
        targets = {t for t in imports_of(tree, module, is_package, modules) if t in modules}
        graph[module] = targets - {module}
        mine = layer_of(module)
        for target in sorted(graph[module]):
            theirs = layer_of(target)
            if mine is not None and theirs is not None and theirs > mine:
                findings.append(Finding("upward-import", rel, target))
    return findings, graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), each sorted.

    A package's ``__init__`` importing its own submodules is not a cycle (Python loads the
    package first, then the submodule), so edges from a submodule to its parent package and
    from a package to its own submodules are left out.
    """

    def related(a: str, b: str) -> bool:
        return a.startswith(b + ".") or b.startswith(a + ".")

    edges = {m: {t for t in ts if not related(m, t)} for m, ts in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]
    sys.setrecursionlimit(10_000)

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return sorted(out)


_C_FUNC = re.compile(r"^[A-Za-z_][\w \*]*\b(\w+)\s*\([^;]*$")


def c_findings(csrc: Path, root: Path = ROOT) -> list[Finding]:
    """C functions longer than MAX_C_FUNCTION_LINES (a definition starts in column 0)."""
    findings = []
    for path in sorted(csrc.rglob("*.c")):
        rel = str(path.relative_to(root))
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
        i = 0
        while i < len(lines):
            m = _C_FUNC.match(lines[i])
            if not m or lines[i].startswith(("static const", "typedef", "#")):
                i += 1
                continue
            j = i
            while j < len(lines) and "{" not in lines[j] and not lines[j].rstrip().endswith(";"):
                j += 1
            if j >= len(lines) or lines[j].rstrip().endswith(";"):
                i = j + 1
                continue
            depth, k = 0, j
            while k < len(lines):
                depth += lines[k].count("{") - lines[k].count("}")
                if depth == 0:
                    break
                k += 1
            length = k - i + 1
            if length > MAX_C_FUNCTION_LINES:
                findings.append(Finding("c-function-lines", f"{rel}:{m.group(1)}", length))
            i = k + 1
    return findings


def measure(root: Path = ROOT) -> list[Finding]:
    """Every finding on the tree under ``root``."""
    found, graph = python_findings(root / "backend", root)
    for comp in cycles(graph):
        found.append(Finding("import-cycle", " <-> ".join(comp), len(comp)))
    found += c_findings(root / "csrc", root)
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    found = measure()
    if args.json:
        print(json.dumps({"findings": [asdict(f) for f in found]}))
        return 0
    rules = ("module-lines", "py-function-lines", "c-function-lines", "upward-import")
    for rule in (*rules, "import-cycle"):
        rows = [f for f in found if f.rule == rule]
        print(f"{rule}: {len(rows)}")
        for f in rows:
            print(f"  {f.where}  {f.value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
