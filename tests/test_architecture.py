"""The package's shape: imports run only from higher layers to lower ones, so there is no
import loop (between packages or inside one), and the folders read as the closed loop.

Every import counts, a lazy one inside a function or one under ``TYPE_CHECKING`` included: the
tests walk each module's whole syntax tree.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "udetask"
TOP = "udetask"

#: lowest first; a module may import only from its own layer's unit or lower layers
LAYERS = [
    ["errors", "files", "strict_numbers", "version"],
    ["engine",                         # the compiled core (udetask._engine), loaded once
     "expressions", "interrupts", "settings", "vectors", "yamlsafe"],
    ["derivatives"],
    ["results"],                       # plain data: imports nothing of the loop
    ["figure_process"],                # compare's figures, drawn in a process started first
    ["references", "data_reference", "robot"],
    ["config"],                        # the schema: finds controllers through a passed lookup
    ["controllers", "plant"],
    ["loading"],                       # the schema bound to the controller registry
    ["sim"],
    ["viz"],
    ["spec"],
    ["api", "compare", "campaign", "controller"],
    ["tune"],                          # gains searched over a campaign's plants
    ["cli", "__init__"],
    ["__main__"],
]
RANK = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def _unit(module: str) -> str:
    """The layer unit of a dotted module name: ``udetask.sim.loop`` -> ``sim``; the top
    package itself is ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[str]:
    """Every udetask module ``path`` imports, anywhere in it.  ``from P import x`` imports
    the package ``P`` (its ``__init__`` runs first) and, when ``x`` is a module, ``P.x``."""
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
            out += [f"{node.module}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names]
    return [m for m in out if m == TOP or m.startswith(TOP + ".")]


def _modules() -> dict[str, Path]:
    """{dotted name: file}; a package is named by its folder (``udetask.sim``)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """{module: the udetask modules it imports}, each import resolved to the module or
    package it names (``from udetask.results import number`` names ``udetask.results``)."""
    def resolve(target: str) -> str:
        while target not in modules and "." in target:
            target = target.rsplit(".", 1)[0]
        return target

    return {name: {r for t in _imports(path) if (r := resolve(t)) != name and r in modules}
            for name, path in modules.items()}


def import_loops(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of ``graph`` with more than one module (Tarjan's
    algorithm, iterative): each is a set of modules that import each other in a circle."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    groups: list[list[str]] = []
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                group = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    group.append(member)
                    if member == node:
                        break
                if len(group) > 1:
                    groups.append(sorted(group))
    return groups


def _circle(graph: dict[str, set[str]], group: list[str]) -> str:
    """One import circle through the first module of ``group``, as ``a -> b -> a``."""
    members, start = set(group), group[0]
    paths = {start: [start]}
    frontier = [start]
    while frontier:
        nxt = []
        for node in frontier:
            for child in sorted(graph[node] & members):
                if child == start:
                    return " -> ".join([*paths[node], start])
                if child not in paths:
                    paths[child] = [*paths[node], child]
                    nxt.append(child)
        frontier = nxt
    return " -> ".join(group)


def test_every_module_belongs_to_a_layer():
    units = {_unit(name) for name in _modules()}
    assert units <= set(RANK), sorted(units - set(RANK))


def test_no_import_runs_from_a_lower_layer_to_a_higher_one():
    bad = []
    for name, path in _modules().items():
        src = _unit(name)
        for target in _imports(path):
            dst = _unit(target)
            if dst == src:
                continue
            if RANK[dst] >= RANK[src]:
                bad.append(f"{name} imports {target}")
    assert not bad, "\n".join(bad)


def test_no_import_loop_between_modules():
    """No circle at all: a package's ``__init__`` may re-export its own modules only because
    none of them imports the package back."""
    graph = _graph(_modules())
    loops = [f"{_circle(graph, group)}   (circles join: {', '.join(group)})"
             for group in import_loops(graph)]
    assert not loops, "\n".join(loops)


def test_the_loop_finder_sees_a_circle_inside_a_package():
    """The finder itself: a package whose module imports the package back is a circle, one
    that only re-exports its modules is not (the filter that once hid such circles is gone)."""
    back = {"p": {"p.a", "p.b"}, "p.a": {"p.b"}, "p.b": {"p"}, "q": set()}
    assert import_loops(back) == [["p", "p.a", "p.b"]]
    assert _circle(back, ["p", "p.a", "p.b"]) in ("p -> p.b -> p", "p -> p.a -> p.b -> p")
    one_way = {"p": {"p.a", "p.b"}, "p.a": {"p.b"}, "p.b": set()}
    assert import_loops(one_way) == []


def test_a_lazy_import_counts(tmp_path):
    """An import inside a function (or under TYPE_CHECKING) is an import of the module."""
    module = tmp_path / "m.py"
    module.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                      "    from udetask.results.result import SimResult\n"
                      "def f():\n    from udetask.results import plots\n")
    assert set(_imports(module)) == {"udetask.results.result", "udetask.results.result.SimResult",
                                     "udetask.results", "udetask.results.plots"}


def test_one_version():
    """The version has one definition below every layer; the top package re-exports it and
    the package metadata says the same."""
    tomllib = pytest.importorskip("tomllib")          # Python 3.11+
    import udetask
    from udetask.version import VERSION

    assert udetask.__version__ == VERSION
    project = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["project"]
    assert project["version"] == VERSION
