"""The dependency rule (docs/ARCHITECTURE.md): bottom layer <- estimators, planner <- policy <- mission;
sitl depends on the bottom layer only. Read from the source itself, every import statement
(function-local ones too), so a lazy import cannot hide an upward edge."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("contracts", "models", "estimators", "planner", "policy", "mission", "sitl")

#: what each package may import (itself always)
ALLOWED = {
    "contracts": set(),
    "models": {"contracts"},
    "estimators": {"models", "contracts"},
    "planner": {"models", "contracts"},
    "policy": {"estimators", "planner", "models", "contracts"},
    "mission": {"policy", "estimators", "planner", "models", "contracts"},
    "sitl": {"models", "contracts"},
}


def _imports(path: Path, package: str) -> set[str]:
    """Top-level project packages imported by one module (absolute and relative imports)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    rel_parts = path.relative_to(ROOT).with_suffix("").parts
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = rel_parts[:len(rel_parts) - node.level]
                out.add(base[0] if base else package)
            elif node.module:
                out.add(node.module.split(".")[0])
    return {p for p in out if p in PACKAGES}


def _graph() -> dict[str, dict[str, list[str]]]:
    g: dict[str, dict[str, list[str]]] = {p: {} for p in PACKAGES}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if "generated" in path.parts:
                continue
            for dep in _imports(path, pkg) - {pkg}:
                g[pkg].setdefault(dep, []).append(str(path.relative_to(ROOT)))
    return g


@pytest.mark.parametrize("package", PACKAGES)
def test_each_package_imports_only_what_the_rule_allows(package):
    bad = {dep: files for dep, files in _graph()[package].items() if dep not in ALLOWED[package]}
    assert not bad, f"{package} imports {sorted(bad)} against the dependency rule: {bad}"


def test_the_package_graph_has_no_cycle():
    g = {p: set(deps) for p, deps in _graph().items()}
    state: dict[str, int] = {}

    def visit(p, stack):
        if state.get(p) == 1:
            raise AssertionError(f"package cycle: {' -> '.join([*stack, p])}")
        if state.get(p) == 2:
            return
        state[p] = 1
        for q in sorted(g[p]):
            visit(q, [*stack, p])
        state[p] = 2

    for p in PACKAGES:
        visit(p, [])


def test_the_rule_itself_is_acyclic_and_the_checker_sees_edges():
    """The checker is not vacuous: it finds the edges we know exist."""
    g = _graph()
    assert "models" in g["estimators"] and "policy" in g["mission"] and "contracts" in g["sitl"]
