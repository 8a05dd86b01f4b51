"""The package's layout holds: rooms import only downwards (the storage room at the bottom,
then sim, control, deploy and gymnasium_env, rl, evaluation, the run machinery,
and the recipes on top), no module imports itself back through others, every module has its
test module, and the public names load on first use."""

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vbc_trl"
#: The rank of each room: a module may import modules of its own rank or lower.
RANKS = {"store": 0, "sim": 1, "control": 2, "deploy": 3, "gymnasium_env": 3, "rl": 4,
         "evaluation": 5, "runs": 6, "recipes": 7}
#: The recipes are tested through their command lines, REINFORCE's and PPO's in one module.
RECIPE_TESTS = {"reinforce": "value_recipes", "ppo": "value_recipes"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The ``vbc_trl`` modules ``path`` imports, at any depth of the file (lazy imports
    inside functions count too), resolved to module names."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("vbc_trl")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if not target.startswith("vbc_trl"):
                continue
            for alias in node.names:  # "from . import options" names a module
                candidate = f"{target}.{alias.name}"
                found.add(candidate if _exists(candidate) else target)
    return {m for m in found if _exists(m)}


def _exists(module: str) -> bool:
    rel = Path(*module.split("."))
    return (ROOT / rel).with_suffix(".py").is_file() or (ROOT / rel / "__init__.py").is_file()


MODULES = {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}
GRAPH = {name: _imports(path) - {name} for name, path in MODULES.items()}


def _room(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None  # the package's own __init__ has no room


def test_every_module_belongs_to_a_room():
    assert {_room(m) for m in MODULES} - {None} == set(RANKS)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _room(m)))
def test_no_import_from_a_higher_room(module):
    rank = RANKS[_room(module)]
    higher = sorted(m for m in GRAPH[module] if _room(m) and RANKS[_room(m)] > rank)
    assert not higher, f"{module} imports {higher} from a higher room"


def test_no_import_cycle():
    """Depth-first search over the import graph (package ``__init__`` files re-export and
    are left out); a back edge is a cycle."""
    graph = {m: {d for d in deps if not MODULES[d].name == "__init__.py"}
             for m, deps in GRAPH.items() if MODULES[m].name != "__init__.py"}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node):
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if state.get(dep) == 1:
                raise AssertionError("import cycle: " + " -> ".join([*stack[stack.index(dep):], dep]))
            if dep not in state:
                visit(dep)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node)


def test_the_checks_find_what_they_look_for(tmp_path):
    """The graph is not empty and sees lazy imports: ``rl.collectors`` imports
    ``rl.ray_cluster`` inside a function, and ``runs.config`` imports ``rl.checkpoint`` there."""
    assert "vbc_trl.rl.ray_cluster" in GRAPH["vbc_trl.rl.collectors"]
    assert "vbc_trl.rl.checkpoint" in GRAPH["vbc_trl.runs.config"]
    assert "vbc_trl.store.options" in GRAPH["vbc_trl.sim.simulator"]


@pytest.mark.parametrize("module", sorted(m for m, p in MODULES.items() if p.name != "__init__.py"))
def test_every_module_has_its_test_module(module):
    parts = module.split(".")[1:]
    name = parts[-1]
    if parts[0] == "recipes":
        name = RECIPE_TESTS.get(name, f"{name}_recipe")
    test = ROOT / "tests" / Path(*parts[:-1]) / f"test_{name}.py"
    assert test.is_file(), f"{module} has no {test.relative_to(ROOT)}"


def test_package_names_load_on_first_use():
    import vbc_trl

    assert vbc_trl.make_env is importlib.import_module("vbc_trl.rl.env").make_env
    assert vbc_trl.CameraIntrinsics is importlib.import_module("vbc_trl.sim.camera").CameraIntrinsics
    assert set(vbc_trl.__all__) <= set(dir(vbc_trl))
    for name in vbc_trl.__all__:
        assert getattr(vbc_trl, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        vbc_trl.nope  # noqa: B018
