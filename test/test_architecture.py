"""The layout of docs/architecture.md: no import circle, and no subpackage imports one above it."""
import ast
from pathlib import Path
from typing import Dict, List, Set

import pytest

CORE = Path(__file__).resolve().parent.parent / "eposenet_core"
# lowest first: a module may import its own layer and those below it (docs/architecture.md)
LAYERS = ["geometry", "models", "runtime", "data", "evaluation", "training", "commands"]


def module_name(path: Path) -> str:
    parts = list(path.relative_to(CORE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(source: str, module: str, is_package: bool, known: Set[str]) -> Set[str]:
    """eposenet_core modules that ``source`` imports anywhere (function-level imports too)."""
    base = module.split(".") if is_package else module.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            target = node.module or ""
            if node.level:
                target = ".".join(base[:len(base) - node.level + 1] + ([node.module] if node.module else []))
            for alias in node.names:
                found.add(f"{target}.{alias.name}" if f"{target}.{alias.name}" in known else target)
        elif isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
    return {name for name in found if name in known and name != module}


def import_graph() -> Dict[str, Set[str]]:
    paths = {module_name(p): p for p in CORE.rglob("*.py")}
    return {name: imports_of(p.read_text(), name, p.name == "__init__.py", set(paths)) for name, p in paths.items()}


def layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.index(parts[1]) if len(parts) > 1 else -1


def upward_imports(graph: Dict[str, Set[str]]) -> List[str]:
    return sorted(f"{a} -> {b}" for a, deps in graph.items() for b in deps if layer(b) > layer(a))


def find_cycle(graph: Dict[str, Set[str]]) -> List[str]:
    """One import circle as a list of modules, or [] when there is none (depth-first search)."""
    state: Dict[str, int] = {}
    stack: List[str] = []

    def visit(node: str) -> List[str]:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                return stack[stack.index(dep):] + [dep]
            if dep not in state:
                cycle = visit(dep)
                if cycle:
                    return cycle
        stack.pop()
        state[node] = 2
        return []

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return []


def test_every_module_sits_in_a_layer():
    unplaced = [m for m in import_graph() if m != "eposenet_core" and m.split(".")[1] not in LAYERS]
    assert unplaced == []


def test_no_import_circle():
    assert find_cycle(import_graph()) == []


def test_no_subpackage_imports_one_above_it():
    assert upward_imports(import_graph()) == []


def test_the_checks_catch_a_circle_and_an_upward_import():
    known = {"eposenet_core.runtime.a", "eposenet_core.runtime.b", "eposenet_core.training.c"}
    a = imports_of("from .b import X\n", "eposenet_core.runtime.a", False, known)
    b = imports_of("def f():\n    from ..training import c\n    from . import a\n", "eposenet_core.runtime.b",
                   False, known)
    graph = {"eposenet_core.runtime.a": a, "eposenet_core.runtime.b": b, "eposenet_core.training.c": set()}
    assert find_cycle(graph) == ["eposenet_core.runtime.a", "eposenet_core.runtime.b", "eposenet_core.runtime.a"]
    assert upward_imports(graph) == ["eposenet_core.runtime.b -> eposenet_core.training.c"]


@pytest.mark.parametrize("name", LAYERS[1:])
def test_docs_describe_each_subpackage(name):
    assert f"`{name}/`" in (CORE.parent / "docs" / "architecture.md").read_text()
