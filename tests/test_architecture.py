"""The import graph: one direction between the packages, and no cycle among the modules."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robustdrive", "attacks", "defenses")


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _graph() -> dict[str, set[str]]:
    """Every module's imports of our own modules, at any depth of the file (functions included)."""
    files = {_module(p): p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        deps: set[str] = set()
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from the package, ``level - 1`` packages up
                    up = package.split(".")[: len(package.split(".")) - node.level + 1]
                    base = ".".join([*up, base] if base else up)
                targets = [base, *(f"{base}.{a.name}" for a in node.names)]
            deps.update(t for t in targets if t in files and t != name)
        graph[name] = deps
    return graph


def _type_checking_only(name: str) -> set[str]:
    """Imports made only for annotations (``if TYPE_CHECKING:``): they never run."""
    path = ROOT / (name.replace(".", "/") + ".py")
    if not path.is_file():
        path = ROOT / name.replace(".", "/") / "__init__.py"
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            for inner in ast.walk(node):
                if isinstance(inner, ast.ImportFrom) and inner.module:
                    out.add(inner.module)
    return out


def test_the_core_never_imports_attacks_or_defenses_and_attacks_never_import_defenses() -> None:
    for name, deps in _graph().items():
        top = name.split(".")[0]
        forbidden = {"robustdrive": ("attacks", "defenses"), "attacks": ("defenses",)}.get(top, ())
        bad = sorted(d for d in deps if d.split(".")[0] in forbidden)
        assert not bad, f"{name} imports {bad}: the core finds plug-ins through robustdrive.registry"


def test_no_import_cycle_even_through_imports_inside_functions() -> None:
    graph = {n: d - _type_checking_only(n) for n, d in _graph().items()}
    # A package's __init__ re-exporting its submodules is not a cycle through them.
    for name, deps in graph.items():
        graph[name] = {d for d in deps if not name.startswith(d + ".")}
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(node: str) -> None:
        state[node] = 1
        path.append(node)
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                cycle = [*path[path.index(dep) :], dep]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep)
        path.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)
