import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Composite, Unbounded

from vbc_trl.rl.actors import make_dspg_actor
from vbc_trl.rl.loss import DSPGLoss, reward_to_go

GAMMA = 0.9


def _reference_reward_to_go(reward, done, mask, gamma):
    """Hand double loop over ``[N, T]`` python lists."""
    out = []
    for r_row, d_row, m_row in zip(reward, done, mask, strict=True):
        row = []
        for t in range(len(r_row)):
            g = 0.0
            if m_row[t]:
                for t2 in range(t, len(r_row)):
                    if not m_row[t2]:
                        break
                    g += gamma ** (t2 - t) * r_row[t2]
                    if d_row[t2]:
                        break
            row.append(g)
        out.append(row)
    return torch.tensor(out, dtype=torch.float64)


def _episodes_batch():
    """Rows: two done episodes then a cut one; a done episode then padding; a cut one then padding."""
    torch.manual_seed(0)
    n, t = 3, 9
    reward = torch.randn(n, t, dtype=torch.float64)
    done = torch.rand(n, t) < 0.5  # random flags everywhere; the valid ones are set below
    mask = torch.ones(n, t, dtype=torch.bool)
    done[0] = False
    done[0, [2, 5]] = True  # row 0: episodes 0-2, 3-5, then 6-8 cut (not done at the end)
    done[1, :4] = torch.tensor([False, False, False, True])
    mask[1, 4:] = False  # row 1: episode 0-3, then padding with garbage rewards and dones
    done[2, :6] = False
    mask[2, 6:] = False  # row 2: cut trajectory 0-5, then padding
    return reward, done, mask


def test_reward_to_go_matches_double_loop():
    reward, done, mask = _episodes_batch()
    expected = _reference_reward_to_go(reward.tolist(), done.tolist(), mask.tolist(), GAMMA)
    got = reward_to_go(reward, done, GAMMA, mask)
    torch.testing.assert_close(got, expected)
    assert got[0, 2] == reward[0, 2]  # G_t = r_t on the last step of an episode
    assert (got[~mask] == 0).all()


def test_reward_to_go_shapes():
    reward, done, mask = _episodes_batch()
    expected = reward_to_go(reward, done, GAMMA, mask)
    # trailing feature dim, with the mask as [N, T] or [N, T, 1]
    got = reward_to_go(reward[..., None], done[..., None], GAMMA, mask)
    torch.testing.assert_close(got, expected[..., None])
    got = reward_to_go(reward[..., None], done[..., None], GAMMA, mask[..., None])
    torch.testing.assert_close(got, expected[..., None])
    # extra leading batch dims
    stacked = reward_to_go(
        reward.expand(2, -1, -1), done.expand(2, -1, -1), GAMMA, mask.expand(2, -1, -1)
    )
    torch.testing.assert_close(stacked, expected.expand(2, -1, -1))
    # no mask: everything valid
    full = _reference_reward_to_go(reward.tolist(), done.tolist(), [[True] * 9] * 3, GAMMA)
    torch.testing.assert_close(reward_to_go(reward, done, GAMMA), full)


def test_reward_to_go_rejects_bad_input():
    reward, done, mask = _episodes_batch()
    with pytest.raises(ValueError, match="gamma"):
        reward_to_go(reward, done, 1.5)
    with pytest.raises(ValueError, match="done"):
        reward_to_go(reward, done[..., None], GAMMA)
    with pytest.raises(ValueError, match="mask"):
        reward_to_go(reward, done, GAMMA, mask[:, :-1])


