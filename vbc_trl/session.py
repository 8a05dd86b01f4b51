"""What every training recipe's ``main`` does the same way, around its learner: start the
collector, keep the main loop's failures and signals to one line, record the run's state in
``state.json``, and end the run with its final checkpoint, learning curve, closed logger and
summary. A recipe reads top to bottom with these calls in it.

The state file of a run directory is ``running`` (with the PID, start time and command) from
the collector's start, then ``finished`` (the final checkpoint), ``interrupted`` (the signal
and the checkpoint of the last complete epoch) or ``failed`` (the one-line error); each
version is written whole (``vbc_trl.files.atomic_output``).
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import sys
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

from .cli import fail
from .files import atomic_output

STATE_FILE = "state.json"
#: The seed stream of a local collector rebuilt after a dead worker: ``derive_seed(seed,
#: epoch, RESTART_STREAM, restart)``, apart from the ``(seed, epoch)`` streams of a start or
#: resume and the ``(seed, epoch, 1)`` starts of an evaluation.
RESTART_STREAM = 2


def record_state(run_dir: Path, state: str, **fields) -> dict:
    """Write ``state.json`` of ``run_dir``: ``state`` with ``fields``, over what the file held
    (so the PID, start time and command of ``running`` stay); returns what was written."""
    path = Path(run_dir) / STATE_FILE
    recorded = json.loads(path.read_text()) if path.is_file() else {}
    recorded.update(fields, state=state, updated=_now())
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(recorded, indent=2) + "\n")
    return recorded


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


@contextmanager
def _signals_ignored(*signums: int) -> Iterator[None]:
    """``signums`` ignored inside (processes started there inherit it), restored after."""
    previous = {signum: signal.signal(signum, signal.SIG_IGN) for signum in signums}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


class RestartingCollector:
    """The recipe's collector (``collector``), seeded from ``(seed, epoch)`` (a resumed run
    with one worker then takes up the checkpoint's collection state,
    ``vbc_trl.rl.continuation``), holding the trainer's weights; iterating it gives the
    collector's batches.

    Its local worker processes start with SIGINT ignored: a Ctrl-C reaches the whole process
    group, and the trainer, not each worker, decides how the run ends. A dead local worker
    (``CollectorWorkerError``) is raised, or, while ``collector.max_restarts`` allows, every
    worker is replaced by a rebuilt collector (seeded ``derive_seed(seed, epoch,
    RESTART_STREAM, restart)``, the current weights) and collection goes on; its trajectory
    ids are shifted past every id seen, so no episode joins one of the lost collector's.
    Ray replaces its own actors (``vbc_trl.rl.ray_cluster``)."""

    def __init__(self, cfg: Mapping, actor, run_dir: Path, progress) -> None:
        from .rl.training import derive_seed

        self.cfg, self.actor, self.run_dir, self.progress = cfg, actor, run_dir, progress
        self.restarts = 0
        local = cfg["collector"]["backend"] == "local"
        self.max_restarts = int(cfg["collector"]["max_restarts"]) if local else 0
        self._id_offset = 0
        self._next_id = 0
        self.collector = self._build(derive_seed(cfg["seed"], progress.epoch))
        self._batches = iter(self.collector)

    def _build(self, seed: int):
        from .rl.training import make_training_collector

        with _signals_ignored(signal.SIGINT):
            collector = make_training_collector(self.cfg, self.actor, self.run_dir)
        collector.set_seed(seed)
        collector.update_policy_weights_()
        return collector

    def __iter__(self) -> RestartingCollector:
        return self

    def __next__(self):
        from .rl.errors import CollectorWorkerError
        from .rl.training import derive_seed

        while True:
            try:
                return self._relabel(next(self._batches))
            except CollectorWorkerError as err:
                if self.restarts >= self.max_restarts:
                    raise
                self.restarts += 1
                print(f"warning: {err}; restarting the collector ({self.restarts}/{self.max_restarts})",
                      file=sys.stderr, flush=True)
                self.collector.shutdown()
                self.collector = self._build(derive_seed(self.cfg["seed"], self.progress.epoch,
                                                         RESTART_STREAM, self.restarts))
                self._batches = iter(self.collector)
                self._id_offset = self._next_id

    def _relabel(self, batch):
        key = ("collector", "traj_ids")
        ids = batch.get(key, None)
        if ids is None:
            return batch
        if self._id_offset:
            ids = ids.where(ids < 0, ids + self._id_offset)
            batch.set(key, ids)
        if (ids >= 0).any():
            self._next_id = max(self._next_id, int(ids.max()) + 1)
        return batch

    def update_policy_weights_(self) -> None:
        self.collector.update_policy_weights_()

    def shutdown(self) -> None:
        """Stop the workers (once; later calls do nothing)."""
        collector, self.collector = self.collector, None
        if collector is not None:
            collector.shutdown()


def start_collector(cfg: Mapping, actor, run_dir: Path, progress) -> RestartingCollector:
    """The recipe's :class:`RestartingCollector`, the run's state recorded ``running`` first.
    An unreachable Ray address is one line and exit 2; a worker that dies at start one line
    and exit 1 (the state ``failed``)."""
    from .rl.errors import CollectorWorkerError, RayAddressError

    record_state(run_dir, "running", pid=os.getpid(), started=_now(), command=shlex.join([sys.executable, *sys.argv]))
    try:
        return RestartingCollector(cfg, actor, run_dir, progress)
    except RayAddressError as err:
        record_state(run_dir, "failed", error=str(err))
        fail(str(err))
    except CollectorWorkerError as err:
        record_state(run_dir, "failed", error=str(err))
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)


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


class StopRequested(Exception):
    """A handled signal arrived; raised between epochs (:meth:`TrainingLoop.epochs`)."""


class TrainingLoop:
    """What the main loop checks: :meth:`epochs` gives the epochs of ``bar`` until a signal
    asks the run to stop (``torchrl.checkpoint.StopOnSignal``: the first SIGINT or SIGTERM
    is a request, a second one a ``KeyboardInterrupt``)."""

    def __init__(self, stop) -> None:
        self.stop = stop

    def epochs(self, bar: Iterable[int]) -> Iterator[int]:
        for epoch in bar:
            if self.stop.requested:
                raise StopRequested(self.stop.signal_name)
            yield epoch


@contextmanager
def training(collector, checkpoints, progress, run_dir: Path) -> Iterator[TrainingLoop]:
    """Around the main loop (``for epoch in loop.epochs(bar)``):

    * SIGINT or SIGTERM: the epoch under way finishes, the checkpoint of the last complete
      epoch is written (further signals ignored while it is), one line ``interrupted by
      SIGTERM: checkpoint <path> (epoch <n>)``, exit 128 + the signal's number; a second
      signal before the epoch ends stops at once, pointing to the last checkpoint written;
    * a worker that dies: one line naming it and the last checkpoint, exit 1;
    * anything else raised: the state ``failed``, and the error as it is;

    the collector (its workers, its Ray actors and local cluster) is shut down however the
    loop ends, and the run's state recorded."""
    from torchrl.checkpoint import StopOnSignal

    from .rl.errors import CollectorWorkerError

    first_epoch = progress.epoch
    with StopOnSignal() as stop:
        try:
            yield TrainingLoop(stop)
        except StopRequested as request:
            _interrupted(str(request), checkpoints, progress, run_dir, saved_now=progress.epoch > first_epoch,
                         collector=collector)
        except KeyboardInterrupt:
            _interrupted(stop.signal_name or "SIGINT", checkpoints, progress, run_dir, saved_now=False,
                         collector=collector)
        except CollectorWorkerError as err:
            line = f"{err}; last checkpoint: {checkpoints.last() or 'none'}"
            record_state(run_dir, "failed", error=line)
            print(f"error: {line}", file=sys.stderr)
            sys.exit(1)
        except Exception as err:
            record_state(run_dir, "failed", error=f"{type(err).__name__}: {_first_line(err)}")
            raise
        finally:
            collector.shutdown()


