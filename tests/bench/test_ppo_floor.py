"""The bench's PPO update floor (``bench/ppo_floor.py``) computes what the recipe's update
computes: on the recipe's own networks, their weights copied into the floor's plain-torch
layers, and one minibatch, its loss and its gradients are ``ClipPPOLoss``'s."""

import sys
from pathlib import Path

import torch
from tensordict import TensorDict

from vbc_trl.recipes import CONFIG_DIR
from vbc_trl.rl.learners import make_models, make_ppo_loss
from vbc_trl.runs.cli import load_recipe_config

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import ppo_floor  # noqa: E402  (the bench's modules import each other as top-level modules)


def test_floor_loss_and_gradients_are_clip_ppo_loss():
    cfg = load_recipe_config(CONFIG_DIR, ppo_floor.LEARNER, ["env.features=analytic"])
    torch.manual_seed(3)
    models = make_models(cfg, ppo_floor.LEARNER)
    module, _ = make_ppo_loss(cfg, models.actor, models.critic)
    obs_dim, act_dim = models.meta["observation_dim"], models.meta["action_dim"]
    mlp, scale = models.actor.module[0].module  # the mean's tanh MLP, the log-std's module
    with torch.no_grad():  # a std other than the start's, so that exp(log_std) is exercised
        scale.state_independent_scale.fill_(-0.7)

    actor = ppo_floor.tanh_mlp([obs_dim, *cfg.policy.hidden, act_dim])
    critic = ppo_floor.tanh_mlp([obs_dim, *cfg.critic.hidden, 1])
    actor.load_state_dict(mlp.state_dict())
    critic.load_state_dict(models.critic.module.state_dict())
    log_std = torch.nn.Parameter(scale.state_independent_scale.detach().clone())

    n = 512
    batch = {"observation": torch.randn(n, obs_dim), "action": torch.randn(n, act_dim),
             # old log-probs near the new ones, so that some ratios are clipped and some not
             "log_prob": torch.randn(n) * 0.3 - 1.5, "advantage": torch.randn(n) * 2 + 0.5,
             "value_target": torch.randn(n)}
    keys = module.tensor_keys
    td = TensorDict({"observation": batch["observation"], keys.action: batch["action"],
                     keys.sample_log_prob: batch["log_prob"], keys.advantage: batch["advantage"][:, None],
                     keys.value_target: batch["value_target"][:, None]}, batch_size=[n]).reshape(1, n)

    out = module(td)  # a one-seed job's minibatch ([1, n]) and its per-frame losses, as the recipe takes them
    theirs = out["loss_objective"].mean() + out["loss_critic"].mean() + out["loss_entropy"].mean()
    assert 0.05 < float(out["clip_fraction"]) < 0.95  # both branches of the clip are taken
    clip, coeff = float(cfg.loss.clip_epsilon), float(cfg.loss.critic_coeff)
    ours = ppo_floor.clipped_loss(actor, critic, log_std, batch, clip, coeff)
    torch.testing.assert_close(ours, theirs.reshape(()), rtol=1e-5, atol=1e-6)

    theirs.backward()
    ours.backward()
    pairs = [*zip(actor.parameters(), mlp.parameters(), strict=True),
             *zip(critic.parameters(), models.critic.module.parameters(), strict=True),
             (log_std, scale.state_independent_scale)]
    for mine, reference in pairs:
        torch.testing.assert_close(mine.grad, reference.grad, rtol=1e-4, atol=1e-6)
