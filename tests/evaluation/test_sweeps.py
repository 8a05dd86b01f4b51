"""Learners over seeds: the IQM against scipy's trimmed mean, its bootstrap interval, runs
found on disk, and learning curves read from the logs and put on a common grid."""

import csv

import numpy as np
import pytest
import torch
from scipy.stats import trim_mean
from torchrl.data import Unbounded

from vbc_trl.evaluation.sweeps import find_runs, iqm, iqm_interval, learning_curves, read_curve
from vbc_trl.rl.actors import make_dspg_actor
from vbc_trl.rl.checkpoint import save_checkpoint


@pytest.mark.parametrize("n", range(1, 13))
def test_iqm_is_scipys_trimmed_mean(n):
    values = np.random.default_rng(n).normal(30, 5, n)
    assert iqm(values) == pytest.approx(trim_mean(values, 0.25))


def test_iqm_interval_holds_the_iqm_is_reproducible_and_ignores_nans():
    values = [31.0, 29.5, 35.0, 30.2, 28.8, np.nan]
    value, low, high = iqm_interval(values, seed=3)
    assert value == pytest.approx(trim_mean([31.0, 29.5, 35.0, 30.2, 28.8], 0.25))
    assert low <= value <= high and high - low > 0
    assert iqm_interval(values, seed=3) == (value, low, high)
    assert iqm_interval([30.0] * 4, seed=0) == (30.0, 30.0, 30.0)
    assert all(np.isnan(iqm_interval([np.nan], seed=0)))


def _run(root, name, learner, seed, epochs, curve, step_cost=None, **make_env):
    """A run directory as a recipe leaves it: checkpoints and the CSV log of ``curve``."""
    make_env = {"scenario": "hard", **make_env} if step_cost is None else {"scenario": "hard", "step_cost": step_cost,
                                                                          **make_env}
    actor = make_dspg_actor(Unbounded(shape=(4,)), Unbounded(shape=(1,)))
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda e: 1.0)
    run = root / name
    for epoch in epochs:
        save_checkpoint(run / "checkpoints" / f"epoch_{epoch:06d}.ckpt", actor=actor, optimizer=optimizer,
                        scheduler=scheduler, progress={"epoch": epoch, "frames": 100 * epoch},
                        config={"seed": seed}, env={"learner": learner, "make_env": make_env},
                        metrics={})
    for metric, column in (("eval/cycles_mean", 2), ("time/elapsed_s", 1)):
        path = run / "logs" / "scalars" / f"{metric}.csv"
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            csv.writer(f).writerows([(row[0], row[column]) for row in curve])
    return run


def test_find_runs_takes_each_runs_last_checkpoint_and_refuses_repeated_seeds(tmp_path):
    sweep = tmp_path / "sweep"
    _run(sweep, "seed1_1", "ppo", 1, [2, 4], [(100, 1.0, 50.0)])
    _run(sweep, "seed0_0", "ppo", 0, [2, 4, 6], [(100, 1.0, 50.0)])
    _run(tmp_path / "single", "run", "reinforce", 0, [3], [(100, 1.0, 50.0)])
    runs = find_runs([sweep, tmp_path / "single"])
    assert [(r.learner, r.seed, r.checkpoint.name, r.frames) for r in runs] == [
        ("reinforce", 0, "epoch_000003.ckpt", 300), ("ppo", 0, "epoch_000006.ckpt", 600),
        ("ppo", 1, "epoch_000004.ckpt", 400)]
    assert runs[1].name == "PPO seed 0" and runs[0].scenario == "hard"
    _run(tmp_path / "again", "run", "ppo", 1, [2], [(100, 1.0, 50.0)])
    with pytest.raises(ValueError, match="two PPO runs with seed 1"):
        find_runs([sweep, tmp_path / "again"])
    _run(tmp_path / "priced", "run", "ppo", 1, [2], [(100, 1.0, 50.0)], step_cost=0.5)
    priced = find_runs([sweep, tmp_path / "priced"])  # another reward: another arm, seeds apart
    assert [r.name for r in priced] == ["PPO seed 0", "PPO seed 1", "PPO (step cost 0.5) seed 1"]
    _run(tmp_path / "residual", "run", "ppo", 1, [2], [(100, 1.0, 50.0)], step_cost=0.5, action="residual")
    residual = find_runs([tmp_path / "residual", tmp_path / "priced"])  # a residual action: its own arm
    assert [r.name for r in residual] == ["PPO (step cost 0.5) seed 1", "PPO residual (step cost 0.5) seed 1"]
    _run(tmp_path / "unshaped", "run", "ppo", 1, [2], [(100, 1.0, 50.0)], step_cost=0.5, action="residual",
         reward_scale=0.0)
    unshaped = find_runs([tmp_path / "residual", tmp_path / "unshaped"])  # another R: another arm
    assert [r.name for r in unshaped] == ["PPO residual (step cost 0.5) seed 1",
                                          "PPO residual (step cost 0.5, R 0) seed 1"]
    _run(tmp_path / "smooth", "run", "ppo", 1, [2], [(100, 1.0, 50.0)], step_cost=0.5, action="residual",
         reward_scale=0.0, w_fluctuation=2.0)
    smooth = find_runs([tmp_path / "smooth", tmp_path / "unshaped"])  # a fluctuation weight: another arm
    assert [r.name for r in smooth] == ["PPO residual (step cost 0.5, R 0) seed 1",
                                        "PPO residual (step cost 0.5, R 0, fluctuation 2) seed 1"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no training run"):
        find_runs([tmp_path / "empty"])


def test_learning_curves_interpolate_each_seed_on_a_common_grid(tmp_path):
    a = _run(tmp_path, "a", "ppo", 0, [1], [(0, 0.0, 60.0), (100, 10.0, 40.0), (200, 20.0, 30.0)])
    _run(tmp_path, "b", "ppo", 1, [1], [(0, 0.0, 50.0), (200, 40.0, 20.0)])
    np.testing.assert_array_equal(read_curve(a), [[0, 0, 60], [100, 10, 40], [200, 20, 30]])
    curves = learning_curves(find_runs([tmp_path]), points=3)
    frames = curves["PPO"]["frames"]
    assert curves["PPO"]["seeds"] == 2 and frames["x"] == [0.0, 100.0, 200.0]
    # at 100 frames: run a 40, run b halfway from 50 to 20, 35
    assert frames["mean"] == pytest.approx([55.0, 37.5, 25.0])
    assert frames["low"] == pytest.approx([50.0, 35.0, 20.0]) and frames["high"] == pytest.approx([60.0, 40.0, 30.0])
    seconds = curves["PPO"]["seconds"]  # the common span of wall time: 0 to 20 s
    assert seconds["x"] == [0.0, 10.0, 20.0]
    assert seconds["mean"] == pytest.approx([55.0, (40.0 + 42.5) / 2, (30.0 + 35.0) / 2])
