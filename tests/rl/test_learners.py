"""The learners' models and losses: the actor and critic each learner gets, REINFORCE's
advantage and PPO's GAE against their definitions written out by hand, PPO's ratio at the
collecting policy, PPO's diagnostics per seed against TorchRL's loss on each seed's rows
alone, and the linear LR decay."""

import numpy as np
import pytest
import torch
from factories import recipe_config, with_overrides
from tensordict import TensorDict
from torchrl.objectives import ClipPPOLoss

from vbc_trl.rl.learners import (
    Models,
    make_linear_scheduler,
    make_models,
    make_ppo_loss,
    make_reinforce_loss,
)

GAMMA = 0.9
#: Two robots, six steps: robot 0 terminates at step 2 and runs on; robot 1 is truncated at
#: step 3 (done, not terminated) and is cut by the batch's end at step 5.
TERMINATED = torch.tensor([[0, 0, 1, 0, 0, 0], [0, 0, 0, 0, 0, 0]], dtype=torch.bool)
TRUNCATED = torch.tensor([[0, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0]], dtype=torch.bool)


@pytest.fixture(scope="module", params=["ppo", "reinforce"])
def value_learner(request) -> tuple[str, dict, Models]:
    cfg = with_overrides(recipe_config(request.param), **{"loss.gamma": GAMMA})
    return request.param, cfg, make_models(cfg, request.param)


def _batch(models: Models, seed: int = 0) -> TensorDict:
    """A ``[2, 6]`` batch as a collector writes it, the actions drawn by the actor."""
    g = torch.Generator().manual_seed(seed)
    dim = models.meta["observation_dim"]
    obs = torch.randn(2, 6, dim, generator=g)
    next_obs = torch.randn(2, 6, dim, generator=g)
    td = TensorDict({
        "observation": obs, "exploration": torch.randn(2, 6, models.meta["action_dim"], generator=g),
        "next": {"observation": next_obs, "reward": torch.randn(2, 6, 1, generator=g),
                 "terminated": TERMINATED[..., None], "truncated": TRUNCATED[..., None],
                 "done": (TERMINATED | TRUNCATED)[..., None]},
        "done": torch.zeros(2, 6, 1, dtype=torch.bool), "terminated": torch.zeros(2, 6, 1, dtype=torch.bool),
    }, batch_size=[2, 6])
    with torch.no_grad():
        models.actor(td)
    return td


def _by_definition(td: TensorDict, critic, lam: float) -> np.ndarray:
    """``A_t = sum_{k=t}^{e} (gamma lam)^(k-t) delta_k`` up to the end ``e`` of ``t``'s episode
    in the batch, ``delta_k = r_k + gamma V(s'_k) (1 - terminated_k) - V(s_k)``."""
    with torch.no_grad():
        v = critic(td.select("observation").clone())["state_value"][..., 0].numpy()
        v_next = critic(TensorDict(observation=td["next", "observation"], batch_size=td.batch_size))[
            "state_value"][..., 0].numpy()
    r = td["next", "reward"][..., 0].numpy()
    term = td["next", "terminated"][..., 0].numpy()
    done = td["next", "done"][..., 0].numpy()
    delta = r + GAMMA * v_next * (1 - term) - v
    out = np.zeros_like(r)
    for b in range(r.shape[0]):
        for t in range(r.shape[1]):
            end = next((k for k in range(t, r.shape[1]) if done[b, k]), r.shape[1] - 1)
            out[b, t] = sum((GAMMA * lam) ** (k - t) * delta[b, k] for k in range(t, end + 1))
    return out


def test_each_learner_gets_its_actor_and_critic():
    for learner, actor_kind, has_critic in (("dspg", "dspg", False), ("reinforce", "gaussian", True),
                                            ("ppo", "gaussian", True)):
        models = make_models(recipe_config(learner), learner)
        assert models.meta["learner"] == learner and models.meta["actor"] == actor_kind
        assert (models.critic is not None) == has_critic


def test_ppo_and_reinforce_choose_the_gain_and_the_mix_from_the_full_observation(value_learner):
    learner, cfg, models = value_learner
    assert cfg["env"]["action"] == "mix_gain" and cfg["env"]["observation"] == "full"
    assert models.meta["observation_dim"] == 10 and models.meta["action_dim"] == 2
    td = _batch(models)
    assert td["action"].shape == (2, 6, 2) and td["action_log_prob"].shape == (2, 6)
    names = [n for n, _ in models.actor.named_parameters()]
    assert any("state_independent_scale" in n for n in names)  # the std is learned


