"""The house's floors, read from the imports (function-level ones too): every arrow between the
package's modules points to the same floor or one below, and no modules import each other in a
circle. A new module must be given a floor here."""

import ast
import os

import pytest

import sb3_pointcloud

PKG = os.path.dirname(sb3_pointcloud.__file__)

# floor 0: core (the agent's parts); 1: the rl_zoo3 adapter; 2: experiments; 3: the interface.
FLOORS = {
    0: {"arch", "point_ops", "extractor", "policies", "buffers", "masks", "io", "stats", "plots", "wrappers",
        "baselines", "planner", "callbacks", "model_files", "credentials", "checks", "presets", "algorithms",
        "algorithms.dqn", "algorithms.qrdqn", "algorithms.rainbow",
        "algorithms.masked", "algorithms.registry", "__init__"},
    1: {"zoo", "zoo.registry", "zoo.patches", "zoo.parser"},
    2: {"evaluation", "diagnostics", "experiment", "study", "study.sampler", "study.settings", "study.storage",
        "study.trial", "study.worker", "study_report", "report", "main_job", "distill"},
    3: {"cli", "__main__"},
}
FLOOR_OF = {m: f for f, ms in FLOORS.items() for m in ms}


def _modules() -> dict[str, str]:
    out = {}
    for root, _, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(root, f), PKG)[:-3].replace(os.sep, ".")
                out[rel[: -len(".__init__")] if rel.endswith(".__init__") else rel] = os.path.join(root, f)
    return out


def _imports(name: str, path: str, known: set[str], source: str | None = None) -> set[str]:
    """The package's modules that ``name`` imports: ``from ... import`` (absolute or relative) and
    plain ``import sb3_pointcloud.x`` alike, at any depth of the file."""
    package = name if path.endswith("__init__.py") else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(open(path).read() if source is None else source)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "sb3_pointcloud":
                    found.add("__init__")
                elif alias.name.startswith("sb3_pointcloud."):
                    parts = alias.name[len("sb3_pointcloud."):].split(".")
                    # `import sb3_pointcloud.a.b` imports a.b (and a); take the deepest known module
                    deepest = next((".".join(parts[:i]) for i in range(len(parts), 0, -1)
                                    if ".".join(parts[:i]) in known), None)
                    if deepest:
                        found.add(deepest)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".") if package else []
                base = base[: len(base) - node.level + 1] if node.level > 1 else base
                target = ".".join([*base, *(node.module.split(".") if node.module else [])])
            elif node.module and node.module.startswith("sb3_pointcloud"):
                target = node.module[len("sb3_pointcloud."):] if "." in node.module else ""
            else:
                continue
            for alias in node.names:  # `from . import study` names a module
                sub = f"{target}.{alias.name}" if target else alias.name
                found.add(sub if sub in known else target or "__init__")
    return {m for m in found if m in known and m != name}


def _graph():
    mods = _modules()
    known = set(mods)
    return {m: _imports(m if m != "__init__" else "", p, known) - {"__init__"} for m, p in mods.items()}


def test_every_module_has_a_floor():
    assert set(_graph()) <= set(FLOOR_OF), sorted(set(_graph()) - set(FLOOR_OF))


def test_arrows_only_point_down_or_sideways():
    up = [(m, t) for m, ts in _graph().items() for t in ts if FLOOR_OF[t] > FLOOR_OF[m]]
    assert not up, f"imports that run up a floor: {up}"


def test_no_circles():
    graph = _graph()
    state: dict[str, int] = {}

    def visit(m, path):
        state[m] = 1
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                raise AssertionError(f"circle: {' -> '.join([*path, m, t])}")
            if t not in state:
                visit(t, [*path, m])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [])


@pytest.mark.parametrize("planted", ["import sb3_pointcloud.cli", "from sb3_pointcloud import cli",
                                     "from ..cli import main", "def f():\n    import sb3_pointcloud.study.worker"])
def test_a_planted_import_up_a_floor_is_caught(planted):
    """The reader sees each form of an import from the core (algorithms.rainbow) into a higher floor."""
    known = set(_modules())
    path = os.path.join(PKG, "algorithms", "rainbow.py")
    targets = _imports("algorithms.rainbow", path, known, source=planted)
    up = [t for t in targets if FLOOR_OF[t] > FLOOR_OF["algorithms.rainbow"]]
    assert up, (planted, targets)
