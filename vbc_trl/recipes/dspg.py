"""DSPG training of the Jacobian-mix policy (paper sections 3.2-3.3, 4.2).

    python recipes/dspg.py                                  # defaults: config/dspg.yaml
    python recipes/dspg.py optim.epochs=50 collector.num_workers=1 seed=3
    python recipes/dspg.py resume=runs/<run>/checkpoints/epoch_000100.ckpt

Each run writes ``runs/<scenario>_seed<seed>_<time>/``: the resolved config (``.hydra/``),
the CSV log (``logs/``), checkpoints (``checkpoints/``) and ``learning_curve.png``.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from vbc_trl.recipes import CONFIG_DIR, training_command
from vbc_trl.runs.finish import finish
from vbc_trl.runs.progress import ProgressBar
from vbc_trl.runs.rewind import continue_in_place
from vbc_trl.runs.seed_runs import Run
from vbc_trl.runs.session import reading_checkpoint, start_collector, training


@hydra.main(config_path=CONFIG_DIR, config_name="dspg", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # heavy imports here, after the config check of run (as TorchRL's recipes do)
    import torch

    from vbc_trl.evaluation.rollouts import eval_metrics
    from vbc_trl.rl.actors import set_exploration_std
    from vbc_trl.rl.continuation import continue_collection
    from vbc_trl.rl.episodes import EpisodeAssembler
    from vbc_trl.rl.learners import make_dspg_loss, make_models
    from vbc_trl.rl.training import (
        CheckpointWriter,
        EpochClock,
        end_epoch,
        epoch_metrics,
        eval_options,
        exploration_std,
        gradient_step,
        make_logger,
        make_optimizer,
        make_scheduler,
        next_episodes,
        resume,
    )

    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    torch.manual_seed(cfg.seed)

    # Models, from a throw-away proof env's specs --------------------------------------------
    models = make_models(cfg, "dspg")
    actor = models.actor

    # Loss, optimiser, LR schedule; the progress of the run resumed from, if any -------------
    loss_module = make_dspg_loss(cfg, actor)
    optimizer = make_optimizer(cfg, actor.parameters())
    scheduler = make_scheduler(cfg, optimizer)
    # (resumed in the run directory it came from: its logs and checkpoints rewound to it)
    with reading_checkpoint():
        progress = resume(cfg.resume, actor, optimizer, scheduler)
        continue_in_place(cfg.logger.backend, [run_dir], [cfg.resume] if cfg.resume else [], [progress])
    set_exploration_std(actor, exploration_std(cfg, progress.epoch))

    # Collector and pending episodes: taken up from the checkpoint when it holds them -------
    collector = start_collector(cfg, actor, run_dir, progress)
    assembler = EpisodeAssembler()
    with reading_checkpoint():
        collection = continue_collection(cfg, collector.collector, assembler)

    # Logger and checkpoints -----------------------------------------------------------------
    logger = make_logger(cfg, run_dir)
    checkpoints = CheckpointWriter(
        run_dir / "checkpoints", actor=actor, optimizer=optimizer, scheduler=scheduler,
        config=OmegaConf.to_container(cfg, resolve=True), env=models.meta, **collection,
    )

    run = Run(run_dir, progress, checkpoints, logger, cfg.seed)

    def update(episodes) -> dict:
        loss_td = loss_module(episodes)
        grad_norm = gradient_step(loss_td["loss_objective"], actor.parameters(), optimizer,
                                  cfg.optim.max_grad_norm)
        return {**{k: float(v.detach()) for k, v in loss_td.items()}, "grad_norm": grad_norm}

    # Main loop ------------------------------------------------------------------------------
    epochs = int(cfg.optim.epochs)
    metrics: dict = {}
    bar = ProgressBar(progress.epoch, epochs, "dspg")
    clock = EpochClock()
    with training(collector, [run]) as loop:
        for epoch in loop.epochs(bar):
            with clock.timing("collect"):
                episodes = next_episodes(collector, assembler, int(cfg.collector.episodes_per_epoch), progress)
            lr = optimizer.param_groups[0]["lr"]
            with clock.timing("update"):
                stats = update(episodes)
                scheduler.step()
                set_exploration_std(actor, exploration_std(cfg, epoch + 1))
            with clock.timing("sync"):
                collector.update_policy_weights_()  # after the std: it is a buffer of the policy
            metrics = epoch_metrics(cfg, epoch, progress, stats, episodes, lr, clock.metrics())
            if cfg.eval.every and (epoch + 1) % cfg.eval.every == 0:
                metrics.update(eval_metrics(actor, eval_options(cfg, epoch), cfg.seed))
            end_epoch(cfg, metrics, progress=progress, epochs=epochs, logger=logger, checkpoints=checkpoints)
            bar.show([metrics])

        # Final checkpoint -------------------------------------------------------------------
        finish([run], [metrics])


run = training_command(main, "dspg")

if __name__ == "__main__":
    run()
