"""DSPG training of the Jacobian-mix policy (paper sections 3.2-3.3, 4.2).

    python recipes/dspg.py                                  # defaults: recipes/config/dspg.yaml
    python recipes/dspg.py optim.epochs=50 collector.num_workers=1 seed=3
    python recipes/dspg.py resume=runs/<run>/checkpoints/epoch_000100.ckpt

Each run writes ``runs/<scenario>_seed<seed>_<time>/``: the resolved config (``.hydra/``),
the CSV log (``logs/``), checkpoints (``checkpoints/``) and ``learning_curve.png``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from vbc_trl.cli import fail, load_recipe_config

CONFIG_DIR = str(Path(__file__).resolve().parent / "config")


@hydra.main(config_path=CONFIG_DIR, config_name="dspg", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # heavy imports here, after the config check of __main__ (as TorchRL's recipes do)
    import torch
    import tqdm

    from vbc_trl.evaluation.metrics import summarise
    from vbc_trl.evaluation.plots import plot_learning_curve
    from vbc_trl.evaluation.rollouts import evaluate
    from vbc_trl.rl.actors import set_exploration_std
    from vbc_trl.rl.episodes import EpisodeAssembler
    from vbc_trl.rl.errors import CollectorWorkerError, RayAddressError
    from vbc_trl.rl.training import (
        CheckpointWriter,
        derive_seed,
        epoch_metrics,
        eval_options,
        exploration_std,
        log_metrics,
        make_actor,
        make_logger,
        make_loss,
        make_optimizer,
        make_scheduler,
        make_training_collector,
        next_episodes,
        resume,
    )

    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    torch.manual_seed(cfg.seed)

    # Models, from a throw-away proof env's specs --------------------------------------------
    actor, env_meta = make_actor(cfg)

    # Loss, optimiser, LR schedule; the progress of the run resumed from, if any -------------
    loss_module = make_loss(cfg, actor)
    optimizer = make_optimizer(cfg, actor.parameters())
    scheduler = make_scheduler(cfg, optimizer)
    progress = resume(cfg, actor, optimizer, scheduler)
    set_exploration_std(actor, exploration_std(cfg, progress.epoch))

    # Collector: worker seeds derive from (seed, epoch), so a resumed run draws new streams ---
    try:
        collector = make_training_collector(cfg, actor, run_dir)
    except RayAddressError as err:
        fail(str(err))
    except CollectorWorkerError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    collector.set_seed(derive_seed(cfg.seed, progress.epoch))
    collector.update_policy_weights_()  # the workers start from the trainer's weights
    assembler = EpisodeAssembler()

    # Logger and checkpoints -----------------------------------------------------------------
    logger = make_logger(cfg, run_dir)
    checkpoints = CheckpointWriter(
        run_dir / "checkpoints", actor=actor, optimizer=optimizer, scheduler=scheduler,
        config=OmegaConf.to_container(cfg, resolve=True), env=env_meta,
    )

    def update(episodes) -> dict:
        loss_td = loss_module(episodes)
        optimizer.zero_grad()
        loss_td["loss_objective"].backward()
        params = list(actor.parameters())
        if cfg.optim.max_grad_norm:
            grad_norm = torch.nn.utils.clip_grad_norm_(params, float(cfg.optim.max_grad_norm))
        else:
            grad_norm = torch.nn.utils.get_total_norm([p.grad for p in params if p.grad is not None])
        optimizer.step()
        return {**{k: float(v.detach()) for k, v in loss_td.items()}, "grad_norm": float(grad_norm)}

    # Main loop ------------------------------------------------------------------------------
    epochs = int(cfg.optim.epochs)
    batches = iter(collector)
    metrics: dict = {}
    bar = tqdm.tqdm(range(progress.epoch, epochs), initial=progress.epoch, total=epochs,
                    dynamic_ncols=True)
    start = time.perf_counter()
    try:
        for epoch in bar:
            episodes = next_episodes(batches, assembler, int(cfg.collector.episodes_per_epoch), progress)
            lr = optimizer.param_groups[0]["lr"]
            stats = update(episodes)
            scheduler.step()
            set_exploration_std(actor, exploration_std(cfg, epoch + 1))
            collector.update_policy_weights_()  # after the std: it is a buffer of the policy
            metrics = epoch_metrics(cfg, epoch, progress, stats, episodes, lr,
                                    time.perf_counter() - start)
            if cfg.eval.every and (epoch + 1) % cfg.eval.every == 0:
                summary = summarise(evaluate({"dspg": actor}, **eval_options(cfg, epoch))["dspg"],
                                    seed=cfg.seed)
                metrics["eval/cycles_mean"] = summary["cycles_mean"]
                metrics["eval/success_rate"] = summary["success_rate"]
            log_metrics(logger, metrics)
            progress.finish_epoch(metrics)
            bar.set_postfix(ret=f"{metrics['train/return']:.2f}",
                            success=f"{metrics['train/success_rate']:.2f}", lr=f"{lr:.3g}")
            if progress.epoch % cfg.checkpoint.every == 0 and progress.epoch < epochs:
                checkpoints.save(progress, metrics)

        # Final checkpoint -------------------------------------------------------------------
        final = checkpoints.save(progress, metrics)
        if progress.history:
            plot_learning_curve(progress.history, run_dir / "learning_curve.png")
        print(f"final checkpoint: {final}")
    except CollectorWorkerError as err:
        print(f"error: {err}; last checkpoint: {checkpoints.last() or 'none'}", file=sys.stderr)
        sys.exit(1)
    finally:
        collector.shutdown()


if __name__ == "__main__":
    load_recipe_config(CONFIG_DIR, "dspg", sys.argv[1:])  # bad input: one line, exit 2
    main()
