"""The project's import graph: no circles, nothing imported from a higher layer.

The graph is read from the source with ``ast`` (nothing is imported): every ``import`` and ``from ...
import`` statement of every module of ``datasets``, ``fastslam``, ``baselines`` and ``validation``,
function-level ones included (an import inside a function hides a circle, it does not remove it),
relative imports resolved. ``from pkg import name`` is an edge to ``pkg.name`` when that is a module,
else to ``pkg`` (its ``__init__``). Importing a module also runs its parents' ``__init__``; those
implied edges are not counted (every package's ``__init__`` would otherwise sit in a circle with its
own modules).

Layers, bottom to top (a module may import from its own layer or lower ones):

* packages: ``datasets`` < ``fastslam``, ``baselines`` < ``validation``; ``fastslam`` and
  ``baselines`` never import each other.
* inside ``validation`` (:data:`VALIDATION_LAYERS`): 0 encoding, stats, registry, runner, sources,
  tomlfields, external;
  1 metrics; 2 rundir, history; 3 judge; 4 sweep; 5 present; 6 profiles, cli.

:data:`ALLOWED` lists the edges known to be outstanding, each with the helper whose change removes
it. The graph is checked without them; every other edge must keep the rules, and every listed edge
must still exist (a removed edge's entry is deleted, so the list only shrinks).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("datasets", "fastslam", "baselines", "validation")

#: (importer, imported): known-outstanding edges and who removes them; empty once every part is merged
ALLOWED: dict[tuple[str, str], str] = {
}

#: the layer of each part of ``validation`` (a module takes the layer of its longest listed prefix)
VALIDATION_LAYERS: dict[str, int] = {
    "validation": 0,  # the package's __init__ (a docstring)
    "validation.encoding": 0, "validation.stats": 0, "validation.registry": 0, "validation.runner": 0,
    "validation.sources": 0, "validation.tomlfields": 0, "validation.external": 0,
    "validation.metrics": 1,
    "validation.rundir": 2, "validation.history": 2, "validation.history_input": 2,
    "validation.judge": 3,
    "validation.sweep": 4,
    "validation.present": 5,
    "validation.profiles": 6, "validation.cli": 6, "validation.__main__": 6,
}
PACKAGE_LAYERS = {"datasets": 0, "fastslam": 1, "baselines": 1, "validation": 2}
NEVER = {("fastslam", "baselines"), ("baselines", "fastslam")}


def module_files() -> dict[str, Path]:
    """Module name -> file, for every module of the project's packages."""
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


def _resolve(importer: str, is_package: bool, node: ast.ImportFrom) -> str:
    """The absolute module a ``from`` statement names (relative levels resolved)."""
    if not node.level:
        return node.module or ""
    base = importer.split(".") if is_package else importer.split(".")[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _project(name: str, modules) -> str | None:
    """The project module ``name`` refers to (itself, or its nearest enclosing package), or None."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def import_graph() -> dict[str, set[str]]:
    """importer -> the project modules it imports (every statement, at any depth)."""
    files = module_files()
    graph: dict[str, set[str]] = {m: set() for m in files}
    for mod, path in files.items():
        is_package = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = _resolve(mod, is_package, node)
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in files else base for a in node.names]
            for t in targets:
                dep = _project(t, files)
                if dep is not None and dep != mod:
                    graph[mod].add(dep)
    return graph


def layer(mod: str) -> tuple[int, int]:
    """(package layer, layer inside validation) of a module."""
    top = mod.split(".")[0]
    inner = 0
    if top == "validation":
        keys = [k for k in VALIDATION_LAYERS if mod == k or mod.startswith(k + ".")]
        if not keys:
            raise AssertionError(f"{mod} is in no layer of VALIDATION_LAYERS: place it there")
        inner = VALIDATION_LAYERS[max(keys, key=len)]
    return PACKAGE_LAYERS[top], inner


def _checked_graph() -> dict[str, set[str]]:
    return {m: {d for d in deps if (m, d) not in ALLOWED} for m, deps in import_graph().items()}


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, on, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def upward_edges(graph: dict[str, set[str]]) -> list[str]:
    bad = []
    for mod, deps in sorted(graph.items()):
        for dep in sorted(deps):
            a, b = mod.split(".")[0], dep.split(".")[0]
            if (a, b) in NEVER:
                bad.append(f"{mod} -> {dep} ({a} and {b} never import each other)")
            elif layer(dep) > layer(mod):
                bad.append(f"{mod} (layer {layer(mod)}) -> {dep} (layer {layer(dep)})")
    return bad


def test_every_validation_module_has_a_layer():
    for mod in module_files():
        layer(mod)


def test_no_import_circle():
    found = circles(_checked_graph())
    assert not found, "import circles: " + "; ".join(" <-> ".join(c) for c in found)


def test_no_import_from_a_higher_layer():
    bad = upward_edges(_checked_graph())
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_allowed_edges_still_exist():
    """An entry whose edge is gone is deleted from ALLOWED (the list only shrinks)."""
    graph = import_graph()
    stale = [f"{a} -> {b} ({who})" for (a, b), who in ALLOWED.items() if b not in graph.get(a, ())]
    assert not stale, "ALLOWED lists edges that no longer exist, delete them: " + "; ".join(stale)


# --------------------------------------------------------------------------------- the checker itself


def test_graph_sees_function_level_and_relative_imports():
    g = import_graph()
    assert "validation.rundir.store" in g["validation.rundir.results"]  # relative, module level
    assert "validation.rundir.results" in g["validation.cli.report"]  # relative, inside a function
    assert "validation.sweep.run" in g["validation.sweep"]  # relative, from a package's __init__


@pytest.mark.parametrize("graph, n", [
    ({"a.x": {"a.y"}, "a.y": {"a.z"}, "a.z": {"a.x"}}, 1),
    ({"a.x": {"a.y"}, "a.y": set()}, 0),
])
def test_circles_finds_a_three_module_loop(graph, n):
    assert len(circles(graph)) == n


def test_upward_edges_named():
    assert upward_edges({"validation.rundir.x": {"validation.judge.y"}}) == [
        "validation.rundir.x (layer (2, 2)) -> validation.judge.y (layer (2, 3))"]
    assert upward_edges({"fastslam.x": {"baselines.y"}})[0].endswith("never import each other)")
    assert upward_edges({"datasets.x": {"validation.y"}})
    assert not upward_edges({"validation.present.x": {"validation.sweep.y", "datasets.z"}})
