"""Builders the training recipes share: env factories, the optimiser, DSPG's LR and
exploration schedules, the collector, the logger, seeds, resuming, checkpoints and the
per-epoch metrics. The recipes (``recipes/dspg.py``, ``reinforce.py``, ``ppo.py``) only wire
them, with each learner's models and loss from ``vbc_trl.rl.learners``; their config is
checked by ``vbc_trl.runs.config`` first."""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.record.loggers import Logger

from ..store import options, signing
from ..store.checkpoint_archive import read_verified, remove_leftovers
from ..store.files import naming_writes, remove_whole
from .checkpoint import restore_checkpoint, save_checkpoint
from .collectors import make_collector
from .env import make_env
from .ranking import checkpoint_score, ranking_of
from .tracking import flat_hparams, open_logger


def env_kwargs(cfg: Mapping) -> dict:
    """The ``make_env`` arguments of the training env (stored in checkpoints)."""
    e = cfg["env"]
    return {
        "scenario": e["scenario"],
        "features": e["features"],
        "batch_size": int(e["batch_size"]),
        "dynamics": options.dynamics_switch(e["dynamics"]),
        "gain": float(e["gain"]),
        "max_steps": int(e["max_steps"]),
        "reward_scale": float(cfg["loss"]["reward_scale"]),
        "failure_reward": float(cfg["loss"]["failure_reward"]),
        "w_fluctuation": float(cfg["loss"]["w_fluctuation"]),
        "w_fluctuation_max": (None if cfg["loss"]["w_fluctuation_max"] in (None, "")
                              else float(cfg["loss"]["w_fluctuation_max"])),
        "step_cost": float(cfg["loss"]["step_cost"]),
        "action": e["action"],
        "observation": e["observation"],
        "gain_min": float(e["gain_min"]),
        "gain_max": float(e["gain_max"]),
        "mix": float(e["mix"]),
        "base": str(e["base"] or ""),
        "residual_scale": float(e["residual_scale"]),
    }


def env_factory(kwargs: Mapping, seed: int) -> functools.partial:
    """A picklable env factory: workers build their own env (and PyBullet clients)."""
    return functools.partial(make_env, seed=seed, **kwargs)


def derive_seed(seed: int, *key: int) -> int:
    """A 32-bit seed for stream ``key`` of run ``seed``; distinct keys give independent,
    non-overlapping numpy streams (``SeedSequence`` spawning)."""
    sequence = np.random.SeedSequence(int(seed), spawn_key=tuple(int(k) for k in key))
    return int(sequence.generate_state(1)[0])


def make_optimizer(cfg: Mapping, params, lr: float | None = None) -> torch.optim.Optimizer:
    """``optim.name``: SGD, the plain gradient step of eq. 12, or Adam; at ``lr`` (by default
    ``optim.lr_max``, DSPG's eta_max)."""
    lr = float(cfg["optim"]["lr_max"] if lr is None else lr)
    if cfg["optim"]["name"] == "adam":
        return torch.optim.Adam(params, lr=lr)
    return torch.optim.SGD(params, lr=lr)


def make_scheduler(cfg: Mapping, optimizer) -> torch.optim.lr_scheduler.CosineAnnealingLR:
    """Eq. 13: cosine annealing from lr_max to lr_min over T_max = optim.epochs epochs."""
    return torch.optim.lr_scheduler.CosineAnnealingLR(
        optimizer, T_max=int(cfg["optim"]["epochs"]), eta_min=float(cfg["optim"]["lr_min"])
    )


def cosine_lr(epoch: int, *, lr_max: float, lr_min: float, epochs: int) -> float:
    """Eq. 13 in closed form, for checks and docs."""
    return lr_min + 0.5 * (1.0 + math.cos(math.pi * epoch / epochs)) * (lr_max - lr_min)


def exploration_std(cfg: Mapping, epoch: int) -> float:
    """Eq. 14's noise std at ``epoch``: linear from policy.std to policy.std_final."""
    start, end = float(cfg["policy"]["std"]), float(cfg["policy"]["std_final"])
    frac = min(1.0, epoch / max(1, int(cfg["optim"]["epochs"]) - 1))
    return start + (end - start) * frac


