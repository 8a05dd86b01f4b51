"""What every training recipe's ``main`` does the same way, around its learner: start the
collector, keep the main loop's failures and signals to one line, record the run's state in
``state.json``, and end the run with its final checkpoint, learning curve, closed logger and
summary (``vbc_trl.runs.finish``). A recipe reads top to bottom with these calls in it.

The state file of a run directory is ``running`` (with the process's identity,
``vbc_trl.runs.run_state.process_identity``, its start time and command) from the collector's
start, then ``finished`` (the final checkpoint), ``interrupted`` (the signal and the
checkpoint of the last complete epoch, or none) or ``failed`` (the one-line error); each
version is written whole (``vbc_trl.store.files.atomic_output``). ``vbc_trl.runs.run_state`` reads it,
and tells a ``running`` run whose process is gone as ``died``.

SIGINT and SIGTERM are handled from before the state says ``running``
(``vbc_trl.runs.stop_requests``): one that comes while the collector starts is acted on as soon
as its workers are up, one that comes later at the end of the epoch under way.
"""

from __future__ import annotations

import json
import shlex
import signal
import sys
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

from ..store.files import WRITE_ERRNOS, atomic_output, describe_errno, refusal_line
from .cli import fail
from .run_state import STATE_FILE, process_identity
from .seed_runs import Run
from .stop_requests import StopRequests, signals_ignored, spawning

#: The seed stream of a local collector rebuilt after a dead worker: ``derive_seed(seed,
#: epoch, RESTART_STREAM, restart)``, apart from the ``(seed, epoch)`` streams of a start or
#: resume and the ``(seed, epoch, 1)`` starts of an evaluation.
RESTART_STREAM = 2


def record_state(run_dir: Path, state: str, **fields) -> dict:
    """Write ``state.json`` of ``run_dir``: ``state`` with ``fields``, over what the file held
    (so the PID, start time and command of ``running`` stay), or, for ``running``, afresh
    (a run continued in its own directory records nothing of its earlier end); returns what
    was written."""
    path = Path(run_dir) / STATE_FILE
    recorded = json.loads(path.read_text()) if path.is_file() and state != "running" else {}
    recorded.update(fields, state=state, updated=_now())
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(recorded, indent=2) + "\n")
    return recorded


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


class RestartingCollector:
    """The recipe's collector (``collector``), each seed of the job (``seeds``) seeding its
    group of robots from ``(seed, epoch)`` (a resumed run with one worker then takes up the
    checkpoint's collection state, ``vbc_trl.rl.continuation``), holding the trainer's
    weights; iterating it gives the collector's batches.

    Its local worker processes start with SIGINT blocked (``vbc_trl.runs.stop_requests.spawning``):
    a Ctrl-C reaches the whole process group, and the trainer, not each worker, decides how
    the run ends. A dead local worker
    (``CollectorWorkerError``) is raised, or, while ``collector.max_restarts`` allows, every
    worker is replaced by a rebuilt collector (seeded ``derive_seed(seed, epoch,
    RESTART_STREAM, restart)`` for each seed, the current weights) and collection goes on; its trajectory
    ids are shifted past every id seen, so no episode joins one of the lost collector's.
    Ray replaces its own actors (``vbc_trl.rl.ray_cluster``). ``stop`` is the run's signal
    handler (``vbc_trl.runs.stop_requests.StopRequests``), installed by ``start_collector`` and
    armed by ``training``."""

    def __init__(self, cfg: Mapping, actor, run_dir: Path, progress, seeds) -> None:
        self.cfg, self.actor, self.run_dir, self.progress = cfg, actor, run_dir, progress
        self.seeds = [int(s) for s in seeds]
        self.restarts = 0
        self.stop: StopRequests | None = None
        local = cfg["collector"]["backend"] == "local"
        self.max_restarts = int(cfg["collector"]["max_restarts"]) if local else 0
        self._id_offset = 0
        self._next_id = 0
        self.collector = self._build(progress.epoch)
        self._batches = iter(self.collector)

    def _build(self, epoch: int, *restart: int):
        from ..rl.training import derive_seed, make_training_collector

        group_seeds = [derive_seed(seed, epoch, *restart) for seed in self.seeds]
        with spawning():
            collector = make_training_collector(self.cfg, self.actor, self.run_dir, group_seeds)
        collector.set_seed(group_seeds[0])
        collector.update_policy_weights_()
        return collector

    def __iter__(self) -> RestartingCollector:
        return self

    def __next__(self):
        from ..rl.errors import CollectorWorkerError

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
                self.collector = self._build(self.progress.epoch, RESTART_STREAM, self.restarts)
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


