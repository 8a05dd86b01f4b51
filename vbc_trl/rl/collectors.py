"""Collector construction: one process (``Collector``), several (``MultiSyncCollector``), or
Ray actors (``backend="ray"``, :mod:`vbc_trl.rl.ray_cluster`), possibly on other machines.
A local worker process that dies raises :class:`vbc_trl.rl.errors.CollectorWorkerError`
naming its index and PID, as a dead Ray actor does.

Env factories must be picklable (``functools.partial(make_env, ...)``): with two or more
workers each one builds its own env, and so its own PyBullet clients, inside its process.
Policy weights reach the workers through an atomic shared-memory scheme, so a worker never
copies half-updated weights. Env, policy and storage live on the CPU (``device="cpu"``), which
also spares the collector a device cast of every step's data. With Ray, weights travel through Ray's object store and each
push waits until every worker has them.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvBase

from ..store import options
from .errors import CollectorWorkerError, RayAddressError

#: How a one-process ``Collector`` hands out a batch: its steps stacked once into fresh
#: tensors, yielded as they are. TorchRL's default stacks them into buffers it keeps for the
#: next batch, then yields a clone: two copies of every entry where one suffices, and with
#: torch's intra-op threads on a busy machine each copy waits for a core. The batches are the
#: same entry for entry, and no two of them share memory.
SINGLE_COLLECTOR_OPTIONS = {"use_buffers": False, "return_same_td": True}


class WorkerCheckedCollector(MultiSyncCollector):
    """``MultiSyncCollector`` whose dead worker is a :class:`CollectorWorkerError` naming its
    index, PID and exit status.

    TorchRL raises a bare ``RuntimeError`` for it, after terminating the other workers (or a
    ``ValueError`` when one of them takes more than its 0.1 s to exit), and their PIDs can no
    longer be read then: they are kept from the start. A worker that dies just after
    TorchRL's check of the workers and before its next message to them shows as the broken
    pipe of that message instead (``OSError``); its process is then still exiting, so the
    dead worker is waited for (``EXIT_WAIT_S``). The workers still running are stopped here,
    so that the shutdown that follows finds none."""

    STOP_S = 5.0  # a terminated worker's time to exit before it is killed
    EXIT_WAIT_S = 2.0  # a worker whose pipe is broken: its time to be seen as exited
    #: What a dead worker raises in the trainer: TorchRL's errors, or a broken pipe
    WORKER_DEATH_ERRORS = (RuntimeError, ValueError, OSError, EOFError)

    def _run_processes(self) -> None:
        super()._run_processes()
        self.worker_pids = [proc.pid for proc in self.procs]

    def iterator(self) -> Iterator[TensorDictBase]:
        try:
            yield from super().iterator()
        except self.WORKER_DEATH_ERRORS:
            dead = self._dead_worker(wait=self.EXIT_WAIT_S)
            if dead is None:
                raise
            self._stop_workers()
            raise dead from None

    def update_policy_weights_(self, *args, **kwargs) -> None:
        """TorchRL's weight sync, skipped while a worker is dead: it would wait for the dead
        worker's acknowledgement (``WEIGHT_SYNC_TIMEOUT``, 60 s) before going on; the next
        batch reports the worker instead, also when the worker dies during the sync."""
        if self._exited():
            return
        try:
            super().update_policy_weights_(*args, **kwargs)
        except self.WORKER_DEATH_ERRORS:
            if self._dead_worker(wait=self.EXIT_WAIT_S) is None:
                raise

    def _exited(self) -> list[tuple[int, int]]:
        return [(index, proc.exitcode) for index, proc in enumerate(self.procs)
                if not proc._closed and proc.exitcode is not None]

    def _dead_worker(self, wait: float = 0.0) -> CollectorWorkerError | None:
        """The worker that died on its own: one not ended by TorchRL's SIGTERM if there is
        one, else the first that exited; waiting up to ``wait`` seconds for one to exit."""
        deadline = time.monotonic() + wait
        while not (exited := self._exited()) and time.monotonic() < deadline:
            time.sleep(0.01)
        if not exited:
            return None
        index, code = next(((i, c) for i, c in exited if c != -signal.SIGTERM), exited[0])
        pid = self.worker_pids[index]
        return CollectorWorkerError(f"collector worker {index} (pid {pid}) died: {exit_status(code)}",
                                    worker=index, pid=pid)

    def _stop_workers(self) -> None:
        running = [proc for proc in self.procs if not proc._closed and proc.exitcode is None]
        for proc in running:
            proc.terminate()
        for proc in running:
            proc.join(self.STOP_S)
            if proc.exitcode is None:
                proc.kill()
                proc.join()


def exit_status(code: int) -> str:
    """A process's exit code as words: ``killed by SIGKILL`` for ``-9``, ``exit code 1``."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def make_collector(
    env_factory: Callable[[], EnvBase],
    policy: TensorDictModuleBase,
    *,
    num_workers: int,
    frames_per_batch: int,
    total_frames: int = -1,
    backend: str = "local",
    ray_address: str = "",
    cpus_per_worker: float = 1.0,
    max_restarts: int = 0,
    log_dir: str | None = None,
) -> Collector | MultiSyncCollector:
    """A collector over ``num_workers`` copies of the env; ``frames_per_batch`` is the total
    over workers (robot-steps, i.e. env steps times the env's batch size).

    ``backend="ray"``: ``num_workers`` Ray actors of ``cpus_per_worker`` CPUs each (no GPU), on
    the cluster at ``ray_address`` (``host:port``), or on a local one started on loopback when
    it is empty (Ray's temp dir is linked as ``log_dir/ray``). A dead worker raises
    :class:`vbc_trl.rl.errors.CollectorWorkerError`, or is replaced up to ``max_restarts``
    times; an unreachable address raises :class:`vbc_trl.rl.errors.RayAddressError`. A dead
    local worker (two or more) raises ``CollectorWorkerError``; replacing it is the trainer's
    part (:class:`vbc_trl.runs.session.RestartingCollector`)."""
    num_workers = options.integer("collector.num_workers", num_workers, minimum=1)
    options.choice("collector.backend", backend, options.COLLECTOR_BACKENDS)
    if backend == "ray":
        try:
            from .ray_cluster import make_ray_collector
        except ImportError as err:
            raise RayAddressError(
                f"collector.backend='ray' needs Ray ({err}): pip install 'vbc-trl[ray]'"
            ) from None

        return make_ray_collector(
            env_factory, policy, num_workers=num_workers, frames_per_batch=frames_per_batch,
            total_frames=total_frames, address=ray_address, cpus_per_worker=cpus_per_worker,
            max_restarts=max_restarts, log_dir=log_dir,
        )
    if num_workers == 1:
        return Collector(
            env_factory, policy, frames_per_batch=frames_per_batch, total_frames=total_frames,
            device="cpu", auto_register_policy_transforms=False, **SINGLE_COLLECTOR_OPTIONS,
        )
    from torchrl.weight_update import SharedMemWeightSyncScheme

    return WorkerCheckedCollector(
        [env_factory] * num_workers,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        device="cpu",
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
        auto_register_policy_transforms=False,
    )
