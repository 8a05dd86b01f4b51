"""recipes/compare_learners.py on real (tiny) runs of the PPO and REINFORCE recipes: the
aggregates over seeds agree with the runs' own summaries, the best seed is the one with the
best training score, the result set is written, and bad input is one line and exit 2."""

from __future__ import annotations

import functools
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
from recipe_runs import ROOT, TIMEOUT_S, load_recipe, run_recipe_main

run_main = functools.partial(run_recipe_main, load_recipe("compare_learners"))  # (code, stdout, stderr)

TUNED = ROOT / "docs" / "results" / "ladder" / "hard" / "tuned.json"
TINY = ["collector.total_frames=128", "collector.num_workers=1", "env.batch_size=4", "collector.steps_per_batch=8",
        "eval.every=2", "eval.episodes=2", "logger.backend=csv", "env.max_steps=40"]
FAST = ["--episodes", "4", "--oracle-episodes", "2", "--oracle-cache", "none"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("learner_runs")
    procs = [subprocess.Popen([sys.executable, str(ROOT / "recipes" / "ppo.py"), "-m", *TINY, "seed=0,1",
                               "loss.mini_batch_size=16", f"checkpoint.dir={root / 'ppo'}"], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True),
             subprocess.Popen([sys.executable, str(ROOT / "recipes" / "reinforce.py"), *TINY, "seed=0",
                               f"checkpoint.dir={root / 'reinforce'}"], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)]
    for proc in procs:
        _, err = proc.communicate(timeout=TIMEOUT_S)
        assert proc.returncode == 0, err[-2000:]
    return root



def test_learners_aggregated_over_seeds(runs, tmp_path, capsys):
    out = tmp_path / "cmp"
    code, stdout, err = run_main([str(runs / "ppo"), str(runs / "reinforce"), str(runs), "--tune-baselines", str(TUNED),
                                  *FAST, "--out", str(out)], capsys)
    assert code == 0, err
    result = json.loads((out / "results.json").read_text())
    assert list(result["learners"]) == ["REINFORCE", "PPO"]
    ppo = result["learners"]["PPO"]
    assert ppo["seeds"] == [0, 1] and result["learners"]["REINFORCE"]["seeds"] == [0]
    mine = [r for r in result["runs"] if r["learner"] == "ppo"]
    # two seeds: the IQM cuts nothing, so it is the mean of the two runs' summaries
    assert ppo["aggregate"]["success_rate"]["iqm"] == pytest.approx(np.mean([r["summary"]["success_rate"] for r in mine]))
    best = min(mine, key=lambda r: (r["training_score"], r["seed"]))
    assert ppo["best_seed"] == best["seed"] and ppo["best_summary"] == best["summary"]
    assert result["reference"] in result["baselines"] and result["oracle"]["episodes"] == 2
    assert result["floor"]["method"] == "floor" and "PPO" in result["curves"]
    assert (out / "curves.png").stat().st_size > 1000 and (out / "results.md").read_text() in stdout
    assert "| PPO | 2 |" in stdout


def test_the_result_set_names_the_runs_from_the_run_root_not_the_machine(runs, tmp_path, capsys, monkeypatch):
    """The runs lie outside the current directory: the command and the checkpoints are named
    from the run root (``RUNS``, the folder holding the runs given) and resolve back to the
    runs with it put in place; no file of the set names the machine's folders."""
    from vbc_trl.evaluation.result_paths import PathNamer

    monkeypatch.chdir(ROOT)
    out = tmp_path / "cmp"
    code, _, err = run_main([str(runs / "ppo"), str(runs / "reinforce"), "--tune-baselines", str(TUNED),
                             *FAST, "--out", str(out)], capsys)
    assert code == 0, err
    for name in ("results.json", "results.md"):
        text = (out / name).read_text()
        assert str(runs) not in text, name
        assert str(ROOT) not in text, name
    result = json.loads((out / "results.json").read_text())
    assert result["schema_version"] == 2
    assert result["command"].startswith("python recipes/compare_learners.py RUNS/ppo RUNS/reinforce --tune-baselines "
                                        "docs/results/ladder/hard/tuned.json")
    named = [r["checkpoint"] for r in result["runs"]]
    assert all(n.startswith("RUNS/") for n in named), named
    assert sorted(PathNamer(ROOT).resolve(n, runs).resolve() for n in named) == sorted(
        p.resolve() for p in runs.rglob("checkpoints/epoch_*.ckpt") if p == max(p.parent.glob("epoch_*.ckpt")))


def test_bad_input_is_one_line_and_exit_2(runs, tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    again = tmp_path / "again"
    shutil.copytree(next((runs / "ppo").glob("*/seed0_0")), again / "ppo_seed0")
    cases = [
        ([str(tmp_path / "empty"), "--tune-baselines", str(TUNED)], "no training run"),
        ([str(runs / "ppo"), str(again), "--tune-baselines", str(TUNED)], "two PPO runs with seed 0"),
        ([str(runs / "ppo"), "--tune-baselines", "/dev/null"], "cannot read the tuned baselines file"),
        ([str(runs / "ppo"), "--tune-baselines", str(TUNED), "--episodes", "0"], "--episodes"),
        ([str(runs / "ppo")], "--tune-baselines"),
    ]
    for argv, message in cases:
        code, _, err = run_main([*argv, *FAST], capsys)
        assert code == 2, (argv, err)
        assert err.startswith("error: ") and message in err and len(err.strip().splitlines()) == 1, (argv, err)
