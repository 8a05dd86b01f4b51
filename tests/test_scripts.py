"""The training scripts' one setting for a Ray cluster, ``RAY_SWEEP`` (``scripts/sweep_setting.sh``):
what it adds to a recipe's command line, and that a bad value stops a script with the recipe's
own refusal (one line, exit 2) and nothing else."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAUNCHER = ["hydra/launcher=ray_cluster"]


def _arrays(ray_sweep: str | None) -> dict[str, list[str]]:
    """``multirun`` and ``one_job`` as ``scripts/sweep_setting.sh`` sets them, one word a line."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_SWEEP"}
    if ray_sweep is not None:
        env["RAY_SWEEP"] = ray_sweep
    script = ('set -euo pipefail; source scripts/sweep_setting.sh; printf "%s\\n" "${multirun[@]}"; echo ==; '
              'printf "%s\\n" "${one_job[@]}"')
    out = subprocess.run(["bash", "-c", script], cwd=ROOT, env=env, capture_output=True, text=True, check=True).stdout
    multirun, one_job = out.split("==\n")
    return {"multirun": multirun.splitlines(), "one_job": [w for w in one_job.splitlines() if w]}


@pytest.mark.parametrize("ray_sweep", [None, ""], ids=["unset", "empty"])
def test_without_the_setting_the_scripts_run_as_on_one_machine(ray_sweep):
    assert _arrays(ray_sweep) == {"multirun": ["-m"], "one_job": []}


def test_an_address_puts_every_job_on_that_cluster_and_a_single_run_becomes_a_sweep_of_one():
    wanted = ["-m", *LAUNCHER, "hydra.launcher.address=10.0.0.5:6379"]
    assert _arrays("10.0.0.5:6379") == {"multirun": wanted, "one_job": wanted}


def test_local_is_a_private_cluster_of_this_machine():
    wanted = ["-m", *LAUNCHER, "hydra.launcher.address="]
    assert _arrays("local") == {"multirun": wanted, "one_job": wanted}


@pytest.mark.parametrize("script, extra", [("score_reward.sh", {"BATCHED": "1"}), ("compare_learners.sh", {}),
                                           ("preference_front.sh", {})])
def test_a_value_that_is_no_address_is_the_recipe_s_one_line_refusal(script, extra, tmp_path):
    env = {**os.environ, **extra, "PYTHON": sys.executable, "PYTHONPATH": str(ROOT), "RAY_SWEEP": "nohost", "SCENARIOS": "hard", "LEARNERS": "ppo", "PRICED": "",
           "RUNS": str(tmp_path / "runs"), "OUT": str(tmp_path / "out")}
    result = subprocess.run(["bash", f"scripts/{script}"], cwd=ROOT, env=env, capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    assert result.stderr.splitlines() == ["error: hydra.launcher.address='nohost' is not allowed: host:port of a "
                                          "Ray head, or empty"]
    assert [line for line in result.stdout.splitlines() if not line.startswith("== hard: ")] == []
    assert not (tmp_path / "runs").exists()
    assert not (tmp_path / "out").exists()