def _interrupted(name: str, checkpoints, progress, run_dir: Path, *, saved_now: bool, collector) -> None:
    """End an interrupted run: with ``saved_now`` the checkpoint of the last complete epoch
    is written, else the last one written stands; one line, exit 128 + the signal number."""
    with _signals_ignored(signal.SIGINT, signal.SIGTERM):
        path = checkpoints.save(progress, progress.metrics) if saved_now else checkpoints.last()
        collector.shutdown()
        record_state(run_dir, "interrupted", signal=name, checkpoint=str(path) if path else None,
                     epoch=progress.epoch)
    where = f"checkpoint {path} (epoch {progress.epoch})" if saved_now else f"last checkpoint {path or 'none'}"
    print(f"interrupted by {name}: {where}", file=sys.stderr, flush=True)
    sys.exit(128 + signal.Signals[name].value)


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__


#: The training metrics the run's summary reports (with every ``eval/`` metric of the last
#: epoch).
SUMMARY_METRICS = ("train/return", "train/success_rate", "train/episode_length")


def finish(checkpoints, progress, metrics: dict, run_dir: Path, logger=None) -> Path:
    """The final checkpoint and ``learning_curve.png``, the ``logger`` closed (its files
    complete), and the run's summary printed (``summary_lines``)."""
    from .evaluation.plots import plot_learning_curve
    from .rl.tracking import close_logger

    final = checkpoints.save(progress, metrics)
    record_state(run_dir, "finished", checkpoint=str(final), epoch=progress.epoch)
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
    import tqdm
    from omegaconf import OmegaConf

    from .config import run_iterations
    from .evaluation.rollouts import eval_metrics
    from .rl.continuation import continue_collection
    from .rl.episodes import EpisodeTally
    from .rl.training import (
        CheckpointWriter,
        EpochClock,
        batch_metrics,
        end_epoch,
        eval_options,
        make_logger,
        resume,
    )

    actor, critic = models.actor, models.critic
    with reading_checkpoint():
        progress = resume(cfg, actor, optimizer, scheduler, critic=critic)
    collector = start_collector(cfg, actor, run_dir, progress)
    tally = EpisodeTally()
    with reading_checkpoint():
        collection = continue_collection(cfg, collector.collector, tally)
    logger = make_logger(cfg, run_dir)
    checkpoints = CheckpointWriter(run_dir / "checkpoints", actor=actor, critic=critic, optimizer=optimizer,
                                   scheduler=scheduler, config=OmegaConf.to_container(cfg, resolve=True),
                                   env=models.meta, **collection)
    epochs = run_iterations(cfg)
    metrics: dict = {}
    bar = tqdm.tqdm(range(progress.epoch, epochs), initial=progress.epoch, total=epochs, dynamic_ncols=True,
                    desc=learner)
    clock = EpochClock()
    with training(collector, checkpoints, progress, run_dir) as loop:
        for epoch in loop.epochs(bar):
            with clock.timing("collect"):
                batch = next(collector)
            progress.frames += batch.numel()
            lr = optimizer.param_groups[0]["lr"]
            with clock.timing("update"):
                stats = update(batch)
                scheduler.step()
            with clock.timing("sync"):
                collector.update_policy_weights_()
            metrics = batch_metrics(epoch, progress, stats, tally.add(batch), lr, clock.metrics())
            if cfg["eval"]["every"] and (epoch + 1) % cfg["eval"]["every"] == 0:
                metrics.update(eval_metrics(actor, eval_options(cfg, epoch), cfg["seed"]))
            end_epoch(cfg, metrics, progress=progress, epochs=epochs, logger=logger, checkpoints=checkpoints,
                      bar=bar)
        return finish(checkpoints, progress, metrics, run_dir, logger)
