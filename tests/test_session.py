"""The recipes' session: the collector seeded from (seed, epoch), a dead worker as one line and
exit 1 with the collector shut down, and the final checkpoint with its learning curve and the
run's summary."""

import pytest
import torch
from factories import recipe_config, with_overrides

from vbc_trl.rl.errors import CollectorWorkerError
from vbc_trl.rl.learners import make_models
from vbc_trl.rl.training import CheckpointWriter, Progress, derive_seed, make_training_collector
from vbc_trl.session import finish, start_collector, training

TINY = {"collector.num_workers": 1, "env.batch_size": 2, "collector.steps_per_batch": 5}


def _writer(tmp_path, models) -> CheckpointWriter:
    optimizer = torch.optim.SGD(models.actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    return CheckpointWriter(tmp_path / "checkpoints", actor=models.actor, optimizer=optimizer,
                            scheduler=scheduler, config=recipe_config("dspg"), env=models.meta)


def test_start_collector_seeds_from_the_run_seed_and_epoch(tmp_path):
    """Its first batch is that of a collector seeded by hand with ``derive_seed(seed, epoch)``."""
    cfg = with_overrides(recipe_config("dspg"), **TINY, seed=7)
    actor = make_models(cfg, "dspg").actor
    torch.manual_seed(0)
    started = start_collector(cfg, actor, tmp_path, epoch=3)
    first = next(iter(started))
    started.shutdown()
    torch.manual_seed(0)
    by_hand = make_training_collector(cfg, actor, tmp_path)
    by_hand.set_seed(derive_seed(7, 3))
    expected = next(iter(by_hand))
    by_hand.shutdown()
    assert torch.equal(first["observation"], expected["observation"])
    assert torch.equal(first["next", "reward"], expected["next", "reward"])


class _Collector:
    """Stands in for a collector: records that it was shut down."""

    shut_down = False

    def shutdown(self) -> None:
        self.shut_down = True


def test_a_dead_worker_is_one_line_naming_the_last_checkpoint(tmp_path, capsys):
    models = make_models(recipe_config("dspg"), "dspg")
    writer = _writer(tmp_path, models)
    saved = writer.save(Progress(epoch=2), {"epoch": 2})
    collector = _Collector()
    with pytest.raises(SystemExit) as exit_, training(collector, writer):
        raise CollectorWorkerError("collector worker 1 (pid 123) died", worker=1, pid=123)
    assert exit_.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: collector worker 1 (pid 123) died; last checkpoint: {saved}"]
    assert collector.shut_down


def test_the_collector_is_shut_down_when_the_loop_ends():
    collector = _Collector()
    with training(collector, None):
        pass
    assert collector.shut_down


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
    final = finish(writer, progress, last, tmp_path)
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
