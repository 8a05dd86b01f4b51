"""PPO training (TorchRL's ``ClipPPOLoss`` with GAE) of a policy that chooses the gain and the
Jacobian mix each cycle.

    python recipes/ppo.py                                   # defaults: config/ppo.yaml
    python recipes/ppo.py env.scenario=visp_random collector.total_frames=2_000_000 seed=3
    python recipes/ppo.py -m seed=0,1,2,3,4                 # a seed sweep, one run directory each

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

    from vbc_trl.config import run_iterations
    from vbc_trl.rl.learners import make_linear_scheduler, make_models, make_ppo_loss
    from vbc_trl.rl.training import gradient_step, make_optimizer
    from vbc_trl.session import train_on_batches

    run_dir = Path(hydra.core.hydra_config.HydraConfig.get().runtime.output_dir)
    torch.manual_seed(cfg.seed)

    # Models, from a throw-away proof env's specs --------------------------------------------
    models = make_models(cfg, "ppo")
    actor, critic = models.actor, models.critic

    # Loss and advantage module, optimiser, LR schedule --------------------------------------
    loss_module, advantage = make_ppo_loss(cfg, actor, critic)
    params = list(actor.parameters()) + list(critic.parameters())
    optimizer = make_optimizer(cfg, params, lr=cfg.optim.lr)
    scheduler = make_linear_scheduler(cfg, optimizer, run_iterations(cfg))
    keys = ("loss_objective", "loss_critic", "loss_entropy", "clip_fraction", "kl_approx")
    # the entries the loss reads; only these are shuffled into minibatches
    tensor_keys = loss_module.tensor_keys
    loss_inputs = list(dict.fromkeys([*actor.in_keys, *critic.in_keys, tensor_keys.action,
                                      tensor_keys.sample_log_prob, tensor_keys.advantage,
                                      tensor_keys.value_target]))

    def update(batch) -> dict:
        """``loss.ppo_epochs`` passes of minibatches over the batch, GAE recomputed before each
        pass; the means of the losses and diagnostics over the gradient steps."""
        totals = dict.fromkeys((*keys, "grad_norm"), 0.0)
        steps = 0
        for _ in range(int(cfg.loss.ppo_epochs)):
            with torch.no_grad():
                flat = advantage(batch).select(*loss_inputs).reshape(-1)
            for index in torch.randperm(flat.numel()).split(int(cfg.loss.mini_batch_size)):
                loss_td = loss_module(flat[index])
                loss = loss_td["loss_objective"] + loss_td["loss_critic"] + loss_td["loss_entropy"]
                totals["grad_norm"] += gradient_step(loss, params, optimizer, cfg.optim.max_grad_norm)
                for key in keys:
                    totals[key] += float(loss_td[key].detach())
                steps += 1
        return {key: value / steps for key, value in totals.items()}

    # Collector, logger, checkpoints and the main loop: one update per collector batch ------
    train_on_batches(cfg, "ppo", run_dir, models=models, optimizer=optimizer, scheduler=scheduler,
                     update=update)


run = training_command(main, "ppo")

if __name__ == "__main__":
    run()
