"""The package's import graph (read with ``ast``, nothing imported): layered, and without circles.

Units are the top-level modules ("core") and the subpackages.  A unit may import only from units of a
lower layer (or itself); units of one layer are independent of each other (the grid and physics backends,
the experts and the policy, ...).  Function-level imports count too: a lazy import is still a dependency.
"""

from __future__ import annotations

import ast
import functools
from collections import defaultdict
from pathlib import Path

import tirl_phys

ROOT = Path(tirl_phys.__file__).parent

# lowest first; what each layer is for is in the README's architecture section
LAYERS = [
    {"core"},  # contracts, rules, observations, the plan judge, the decision step, frames
    {"benchmarks", "grid", "experts", "policy", "viz"},  # DHC data, the grid backend, planners, networks, recordings
    {"policy_loader"},  # the one way a policy file is opened (physics, evaluate and the commands use it)
    {"physics", "train", "shield"},  # MuJoCo AGVs (uses viz), training, the PIBT shield (experts + policy)
    {"evaluate", "vda5050", "lifelong"},  # benchmarks of any solver (grid or physics); the VDA 5050 twin; lifelong
    {"commands"},
    {"cli"},
]
RANK = {unit: i for i, layer in enumerate(LAYERS) for unit in layer}
# top-level modules that are not core: they combine units of layer 1
OWN_UNIT = {"tirl_phys.shield": "shield", "tirl_phys.policy_loader": "policy_loader"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _unit(module: str) -> str:
    if module in OWN_UNIT:
        return OWN_UNIT[module]
    parts = module.split(".")
    if len(parts) == 1 or (ROOT / f"{parts[1]}.py").is_file() and parts[1] != "cli":
        return "core"
    return parts[1]


@functools.cache
def import_graph() -> dict[str, dict[str, bool]]:
    """module -> {imported tirl_phys module: imported at module level (True) or only inside a function}."""
    graph: dict[str, dict[str, bool]] = {}
    for path in sorted(ROOT.rglob("*.py")):
        mod = _module_name(path)
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        tree = ast.parse(path.read_text(encoding="utf-8"))
        top = {id(n) for n in tree.body}
        for node in tree.body:  # imports in module-level if/try blocks are module level too
            if isinstance(node, (ast.If, ast.Try)):
                top.update(id(n) for n in ast.walk(node))
        out: dict[str, bool] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                names = [target] + [f"{target}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            for name in names:
                while name and not _exists(name):
                    name = name.rpartition(".")[0]
                if name.startswith("tirl_phys") and name != mod:
                    out[name] = out.get(name, False) or id(node) in top
        graph[mod] = out
    return graph


def _exists(module: str) -> bool:
    rel = Path(*module.split("."))
    return (ROOT.parent / rel).with_suffix(".py").is_file() or (ROOT.parent / rel / "__init__.py").is_file()


def test_every_unit_has_a_layer():
    units = {_unit(m) for m in import_graph()}
    assert units <= set(RANK), units - set(RANK)


def test_imports_go_down_the_layers_only():
    bad = []
    for mod, targets in import_graph().items():
        a = _unit(mod)
        for target in targets:
            b = _unit(target)
            if a != b and not RANK[b] < RANK[a]:
                bad.append(f"{mod} ({a}, layer {RANK[a]}) imports {target} ({b}, layer {RANK[b]})")
    assert not bad, "\n".join(bad)


def test_no_import_circles():
    """No circle among modules through module-level imports, and none among units through any import."""
    graph = import_graph()
    module_level = {m: {t for t, top in ts.items() if top} for m, ts in graph.items()}
    units: dict[str, set[str]] = defaultdict(set)
    for m, ts in graph.items():
        units[_unit(m)].update(_unit(t) for t in ts if _unit(t) != _unit(m))
    for g in (module_level, units):
        state: dict[str, int] = {}

        def visit(n: str, path: list[str], g=g, state=state) -> None:
            state[n] = 1
            for t in sorted(g.get(n, ())):
                if t == n or (t.startswith(n + ".") and n in graph and t in graph):
                    continue  # a package importing its own submodule is not a circle
                assert state.get(t) != 1, f"import circle: {' -> '.join(path + [n, t])}"
                if t not in state:
                    visit(t, path + [n])
            state[n] = 2

        for n in sorted(g):
            if n not in state:
                visit(n, [])


def test_grid_and_physics_never_import_each_other():
    for mod, targets in import_graph().items():
        for target in targets:
            assert {_unit(mod), _unit(target)} != {"grid", "physics"}, f"{mod} imports {target}"