def make_training_collector(cfg: Mapping, actor, run_dir: Path, group_seeds: Sequence[int]):
    """The collector of the recipe: ``collector.num_workers`` envs of ``env.batch_size``
    robots for each of the job's seeds (``group_seeds``: the seed each seed's robots are
    seeded from, ``VisualServoEnv``'s seed groups), ``collector.steps_per_batch`` env steps
    per worker per batch, each env writing only the entries training reads
    (``entries="training"``). Seed it with ``group_seeds[0]``."""
    col = cfg["collector"]
    workers = int(col["num_workers"])
    robots = int(cfg["env"]["batch_size"]) * len(group_seeds)
    kwargs = {**env_kwargs(cfg), "entries": "training", "batch_size": robots, "group_seeds": tuple(group_seeds)}
    return make_collector(
        env_factory(kwargs, seed=group_seeds[0]), actor, num_workers=workers,
        frames_per_batch=workers * robots * int(col["steps_per_batch"]),
        backend=col["backend"], ray_address=col["ray_address"] or "",
        cpus_per_worker=float(col["cpus_per_worker"]), max_restarts=int(col["max_restarts"]),
        log_dir=str(run_dir),
    )


def make_logger(cfg: Mapping, run_dir: Path) -> Logger | None:
    """The run's TorchRL logger of ``logger.backend`` (``tracking.open_logger``; ``None`` when
    it is empty), with the resolved config logged as its hyperparameters, one ``a.b.c`` key
    each."""
    if not cfg["logger"]["backend"]:
        return None
    logger = open_logger(cfg["logger"], run_dir)
    logger.log_hparams(flat_hparams(cfg))
    return logger


@dataclass
class Progress:
    """Where a run stands: epochs done, frames collected, the learning curve so far (one
    ``{epoch, return, success_rate}`` per epoch) and the metrics of the last epoch done (what
    a checkpoint of it is saved with)."""

    epoch: int = 0
    frames: int = 0
    history: list[dict] = field(default_factory=list)
    metrics: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"epoch": self.epoch, "frames": self.frames, "history": list(self.history)}

    def finish_epoch(self, metrics: Mapping) -> None:
        self.epoch = int(metrics["epoch"])
        self.metrics = dict(metrics)
        self.history.append({"epoch": self.epoch, "return": metrics["train/return"],
                             "success_rate": metrics["train/success_rate"]})


def resume(path, actor, optimizer, scheduler, critic=None) -> Progress:
    """The progress of the run whose checkpoint is ``path`` (a recipe's ``resume``), its
    states loaded into the live objects (the global RNG too); a fresh ``Progress`` without
    one (an empty ``path``)."""
    if not path:
        return Progress()
    saved = restore_checkpoint(path, actor=actor, optimizer=optimizer, scheduler=scheduler,
                               critic=critic)
    progress = saved["progress"]
    return Progress(int(progress["epoch"]), int(progress["frames"]), list(progress.get("history", [])))


