"""REINFORCE with a learned value baseline (TorchRL's ``ReinforceLoss``) of a policy that
chooses the gain and the Jacobian mix each cycle.

    python recipes/reinforce.py                             # defaults: config/reinforce.yaml
    python recipes/reinforce.py env.scenario=visp_random collector.total_frames=2_000_000 seed=3
    python recipes/reinforce.py -m seed=0,1,2,3,4           # a seed sweep, one run directory each

An epoch is one collector batch and one gradient step: the advantage (the discounted return
minus ``V(s)``) weights the log-probabilities, and ``V`` regresses on the return. Each run
writes ``runs/reinforce_<scenario>_seed<seed>_<time>/`` (a sweep
``runs/reinforce_<scenario>_sweep_<time>/seed<seed>_<job>/``): the resolved config, the CSV
log, checkpoints and ``learning_curve.png``.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from vbc_trl.recipes import CONFIG_DIR, training_command


@hydra.main(config_path=CONFIG_DIR, config_name="reinforce", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # heavy imports here, after the config check of run (as TorchRL's recipes do)
    import torch

    from vbc_trl.config import run_iterations
    from vbc_trl.rl.learners import make_linear_scheduler, make_models, make_reinforce_loss
    from vbc_trl.rl.training import gradient_step, make_optimizer
    from vbc_trl.session import train_on_batches

    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    torch.manual_seed(cfg.seed)

    # Models, from a throw-away proof env's specs --------------------------------------------
    models = make_models(cfg, "reinforce")

    # Loss, optimiser, LR schedule -----------------------------------------------------------
    loss_module = make_reinforce_loss(cfg, models.actor, models.critic)
    params = list(models.actor.parameters()) + list(models.critic.parameters())
    optimizer = make_optimizer(cfg, params, lr=cfg.optim.lr)
    scheduler = make_linear_scheduler(cfg, optimizer, run_iterations(cfg))

    def update(batch) -> dict:
        """One gradient step on the whole batch: the policy's loss plus ``loss.critic_coeff``
        times the critic's."""
        loss_td = loss_module(batch)
        loss = loss_td["loss_actor"] + float(cfg.loss.critic_coeff) * loss_td["loss_value"]
        grad_norm = gradient_step(loss, params, optimizer, cfg.optim.max_grad_norm)
        return {"loss_actor": float(loss_td["loss_actor"].detach()),
                "loss_value": float(loss_td["loss_value"].detach()), "grad_norm": grad_norm}

    # Collector, logger, checkpoints and the main loop: one update per collector batch ------
    train_on_batches(cfg, "reinforce", run_dir, models=models, optimizer=optimizer, scheduler=scheduler,
                     update=update)


run = training_command(main, "reinforce")

if __name__ == "__main__":
    run()
