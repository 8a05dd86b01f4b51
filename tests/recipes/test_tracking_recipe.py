"""A tiny PPO run through its real command line with ``logger.backend=tensorboard``: the
TensorBoard files hold every epoch's metrics and the run's resolved config as
hyperparameters, and the run ends with its summary block, each line checked against what the
run left behind (the TensorBoard scalars, the checkpoints' own metrics)."""

from __future__ import annotations

import math
import re

import pytest
from omegaconf import OmegaConf
from recipe_runs import ROOT, Runs, checkpoints, tensorboard_hparams, tensorboard_scalars

from vbc_trl.rl.checkpoint import read_checkpoint
from vbc_trl.rl.tracking import flat_hparams

EPOCHS, FRAMES = 4, 32
TINY = [f"collector.total_frames={EPOCHS * FRAMES}", "collector.num_workers=1", "env.batch_size=4",
        "collector.steps_per_batch=8", "env.max_steps=12", "loss.mini_batch_size=16", "loss.ppo_epochs=2",
        "eval.every=2", "eval.episodes=2", "checkpoint.every=2", "logger.backend=tensorboard", "seed=0"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    runs = Runs(tmp_path_factory.mktemp("tracking_recipe"), ROOT / "recipes" / "ppo.py")
    runs.start("tensorboard", TINY)
    try:
        yield runs.wait("tensorboard").check()
    finally:
        runs.kill_all()


def _values(text: str) -> dict[str, float]:
    return {key: float(value) for key, value in re.findall(r"([a-z_]+/[a-z_]+) (\S+?)(?:,|\)|$)", text)}


def test_the_run_logs_every_epoch_and_its_config_to_tensorboard(run):
    logs = run.run_dir / "logs"
    assert [step for step, _ in tensorboard_scalars(logs, "train/success_rate")] == [
        FRAMES * (k + 1) for k in range(EPOCHS)]
    assert [step for step, _ in tensorboard_scalars(logs, "eval/cycles_mean")] == [FRAMES * 2, FRAMES * 4]
    resolved = OmegaConf.to_container(OmegaConf.load(run.run_dir / ".hydra" / "config.yaml"), resolve=True)
    expected = flat_hparams(resolved)
    assert tensorboard_hparams(logs) == expected
    assert expected["logger.backend"] == "tensorboard" and expected["collector.total_frames"] == EPOCHS * FRAMES


def test_the_run_ends_with_its_summary(run):
    lines = run.stdout.strip().splitlines()[-5:]
    kept = checkpoints(run.run_dir)
    assert lines[0] == f"run directory: {run.run_dir}"
    assert lines[1].startswith(f"final metrics (epoch {EPOCHS}, {EPOCHS * FRAMES} frames): ")
    final = _values(lines[1].partition(": ")[2])
    assert set(final) == {"train/return", "train/success_rate", "train/episode_length", "eval/cycles_mean",
                          "eval/success_rate"}
    for key, printed in final.items():
        step, value = tensorboard_scalars(run.run_dir / "logs", key)[-1]
        assert step == EPOCHS * FRAMES
        assert printed == pytest.approx(value, rel=1e-3, nan_ok=True), key
    assert lines[2] == f"final checkpoint: {kept[EPOCHS]}"
    saved = {epoch: read_checkpoint(path)["metrics"] for epoch, path in kept.items()}

    def by_hand(epoch):
        cycles = saved[epoch]["eval/cycles_mean"]
        return saved[epoch]["eval/success_rate"], -cycles if math.isfinite(cycles) else -math.inf

    best = max(sorted(saved), key=by_hand)  # the earliest of equals
    assert lines[3].startswith(f"best checkpoint: {kept[best]} (epoch {best}: eval/success_rate ")
    assert lines[4] == f"logger: tensorboard, {run.run_dir / 'logs'}"
