"""The experiments package's rooms: every module imports on its own, and no two modules import each other."""

import ast
import importlib
from pathlib import Path

import pytest

import sb3_clwpo.experiments

PACKAGE = "sb3_clwpo.experiments"
ROOT = Path(sb3_clwpo.experiments.__file__).parent
ROOMS = ("runs", "results", "figures", "probe")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join((PACKAGE, *parts)).removesuffix(".__init__")


MODULES = sorted(_module_name(path) for path in ROOT.rglob("*.py"))


def import_graph() -> dict[str, set[str]]:
    """``{module: the package's modules it imports}``, counting imports inside functions (a lazy import is still a cycle)."""
    graph: dict[str, set[str]] = {}
    for path in ROOT.rglob("*.py"):
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith(PACKAGE):
                # ``from package import module`` names a module; ``from module import name`` the module itself.
                named = (f"{node.module}.{alias.name}" for alias in node.names)
                edges |= {name if name in MODULES else node.module for name in named}
            elif isinstance(node, ast.Import):
                edges |= {alias.name for alias in node.names if alias.name.startswith(PACKAGE)}
        module = _module_name(path)
        graph[module] = {edge for edge in edges if edge in MODULES and edge != module}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as ``[a, b, ..., a]``, or None (a depth-first search)."""
    done: set[str] = set()

    def visit(module: str, stack: list[str]) -> list[str] | None:
        for imported in sorted(graph.get(module, ())):
            if imported in stack:
                return [*stack[stack.index(imported) :], imported]
            if imported not in done:
                cycle = visit(imported, [*stack, imported])
                if cycle is not None:
                    return cycle
        done.add(module)
        return None

    for module in sorted(graph):
        cycle = visit(module, [module])
        if cycle is not None:
            return cycle
    return None


def test_rooms_hold_every_module() -> None:
    top = {path.stem for path in ROOT.glob("*.py")}
    assert top == {"__init__", "__main__"}, f"modules outside the rooms: {sorted(top - {'__init__', '__main__'})}"
    for room in ROOMS:
        docstring = ast.get_docstring(ast.parse((ROOT / room / "__init__.py").read_text()))
        assert docstring, f"{room}/__init__.py has no docstring"


def test_no_import_cycle() -> None:
    assert find_cycle(import_graph()) is None
    # The check finds the cycle the sweep and the Ray backend once had.
    assert find_cycle({"sweep": {"ray_backend"}, "ray_backend": {"sweep"}}) == ["ray_backend", "sweep", "ray_backend"]


@pytest.mark.parametrize("module", [module for module in MODULES if not module.endswith("__main__")])
def test_module_imports(module: str) -> None:
    importlib.import_module(module)
