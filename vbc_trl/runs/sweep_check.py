"""The checks of a sweep on a Ray cluster (``-m hydra/launcher=ray_cluster``, Hydra's launcher
of ``hydra_plugins.vbc_trl_launcher``), made before Hydra starts and before torch loads: bad
input is one line naming it and exit 2, with nothing started and nothing written.

Refused: the launcher without ``-m``; a bad ``hydra.launcher.*`` value; a job collecting
through Ray itself (``collector.backend=ray``: a sweep job's collection stays on its node); an
address that does not answer; a job declaring more CPUs than any node of the cluster has; a
given ``hydra.sweep.dir`` that already holds something, unless ``hydra.launcher.overwrite=true``
(then, once every other check has passed, what it held is removed, renamed aside first).
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Sequence
from pathlib import Path

from ..store import options
from .cli import fail
from .given_folders import FRESH_FOLDER, held_entries, refuse_held

LAUNCHER = "hydra/launcher=ray_cluster"


def register_launcher() -> None:
    """Make the ``ray_cluster`` launcher known to Hydra: its settings in the ``ConfigStore``
    (group ``hydra/launcher``) and its class among Hydra's plugins (which an editable install
    may hide from Hydra's scan of the ``hydra_plugins`` namespace)."""
    from hydra.core.plugins import Plugins

    from hydra_plugins.vbc_trl_launcher.ray_cluster_launcher import RayClusterLauncher

    Plugins.instance().register(RayClusterLauncher)


def wants_cluster(argv: Sequence[str]) -> bool:
    """Whether the command line picks the ``ray_cluster`` launcher."""
    return any(a.lstrip("+~") in (LAUNCHER, f"override {LAUNCHER}") for a in argv)


def check_cluster_sweep(config_dir: str, config_name: str, argv: Sequence[str], configs: Sequence) -> None:
    """Refuse, in one line and exit 2, a cluster sweep that could not run (module docstring);
    ``configs`` are the sweep's composed job configs. Nothing happens for another command."""
    if not wants_cluster(argv):
        return
    if not {"-m", "--multirun"} & set(argv):
        fail(f"{LAUNCHER} runs the jobs of a sweep: give -m (a single run runs here)")
    hydra_cfg = _hydra_config(config_dir, config_name, argv)
    launcher = hydra_cfg.launcher
    if int(launcher.max_retries) < 0:
        fail(f"hydra.launcher.max_retries={launcher.max_retries} is not allowed: 0 or more")
    if launcher.cpus_per_job is not None and not float(launcher.cpus_per_job) > 0:
        fail(f"hydra.launcher.cpus_per_job={launcher.cpus_per_job} is not allowed: more than 0, or empty")
    for cfg in configs:
        if cfg.collector.backend == "ray":
            fail("collector.backend=ray is not allowed in a cluster sweep: each job collects on its own node "
                 "(spread either one run's collection or a sweep's jobs, docs/distributed.md)")
    from .cluster_sweep import check_job_cpus, job_cpus

    most = _most_cpus(str(launcher.address))
    check_job_cpus([(f"job {n}", job_cpus(launcher.cpus_per_job, cfg)) for n, cfg in enumerate(configs)], most,
                   launcher.cpus_per_job)
    _check_sweep_folder(hydra_cfg, bool(launcher.overwrite))


def _hydra_config(config_dir: str, config_name: str, argv: Sequence[str]):
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    overrides = [a for a in argv if a not in ("-m", "--multirun") and (a.startswith("hydra") or wants_cluster([a]))]
    try:
        with initialize_config_dir(config_dir=config_dir, version_base="1.3"):
            return compose(config_name=config_name, overrides=overrides, return_hydra_config=True).hydra
    except (HydraException, OmegaConfBaseException) as err:
        fail(_launcher_refusal(err))


def _launcher_refusal(err: Exception) -> str:
    """One line of a launcher setting Hydra refused: the override and why (``Value 'abc' of
    type 'str' could not be converted to Integer``)."""
    lines = [line.strip() for line in str(err).strip().splitlines() if line.strip()]
    cause = err.__cause__
    why = str(cause).strip().splitlines()[0] if cause is not None and str(cause).strip() else ""
    head = lines[0] if lines else type(err).__name__
    return f"{head}: {why}" if why and why not in head else head


def _most_cpus(address: str) -> float:
    """The most CPUs a node of the cluster at ``address`` has (this machine's for a private
    cluster); an address that does not answer: one line, exit 2."""
    if not address:
        return float(os.cpu_count() or 1)
    try:
        options.ray_address(address, "hydra.launcher.address")
    except options.OptionError as err:
        fail(str(err))
    from ..rl.errors import RayAddressError
    from ..rl.ray_runtime import RayRuntime
    from .cluster_sweep import cluster_cpus

    runtime = RayRuntime(address, label="hydra.launcher.address")
    try:
        runtime.start()
        return cluster_cpus()
    except RayAddressError as err:
        fail(str(err))
    finally:
        runtime.stop()


def _check_sweep_folder(hydra_cfg, overwrite: bool) -> None:
    """A given sweep folder that holds something is refused, or, with ``overwrite``, emptied
    (its entries renamed aside, then removed)."""
    from omegaconf import OmegaConf

    raw = OmegaConf.to_container(hydra_cfg.sweep, resolve=False)["dir"]
    if FRESH_FOLDER in str(raw):
        return
    folder = Path(str(hydra_cfg.sweep.dir))
    held = held_entries(folder)
    if not held:
        return
    if not overwrite:
        refuse_held("hydra.sweep.dir", folder, held, "give a new folder, or hydra.launcher.overwrite=true to "
                                                     "replace them")
    aside = folder.with_name(f".{folder.name}.{uuid.uuid4().hex}.replaced")
    aside.mkdir()
    for entry in held:
        os.replace(entry, aside / entry.name)
    shutil.rmtree(aside, ignore_errors=True)
