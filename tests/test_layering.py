"""The import graph of the project's packages, read from the source with ``ast``.

Layers, bottom up: ``schemas`` (the wire contract) → ``objectgrabber.bus`` (the Zenoh runtime)
and ``robots`` (robot, gripper, object and world data) → ``compose`` (fleet files, supervisor)
→ ``services.*`` (one package per process) and the rest of ``objectgrabber`` (SDK, CLI, viewer).
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("schemas", "objectgrabber", "robots", "compose", "services")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imported(module: str, path: Path) -> Iterator[str]:
    """Every project module ``module`` imports, at the top or inside functions."""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package[: len(package) - node.level + 1]
                base = ".".join([*parent, *([node.module] if node.module else [])])
            names = [base, *(f"{base}.{alias.name}" for alias in node.names)]
        else:
            continue
        yield from (name for name in names if name in MODULES)


GRAPH = {m: sorted(set(_imported(m, p)) - {m}) for m, p in MODULES.items()}


def _in(module: str, *prefixes: str) -> bool:
    return any(module == p or module.startswith(p + ".") for p in prefixes)


def _violations(layer: str, allowed: tuple[str, ...]) -> list[str]:
    return [
        f"{m} imports {d}"
        for m, deps in GRAPH.items()
        if _in(m, layer)
        for d in deps
        if not _in(d, layer, *allowed)
    ]


def test_the_graph_covers_the_source_tree() -> None:
    assert "objectgrabber.bus.node" in GRAPH and "services.runtime" in GRAPH
    assert "schemas.keys" in GRAPH["objectgrabber.bus.node"]


@pytest.mark.parametrize(
    ("layer", "allowed"),
    [
        ("schemas", ()),
        ("objectgrabber.bus", ("schemas",)),
        ("robots", ("schemas",)),
        ("compose", ("schemas", "objectgrabber.bus", "robots")),
    ],
)
def test_a_lower_layer_imports_only_the_layers_below(layer: str, allowed: tuple[str, ...]) -> None:
    assert _violations(layer, allowed) == []


def test_services_do_not_import_each_other() -> None:
    wrong = [
        f"{m} imports {d}"
        for m, deps in GRAPH.items()
        if _in(m, "services")
        for d in deps
        if _in(d, "services")
        and d.split(".")[:2] != m.split(".")[:2]
        and not _in(d, "services.runtime")
        and d != "services"
    ]
    assert wrong == []


def test_nothing_outside_services_imports_a_service() -> None:
    wrong = [
        f"{m} imports {d}"
        for m, deps in GRAPH.items()
        if not _in(m, "services")
        for d in deps
        if _in(d, "services")
    ]
    assert wrong == []


def _group(module: str) -> str:
    """The package a module belongs to, as a layer: ``objectgrabber.bus``, ``services.gripper``,
    ``robots``, ..."""
    parts = module.split(".")
    return ".".join(parts[:2] if parts[0] in ("objectgrabber", "services") else parts[:1])


PACKAGE_GRAPH = {
    group: sorted(
        {_group(d) for m, deps in GRAPH.items() if _group(m) == group for d in deps} - {group}
    )
    for group in {_group(m) for m in GRAPH}
}


def _cycle(graph: dict[str, list[str]]) -> list[str]:
    """One import cycle as a path of nodes, or [] (depth-first search, colours)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(module: str) -> list[str]:
        state[module] = 1
        path.append(module)
        for dep in graph[module]:
            if state.get(dep) == 1:
                return [*path[path.index(dep) :], dep]
            if dep not in state and (found := visit(dep)):
                return found
        path.pop()
        state[module] = 2
        return []

    for module in graph:
        if module not in state and (found := visit(module)):
            return found
    return []


def test_the_import_graph_has_no_cycle() -> None:
    assert _cycle(GRAPH) == []


def test_the_packages_import_each_other_without_a_cycle() -> None:
    assert "objectgrabber.bus" in PACKAGE_GRAPH["compose"]
    assert _cycle(PACKAGE_GRAPH) == []


def _string_literals(path: Path) -> Iterator[tuple[int, str]]:
    """Every string constant of a module but its docstrings."""
    tree = ast.parse(path.read_text(), str(path))
    docstrings = {
        id(node.body[0].value)
        for node in ast.walk(tree)
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef)
        and node.body
        and isinstance(node.body[0], ast.Expr)
        and isinstance(node.body[0].value, ast.Constant)
    }
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Constant)
            and isinstance(node.value, str)
            and id(node) not in docstrings
        ):
            yield node.lineno, node.value


def test_wire_keys_and_operation_names_are_spelled_only_in_schemas() -> None:
    from schemas import keys

    names = {
        *keys.SIM_OPERATIONS,
        *keys.ACTION_CALLS,
        *keys.ACTIONS,
        keys.JOINT_STATES,
        keys.MANIP_QUERY,
        keys.CART_MOVE,
    }
    # The CLI's verbs are named after the operations they call (``grabber sim reset``).
    cli_verbs = {
        ("objectgrabber.cli.sim_commands", keys.SNAPSHOT),
        ("objectgrabber.cli.sim_commands", keys.RESET),
    }
    prefixes = (f"{keys.SIM}/", f"{keys.HW}/", "_action", f"{keys.SUPERVISOR}/", f"{keys.ROOT}/")
    spelled = [
        f"{path.relative_to(ROOT)}:{line}: {value!r}"
        for module, path in MODULES.items()
        if not _in(module, "schemas")
        for line, value in _string_literals(path)
        if (value in names or value.startswith(prefixes) or "/_action/" in value)
        and (module, value) not in cli_verbs
    ]
    assert spelled == []
