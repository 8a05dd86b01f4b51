"""The run directories of a job's seeds: each seed of a batched job (``seeds=[0,1,2]``)
writes ``<job>/seed<k>/`` with everything a one-seed run writes (``.hydra/config.yaml`` with
its own ``seed``, the logger's files, checkpoints, ``state.json``, the learning curve), so
that ``evaluate.py --run``, ``compare_learners.py``, ``vbc-export`` and ``resume=`` take each
one as they take a one-seed run. A one-seed run (``seed=N``) is a job of one seed whose run
directory is the job's.

A seed's config is the job's with ``seed`` set to it and ``seeds`` null: resuming one of its
checkpoints continues that seed alone. Its checkpoints hold its own networks, its share of
the optimiser's state, its random generator's state and, with one worker, its robots'
collection state, so they are one-seed checkpoints. ``resume=<job>`` continues every seed of
the job from their checkpoints of one epoch (``job_checkpoints``).
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ..store.files import atomic_output


@dataclass
class Run:
    """One run directory of a training job and what the job writes to it: its progress,
    checkpoints (``save``, ``last``, ``best``) and logger (``None``: none)."""

    run_dir: Path
    progress: object
    checkpoints: object
    logger: object = None
    seed: int | None = None
    config: dict = field(default_factory=dict)


def seed_config(config: Mapping, seed: int) -> dict:
    """The resolved config of seed ``seed``'s run in a job of ``config``."""
    out = copy.deepcopy(dict(config))
    out["seed"], out["seeds"] = int(seed), None
    return out


def seed_run_dirs(job_dir: Path, config: Mapping) -> list[Path]:
    """Where each seed of the job writes: ``<job>/seed<k>/`` for a batched job, the job's
    own directory for a one-seed run."""
    if config.get("seeds") is None:
        return [Path(job_dir)]
    return [Path(job_dir) / f"seed{int(seed)}" for seed in config["seeds"]]


def job_checkpoints(job_dir: str | Path) -> list[Path]:
    """The checkpoints a batched job resumes from (``resume=<job>``): each seed's, in the
    order of the job's ``seeds`` (its ``.hydra/config.yaml``, read as data), of the last
    epoch every seed has a checkpoint of. Raises ``ValueError`` naming the folder when it is
    no batched job's or its seeds share no epoch."""
    from ..evaluation.trained_run import read_run_config

    job = Path(job_dir)
    config_file = job / ".hydra" / "config.yaml"
    if not config_file.is_file():
        raise ValueError(f"{job} is no batched job's folder: it has no .hydra/config.yaml")
    seeds = read_run_config(job, config_file).get("seeds")
    if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
        raise ValueError(f"{job} is no batched job's folder: its config lists no seeds")
    by_epoch = []
    for seed in seeds:
        found = {int(m.group(1)): path for path in (job / f"seed{seed}" / "checkpoints").glob("epoch_*.ckpt")
                 if (m := re.fullmatch(r"epoch_(\d{6})\.ckpt", path.name))}
        by_epoch.append(found)
    common = set.intersection(*(set(found) for found in by_epoch))
    if not common:
        raise ValueError(f"{job}: its seeds {seeds} have no checkpoint of one epoch in common")
    epoch = max(common)
    return [found[epoch] for found in by_epoch]


def write_run_config(run_dir: Path, config: Mapping) -> Path:
    """``<run_dir>/.hydra/config.yaml``, the config a run directory is read by, written
    whole."""
    from omegaconf import OmegaConf

    path = Path(run_dir) / ".hydra" / "config.yaml"
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(OmegaConf.to_yaml(OmegaConf.create(dict(config))))
    return path


class SeedCheckpointWriter:
    """A ``CheckpointWriter`` of seed ``index`` of a job's ``SeedModels``: before each save
    the seed's trained networks are copied into its one-seed networks, and the global
    generator holds the seed's state, which the checkpoint records."""

    def __init__(self, writer, models, index: int) -> None:
        self.writer, self.models, self.index = writer, models, int(index)

    def save(self, progress, metrics: dict) -> Path:
        self.models.write_solo(self.index)
        with self.models.rng.active(self.index):
            return self.writer.save(progress, metrics)

    def last(self) -> Path | None:
        return self.writer.last()

    @property
    def best(self):
        return self.writer.best

    @property
    def ranking(self):
        return self.writer.ranking

    @property
    def config(self) -> dict:
        return self.writer.config


def make_seed_runs(config: Mapping, job_dir: Path, *, models, optimizer, scheduler, progresses,
                   collections) -> list[Run]:
    """One ``Run`` per seed of ``models`` (``vbc_trl.rl.learners.SeedModels``): its run
    directory (its ``.hydra/config.yaml`` written for a batched job's seed), the progress of
    ``progresses``, its logger and its checkpoint writer. ``collections``: each seed's
    collection state, the parts its checkpoints hold (``vbc_trl.rl.continuation``)."""
    from ..rl.seeds import SeedOptimizerState
    from ..rl.training import CheckpointWriter, make_logger

    runs = []
    dirs = seed_run_dirs(job_dir, config)
    for index, (seed, run_dir, collection) in enumerate(zip(models.seeds, dirs, collections, strict=True)):
        own = seed_config(config, seed) if config.get("seeds") is not None else dict(config)
        if config.get("seeds") is not None:
            write_run_config(run_dir, own)
        solo = models.solo[index]
        writer = CheckpointWriter(run_dir / "checkpoints", actor=solo.actor, critic=solo.critic,
                                  optimizer=SeedOptimizerState(optimizer, index, models.num_seeds),
                                  scheduler=scheduler, config=own, env=models.meta, **collection)
        runs.append(Run(run_dir, progresses[index], SeedCheckpointWriter(writer, models, index),
                        make_logger(own, run_dir), seed, own))
    return runs