class CheckpointWriter:
    """Writes ``checkpoints/epoch_<epoch>.ckpt`` of one run with its fixed parts, keeps the
    best of those it wrote (``vbc_trl.rl.ranking.BEST_BY``: by the evaluation when ``config`` evaluates; the
    earliest of equals), and removes the others but the last ``checkpoint.keep_last`` (0:
    none removed). At start it removes the leftovers of killed writes from its folder
    (``checkpoint_archive.remove_leftovers``; the folder is the run's own) and ranks the
    checkpoints the folder holds (those of a run continued in its own directory, by the
    ``metrics`` part each was saved with, read as data after its integrity check), so that
    it keeps the best the run never stopped would keep. ``parts``: live
    objects saved with each checkpoint (the run's ``collection`` state).

    ``torchrl.checkpoint.CheckpointRotation`` is not used: it names and writes the archives
    itself, and these are named by epoch and get their integrity record (and, with
    ``checkpoint.signing_key``, their signature) before they take their name."""

    def __init__(self, directory: Path, *, actor, optimizer, scheduler, config: dict, env: dict,
                 critic=None, **parts) -> None:
        self.directory = Path(directory)
        if self.directory.is_dir():
            remove_leftovers(self.directory)
        self.states = {"actor": actor, "optimizer": optimizer, "scheduler": scheduler, "critic": critic, **parts}
        self.config, self.env = config, env
        key_file = config["checkpoint"].get("signing_key")
        self.signing_key = signing.read_key(key_file) if key_file else None
        self.keep_last = int(config["checkpoint"].get("keep_last", 0))
        self.ranking = ranking_of(config)
        #: ``(score, path, metrics)`` of the best checkpoint written; ``None`` before one ranks.
        self.best: tuple[tuple, Path, dict] | None = None
        for path in sorted(self.directory.glob("epoch_*.ckpt")):  # a run continued in its own folder
            self._rank(path, read_verified(path, ()).json_part("metrics"))

    def _rank(self, path: Path, metrics: dict) -> None:
        """Take the checkpoint ``path`` saved with ``metrics`` as the best if it ranks above
        the best so far (the earliest of equals stays)."""
        score = checkpoint_score(metrics, self.ranking)
        if score is not None and (self.best is None or score > self.best[0]):
            self.best = (score, path, dict(metrics))

    def save(self, progress: Progress, metrics: dict) -> Path:
        path = save_checkpoint(
            self.directory / f"epoch_{progress.epoch:06d}.ckpt", **self.states,
            progress=progress.as_dict(), config=self.config, env=self.env, metrics=metrics,
            signing_key=self.signing_key,
        )
        self._rank(path, metrics)
        self.prune()
        return path

    def prune(self) -> list[Path]:
        """Remove the checkpoints but the last ``keep_last`` and the best; the paths removed.
        Each is renamed aside first, so none is ever seen half-removed."""
        if not self.keep_last:
            return []
        kept = sorted(self.directory.glob("epoch_*.ckpt"))
        best = self.best[1] if self.best else None
        removed = [p for p in kept[:-self.keep_last] if p != best]
        for path in removed:
            remove_whole(path)
        return removed

    def last(self) -> Path | None:
        kept = sorted(self.directory.glob("epoch_*.ckpt"))
        return kept[-1] if kept else None


def gradient_step(loss: torch.Tensor, params, optimizer, max_grad_norm) -> float:
    """One optimiser step on ``loss``: zero the gradients, backpropagate, clip their norm to
    ``max_grad_norm`` (empty or 0: no clipping), step; returns the norm before clipping."""
    params = list(params)
    optimizer.zero_grad()
    loss.backward()
    if max_grad_norm:
        grad_norm = torch.nn.utils.clip_grad_norm_(params, float(max_grad_norm))
    else:
        grad_norm = torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None])
    optimizer.step()
    return float(grad_norm)


def next_episodes(batches, assembler, count: int, progress: Progress) -> TensorDictBase:
    """The next ``count`` complete episodes, collecting batches (and counting their frames in
    ``progress``) until the assembler holds them."""
    while assembler.num_complete < count:
        batch = next(batches)
        progress.frames += batch.numel()
        assembler.add(batch)
    return assembler.pop(count)


class EpochClock:
    """Where a training run's time goes: the seconds since it started, and this epoch's
    seconds in each timed part: the collection, the update (the gradient steps and the LR
    schedule) and the weight sync to the collector's workers. The recipes log them as
    ``time/elapsed_s``, ``time/collect_s``, ``time/update_s`` and ``time/sync_s``, which
    say whether a faster env or a cheaper update would shorten the run."""

    PARTS = ("collect", "update", "sync")

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.seconds = dict.fromkeys(self.PARTS, 0.0)

    @contextlib.contextmanager
    def timing(self, part: str) -> Iterator[None]:
        """Adds the seconds of the ``with`` block to this epoch's ``part``."""
        begin = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[part] += time.perf_counter() - begin

    def metrics(self) -> dict:
        """The ``time/`` scalars of the epoch that ends; the next epoch's parts start at 0."""
        out = {"time/elapsed_s": time.perf_counter() - self.start,
               **{f"time/{part}_s": seconds for part, seconds in self.seconds.items()}}
        self.seconds = dict.fromkeys(self.PARTS, 0.0)
        return out


