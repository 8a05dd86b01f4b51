"""The main loop of a learner that trains on the collector's batches, one update per batch
(REINFORCE, PPO), for every seed of its job at once: what ``recipes/reinforce.py`` and
``recipes/ppo.py`` share once they have built their models, optimiser and update step."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .finish import finish
from .progress import ProgressBar
from .session import reading_checkpoint, start_collector, training


def train_on_batches(cfg: Mapping, learner: str, run_dir: Path, *, models, optimizer, scheduler,
                     update) -> list[Path]:
    """The main loop of a learner that trains the seeds of a job on the collector's batches
    (REINFORCE, PPO; ``models``: ``vbc_trl.rl.learners.SeedModels``): resume from
    ``cfg.resume`` if given (a one-seed run's checkpoint or a batched job's folder; in the
    run directories it came from, rewound to it first: ``vbc_trl.runs.rewind``), then one
    epoch per batch: ``update(batch)`` on the batch laid out ``[S, ...]``
    (``vbc_trl.rl.seeds.seed_major``; its loss statistics, ``[S]`` each), the LR schedule's step, the new weights to the workers, each seed's
    metrics (with the episodes that ended in its part of the batch), an evaluation every
    ``eval.every`` epochs, each seed's log and a checkpoint every ``checkpoint.every``, in its
    own run directory (``vbc_trl.runs.seed_runs``). Returns the final checkpoints."""
    from omegaconf import OmegaConf

    from ..evaluation.rollouts import eval_metrics
    from ..rl.continuation import seed_collections
    from ..rl.episodes import EpisodeTally
    from ..rl.seeds import SeedOptimizerState, seed_major
    from ..rl.training import EpochClock, Progress, batch_metrics, end_epoch, eval_options, resume
    from .config import run_iterations
    from .rewind import continue_in_place
    from .seed_runs import job_checkpoints, make_seed_runs, seed_run_dirs

    config = OmegaConf.to_container(cfg, resolve=True)
    S = models.num_seeds
    progresses = [Progress() for _ in range(S)]
    # a one-seed run's checkpoint, or a batched job's folder: its seeds' checkpoints of one epoch
    resumed = job_checkpoints(cfg["resume"]) if cfg["resume"] and Path(cfg["resume"]).is_dir() else \
        [cfg["resume"]] if cfg["resume"] else []
    for k, path in enumerate(resumed):
        with reading_checkpoint():
            progresses[k] = resume(path, models.solo[k].actor, SeedOptimizerState(optimizer, k, S), scheduler,
                                   critic=models.solo[k].critic)
        models.read_solo(k)
        models.rng.capture(k)
    run_dirs = seed_run_dirs(run_dir, config)
    with reading_checkpoint():  # in the run directories the checkpoints came from: rewound to them
        continue_in_place(config["logger"]["backend"], run_dirs, resumed, progresses)
    collector = start_collector(cfg, models.actor, run_dir, progresses[0], run_dirs, models.seeds)
    tallies = [EpisodeTally() for _ in range(S)]
    with reading_checkpoint():  # the generator states each checkpoint restores are those captured above
        collections = seed_collections(collector.collector, tallies, resumed)
    runs = make_seed_runs(config, run_dir, models=models, optimizer=optimizer, scheduler=scheduler,
                          progresses=progresses, collections=collections)
    epochs = run_iterations(cfg)
    metrics: list[dict] = [{} for _ in runs]
    bar = ProgressBar(progresses[0].epoch, epochs, learner)
    clock = EpochClock()
    with training(collector, runs) as loop:
        for epoch in loop.epochs(bar):
            with clock.timing("collect"):
                batch = seed_major(next(collector), S)
            lr = optimizer.param_groups[0]["lr"]
            with clock.timing("update"):
                stats = update(batch)
                scheduler.step()
            with clock.timing("sync"):
                collector.update_policy_weights_()
            times = clock.metrics()
            for k, run in enumerate(runs):
                run.progress.frames += batch[k].numel()
                metrics[k] = batch_metrics(epoch, run.progress, {key: float(v[k]) for key, v in stats.items()},
                                           tallies[k].add(batch[k]), lr, times)
                if cfg["eval"]["every"] and (epoch + 1) % cfg["eval"]["every"] == 0:
                    actor = models.write_solo(k).actor
                    metrics[k].update(eval_metrics(actor, eval_options(run.config, epoch), run.seed))
                end_epoch(cfg, metrics[k], progress=run.progress, epochs=epochs, logger=run.logger,
                          checkpoints=run.checkpoints)
            bar.show(metrics)
        return finish(runs, metrics)
