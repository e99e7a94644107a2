"""The package's import graph: no cycle, and no import from a lower layer to a higher one
(the order is ``ortho_drake.LAYERS``), read from the source with ast (nothing imported)."""

from __future__ import annotations

import ast
from pathlib import Path

import ortho_drake

PACKAGE = Path(ortho_drake.__file__).parent


def imports() -> dict[str, set[str]]:
    """Every project module (dotted) and the project modules it imports, anywhere in it."""
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        if "lcmtypes" in path.parts:  # lcm-gen's output, imports only itself
            continue
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            else:
                continue
            found.update(n for n in names if n.startswith("ortho_drake."))
        graph[name] = found
    return graph


def layer(module: str) -> int:
    return ortho_drake.LAYERS.index(module.split(".")[1])


def upward(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{a} imports {b}" for a, deps in graph.items() for b in deps
                  if a.count(".") and layer(b) > layer(a))


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_every_subpackage_has_its_layer():
    top = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    top |= {p.stem for p in PACKAGE.glob("*.py") if p.stem != "__init__"}
    assert top == set(ortho_drake.LAYERS)


def test_no_import_goes_up_a_layer_or_round_a_cycle():
    graph = imports()
    assert upward(graph) == []
    assert cycles(graph) == []


def test_the_checks_see_an_upward_import_and_a_cycle():
    """The two checks on a graph with one of each (what the package's would be if
    config/scenario.py imported the patient again, and patient.py imported geometry)."""
    graph = imports()
    graph["ortho_drake.config.scenario"] = graph["ortho_drake.config.scenario"] | {
        "ortho_drake.patient.patient"}
    graph["ortho_drake.patient.patient"] = graph["ortho_drake.patient.patient"] | {
        "ortho_drake.patient.geometry"}
    assert upward(graph) == ["ortho_drake.config.scenario imports ortho_drake.patient.patient"]
    assert any({"ortho_drake.patient.geometry", "ortho_drake.patient.patient"} <= set(c)
               for c in cycles(graph))