def start_collector(cfg: Mapping, actor, run_dir: Path, progress, run_dirs=None, seeds=None) -> RestartingCollector:
    """The recipe's :class:`RestartingCollector` for the job's ``seeds`` (default: ``seed``),
    the state of each of its ``run_dirs`` (default: ``run_dir``) recorded ``running`` first,
    with SIGINT and SIGTERM handled before (``vbc_trl.runs.stop_requests``). A signal that came
    while the collector started stops the run once its workers are up: the workers shut
    down, each state ``interrupted``, one line, exit 128 + the signal's number. An
    unreachable Ray address is one line and exit 2; a worker that dies at start one line and
    exit 1 (the state ``failed``)."""
    from ..rl.errors import CollectorWorkerError, RayAddressError

    stop = StopRequests().install()  # the run's own: what an earlier run of this process recorded is not its
    try:
        run_dirs = [run_dir] if run_dirs is None else list(run_dirs)
        for path in run_dirs:
            record_state(path, "running", **process_identity(), started=_now(),
                         command=shlex.join([sys.executable, *sys.argv]))
        try:
            collector = RestartingCollector(cfg, actor, run_dir, progress, [cfg["seed"]] if seeds is None else seeds)
        except (RayAddressError, CollectorWorkerError) as err:
            for path in run_dirs:
                record_state(path, "failed", error=str(err))
            if isinstance(err, RayAddressError):
                fail(str(err))
            print(f"error: {err}", file=sys.stderr)
            sys.exit(1)
        if stop.requested:
            with signals_ignored():
                _stopped(stop.signal_name, run_dirs, [None] * len(run_dirs), progress.epoch, collector,
                         saved_now=False)
    except BaseException:
        stop.restore()
        raise
    collector.stop = stop
    return collector


@contextmanager
def reading_checkpoint() -> Iterator[None]:
    """Around loading a resumed run's states: a checkpoint whose states do not fit the live
    objects (``vbc_trl.store.checkpoint_archive.CheckpointDamaged``, naming the file) is one line
    and exit 2."""
    from ..store.checkpoint_archive import CheckpointDamaged

    try:
        yield
    except CheckpointDamaged as err:
        fail(str(err))


class StopRequested(Exception):
    """A handled signal arrived; raised between epochs (:meth:`TrainingLoop.epochs`)."""


class TrainingLoop:
    """What the main loop checks: :meth:`epochs` gives the epochs of ``bar`` until a signal
    asks the run to stop (``vbc_trl.runs.stop_requests.StopRequests``, armed: the first SIGINT or
    SIGTERM is a request, a second one a ``KeyboardInterrupt``, as TorchRL's
    ``StopOnSignal``)."""

    def __init__(self, stop) -> None:
        self.stop = stop

    def epochs(self, bar: Iterable[int]) -> Iterator[int]:
        for epoch in bar:
            if self.stop.requested:
                raise StopRequested(self.stop.signal_name)
            yield epoch


