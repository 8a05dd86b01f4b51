"""PPO training (TorchRL's ``ClipPPOLoss`` with GAE) of a policy that chooses the gain and the
Jacobian mix each cycle.

    python recipes/ppo.py                                   # defaults: config/ppo.yaml
    python recipes/ppo.py env.scenario=visp_random collector.total_frames=2_000_000 seed=3
    python recipes/ppo.py seeds=[0,1,2,3,4]                 # five seeds in one job, one run directory each
    python recipes/ppo.py -m seed=0,1,2,3,4                 # a seed sweep, one job each

An epoch is one collector batch: GAE over it, then ``loss.ppo_epochs`` passes of minibatches
of ``loss.mini_batch_size`` frames. Each run writes ``runs/ppo_<scenario>_seed<seed>_<time>/``
(a sweep ``runs/ppo_<scenario>_sweep_<time>/seed<seed>_<job>/``): the resolved config, the
CSV log, checkpoints and ``learning_curve.png``.
"""

from __future__ import annotations

from pathlib import Path

import hydra
from omegaconf import DictConfig

from vbc_trl.recipes import CONFIG_DIR, training_command


@hydra.main(config_path=CONFIG_DIR, config_name="ppo", version_base="1.3")
def main(cfg: DictConfig) -> None:
    # heavy imports here, after the config check of run (as TorchRL's recipes do)
    import torch

    from vbc_trl.rl.learners import make_linear_scheduler, make_ppo_loss, make_seed_models
    from vbc_trl.rl.seeds import per_seed_mean, seed_gradient_step
    from vbc_trl.rl.training import make_optimizer
    from vbc_trl.runs.batch_training import train_on_batches
    from vbc_trl.runs.config import run_iterations, run_seeds

    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)

    # Models: each seed's networks as its one-seed run builds them, run side by side --------
    models = make_seed_models(cfg, "ppo", run_seeds(cfg))
    actor, critic, S = models.actor, models.critic, models.num_seeds

    # Loss and advantage module, optimiser, LR schedule --------------------------------------
    loss_module, advantage = make_ppo_loss(cfg, actor, critic)
    params = list(actor.parameters()) + list(critic.parameters())
    optimizer = make_optimizer(cfg, params, lr=cfg.optim.lr)
    scheduler = make_linear_scheduler(cfg, optimizer, run_iterations(cfg))
    losses = ("loss_objective", "loss_critic", "loss_entropy")
    diagnostics = ("clip_fraction", "kl_approx")
    # the entries the loss reads; only these are shuffled into minibatches
    tensor_keys = loss_module.tensor_keys
    loss_inputs = list(dict.fromkeys([*actor.in_keys, *critic.in_keys, tensor_keys.action,
                                      tensor_keys.sample_log_prob, tensor_keys.advantage,
                                      tensor_keys.value_target]))
    rows = torch.arange(S).unsqueeze(-1)

    def update(batch) -> dict:
        """``loss.ppo_epochs`` passes of minibatches over the batch ``[S, ...]``, GAE
        recomputed before each pass, each seed's frames shuffled by its own generator; the
        means of each seed's losses, gradient norms and the diagnostics over the gradient
        steps (``[S]`` each)."""
        totals = {key: torch.zeros(S) for key in (*losses, *diagnostics, "grad_norm")}
        steps = 0
        for _ in range(int(cfg.loss.ppo_epochs)):
            with torch.no_grad():
                flat = advantage(batch).select(*loss_inputs).reshape(S, -1)
            for index in models.rng.permutations(flat.shape[1]).split(int(cfg.loss.mini_batch_size), dim=1):
                loss_td = loss_module(flat[rows, index])
                per_seed = {key: per_seed_mean(loss_td[key]) for key in losses}
                totals["grad_norm"] += seed_gradient_step(sum(per_seed.values()).sum(), params, optimizer,
                                                          cfg.optim.max_grad_norm, S)
                for key in losses:
                    totals[key] += per_seed[key].detach()
                for key in diagnostics:
                    totals[key] += loss_td[key]
                steps += 1
        return {key: value / steps for key, value in totals.items()}

    # Collector, logger, checkpoints and the main loop: one update per collector batch ------
    train_on_batches(cfg, "ppo", run_dir, models=models, optimizer=optimizer, scheduler=scheduler,
                     update=update)


run = training_command(main, "ppo")

if __name__ == "__main__":
    run()
