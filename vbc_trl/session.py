"""What every training recipe's ``main`` does the same way, around its learner: start the
collector, keep the main loop's failures to one line, and end the run with its final
checkpoint, learning curve, closed logger and summary. A recipe reads top to bottom with
these three calls in it."""

from __future__ import annotations

import sys
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from .cli import fail


def start_collector(cfg: Mapping, actor, run_dir: Path, epoch: int):
    """The recipe's collector (``vbc_trl.rl.training.make_training_collector``), its worker
    seeds derived from ``(seed, epoch)`` (a resumed run with one worker then takes up the
    checkpoint's collection state, ``vbc_trl.rl.continuation``), the workers holding the
    trainer's weights. An unreachable Ray address is one line and exit 2; a
    worker that dies at start one line and exit 1."""
    from .rl.errors import CollectorWorkerError, RayAddressError
    from .rl.training import derive_seed, make_training_collector

    try:
        collector = make_training_collector(cfg, actor, run_dir)
    except RayAddressError as err:
        fail(str(err))
    except CollectorWorkerError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    collector.set_seed(derive_seed(cfg["seed"], epoch))
    collector.update_policy_weights_()
    return collector


@contextmanager
def reading_checkpoint() -> Iterator[None]:
    """Around loading a resumed run's states: a checkpoint whose states do not fit the live
    objects (``vbc_trl.checkpoint_archive.CheckpointDamaged``, naming the file) is one line
    and exit 2."""
    from .checkpoint_archive import CheckpointDamaged

    try:
        yield
    except CheckpointDamaged as err:
        fail(str(err))


@contextmanager
def training(collector, checkpoints) -> Iterator[None]:
    """Around the main loop: a worker that dies is one line naming it and the last checkpoint,
    and exit 1; the collector is shut down however the loop ends."""
    from .rl.errors import CollectorWorkerError

    try:
        yield
    except CollectorWorkerError as err:
        print(f"error: {err}; last checkpoint: {checkpoints.last() or 'none'}", file=sys.stderr)
        sys.exit(1)
    finally:
        collector.shutdown()


#: The training metrics the run's summary reports (with every ``eval/`` metric of the last
#: epoch).
SUMMARY_METRICS = ("train/return", "train/success_rate", "train/episode_length")


def finish(checkpoints, progress, metrics: dict, run_dir: Path, logger=None) -> Path:
    """The final checkpoint and ``learning_curve.png``, the ``logger`` closed (its files
    complete), and the run's summary printed (``summary_lines``)."""
    from .evaluation.plots import plot_learning_curve
    from .rl.tracking import close_logger

    final = checkpoints.save(progress, metrics)
    if progress.history:
        plot_learning_curve(progress.history, run_dir / "learning_curve.png")
    if logger is not None:
        close_logger(logger)
    print("\n".join(summary_lines(checkpoints, metrics, final, run_dir)))
    return final


def summary_lines(checkpoints, metrics: Mapping, final: Path, run_dir: Path) -> list[str]:
    """Where a finished run stands, a line each: its directory, its last epoch's metrics,
    ``final checkpoint: <path>``, the best checkpoint (by the metrics ``checkpoints`` ranks
    with) and where the logger wrote."""
    from .rl.tracking import logger_location

    shown = [k for k in metrics if k in SUMMARY_METRICS or k.startswith("eval/")]
    ranked = ", ".join(key for key, _ in checkpoints.ranking)
    if checkpoints.best is None:
        best = f"none (no checkpoint has {ranked})"
    else:
        _, path, best_metrics = checkpoints.best
        best = f"{path} (epoch {best_metrics['epoch']}: {_values(best_metrics, [k for k, _ in checkpoints.ranking])})"
    logger_cfg = checkpoints.config["logger"]
    logged = (f"{logger_cfg['backend']}, {logger_location(logger_cfg, run_dir)}" if logger_cfg["backend"]
              else "none (logger.backend is empty)")
    return [f"run directory: {run_dir}",
            f"final metrics (epoch {metrics['epoch']}, {metrics['frames']} frames): {_values(metrics, shown)}",
            f"final checkpoint: {final}",
            f"best checkpoint: {best}",
            f"logger: {logged}"]


def _values(metrics: Mapping, keys) -> str:
    return ", ".join(f"{key} {float(metrics[key]):.4g}" for key in keys)


def train_on_batches(cfg: Mapping, learner: str, run_dir: Path, *, models, optimizer, scheduler,
                     update) -> Path:
    """The main loop of a learner that trains on the collector's batches (REINFORCE, PPO):
    resume from ``cfg.resume`` if given, then one epoch per batch: ``update(batch)`` (its loss
    statistics), the LR schedule's step, the new weights to the workers, the metrics (with
    the episodes that ended in the batch), an evaluation every ``eval.every`` epochs, the log
    and a checkpoint every ``checkpoint.every``. Returns the final checkpoint."""
    import time

    import tqdm
    from omegaconf import OmegaConf

    from .config import run_iterations
    from .evaluation.rollouts import eval_metrics
    from .rl.continuation import continue_collection
    from .rl.episodes import EpisodeTally
    from .rl.training import (
        CheckpointWriter,
        batch_metrics,
        end_epoch,
        eval_options,
        make_logger,
        resume,
    )

    actor, critic = models.actor, models.critic
    with reading_checkpoint():
        progress = resume(cfg, actor, optimizer, scheduler, critic=critic)
    collector = start_collector(cfg, actor, run_dir, progress.epoch)
    tally = EpisodeTally()
    with reading_checkpoint():
        collection = continue_collection(cfg, collector, tally)
    logger = make_logger(cfg, run_dir)
    checkpoints = CheckpointWriter(run_dir / "checkpoints", actor=actor, critic=critic, optimizer=optimizer,
                                   scheduler=scheduler, config=OmegaConf.to_container(cfg, resolve=True),
                                   env=models.meta, **collection)
    epochs = run_iterations(cfg)
    batches = iter(collector)
    metrics: dict = {}
    bar = tqdm.tqdm(range(progress.epoch, epochs), initial=progress.epoch, total=epochs, dynamic_ncols=True,
                    desc=learner)
    start = time.perf_counter()
    with training(collector, checkpoints):
        for epoch in bar:
            batch = next(batches)
            progress.frames += batch.numel()
            lr = optimizer.param_groups[0]["lr"]
            stats = update(batch)
            scheduler.step()
            collector.update_policy_weights_()
            metrics = batch_metrics(epoch, progress, stats, tally.add(batch), lr, time.perf_counter() - start)
            if cfg["eval"]["every"] and (epoch + 1) % cfg["eval"]["every"] == 0:
                metrics.update(eval_metrics(actor, eval_options(cfg, epoch), cfg["seed"]))
            end_epoch(cfg, metrics, progress=progress, epochs=epochs, logger=logger, checkpoints=checkpoints,
                      bar=bar)
        return finish(checkpoints, progress, metrics, run_dir, logger)
