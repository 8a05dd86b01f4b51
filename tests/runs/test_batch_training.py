"""The main loop of the learners that train on collector batches, run in this process for a
two-seed REINFORCE job: one update per batch on the batch laid out ``[S, ...]``, and each
seed's run directory with its own log rows, checkpoints, final checkpoint and state."""

import csv
import json

import torch
from factories import recipe_config, with_overrides
from omegaconf import OmegaConf

from vbc_trl.rl.learners import make_seed_models
from vbc_trl.runs.batch_training import train_on_batches
from vbc_trl.runs.config import run_seeds

EPOCHS = 3
ROBOTS, STEPS = 2, 4  # per seed, one worker
FRAMES_PER_EPOCH = ROBOTS * STEPS


def test_each_seed_of_a_job_gets_its_epochs_log_checkpoints_and_state(tmp_path, capsys):
    cfg = OmegaConf.create(with_overrides(recipe_config("reinforce"), **{
        "seeds": [0, 1], "collector.num_workers": 1, "env.batch_size": ROBOTS, "collector.steps_per_batch": STEPS,
        "collector.total_frames": EPOCHS * FRAMES_PER_EPOCH, "env.max_steps": 12, "eval.every": 0,
        "logger.backend": "csv", "checkpoint.every": 2, "checkpoint.keep_last": 0}))
    models = make_seed_models(cfg, "reinforce", run_seeds(cfg))
    optimizer = torch.optim.SGD(models.actor.parameters(), lr=0.0)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    shapes = []

    def update(batch) -> dict:
        shapes.append(tuple(batch.shape))
        optimizer.step()
        return {"loss_actor": torch.zeros(2), "grad_norm": torch.zeros(2)}

    finals = train_on_batches(cfg, "reinforce", tmp_path, models=models, optimizer=optimizer,
                              scheduler=scheduler, update=update)

    assert shapes == [(2, ROBOTS, STEPS)] * EPOCHS
    run_dirs = [tmp_path / "seed0", tmp_path / "seed1"]
    assert finals == [d / "checkpoints" / f"epoch_{EPOCHS:06d}.ckpt" for d in run_dirs]
    for seed, run_dir in enumerate(run_dirs):
        assert sorted(p.name for p in (run_dir / "checkpoints").glob("*.ckpt")) == [
            "epoch_000002.ckpt", "epoch_000003.ckpt"]
        state = json.loads((run_dir / "state.json").read_text())
        assert (state["state"], state["checkpoint"], state["epoch"]) == ("finished", str(finals[seed]), EPOCHS)
        with (run_dir / "logs" / "scalars" / "train" / "loss_actor.csv").open() as file:
            steps = [int(row[0]) for row in csv.reader(file)]
        assert steps == [FRAMES_PER_EPOCH * (k + 1) for k in range(EPOCHS)]
        assert f"seed: {seed}\n" in (run_dir / ".hydra" / "config.yaml").read_text()
    out = capsys.readouterr().out
    assert [line for line in out.splitlines() if line.startswith("final checkpoint:")] == [
        f"final checkpoint: {path}" for path in finals]
