"""The floor row of ``bench/throughput.py``, ``ppo_update_torch``: PPO's update in plain torch,
sized as ``recipes/ppo.py`` runs it in ``train_ppo_w2`` (the recipe's config with the bench's
``--train-override``s).

What it computes is what any PPO update of those sizes has to: a tanh MLP for the mean of a
Gaussian with a state-independent log-std, a tanh MLP for ``V(s)``, the clipped surrogate with
the advantages normalised per minibatch, the l2 value loss, the gradient-norm clip and Adam,
``loss.ppo_epochs`` passes of ``loss.mini_batch_size``-frame minibatches over one batch of
2 workers x ``env.batch_size`` robots x ``collector.steps_per_batch`` steps. It leaves out
TorchRL, tensordict and the GAE before each pass. So its rate (batch frames per second of
updates) bounds the rate of the recipe's update alone, and through it the training loop's:
``ppo_update_torch/multisync2_batched`` below 0.5 means the loop cannot reach 0.5x the
collector at these sizes, however fast its collection."""

from __future__ import annotations

from itertools import pairwise

from machine import peak_rss_mb
from rows import RowSettings, Timing
from training_rows import TRAINING

#: The recipe and its collector workers this row is sized as.
LEARNER, WORKERS, _ = TRAINING["train_ppo_w2"]


def tanh_mlp(sizes: list[int]):
    """``Linear`` layers of ``sizes[i] -> sizes[i + 1]`` with ``tanh`` between them, as
    TorchRL's ``MLP`` with ``activation_class=nn.Tanh`` builds the recipe's networks."""
    from torch import nn

    layers = []
    for a, b in pairwise(sizes):
        layers += [nn.Linear(a, b), nn.Tanh()]
    return nn.Sequential(*layers[:-1])  # no tanh after the output layer


def clipped_loss(actor, critic, log_std, batch: dict, clip: float, critic_coeff: float):
    """``ClipPPOLoss``'s ``loss_objective + loss_critic`` (l2 critic loss, advantages
    normalised over the minibatch, no entropy term) on ``batch``'s tensors ``observation``,
    ``action``, ``log_prob``, ``advantage`` and ``value_target``, in plain torch."""
    import torch

    dist = torch.distributions.Normal(actor(batch["observation"]), log_std.exp())
    ratio = (dist.log_prob(batch["action"]).sum(-1) - batch["log_prob"]).exp()
    adv = batch["advantage"]
    adv = (adv - adv.mean()) / adv.std().clamp_min(1e-6)
    objective = -torch.min(ratio * adv, ratio.clamp(1 - clip, 1 + clip) * adv).mean()
    value = critic(batch["observation"]).squeeze(-1)
    return objective + critic_coeff * (value - batch["value_target"]).pow(2).mean()


def row_ppo_update_torch(settings: RowSettings, timing: Timing) -> tuple[int, float, float]:
    """Repeated PPO updates of one batch of random data (the cost does not depend on the
    values); each update counts the batch's frames once."""
    import torch

    from vbc_trl.recipes import CONFIG_DIR
    from vbc_trl.rl.learners import make_models
    from vbc_trl.runs.cli import load_recipe_config

    cfg = load_recipe_config(CONFIG_DIR, LEARNER, list(settings.train_overrides))
    meta = make_models(cfg, LEARNER).meta  # the observation and action sizes of the recipe's env
    obs_dim, act_dim = int(meta["observation_dim"]), int(meta["action_dim"])
    frames = WORKERS * int(cfg.env.batch_size) * int(cfg.collector.steps_per_batch)
    passes, minibatch = int(cfg.loss.ppo_epochs), int(cfg.loss.mini_batch_size)
    clip, critic_coeff = float(cfg.loss.clip_epsilon), float(cfg.loss.critic_coeff)
    max_grad_norm = float(cfg.optim.max_grad_norm or 0.0)

    torch.manual_seed(0)
    actor = tanh_mlp([obs_dim, *cfg.policy.hidden, act_dim])
    critic = tanh_mlp([obs_dim, *cfg.critic.hidden, 1])
    log_std = torch.nn.Parameter(torch.zeros(act_dim))
    params = [*actor.parameters(), *critic.parameters(), log_std]
    optimizer = torch.optim.Adam(params, lr=float(cfg.optim.lr))
    batch = {"observation": torch.randn(frames, obs_dim), "action": torch.randn(frames, act_dim),
             **{key: torch.randn(frames) for key in ("log_prob", "advantage", "value_target")}}

    def update() -> int:
        for _ in range(passes):
            for index in torch.randperm(frames).split(minibatch):
                loss = clipped_loss(actor, critic, log_std, {k: v[index] for k, v in batch.items()},
                                    clip, critic_coeff)
                optimizer.zero_grad()
                loss.backward()
                if max_grad_norm:
                    torch.nn.utils.clip_grad_norm_(params, max_grad_norm)
                optimizer.step()
        return frames

    n, elapsed = timing.loop(update, settings.seconds)
    return n, elapsed, peak_rss_mb()


ROWS = {"ppo_update_torch": row_ppo_update_torch}