def epoch_metrics(cfg: Mapping, epoch: int, progress: Progress, stats: Mapping, episodes,
                  lr: float, times: Mapping) -> dict:
    """The metrics of DSPG's epoch ``epoch`` (0-based): namespaced ``train/`` and ``time/``
    scalars (``times``: ``EpochClock.metrics``) plus the epoch number and the frame count."""
    mask = episodes.get(("collector", "mask"))
    last = mask.sum(-1) - 1
    success = episodes.get(("next", "success"))[torch.arange(len(last)), last].float().mean()
    return {
        "epoch": epoch + 1,
        "frames": progress.frames,
        "train/return": stats["return_mean"],
        "train/success_rate": float(success),
        "train/episode_length": stats["episode_length_mean"],
        "train/loss": stats["loss_objective"],
        "train/grad_norm": stats["grad_norm"],
        "train/lr": lr,
        "train/exploration_std": exploration_std(cfg, epoch),
        **times,
    }


def batch_metrics(epoch: int, progress: Progress, stats: Mapping, ended: Mapping, lr: float,
                  times: Mapping) -> dict:
    """The metrics of a REINFORCE or PPO epoch (one collector batch): the loss ``stats``, and
    the return, success rate and length of the episodes that ``ended`` in the batch
    (``EpisodeTally.add``; NaN when none did), and the ``time/`` scalars ``times``
    (``EpochClock.metrics``)."""
    return {
        "epoch": epoch + 1,
        "frames": progress.frames,
        "train/return": ended["return_mean"],
        "train/success_rate": ended["success_rate"],
        "train/episode_length": ended["length_mean"],
        "train/episodes": ended["episodes"],
        **{f"train/{k}": v for k, v in stats.items()},
        "train/lr": lr,
        **times,
    }


def end_epoch(cfg: Mapping, metrics: dict, *, progress: Progress, epochs: int, logger,
              checkpoints: CheckpointWriter) -> None:
    """What ends every epoch of every run: log the metrics, record the epoch in the progress,
    and checkpoint every ``checkpoint.every`` epochs (the last one is the recipe's final
    checkpoint)."""
    log_metrics(logger, metrics)
    progress.finish_epoch(metrics)
    if progress.epoch % int(cfg["checkpoint"]["every"]) == 0 and progress.epoch < epochs:
        checkpoints.save(progress, metrics)


#: The training env's options an evaluation during training keeps.
EVAL_ENV_OPTIONS = ("dynamics", "gain", "action", "observation", "gain_min", "gain_max", "mix", "base",
                    "residual_scale")


def eval_options(cfg: Mapping, epoch: int) -> dict:
    """The ``evaluation.evaluate`` options of the evaluation after epoch ``epoch``: the
    scenario ``eval.scenario`` with the training env's gain, dynamics, action and observation,
    on starts no other epoch uses."""
    kwargs = env_kwargs(cfg)
    return {"scenario": cfg["eval"]["scenario"], "features": cfg["eval"]["features"],
            "episodes": int(cfg["eval"]["episodes"]), "seed": derive_seed(cfg["seed"], epoch, 1),
            **{k: kwargs[k] for k in EVAL_ENV_OPTIONS}}


def log_metrics(logger: Logger | None, metrics: Mapping) -> None:
    """Log the namespaced scalars of ``metrics`` against the frame count, in one call (one
    W&B history row, one MLflow batch); a write the machine refuses is a ``WriteError`` naming
    the log's folder."""
    if logger is None:
        return
    with naming_writes(Path(str(logger.log_dir)) / str(logger.exp_name)):  # a full disk names the log
        logger.log_metrics({key: value for key, value in metrics.items() if "/" in key}, step=metrics["frames"])
