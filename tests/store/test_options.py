"""The option checks: what each accepts, and the one-line message naming the option and what
is allowed when it refuses."""

import math
import re
from pathlib import Path

import pytest

from vbc_trl.store import options
from vbc_trl.store.options import OptionError


@pytest.mark.parametrize(("value", "ok"), [(3, 3), ("4", 4), (2.0, 2), (1e3, 1000)])
def test_integer_accepts_whole_numbers(value, ok):
    assert options.integer("k", value, minimum=1) == ok


@pytest.mark.parametrize("value", [2.5, "abc", None, 0, float("inf"), float("nan")])
def test_integer_refuses(value):
    with pytest.raises(OptionError, match=r"^k=.* is not allowed: must be an integer >= 1$"):
        options.integer("k", value, minimum=1)


def test_integer_upper_bound_is_inclusive_and_named():
    assert options.integer("k", 10, minimum=1, maximum=10) == 10
    with pytest.raises(OptionError, match=r"^k=11 is not allowed: must be an integer in \[1, 10\]$"):
        options.integer("k", 11, minimum=1, maximum=10)
    with pytest.raises(OptionError, match=r"^k=11 is not allowed: must be an integer <= 10$"):
        options.integer("k", 11, maximum=10)


def test_number_bounds_open_and_closed():
    assert options.number("g", 0.0, low=0.0) == 0.0
    with pytest.raises(OptionError, match=r"g=0.0 is not allowed: must be a number > 0"):
        options.number("g", 0.0, low=0.0, low_open=True)
    with pytest.raises(OptionError, match=r"must be in \(0, 1\]"):
        options.gamma(1.5)
    assert options.gamma(1.0) == 1.0
    for bad in (math.inf, math.nan, "x"):
        with pytest.raises(OptionError, match="must be a finite number"):
            options.number("r", bad)


def test_choice_lists_what_is_allowed():
    assert options.choice("f", "analytic", options.FEATURE_MODES) == "analytic"
    with pytest.raises(OptionError, match=r"^f='x' is not allowed: choose one of rendered, analytic$"):
        options.choice("f", "x", options.FEATURE_MODES)
    assert options.loss_baseline("") is None and options.loss_baseline("mean") == "mean"
    with pytest.raises(OptionError, match="choose one of empty, mean"):
        options.loss_baseline("median")


def test_dynamics_switch_and_ray_address():
    assert [options.dynamics_switch(v) for v in (True, False, "on", "off")] == ["on", "off", "on", "off"]
    assert options.ray_address("") is None
    assert options.ray_address("10.0.0.2:6379") == ("10.0.0.2", 6379)
    assert options.ray_address("[::1]:10001") == ("::1", 10001)
    for bad in ("nohost", "host:", ":80", "host:0", "host:70000", "host:abc"):
        with pytest.raises(OptionError, match=r"collector.ray_address=.* host:port"):
            options.ray_address(bad)


def test_the_lists_agree_with_what_uses_them():
    assert set(options.DEFAULT_MOTION) == {(k, f) for k in options.SCENARIO_KINDS for f in options.FEATURE_MODES}
    for (kind, _), motion in options.DEFAULT_MOTION.items():
        assert motion in options.SCENARIO_KINDS[kind]
    assert {m for ms in options.SCENARIO_KINDS.values() for m in ms} == set(options.MOTION_MODELS)
    assert options.MIX_GRID[0] == 0.0 and options.MIX_GRID[-1] == 1.0 and len(options.MIX_GRID) == 11
    assert "paper" in options.scenario_names()


def test_every_logger_package_has_the_extra_its_error_names():
    """``logger_backend`` tells the user to ``pip install "vbc-trl[<backend>]"``: that extra
    exists and installs the backend's package (``tests/test_packaging.py`` checks that ``dev``
    holds every extra)."""
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    extras = tomllib.loads((Path(options.__file__).parents[2] / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]
    assert set(options.LOGGER_PACKAGES) == set(options.LOGGERS) - {"csv"}
    for backend, package in options.LOGGER_PACKAGES.items():
        names = {re.split(r"[<>=\[ ]", requirement)[0] for requirement in extras[backend]}
        assert names == {package}, backend


def test_a_clone_reads_the_scenarios_and_the_urdf_from_its_top_level_envs_folder():
    """Imported from the clone (no ``vbc_trl/envs`` inside the package), the scenarios a
    user edits in ``envs/`` are the ones found; an installed wheel's copy is checked by
    ``ci/smoke_wheel.sh``."""
    root = Path(options.__file__).resolve().parents[2]
    assert not (root / "vbc_trl" / "envs").exists()
    assert options.ENVS_DIR.resolve() == root / "envs"
    assert options.scenario_names() == sorted(p.stem for p in (root / "envs").glob("*.yaml"))
    assert "hard" in options.scenario_names()
