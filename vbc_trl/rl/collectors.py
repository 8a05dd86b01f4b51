"""Collector construction: one process (``Collector``), several (``MultiSyncCollector``), or
Ray actors (``backend="ray"``, :mod:`vbc_trl.rl.ray_cluster`), possibly on other machines.

Env factories must be picklable (``functools.partial(make_env, ...)``): with two or more
workers each one builds its own env, and so its own PyBullet clients, inside its process.
Policy weights reach the workers through an atomic shared-memory scheme, so a worker never
copies half-updated weights. Env, policy and storage live on the CPU (``device="cpu"``), which
also spares the collector a device cast of every step's data. With Ray, weights travel through Ray's object store and each
push waits until every worker has them.
"""

from __future__ import annotations

from collections.abc import Callable

from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector, MultiSyncCollector
from torchrl.envs import EnvBase

from .. import options
from .errors import RayAddressError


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
    times; an unreachable address raises :class:`vbc_trl.rl.errors.RayAddressError`."""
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
            device="cpu", auto_register_policy_transforms=False,
        )
    from torchrl.weight_update import SharedMemWeightSyncScheme

    return MultiSyncCollector(
        [env_factory] * num_workers,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        device="cpu",
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
        auto_register_policy_transforms=False,
    )
