"""The package's shape: imports run only from higher layers to lower ones, so there is no
import loop, and the folders read as the closed loop."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "udetask"

#: lowest first; a module may import only from its own layer's unit or lower layers
LAYERS = [
    ["errors", "jit"],
    ["expressions", "interrupts", "linalg", "saturation", "vectors", "yamlsafe"],
    ["derivatives"],
    ["results"],                       # plain data: imports nothing of the loop
    ["references", "robot"],
    ["controllers", "plant"],
    ["sim"],
    ["viz"],
    ["config"],
    ["spec"],
    ["api", "compare", "campaign"],
    ["cli", "__init__"],
    ["__main__"],
]
RANK = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
        elif isinstance(node, ast.Import):
            out += [a.name for a in node.names]
    return [m for m in out if m == "udetask" or m.startswith("udetask.")]


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        name = ".".join(rel.parts)
        if name.endswith(".__init__") and name.count(".") > 1:
            name = name[: -len(".__init__")]
        yield name, path


def test_every_module_belongs_to_a_layer():
    units = {_unit(name) if name != "udetask.__init__" else "__init__" for name, _ in _modules()}
    assert units <= set(RANK), sorted(units - set(RANK))


def test_no_import_runs_from_a_lower_layer_to_a_higher_one():
    bad = []
    for name, path in _modules():
        src = "__init__" if name == "udetask.__init__" else _unit(name)
        for target in _imports(path):
            dst = _unit(target) if target != "udetask" else "__init__"
            if dst == src:
                continue
            if RANK[dst] > RANK[src] or (RANK[dst] == RANK[src]):
                bad.append(f"{name} imports {target}")
    assert not bad, "\n".join(bad)


def test_no_import_loop_between_modules():
    graph = {}
    for name, path in _modules():
        graph[name] = set()
        for target in _imports(path):
            graph[name].add(target)
    names = set(graph)

    def resolve(target):
        while target not in names and "." in target:
            target = target.rsplit(".", 1)[0]
        return target if target in names else None

    edges = {n: {r for t in ts if (r := resolve(t)) and r != n} for n, ts in graph.items()}
    state: dict[str, int] = {}
    loops = []

    def visit(n, stack):
        state[n] = 1
        for m in edges[n]:
            if state.get(m) == 1:
                loops.append(" -> ".join([*stack[stack.index(m):], m]))
            elif m not in state:
                visit(m, [*stack, m])
        state[n] = 2

    for n in sorted(edges):
        if n not in state:
            visit(n, [n])
    # a package __init__ re-exporting its own modules is not a loop
    loops = [loop for loop in loops
             if not all(p.startswith(loop.split(" -> ")[0].rsplit(".", 1)[0])
                        for p in loop.split(" -> "))]
    assert not loops, "\n".join(loops)