def _trajectories(lengths, *, done_at_end=True, seed=0):
    """``[N, T_max]`` padded trajectories as ``split_trajectories`` lays them out."""
    torch.manual_seed(seed)
    n, t = len(lengths), max(lengths)
    mask = torch.arange(t) < torch.tensor(lengths)[:, None]
    done = torch.zeros(n, t, 1, dtype=torch.bool)
    if done_at_end:
        done[torch.arange(n), torch.tensor(lengths) - 1] = True
    return TensorDict(
        {
            "observation": torch.randn(n, t, 4),
            "action": torch.randn(n, t, 1),
            ("next", "reward"): torch.randn(n, t, 1),
            ("next", "done"): done,
            ("next", "terminated"): done.clone(),
            ("collector", "mask"): mask,
        },
        batch_size=[n, t],
    )


def _actor(hidden=(20, 40), std=0.7):
    return make_dspg_actor(
        Composite(observation=Unbounded(4)), Unbounded(1), hidden=hidden, std=std
    )


def _hand_returns(td):
    mask = td["collector", "mask"]
    reward = td["next", "reward"].squeeze(-1)
    done = td["next", "done"].squeeze(-1)
    return _reference_reward_to_go(reward.tolist(), done.tolist(), mask.tolist(), GAMMA).float()


def test_loss_value_and_gradient_match_closed_form_for_a_linear_gaussian():
    sigma = 0.7
    actor = _actor(hidden=(), std=sigma)  # loc = W obs + b
    (linear,) = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)]
    td = _trajectories([5, 3, 4])
    out = DSPGLoss(actor, gamma=GAMMA)(td)
    out["loss_objective"].backward()

    n = td.shape[0]
    mask = td["collector", "mask"]
    obs, action = td["observation"], td["action"].squeeze(-1)
    g = _hand_returns(td)
    with torch.no_grad():
        mu = linear(obs).squeeze(-1)
    log_prob = (
        -((action - mu) ** 2) / (2 * sigma**2) - math.log(sigma) - 0.5 * math.log(2 * math.pi)
    )
    expected_loss = -(log_prob * g)[mask].sum() / n
    # d/dmu log N(a | mu, sigma) = (a - mu) / sigma^2, and dmu/db = 1, dmu/dW = obs
    score = torch.where(mask, (action - mu) / sigma**2 * g, 0.0)
    torch.testing.assert_close(out["loss_objective"], expected_loss)
    torch.testing.assert_close(linear.bias.grad, -score.sum()[None] / n)
    torch.testing.assert_close(linear.weight.grad, -(score[..., None] * obs).sum((0, 1))[None] / n)


def test_gradient_of_the_paper_actor_output_bias():
    sigma = 0.5
    actor = _actor(std=sigma)
    last = [m for m in actor.modules() if isinstance(m, torch.nn.Linear)][-1]
    td = _trajectories([6, 2, 4, 4], seed=1)
    DSPGLoss(actor, gamma=GAMMA)(td)["loss_objective"].backward()
    mask = td["collector", "mask"]
    with torch.no_grad():
        mu = actor.get_dist(td.select("observation")).loc.squeeze(-1)
    score = torch.where(mask, (td["action"].squeeze(-1) - mu) / sigma**2 * _hand_returns(td), 0.0)
    torch.testing.assert_close(last.bias.grad, -score.sum()[None] / td.shape[0])


def test_action_without_its_action_dim_is_rejected_not_broadcast():
    # [N, T] action against an [N, T, 1] loc would broadcast to [N, T, T] when N == T
    td = _trajectories([3, 3, 2])
    td["action"] = td["action"].squeeze(-1)
    with pytest.raises(ValueError, match=r"log-prob of the actions has shape \(3, 3, 3\)"):
        DSPGLoss(_actor())(td)


def test_reward_with_a_wrong_feature_dim_is_rejected():
    td = _trajectories([3, 2])
    td["next", "reward"] = td["next", "reward"].expand(2, 3, 2).clone()
    with pytest.raises(ValueError, match="reward has shape"):
        DSPGLoss(_actor())(td)


def test_flat_batch_is_rejected():
    td = _trajectories([4])[0]
    with pytest.raises(ValueError, match=r"\[N, T\] padded trajectories"):
        DSPGLoss(_actor())(td)


