"""The end of a finished run: its final checkpoint, its state, its learning curve and its
summary, the best checkpoint among them by the run's ranking."""

import json

import torch
from factories import recipe_config

from vbc_trl.rl.learners import make_models
from vbc_trl.rl.training import CheckpointWriter, Progress
from vbc_trl.runs.finish import finish
from vbc_trl.runs.seed_runs import Run


def _writer(tmp_path, models) -> CheckpointWriter:
    optimizer = torch.optim.SGD(models.actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    return CheckpointWriter(tmp_path / "checkpoints", actor=models.actor, optimizer=optimizer,
                            scheduler=scheduler, config=recipe_config("dspg"), env=models.meta)


def test_finish_writes_the_final_checkpoint_the_learning_curve_and_the_summary(tmp_path, capsys):
    """The summary block: the run directory, the last epoch's train and eval metrics, the
    final checkpoint (the line ci/smoke_train.sh reads), the best checkpoint (DSPG's config
    does not evaluate: the highest train/return of the checkpoints written) and the logger."""
    models = make_models(recipe_config("dspg"), "dspg")
    writer = _writer(tmp_path, models)
    returns = {1: -3.0, 2: -1.5}
    saved = {e: writer.save(Progress(epoch=e), {"epoch": e, "train/return": r}) for e, r in returns.items()}
    progress = Progress(epoch=3, frames=30, history=[{"epoch": e, "return": -e, "success_rate": 0.5}
                                                      for e in (1, 2, 3)])
    last = {"epoch": 3, "frames": 30, "train/return": -2.25, "train/success_rate": 0.5, "train/lr": 0.1,
            "train/episode_length": 12.0, "eval/cycles_mean": 44.5, "eval/success_rate": 1.0}
    (final,) = finish([Run(tmp_path, progress, writer)], [last])
    assert final == tmp_path / "checkpoints" / "epoch_000003.ckpt" and final.is_file()
    assert (tmp_path / "learning_curve.png").stat().st_size > 1000
    assert capsys.readouterr().out.strip().splitlines() == [
        f"run directory: {tmp_path}",
        "final metrics (epoch 3, 30 frames): train/return -2.25, train/success_rate 0.5, "
        "train/episode_length 12, eval/cycles_mean 44.5, eval/success_rate 1",
        f"final checkpoint: {final}",
        f"best checkpoint: {saved[max(returns, key=returns.get)]} (epoch 2: train/return -1.5)",
        f"logger: csv, {tmp_path / 'logs'}",
    ]
    state = json.loads((tmp_path / "state.json").read_text())
    assert (state["state"], state["checkpoint"], state["epoch"]) == ("finished", str(final), 3)
