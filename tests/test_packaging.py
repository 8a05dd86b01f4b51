"""The package as pip builds it: the wheel carries the scenarios and the URDF of
``envs/`` (as ``vbc_trl/envs``), the recipes'
configs and ``py.typed``, and the sweep launcher where Hydra finds plugins; every console script names a function that exists (a recipe's,
or the run browser's); every
third-party import of the package is a declared dependency (runtime or an extra), and the
runtime ones hold nothing that only the tests use. ``ci/smoke_wheel.sh`` installs the wheel
and trains from outside the clone."""

from __future__ import annotations

import ast
import importlib
import os
import shutil
import subprocess
import sys
import zipfile
from configparser import ConfigParser
from pathlib import Path

import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "vbc_trl"
#: The sweep launcher, in the namespace package where Hydra looks for plugins.
PLUGIN = ROOT / "hydra_plugins" / "vbc_trl_launcher"
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
#: Import names whose distribution is named otherwise.
DISTRIBUTIONS = {"cv2": "opencv-python-headless", "yaml": "pyyaml", "foxglove": "foxglove-sdk",
                 "hydra": "hydra-core"}
#: Packages only the tests read with (the product writes MCAP with foxglove-sdk).
TEST_ONLY = {"mcap", "mcap-protobuf-support", "pytest", "scipy", "hypothesis"}


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    """The wheel setuptools builds from a copy of the project's files (no build/ of earlier
    builds in it)."""
    src, out = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("dist")
    shutil.copy(ROOT / "pyproject.toml", src)
    shutil.copy(ROOT / "README.md", src)
    shutil.copytree(PACKAGE, src / "vbc_trl", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "envs", src / "envs")
    shutil.copytree(PLUGIN, src / "hydra_plugins" / PLUGIN.name, ignore=shutil.ignore_patterns("__pycache__"))
    code = f"import setuptools.build_meta as b; print(b.build_wheel({str(out)!r}))"
    proc = subprocess.run([sys.executable, "-c", code], cwd=src, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return zipfile.ZipFile(out / proc.stdout.strip().splitlines()[-1])


def test_the_wheel_carries_the_data_files(wheel):
    names = set(wheel.namelist())
    data = [p for p in PACKAGE.rglob("*") if p.is_file() and p.suffix in (".yaml", ".typed")]
    envs = [p for p in (ROOT / "envs").iterdir() if p.is_file()]
    assert {"vbc_trl/py.typed", "vbc_trl/envs/holonomic_base.urdf",
            "vbc_trl/recipes/config/common.yaml", "vbc_trl/envs/paper.yaml"} <= names
    assert {str(p.relative_to(ROOT)) for p in data} <= names
    assert {f"vbc_trl/envs/{p.name}" for p in envs} <= names


def test_the_wheel_carries_every_module_and_the_launcher_in_hydra_s_plugin_namespace(wheel):
    modules = {str(p.relative_to(ROOT)) for folder in (PACKAGE, PLUGIN) for p in folder.rglob("*.py")}
    assert modules == {n for n in wheel.namelist() if n.endswith(".py")}
    assert "hydra_plugins/__init__.py" not in modules  # a namespace package, shared with other plugins


#: The console scripts that are no recipe: the run browser.
OTHER_SCRIPTS = {"vbc-runs": "vbc_trl.runs.browser:main"}


def test_every_console_script_is_a_recipe_function_or_the_run_browser(wheel):
    info = next(n for n in wheel.namelist() if n.endswith(".dist-info/entry_points.txt"))
    parser = ConfigParser()
    parser.read_string(wheel.read(info).decode())
    scripts = dict(parser["console_scripts"])
    recipes = sorted(p.stem for p in (PACKAGE / "recipes").glob("*.py") if p.stem != "__init__")
    assert sorted(scripts) == sorted([*(f"vbc-{name.replace('_', '-')}" for name in recipes), *OTHER_SCRIPTS])
    for script, target in scripts.items():
        module, _, function = target.partition(":")
        if script in OTHER_SCRIPTS:
            assert target == OTHER_SCRIPTS[script]
        else:
            assert module == f"vbc_trl.recipes.{script[4:].replace('-', '_')}"
        assert callable(getattr(importlib.import_module(module), function))


def _third_party_imports() -> set[str]:
    """Top-level names of every module the package imports that is neither the standard
    library nor the package itself (imports inside functions included)."""
    found = set()
    for path in [*PACKAGE.rglob("*.py"), *PLUGIN.rglob("*.py")]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                found.add(node.module.split(".")[0])
    return found - set(sys.stdlib_module_names) - {"vbc_trl", "hydra_plugins", "__future__"}


def _requirements(lines) -> dict[str, Requirement]:
    reqs = (Requirement(line) for line in lines)
    return {r.name.lower(): r for r in reqs if r.name != PYPROJECT["project"]["name"]}


def test_every_import_is_declared_and_the_runtime_holds_no_test_package():
    runtime = _requirements(PYPROJECT["project"]["dependencies"])
    extras = {name: _requirements(lines) for name, lines in PYPROJECT["project"]["optional-dependencies"].items()}
    declared = set(runtime).union(*extras.values())
    imported = {DISTRIBUTIONS.get(name, name).lower() for name in _third_party_imports()}
    assert {"torch", "torchrl", "ray"} <= imported  # the scan sees lazy imports too
    assert imported <= declared, sorted(imported - declared)
    assert not TEST_ONLY & set(runtime), sorted(TEST_ONLY & set(runtime))
    assert {"mcap", "mcap-protobuf-support"} <= set(extras["dev"])


def test_the_dev_extra_holds_every_other_extra():
    extras = PYPROJECT["project"]["optional-dependencies"]
    dev = [Requirement(line) for line in extras["dev"]]
    itself = [r for r in dev if r.name == PYPROJECT["project"]["name"]]
    assert len(itself) == 1 and itself[0].extras == set(extras) - {"dev"}


def test_ray_is_bounded_to_the_release_tested_and_without_the_dashboard():
    """``vbc_trl.rl.ray_runtime`` patches Ray's private names: the range allows only the
    minor release it was tested on, and Ray core without ``[default]`` (the dashboard is off)."""
    ray = _requirements(PYPROJECT["project"]["optional-dependencies"]["ray"])["ray"]
    assert not ray.extras
    installed = Version(pytest.importorskip("ray").__version__)
    assert ray.specifier.contains(installed)
    assert not ray.specifier.contains(Version(f"{installed.major}.{installed.minor + 1}.0"))
    assert not ray.specifier.contains(Version(f"{installed.major}.{installed.minor - 1}.0"))


def test_hydra_s_own_scan_finds_the_launcher_in_the_wheel(wheel, tmp_path):
    """Hydra's plugin scan runs each module of the ``hydra_plugins`` namespace as it finds it
    (not entered in ``sys.modules``): the launcher must load that way, from the wheel's files."""
    wheel.extractall(tmp_path / "site", members=[n for n in wheel.namelist() if n.startswith("hydra_plugins/")])
    code = ("from hydra.core.plugins import Plugins; from hydra.plugins.launcher import Launcher; "
            "print(sorted(c.__name__ for c in Plugins.instance().discover(Launcher)))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(tmp_path / "site")})
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "RayClusterLauncher" in proc.stdout, proc.stdout
