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
    # heavy imports here, after the config checks of __main__ (as TorchRL's recipes do)
    import torch
    import tqdm

    from vbc_trl.checkpoint import restore_checkpoint, save_checkpoint
    from vbc_trl.collectors import CollectorWorkerError, RayAddressError, make_collector
    from vbc_trl.episodes import EpisodeAssembler
    from vbc_trl.evaluation import evaluate
    from vbc_trl.loss import DSPGLoss
    from vbc_trl.metrics import summarise
    from vbc_trl.plots import plot_learning_curve
    from vbc_trl.policies import make_dspg_actor, set_exploration_std
    from vbc_trl.training import (
        derive_seed,
        env_factory,
        env_kwargs,
        exploration_std,
        make_logger,
        make_optimizer,
        make_scheduler,
    )

    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    config = OmegaConf.to_container(cfg, resolve=True)
    torch.manual_seed(cfg.seed)

    # Models, from a throw-away proof env's specs --------------------------------------------
    make_env_kwargs = env_kwargs(cfg)
    proof = env_factory(make_env_kwargs, seed=0)()
    try:
        actor = make_dspg_actor(
            proof.observation_spec, proof.action_spec, hidden=tuple(cfg.policy.hidden),
            std=exploration_std(cfg, 0),
        )
        env_meta = {
            "make_env": make_env_kwargs,
            "observation_dim": proof.observation_spec["observation"].shape[-1],
            "action_dim": proof.action_spec.shape[-1],
            "hidden": list(cfg.policy.hidden),
            "std": float(cfg.policy.std),
        }
    finally:
        proof.close()

    # Loss, optimiser, LR schedule -----------------------------------------------------------
    loss_module = DSPGLoss(
        actor, gamma=cfg.loss.gamma, normalize_returns=cfg.loss.normalize_returns,
        baseline=cfg.loss.baseline or None,
    )
    optimizer = make_optimizer(cfg, actor.parameters())
    scheduler = make_scheduler(cfg, optimizer)
    start_epoch, frames = 0, 0
    history: list[dict] = []  # per epoch: return and success rate, for learning_curve.png
    if cfg.resume:
        progress = restore_checkpoint(cfg.resume, actor=actor, optimizer=optimizer, scheduler=scheduler)["progress"]
        start_epoch, frames = int(progress["epoch"]), int(progress["frames"])
        history = list(progress.get("history", []))
        if len(history) != start_epoch:
            print(f"warning: {cfg.resume} holds the learning curve of {len(history)} of its "
                  f"{start_epoch} epochs (older checkpoint); learning_curve.png shows those",
                  file=sys.stderr)
    set_exploration_std(actor, exploration_std(cfg, start_epoch))

    # Collector: worker seeds derive from (seed, epoch), so a resumed run draws new streams ---
    workers = int(cfg.collector.num_workers)
    try:
        collector = make_collector(
            env_factory(make_env_kwargs, seed=0), actor, num_workers=workers,
            frames_per_batch=workers * int(cfg.env.batch_size) * int(cfg.collector.steps_per_batch),
            backend=cfg.collector.backend, ray_address=cfg.collector.ray_address or "",
            cpus_per_worker=float(cfg.collector.cpus_per_worker),
            max_restarts=int(cfg.collector.max_restarts), log_dir=str(run_dir),
        )
    except RayAddressError as err:
        fail(str(err))
    except CollectorWorkerError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(1)
    collector.set_seed(derive_seed(cfg.seed, start_epoch))
    collector.update_policy_weights_()  # the workers start from the trainer's weights
    assembler = EpisodeAssembler()

    # Logger ---------------------------------------------------------------------------------
    logger = make_logger(cfg, run_dir)
    checkpoint_dir = run_dir / "checkpoints"

    def update(episodes) -> dict:
        loss_td = loss_module(episodes)
        optimizer.zero_grad()
        loss_td["loss_objective"].backward()
        if cfg.optim.max_grad_norm:
            grad_norm = torch.nn.utils.clip_grad_norm_(actor.parameters(), float(cfg.optim.max_grad_norm))
        else:
            grad_norm = torch.nn.utils.get_total_norm(
                [p.grad for p in actor.parameters() if p.grad is not None]
            )
        optimizer.step()
        out = {k: float(v.detach()) for k, v in loss_td.items()}
        out["grad_norm"] = float(grad_norm)
        return out

    def checkpoint(epoch: int, metrics: dict) -> Path:
        return save_checkpoint(
            checkpoint_dir / f"epoch_{epoch:06d}.ckpt", actor=actor, optimizer=optimizer,
            scheduler=scheduler, progress={"epoch": epoch, "frames": frames, "history": history},
            config=config,
            env=env_meta, metrics=metrics,
        )

    # Main loop ------------------------------------------------------------------------------
    epochs = int(cfg.optim.epochs)
    batches = iter(collector)
    metrics: dict = {}
    bar = tqdm.tqdm(range(start_epoch, epochs), initial=start_epoch, total=epochs, dynamic_ncols=True)
    start = time.perf_counter()
    try:
        for epoch in bar:
            while assembler.num_complete < cfg.collector.episodes_per_epoch:
                batch = next(batches)
                frames += batch.numel()
                assembler.add(batch)
            episodes = assembler.pop(int(cfg.collector.episodes_per_epoch))
            lr = optimizer.param_groups[0]["lr"]
            stats = update(episodes)
            scheduler.step()
            set_exploration_std(actor, exploration_std(cfg, epoch + 1))
            collector.update_policy_weights_()  # after the std: it is a buffer of the policy
            mask = episodes.get(("collector", "mask"))
            last = mask.sum(-1) - 1
            success = episodes.get(("next", "success"))[torch.arange(len(last)), last].float().mean()
            metrics = {
                "epoch": epoch + 1,
                "frames": frames,
                "train/return": stats["return_mean"],
                "train/success_rate": float(success),
                "train/episode_length": stats["episode_length_mean"],
                "train/loss": stats["loss_objective"],
                "train/grad_norm": stats["grad_norm"],
                "train/lr": lr,
                "train/exploration_std": exploration_std(cfg, epoch),
                "time/elapsed_s": time.perf_counter() - start,
            }
            if cfg.eval.every and (epoch + 1) % cfg.eval.every == 0:
                records = evaluate(
                    {"dspg": actor}, scenario="paper", features=cfg.eval.features,
                    episodes=int(cfg.eval.episodes), seed=derive_seed(cfg.seed, epoch, 1),
                    dynamics=make_env_kwargs["dynamics"], gain=make_env_kwargs["gain"],
                )["dspg"]
                summary = summarise(records, seed=cfg.seed)
                metrics["eval/cycles_mean"] = summary["cycles_mean"]
                metrics["eval/success_rate"] = summary["success_rate"]
            if logger is not None:
                for key, value in metrics.items():
                    if "/" in key:
                        logger.log_scalar(key, value, step=frames)
            history.append({"epoch": epoch + 1, "return": metrics["train/return"],
                            "success_rate": metrics["train/success_rate"]})
            bar.set_postfix(ret=f"{metrics['train/return']:.2f}", success=f"{float(success):.2f}", lr=f"{lr:.3g}")
            if (epoch + 1) % cfg.checkpoint.every == 0 and epoch + 1 < epochs:
                checkpoint(epoch + 1, metrics)

        # Final checkpoint -------------------------------------------------------------------
        final = checkpoint(epochs, metrics)
        if history:
            plot_learning_curve(history, run_dir / "learning_curve.png")
        print(f"final checkpoint: {final}")
    except CollectorWorkerError as err:
        kept = sorted(checkpoint_dir.glob("epoch_*.ckpt"))
        print(f"error: {err}; last checkpoint: {kept[-1] if kept else 'none'}", file=sys.stderr)
        sys.exit(1)
    finally:
        collector.shutdown()


if __name__ == "__main__":
    load_recipe_config(CONFIG_DIR, "dspg", sys.argv[1:])  # bad input: one line, exit 2
    main()
