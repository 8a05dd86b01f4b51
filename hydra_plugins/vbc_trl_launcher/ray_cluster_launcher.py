"""Hydra's launcher ``ray_cluster``: every job of a training recipe's sweep (``-m``) on a Ray
cluster, as many at once as the cluster has CPUs for, each resumed from its last checkpoint
when its node dies (``vbc_trl.runs.cluster_sweep``).

    python recipes/ppo.py -m hydra/launcher=ray_cluster hydra.launcher.address=HEAD:6379 \\
        loss.w_fluctuation=1,2 seeds=[0,1,2,3,4]

Hydra finds launchers in the ``hydra_plugins`` namespace package; this module only declares
the launcher and its settings (importing it loads neither Ray nor torch). Hydra's scan runs
the module without entering it in ``sys.modules``, where ``dataclasses`` would look up
postponed annotations: so none are postponed here.
"""

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Optional

from hydra.core.config_store import ConfigStore
from hydra.core.utils import JobReturn
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig


@dataclass
class RayClusterLauncherConf:
    """The settings of ``hydra/launcher=ray_cluster`` (``hydra.launcher.<name>=...``)."""

    _target_: str = "hydra_plugins.vbc_trl_launcher.ray_cluster_launcher.RayClusterLauncher"
    #: host:port of the cluster's head; empty: a private cluster of this machine's CPUs on loopback
    address: str = ""
    #: CPUs Ray reserves for each job; empty: the job's collector.num_workers (at least 1)
    cpus_per_job: Optional[float] = None  # noqa: UP045 (Hydra's structured configs read typing.Optional)
    #: further attempts of a job whose node died or whose recipe failed, each resumed from its last checkpoint
    max_retries: int = 2
    #: replace what a given hydra.sweep.dir already holds (otherwise such a folder is refused)
    overwrite: bool = False


ConfigStore.instance().store(group="hydra/launcher", name="ray_cluster", node=RayClusterLauncherConf,
                             provider="vbc_trl")


class RayClusterLauncher(Launcher):
    """Runs a sweep's jobs on a Ray cluster (``vbc_trl.runs.cluster_sweep.launch``)."""

    def __init__(self, address: str = "", cpus_per_job: float | None = None, max_retries: int = 2,
                 overwrite: bool = False) -> None:
        self.address, self.cpus_per_job = address, cpus_per_job
        self.max_retries, self.overwrite = max_retries, overwrite
        self.config: DictConfig | None = None
        self.hydra_context: HydraContext | None = None
        self.task_function: TaskFunction | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.hydra_context, self.task_function, self.config = hydra_context, task_function, config

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        from vbc_trl.runs.cluster_sweep import launch

        return launch(self, job_overrides, initial_job_idx)