@contextmanager
def training(collector, runs: Sequence[Run]) -> Iterator[TrainingLoop]:
    """Around the main loop (``for epoch in loop.epochs(bar)``) of a job writing ``runs``
    (one per seed, ``vbc_trl.runs.seed_runs.Run``):

    * SIGINT or SIGTERM: the epoch under way finishes, every run's checkpoint of the last
      complete epoch is written (further signals ignored while they are), one line
      ``interrupted by SIGTERM: checkpoint <path> (epoch <n>)``, exit 128 + the signal's
      number; a second signal before the epoch ends stops at once, pointing to the last
      checkpoints written (``no checkpoint yet`` when there is none); a signal that came
      since the collector's start (``start_collector`` installed the handler) stops the run
      before its first epoch;
    * a worker that dies: one line naming it and the last checkpoints, exit 1;
    * a checkpoint, log or state the machine refuses to write (``vbc_trl.store.files.WRITE_ERRNOS``:
      a full disk, a read-only filesystem, a quota): one line naming the file, the error and
      the last checkpoints, exit 1;
    * anything else raised: the state ``failed``, and the error as it is;

    the collector (its workers, its Ray actors and local cluster) is shut down however the
    loop ends, and each run's state recorded."""
    from ..rl.errors import CollectorWorkerError

    first_epoch = runs[0].progress.epoch
    stop = collector.stop.arm()
    try:
        try:
            yield TrainingLoop(stop)
        except StopRequested as request:
            _interrupted(str(request), runs, saved_now=runs[0].progress.epoch > first_epoch, collector=collector)
        except KeyboardInterrupt:
            _interrupted(stop.signal_name or "SIGINT", runs, saved_now=False, collector=collector)
        except CollectorWorkerError as err:
            line = f"{err}; last checkpoint: {_paths([run.checkpoints.last() for run in runs])}"
            for run in runs:
                record_state(run.run_dir, "failed", error=line)
            print(f"error: {line}", file=sys.stderr)
            sys.exit(1)
        except OSError as err:
            if err.errno not in WRITE_ERRNOS:
                _record_failure(runs, err)
                raise
            _write_refused(err, runs)
        except Exception as err:
            _record_failure(runs, err)
            raise
        finally:
            collector.shutdown()
    finally:
        stop.restore()


def _record_failure(runs: Sequence[Run], err: BaseException) -> None:
    """Each run's state ``failed``, with the error's type and first line."""
    for run in runs:
        record_state(run.run_dir, "failed", error=f"{type(err).__name__}: {_first_line(err)}")


def _write_refused(err: OSError, runs: Sequence[Run]) -> None:
    """End a job whose checkpoint, log or state the machine refused to write (a full disk, a
    read-only filesystem, a quota): one line naming the file, the error and the last
    checkpoints written (each still whole: checkpoints take their name only once complete),
    each run's state ``failed`` with that line (or, if the state file cannot be written
    either, the line says so), exit 1."""
    line = f"{refusal_line(err)}; last checkpoint: {_paths([run.checkpoints.last() for run in runs])}"
    unrecorded = []
    for run in runs:
        try:
            record_state(run.run_dir, "failed", error=line)
        except OSError as state_err:
            unrecorded.append(f"{run.run_dir / STATE_FILE} not updated ({describe_errno(state_err)})")
    print(f"error: {'; '.join([line, *unrecorded])}", file=sys.stderr, flush=True)
    sys.exit(1)


def _paths(paths) -> str:
    """Checkpoint paths as one line: ``none`` for a run without one."""
    return ", ".join(str(path) if path else "none" for path in paths)


def _interrupted(name: str, runs: Sequence[Run], *, saved_now: bool, collector) -> None:
    """End an interrupted job: with ``saved_now`` each run's checkpoint of the last complete
    epoch is written, else the last ones written stand; one line, exit 128 + the signal
    number."""
    with signals_ignored():
        paths = [run.checkpoints.save(run.progress, run.progress.metrics) if saved_now else run.checkpoints.last()
                 for run in runs]
        _stopped(name, [run.run_dir for run in runs], paths, runs[0].progress.epoch, collector, saved_now=saved_now)


def _stopped(name: str, run_dirs: Sequence[Path], paths, epoch: int, collector, *, saved_now: bool) -> None:
    """The end of a stopped job (signals ignored): the collector shut down, each run's state
    ``interrupted`` with its checkpoint of ``paths`` (``None``: none), the line, exit 128 +
    the signal's number."""
    collector.shutdown()
    for run_dir, path in zip(run_dirs, paths, strict=True):
        record_state(run_dir, "interrupted", signal=name, checkpoint=str(path) if path else None, epoch=epoch)
    noun = "checkpoint" if len(run_dirs) == 1 else "checkpoints"
    if saved_now:
        where = f"{noun} {_paths(paths)} (epoch {epoch})"
    else:
        where = f"last {noun} {_paths(paths)}" if any(paths) else "no checkpoint yet"
    print(f"interrupted by {name}: {where}", file=sys.stderr, flush=True)
    sys.exit(128 + signal.Signals[name].value)


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