def test_diagnostics():
    td = _trajectories([5, 2, 4], done_at_end=False)
    mask = td["collector", "mask"]
    loss = DSPGLoss(_actor(), gamma=GAMMA)
    out = loss(td)
    assert set(out.keys()) == set(loss.out_keys)
    reward = td["next", "reward"].squeeze(-1)
    torch.testing.assert_close(out["return_mean"], torch.where(mask, reward, 0.0).sum(-1).mean())
    torch.testing.assert_close(out["G_mean"], _hand_returns(td)[mask].mean())
    torch.testing.assert_close(out["episode_length_mean"], torch.tensor(11 / 3))
    assert out["loss_objective"].requires_grad
    assert not any(out[k].requires_grad for k in loss.out_keys[1:])


def test_padding_values_are_ignored():
    loss = DSPGLoss(_actor())
    td = _trajectories([5, 2, 4])
    garbage = td.clone()
    pad = ~td["collector", "mask"]
    for key in ("observation", "action", ("next", "reward")):
        garbage[key][pad] = 1e3
    garbage["next", "done"][pad] = True
    torch.testing.assert_close(loss(garbage)["loss_objective"], loss(td)["loss_objective"])


def test_mean_baseline_cancels_identical_trajectories():
    actor = _actor()
    one = _trajectories([4])
    td = torch.cat([one, one], 0)
    out = DSPGLoss(actor, baseline="mean")(td)
    out["loss_objective"].backward()
    assert out["loss_objective"].abs() < 1e-6
    assert all(p.grad.abs().max() < 1e-6 for p in actor.parameters())


def test_normalized_returns_weight_the_log_prob():
    actor = _actor()
    td = _trajectories([5, 2, 4])
    mask = td["collector", "mask"]
    g = _hand_returns(td)[mask]
    g = (g - g.mean()) / g.std(unbiased=False)
    out = DSPGLoss(actor, gamma=GAMMA, normalize_returns=True)(td)
    log_prob = actor.get_dist(td.select("observation")).log_prob(td["action"]).squeeze(-1)[mask]
    torch.testing.assert_close(
        out["loss_objective"], -(log_prob * g).sum() / 3, rtol=1e-5, atol=1e-5
    )


def test_bad_options_raise():
    with pytest.raises(ValueError, match="baseline"):
        DSPGLoss(_actor(), baseline="critic")
    with pytest.raises(ValueError, match="gamma"):
        DSPGLoss(_actor(), gamma=-0.1)


def test_set_keys_renames_inputs():
    actor = _actor()
    td = _trajectories([5, 2, 4])
    expected = DSPGLoss(actor)(td)["loss_objective"]
    renamed = td.clone()
    renamed.rename_key_("action", "mix_action")
    renamed.rename_key_(("next", "reward"), ("next", "shaped_reward"))
    renamed.rename_key_(("next", "done"), ("next", "end"))
    renamed.rename_key_(("collector", "mask"), "valid")
    loss = DSPGLoss(actor)
    loss.set_keys(action="mix_action", reward="shaped_reward", done="end", mask="valid")
    assert set(loss.in_keys) == {
        "mix_action",
        ("next", "shaped_reward"),
        ("next", "end"),
        "valid",
        "observation",
    }
    torch.testing.assert_close(loss(renamed)["loss_objective"], expected)
    with pytest.raises(KeyError, match="'action'"):
        DSPGLoss(actor)(renamed)
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        loss.set_keys(advantage="adv")


@pytest.mark.parametrize(
    ("key", "producer"),
    [
        ("action", "collector's policy"),
        (("next", "reward"), "env"),
        (("next", "done"), "env"),
        (("collector", "mask"), "split_trajectories or EpisodeAssembler.pop"),
        ("observation", "env"),
    ],
)
def test_missing_key_names_its_producer(key, producer):
    td = _trajectories([3, 2]).exclude(key)
    with pytest.raises(KeyError, match=producer):
        DSPGLoss(_actor())(td)