def test_advantages_follow_their_definition(value_learner):
    """REINFORCE (lambda = 1: the discounted return to the episode's end, bootstrapped where
    the batch cuts it or where it was truncated, minus V) and PPO's GAE (lambda = 0.95)."""
    learner, cfg, models = value_learner
    td = _batch(models)
    if learner == "ppo":
        _, advantage = make_ppo_loss(cfg, models.actor, models.critic)
        with torch.no_grad():
            got = advantage(td.clone())["advantage"][..., 0].numpy()
    else:
        loss = make_reinforce_loss(cfg, models.actor, models.critic)
        with torch.no_grad():
            got = loss.value_estimator(td.clone())["advantage"][..., 0].numpy()
    lam = cfg["loss"]["gae_lambda"]
    np.testing.assert_allclose(got, _by_definition(td, models.critic, lam), rtol=1e-5, atol=1e-6)


def test_ppo_ratio_is_one_at_the_collecting_policy():
    """Before any step the policy is the one that collected: nothing is clipped and the
    surrogate is minus the mean normalised advantage, zero; the losses are kept per frame
    (``[1, 12]``: one seed's minibatch)."""
    cfg = with_overrides(recipe_config("ppo"), **{"loss.gamma": GAMMA})
    models = make_models(cfg, "ppo")
    loss, advantage = make_ppo_loss(cfg, models.actor, models.critic)
    td = _batch(models)
    with torch.no_grad():
        out = loss(advantage(td).reshape(1, -1))
    assert out["loss_objective"].shape == out["loss_critic"].shape == (1, 12)
    assert float(out["clip_fraction"]) == 0.0
    assert abs(float(out["loss_objective"].mean())) < 1e-5
    assert (out["loss_critic"] > 0).all()


def test_ppo_diagnostics_are_each_seeds_own():
    """A minibatch ``[2, 6]`` of two seeds' rows, collected by a policy the current one has
    moved away from (log-probabilities shifted by up to 0.5, about a third of the ratios
    clipped): seed ``k``'s ``clip_fraction`` and ``kl_approx`` are what TorchRL's
    ``ClipPPOLoss`` gives on seed ``k``'s six rows alone, and the two seeds' differ."""
    cfg = with_overrides(recipe_config("ppo"), **{"loss.gamma": GAMMA})
    models = make_models(cfg, "ppo")
    loss, advantage = make_ppo_loss(cfg, models.actor, models.critic)
    td = _batch(models, seed=5)
    with torch.no_grad():
        td = advantage(td)
    shift = torch.tensor([[0.5, -0.4, 0.3, 0.0, 0.1, -0.1], [0.05, 0.0, -0.5, 0.02, 0.0, 0.0]])
    td["action_log_prob"] = td["action_log_prob"] + shift
    alone = ClipPPOLoss(models.actor, models.critic, clip_epsilon=float(cfg["loss"]["clip_epsilon"]),
                        loss_critic_type="l2", normalize_advantage=True)
    with torch.no_grad():
        out = loss(td)
        expected = [alone(td[k:k + 1]) for k in range(2)]
    for key in ("clip_fraction", "kl_approx"):
        assert out[key].shape == (2,)
        for k in range(2):
            torch.testing.assert_close(out[key][k], expected[k][key])
    assert float(out["clip_fraction"][0]) != float(out["clip_fraction"][1])
    assert float(out["kl_approx"][0]) != float(out["kl_approx"][1])


def test_reinforce_gradient_moves_the_mean_along_the_advantage():
    """One step of the policy loss alone raises the log-probability of the actions with a
    positive advantage."""
    cfg = with_overrides(recipe_config("reinforce"), **{"loss.gamma": GAMMA})
    models = make_models(cfg, "reinforce")
    loss = make_reinforce_loss(cfg, models.actor, models.critic)
    td = _batch(models, seed=3)
    with torch.no_grad():
        adv = loss.value_estimator(td.clone())["advantage"][..., 0]
    before = models.actor.get_dist(td.select("observation")).log_prob(td["action"]).detach()
    opt = torch.optim.SGD(models.actor.parameters(), lr=1e-2)
    opt.zero_grad()
    loss(td.clone())["loss_actor"].mean().backward()
    opt.step()
    after = models.actor.get_dist(td.select("observation")).log_prob(td["action"]).detach()
    assert float(((after - before) * adv).sum()) > 0


def test_linear_lr_decay_and_constant_lr():
    param = torch.nn.Parameter(torch.zeros(1))
    for anneal, expected in ((True, [1.0, 0.75, 0.5, 0.25, 0.0]), (False, [1.0] * 5)):
        cfg = with_overrides(recipe_config("ppo"), **{"optim.anneal_lr": anneal})
        optimizer = torch.optim.SGD([param], lr=2.0)
        scheduler = make_linear_scheduler(cfg, optimizer, 4)
        got = []
        for _ in range(5):
            got.append(optimizer.param_groups[0]["lr"] / 2.0)
            optimizer.step()
            scheduler.step()
        np.testing.assert_allclose(got, expected)
