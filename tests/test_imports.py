"""The package's import graph: no cycle, and no import from a lower layer to a higher one
(the order is ``ortho_drake.LAYERS``), read from the source with ast (nothing imported); and
each package's exports."""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

import ortho_drake
import ortho_drake.config
from ortho_drake.framework.exports import lazy_exports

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


def _packages_with_exports() -> list[str]:
    return sorted(".".join(p.parent.relative_to(PACKAGE.parent).parts)
                  for p in PACKAGE.rglob("__init__.py") if "EXPORTS = {" in p.read_text())


def test_every_public_name_is_exported_and_documented_by_its_package():
    """Each package's ``__init__`` lists every public class and function of its modules under
    the module, with what the module holds, and each resolves to the object defined there."""
    packages = _packages_with_exports()
    assert len(packages) >= 14
    missing, wrong = [], []
    for name in packages:
        package = importlib.import_module(name)
        init = (PACKAGE.parent / name.replace(".", "/") / "__init__.py").read_text()
        for path in sorted((PACKAGE.parent / name.replace(".", "/")).glob("*.py")):
            if path.name == "__init__.py":
                continue
            public = [n.name for n in ast.parse(path.read_text()).body
                      if isinstance(n, ast.FunctionDef | ast.ClassDef)
                      and not n.name.startswith("_") and n.name != "main"]
            listed = package.EXPORTS.get(path.stem, ())
            missing += [f"{name}.{path.stem}.{n}" for n in public if n not in listed]
            wrong += [f"{name}.{path.stem}.{n}" for n in listed if n not in public]
            if public:
                assert f'    "{path.stem}": (' in init and "# " in init, path
        modules = {p.stem for p in (PACKAGE.parent / name.replace(".", "/")).iterdir()
                   if p.suffix == ".py" or (p.is_dir() and (p / "__init__.py").exists())}
        # A name that is also a module's would be the module once that is imported.
        assert not set(package.__all__) & modules, (name, set(package.__all__) & modules)
        for export in package.__all__:
            obj = getattr(package, export)
            assert obj.__module__.startswith(name + "."), (name, export, obj.__module__)
    assert not missing, f"public names not in their package's EXPORTS: {missing}"
    assert not wrong, f"EXPORTS naming what the module does not define: {wrong}"


def test_a_package_imports_its_modules_only_when_a_name_is_used():
    code = ("import sys, ortho_drake.config, ortho_drake.gaze, ortho_drake.study; "
            "assert not any(m.startswith(('ortho_drake.config.', 'ortho_drake.gaze.', "
            "'ortho_drake.study.')) for m in sys.modules), sorted(sys.modules); "
            "assert 'sklearn' not in sys.modules and 'pydrake' not in sys.modules; "
            "from ortho_drake.config import load_scenario; "
            "assert load_scenario().setting == 'robot'; "
            "assert 'ortho_drake.gaze.fixation' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)
    with pytest.raises(AttributeError, match="module 'ortho_drake.config' has no attribute "
                                             "'load_scenarios'"):
        ortho_drake.config.load_scenarios  # noqa: B018
    with pytest.raises(ValueError, match="'f' is exported by both a and b"):
        lazy_exports("p", {"a": ("f",), "b": ("f",)})
