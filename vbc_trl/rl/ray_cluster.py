"""The Ray collector of ``collector.backend=ray``, with per-worker failure handling, on the
runtime of :mod:`vbc_trl.rl.ray_runtime`.

Weights go to the workers through Ray's object store (``ray.put`` once, one
``update_policy_weights_`` call per worker, waited for), not through TorchRL's default
``RayWeightSyncScheme``, whose ``TCPStore``/gloo group would open another port on the
host's address.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import ray
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.collectors import Collector, RayWeightUpdater
from torchrl.collectors.distributed import RayCollector

from .errors import CollectorWorkerError
from .ray_runtime import RayRuntime

PUSH_TIMEOUT_S = 20.0     # one weight push to every worker
START_TIMEOUT_S = 180.0   # a worker actor's start: a process importing torch and building the env

def _worker_info(actors: Sequence, indices: Sequence[int]) -> list[tuple[int, str]]:
    """``(pid, node ip)`` of each actor, waiting for them to start (import torch, build env)."""
    refs = [a.__ray_call__.remote(lambda self: (os.getpid(), ray.util.get_node_ip_address()))
            for a in actors]
    ready, _ = ray.wait(refs, num_returns=len(refs), timeout=START_TIMEOUT_S)
    info = []
    for index, ref in zip(indices, refs, strict=True):
        if ref not in ready:
            raise CollectorWorkerError(
                f"collector worker {index} did not start within {START_TIMEOUT_S:.0f} s "
                "(not enough free CPUs in the cluster for collector.cpus_per_worker?)", worker=index)
        try:
            info.append(tuple(ray.get(ref)))
        except ray.exceptions.RayError as err:
            reason = str(err).strip().splitlines()
            raise CollectorWorkerError(f"collector worker {index} failed to start: "
                                       f"{reason[0] if reason else type(err).__name__}",
                                       worker=index) from None
    return info


class _NoopUpdater(RayWeightUpdater):
    """Placeholder: stops ``RayCollector`` from building a ``RayWeightSyncScheme``; weights are
    pushed by :meth:`VbcRayCollector.update_policy_weights_`."""


class VbcRayCollector(RayCollector):
    """A synchronous ``RayCollector`` (one batch per worker per iteration, like
    ``MultiSyncCollector``) that

    * pushes the trainer's current weights (buffers included) to every worker with
      :meth:`update_policy_weights_` and waits until each worker has them;
    * makes trajectory ids unique over workers (each remote ``Collector`` numbers its own
      trajectories from 0): ``id * stride + slot``, ``slot`` the worker's index, or a fresh
      one for a restarted worker;
    * turns a dead worker into :class:`CollectorWorkerError` naming it, or replaces it (new
      actor, current weights, a new seed) while ``max_restarts`` allows.
    """

    def __init__(self, create_env_fn: Callable, policy, *, num_workers: int, frames_per_batch: int,
                 total_frames: int = -1, cpus_per_worker: float = 1.0, max_restarts: int = 0,
                 runtime: RayRuntime | None = None) -> None:
        self._runtime = runtime
        self._max_restarts = int(max_restarts)
        self._restarts = 0
        self._stride = int(num_workers) * (self._max_restarts + 1)
        self._slots = list(range(int(num_workers)))
        self._spawn_args: list[tuple] = []
        self._next_seed: int | None = None  # the first seed no worker uses yet
        remote_config = {"num_cpus": float(cpus_per_worker), "num_gpus": 0}
        super().__init__(
            [create_env_fn] * int(num_workers), policy, frames_per_batch=frames_per_batch,
            total_frames=total_frames, collector_class=Collector, sync=True,
            remote_configs=remote_config, num_collectors=int(num_workers),
            weight_updater=_NoopUpdater(TensorDict(), []),
        )
        self.worker_info = _worker_info(self.remote_collectors, range(self.num_collectors))

    # -- workers --------------------------------------------------------------------------
    def add_collectors(self, create_env_fn, num_envs, policy, collector_kwargs, remote_configs):
        for i, (env_maker, params, config) in enumerate(
            zip(create_env_fn, collector_kwargs, remote_configs, strict=True)
        ):
            self._spawn_args.append((env_maker, dict(params), dict(config), policy))
            self._remote_collectors.append(self._spawn(i))

    def _spawn(self, index: int):
        env_maker, params, config, policy = self._spawn_args[index]
        params = dict(params, worker_idx=index)
        config.setdefault("concurrency_groups", {"_torchrl_stats": 1})
        cls = self.collector_class.as_remote(config).remote
        return self._make_collector(cls, env_maker=env_maker, policy=policy, other_params=params)

    def _describe(self, index: int) -> str:
        pid, node = self.worker_info[index] if index < len(self.worker_info) else (None, "?")
        return f"collector worker {index} (pid {pid} on {node})"

    def _dead(self, index: int, err: BaseException) -> CollectorWorkerError:
        reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        pid = self.worker_info[index][0] if index < len(self.worker_info) else None
        return CollectorWorkerError(f"{self._describe(index)} died: {reason}", worker=index, pid=pid)

    def _restart(self, index: int) -> None:
        """Replace dead worker ``index``: new actor, current weights, fresh seed, fresh slot."""
        try:
            ray.kill(self._remote_collectors[index], no_restart=True)
        except Exception:
            pass
        self._restarts += 1
        actor = self._spawn(index)
        self._remote_collectors[index] = actor
        self._slots[index] = self.num_collectors + self._restarts - 1
        weights = ray.put(self.policy_weights.data)
        calls = [actor.update_policy_weights_.remote(policy_weights=weights)]
        if self._next_seed is not None:
            calls.append(actor.set_seed.remote(self._next_seed))
        done = ray.get(calls, timeout=START_TIMEOUT_S)
        if self._next_seed is not None:
            self._next_seed = done[-1]
        self.worker_info[index] = _worker_info([actor], [index])[0]

    def _handle_death(self, index: int, err: BaseException) -> None:
        error = self._dead(index, err)
        if self._restarts >= self._max_restarts:
            raise error
        print(f"warning: {error}; restarting it ({self._restarts + 1}/{self._max_restarts})",
              flush=True)
        self._restart(index)

    # -- weights and seeds ----------------------------------------------------------------
    def update_policy_weights_(self, policy_or_weights=None, *, worker_ids=None, **kwargs) -> None:
        """Send the trainer's weights to ``worker_ids`` (default: all) and wait for them."""
        if policy_or_weights is None:
            weights = self.policy_weights.data
        elif isinstance(policy_or_weights, torch.nn.Module):
            weights = TensorDict.from_module(policy_or_weights).data
        elif isinstance(policy_or_weights, TensorDictBase):
            weights = policy_or_weights
        else:
            weights = TensorDict(policy_or_weights)
        if worker_ids is None:
            ids = list(range(self.num_collectors))
        else:
            ids = [worker_ids] if isinstance(worker_ids, int) else list(worker_ids)
        ref = ray.put(weights)
        pending = {self._remote_collectors[i].update_policy_weights_.remote(policy_weights=ref): i
                   for i in ids}
        ready, not_ready = ray.wait(list(pending), num_returns=len(pending), timeout=PUSH_TIMEOUT_S)
        for fut in not_ready:
            raise CollectorWorkerError(
                f"{self._describe(pending[fut])} did not take the weights within {PUSH_TIMEOUT_S:.0f} s",
                worker=pending[fut], pid=self.worker_info[pending[fut]][0],
            )
        for fut in ready:
            try:
                ray.get(fut)
            except ray.exceptions.RayActorError as err:
                self._handle_death(pending[fut], err)

    def set_seed(self, seed: int, static_seed: bool = False) -> int:
        """Seed the workers in a chain (each env returns the first seed it leaves unused); a
        restarted worker continues the chain, so no two workers share a stream."""
        self._next_seed = super().set_seed(seed, static_seed)
        return self._next_seed

    # -- collection -----------------------------------------------------------------------
    def _relabel(self, td: TensorDictBase, index: int) -> TensorDictBase:
        key = ("collector", "traj_ids")
        ids = td.get(key, None)
        if ids is not None:
            td.set(key, torch.where(ids >= 0, ids * self._stride + self._slots[index], ids))
        return td

    def _sync_iterator(self):
        total = self.total_frames if self.total_frames >= 0 else float("inf")
        while self.collected_frames < total and not self._stop_event.is_set():
            pending = {actor.next.remote(): i for i, actor in enumerate(self._remote_collectors)}
            results: dict[int, TensorDictBase] = {}
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for fut in ready:
                    index = pending.pop(fut)
                    try:
                        results[index] = self._relabel(ray.get(fut), index)
                    except ray.exceptions.RayActorError as err:
                        self._handle_death(index, err)  # raises, or restarts the worker
                        pending[self._remote_collectors[index].next.remote()] = index
            out = torch.stack([results[i] for i in range(self.num_collectors)])
            self.collected_frames += out.numel()
            yield out

    def shutdown(self, timeout: float | None = None, shutdown_ray: bool = False) -> None:
        try:
            if getattr(self, "_remote_collectors", None) is not None:
                for actor in list(self._remote_collectors):
                    try:
                        ray.kill(actor, no_restart=True)
                    except Exception:
                        pass
                self._remote_collectors.clear()
            lease = getattr(self, "_runtime_lease", None)
            if lease is not None:
                lease.release()
        finally:
            if self._runtime is not None:
                runtime, self._runtime = self._runtime, None
                runtime.stop()


def make_ray_collector(env_factory: Callable, policy, *, num_workers: int, frames_per_batch: int,
                       total_frames: int = -1, address: str = "", cpus_per_worker: float = 1.0,
                       max_restarts: int = 0, log_dir: str | Path | None = None) -> VbcRayCollector:
    """Start (or join) Ray, then build :class:`VbcRayCollector` on it. A local cluster gets
    ``num_workers * cpus_per_worker`` CPUs (at least the machine's count)."""
    num_cpus = None
    if not address:
        num_cpus = max(os.cpu_count() or 1, int(-(-num_workers * float(cpus_per_worker) // 1)))
    runtime = RayRuntime(address, num_cpus=num_cpus, log_dir=log_dir).start()
    try:
        return VbcRayCollector(
            env_factory, policy, num_workers=num_workers, frames_per_batch=frames_per_batch,
            total_frames=total_frames, cpus_per_worker=cpus_per_worker,
            max_restarts=max_restarts, runtime=runtime,
        )
    except BaseException:
        runtime.stop()
        raise
