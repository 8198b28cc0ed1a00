"""The import layers of docs/architecture.md, checked on the source (no import runs).

Every ``import`` and ``from ... import`` statement of the project's packages and of
``tools/`` is read with ``ast``, at module top and inside functions alike (an import
inside a function is still a dependency; it only hides a cycle from Python). Three rules:

1. **No upward import.** A package imports only the packages below it:
   ``pz_dataset`` nothing of ours; ``generators`` and ``benchmarks`` only
   ``pz_dataset`` (never each other); ``pz_train`` ``pz_dataset`` and
   ``benchmarks``; ``baselines`` and ``reference_model`` everything below them,
   not each other. No library package imports ``tools`` (the measurement and
   orchestration scripts, which may import any package).
2. **No cycle between modules**: the graph of explicit module imports has no
   strongly connected component larger than one module.
3. **The wheel is the library**: pyproject's package list finds the library packages
   and neither ``tools`` nor ``tests``; every declared package-data pattern matches a file.
"""
from __future__ import annotations

import ast
import tomllib
from collections import defaultdict
from pathlib import Path

import pytest
import setuptools

ROOT = Path(__file__).resolve().parents[1]

#: package -> the packages of ours it may import (itself always)
ALLOWED: dict[str, set[str]] = {
    "pz_dataset": set(),
    "generators": {"pz_dataset"},
    "benchmarks": {"pz_dataset"},
    "pz_train": {"pz_dataset", "benchmarks"},
    "baselines": {"pz_dataset", "benchmarks", "pz_train"},
    "reference_model": {"pz_dataset", "benchmarks", "pz_train"},
}
#: the top-level tooling package: outside the layers, imports anything, never imported by them
TOOLS = "tools"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> dict[str, Path]:
    mods = {}
    for pkg in (*ALLOWED, TOOLS):
        for p in sorted((ROOT / pkg).rglob("*.py")):
            if "__pycache__" not in p.parts:
                mods[_module_name(p)] = p
    return mods


def _resolve(name: str, mods: dict[str, Path]) -> str | None:
    """The longest project module that ``name`` (a dotted import target) lies in."""
    while name:
        if name in mods:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, path: Path, mods: dict[str, Path]) -> list[tuple[str, int]]:
    """(imported project module, line) for every import statement of ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package
                base = module.split(".")
                base = base[:len(base) - node.level + (1 if is_pkg else 0)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module or ""
            # ``from pkg import sub`` imports the submodule pkg.sub when there is one
            targets = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in mods else prefix
                       for a in node.names]
        else:
            continue
        if isinstance(node, ast.ImportFrom) and _in_type_checking(tree, node):
            continue
        for t in targets:
            r = _resolve(t, mods)
            if r is not None and r != module:
                out.append((r, node.lineno))
    return out


def _in_type_checking(tree: ast.Module, target: ast.AST) -> bool:
    """Whether ``target`` sits under ``if TYPE_CHECKING:`` (annotations only, never run)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            if any(target is n for b in node.body for n in ast.walk(b)):
                return True
    return False


def import_graph() -> dict[str, list[tuple[str, int]]]:
    mods = project_modules()
    return {m: imports_of(m, p, mods) for m, p in mods.items()}


def _top(module: str) -> str:
    return module.split(".", 1)[0]


def upward_imports(graph: dict[str, list[tuple[str, int]]]) -> list[str]:
    bad = []
    for m, deps in graph.items():
        pkg = _top(m)
        if pkg == TOOLS:
            continue
        for d, line in deps:
            if _top(d) != pkg and _top(d) not in ALLOWED[pkg]:
                bad.append(f"{m}:{line} imports {d} ({pkg} may import "
                           f"{sorted(ALLOWED[pkg]) or 'nothing of ours'})")
    return bad


def cycles(graph: dict[str, list[tuple[str, int]]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    edges = {m: sorted({d for d, _ in deps}) for m, deps in graph.items()}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:  # recursion depth is bounded by the module count
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_graph_sees_the_project(graph):
    assert len(graph) > 100 and {"pz_dataset.files", "generators.runner",
                                 "tools.gpu.kit", "tools.perf.report"} <= set(graph)
    assert "pz_dataset.files" in {d for d, _ in graph["pz_dataset.io.layout"]}


def test_no_upward_imports(graph):
    bad = upward_imports(graph)
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_no_import_cycles(graph):
    found = cycles(graph)
    detail = defaultdict(list)
    for comp in found:
        for m in comp:
            edges = {f"  {m}:{line} -> {d}" for d, line in graph[m] if d in comp}
            detail[tuple(comp)] += sorted(edges)
    assert not found, "module cycles:\n" + "\n".join(
        "\n".join([" <-> ".join(c)] + lines) for c, lines in detail.items())


def test_the_checks_catch_what_they_should(tmp_path):
    """The rules themselves: an upward import and a two-module cycle are reported."""
    g = {"pz_dataset.a": [("generators.b", 3)], "generators.b": [("pz_dataset.a", 1)],
         "tools.x": [("generators.b", 2)], "benchmarks.c": [("baselines.d", 9)],
         "baselines.d": [("tools.x", 4)]}
    bad = upward_imports(g)
    assert len(bad) == 3 and bad[0].startswith("pz_dataset.a:3 imports generators.b")
    assert bad[1].startswith("benchmarks.c:9 imports baselines.d")
    assert bad[2].startswith("baselines.d:4 imports tools.x")
    assert cycles(g) == [["generators.b", "pz_dataset.a"]]
    # the AST reader: function-local and relative imports count, TYPE_CHECKING ones do not
    pkg = tmp_path / "p"
    pkg.mkdir()
    src = ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from p import c\n"
           "def f():\n    from . import b\n")
    (pkg / "a.py").write_text(src)
    mods = {"p.a": pkg / "a.py", "p.b": pkg / "b.py", "p.c": pkg / "c.py"}
    assert imports_of("p.a", pkg / "a.py", mods) == [("p.b", 5)]


def test_the_wheel_ships_the_library_and_declared_data_only():
    """pyproject's package list (what ``pip install`` ships) is the library packages and
    their sub-packages, never ``tools`` or ``tests``; every package-data pattern matches."""
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = setuptools.find_packages(where=str(ROOT), **setup["packages"]["find"])
    assert {_top(p) for p in found} == set(ALLOWED)
    assert "generators.mix" in found and "tools" not in found and "tests" not in found
    for pkg, patterns in setup["package-data"].items():
        folder = ROOT.joinpath(*pkg.split("."))
        assert pkg in found, f"package data of {pkg}, which is not shipped"
        for pattern in patterns:
            assert list(folder.glob(pattern)), f"{pkg}: {pattern} matches no file"
