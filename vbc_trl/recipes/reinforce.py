"""REINFORCE with a learned value baseline (TorchRL's ``ReinforceLoss``) of a policy that
chooses the gain and the Jacobian mix each cycle.

    python recipes/reinforce.py                             # defaults: config/reinforce.yaml
    python recipes/reinforce.py env.scenario=visp_random collector.total_frames=2_000_000 seed=3
    python recipes/reinforce.py seeds=[0,1,2,3,4]           # five seeds in one job, one run directory each
    python recipes/reinforce.py -m seed=0,1,2,3,4           # a seed sweep, one job each

An epoch is one collector batch and one gradient step: the advantage (the discounted return
minus ``V(s)``) weights the log-probabilities, and ``V`` regresses on the return. The seeds of
a job (``seeds=[...]``; ``seed=N``: one) train side by side, each on its own robots with its
own networks (``recipes/ppo.py`` says how). Each run writes
``runs/reinforce_<scenario>_seed<seed>_<time>/`` (a batched job ``.../reinforce_<scenario>_seeds0-4_<time>/seed<k>/``;
a sweep ``runs/reinforce_<scenario>_sweep_<time>/<seeds>_<job>/``): the resolved config, the
CSV log, checkpoints and ``learning_curve.png``.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from vbc_trl.recipes import CONFIG_DIR, training_command


@hydra.main(config_path=CONFIG_DIR, config_name="reinforce", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # heavy imports here, after the config check of run (as TorchRL's recipes do)
    from vbc_trl.rl.learners import make_linear_scheduler, make_reinforce_loss, make_seed_models
    from vbc_trl.rl.seeds import per_seed_mean, seed_gradient_step
    from vbc_trl.rl.training import make_optimizer
    from vbc_trl.runs.batch_training import train_on_batches
    from vbc_trl.runs.config import run_iterations, run_seeds

    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)

    # Models: each seed's networks as its one-seed run builds them, run side by side --------
    models = make_seed_models(cfg, "reinforce", run_seeds(cfg))
    S = models.num_seeds

    # Loss, optimiser, LR schedule -----------------------------------------------------------
    loss_module = make_reinforce_loss(cfg, models.actor, models.critic)
    params = list(models.actor.parameters()) + list(models.critic.parameters())
    optimizer = make_optimizer(cfg, params, lr=cfg.optim.lr)
    scheduler = make_linear_scheduler(cfg, optimizer, run_iterations(cfg))

    def update(batch) -> dict:
        """One gradient step on the whole batch ``[S, ...]``: each seed's policy loss plus
        ``loss.critic_coeff`` times its critic's (``[S]`` each, with the gradient norms)."""
        loss_td = loss_module(batch)
        actor_loss, value_loss = per_seed_mean(loss_td["loss_actor"]), per_seed_mean(loss_td["loss_value"])
        loss = (actor_loss + float(cfg.loss.critic_coeff) * value_loss).sum()
        grad_norm = seed_gradient_step(loss, params, optimizer, cfg.optim.max_grad_norm, S)
        return {"loss_actor": actor_loss.detach(), "loss_value": value_loss.detach(), "grad_norm": grad_norm}

    # Collector, logger, checkpoints and the main loop: one update per collector batch ------
    train_on_batches(cfg, "reinforce", run_dir, models=models, optimizer=optimizer, scheduler=scheduler,
                     update=update)


run = training_command(main, "reinforce")

if __name__ == "__main__":
    run()
