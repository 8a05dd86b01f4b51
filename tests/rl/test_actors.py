import pytest
import torch
from tensordict import TensorDict
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vbc_trl.control.mix import action_to_mix
from vbc_trl.rl.actors import (
    fixed_mix_policy,
    make_dspg_actor,
    make_gaussian_actor,
    mean_network,
    policy_from_name,
    set_exploration_std,
)


def _obs(*batch):
    return TensorDict(observation=torch.randn(*batch, 4), batch_size=batch)


def _actor(**kwargs):
    obs_spec = Composite(observation=Unbounded(4))
    return make_dspg_actor(obs_spec, Unbounded(1), **kwargs)


@pytest.mark.parametrize(("name", "mix"), [("c-jm", 1.0), ("d-jm", 0.0), ("a-jm", 0.5)])
def test_named_policies_pick_their_mix(name, mix):
    td = policy_from_name(name)(_obs(3, 5))
    action = td["action"]
    assert action.shape == (3, 5, 1)
    assert action.dtype == torch.float32
    assert abs(action_to_mix(action.numpy()) - mix).max() < 1e-9


@pytest.mark.parametrize("mix", [0.0, 0.1, 0.25, 0.3, 0.5, 0.77, 1.0])
def test_const_policy_picks_its_mix(mix):
    action = policy_from_name(f"const:{mix}")(_obs(2))["action"]
    assert action.shape == (2, 1)
    # float32 actions resolve eq. 16 to about 1e-8 (exact at 0, 0.5, 1 and 0.25)
    assert abs(action_to_mix(action.numpy()) - mix).max() < 1e-8


def test_fixed_policy_follows_unbatched_input_and_action_key():
    td = fixed_mix_policy(0.5, action_key="mix_action")(_obs())
    assert td["mix_action"].shape == (1,)


@pytest.mark.parametrize(
    "name", ["foo", "const:", "const:abc", "const:1.5", "const:-0.1", "const:nan", "C-JM"]
)
def test_bad_policy_names_raise(name):
    with pytest.raises(
        ValueError, match="allowed: c-jm, d-jm, a-jm, const:<x in \\[0,1\\]>"
    ) as err:
        policy_from_name(name)
    assert repr(name) in str(err.value)
    assert "\n" not in str(err.value)


def test_actor_is_4_20_40_1_with_sigmoid():
    actor = _actor()
    linears = [m for m in actor.modules() if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(4, 20), (20, 40), (40, 1)]
    mlp = next(m for m in actor.modules() if isinstance(m, nn.Sequential))
    assert [type(m) for m in mlp] == [nn.Linear, nn.Sigmoid, nn.Linear, nn.Sigmoid, nn.Linear]
    assert actor.in_keys == ["observation"]
    assert "action" in actor.out_keys


def test_actor_std_is_a_buffer_not_a_parameter():
    actor = _actor(std=0.3)
    assert sum(p.numel() for p in actor.parameters()) == 4 * 20 + 20 + 20 * 40 + 40 + 40 + 1
    td = _obs(6)
    assert torch.allclose(actor.get_dist(td).scale, torch.full((6, 1), 0.3))
    set_exploration_std(actor, 0.05)
    assert torch.allclose(actor.get_dist(td).scale, torch.full((6, 1), 0.05))
    with pytest.raises(ValueError, match="positive"):
        set_exploration_std(actor, 0.0)


def test_actor_samples_by_default_and_returns_the_mean_when_deterministic():
    torch.manual_seed(0)
    actor = _actor(std=0.5)
    td = actor(_obs(64))
    assert td["action"].shape == (64, 1)
    assert td["action_log_prob"].shape == (64, 1)
    assert (td["action"] - td["loc"]).abs().max() > 0.1
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        td = actor(_obs(64))
    assert torch.equal(td["action"], td["loc"])


@pytest.mark.parametrize("build", [make_dspg_actor, make_gaussian_actor])
def test_mean_network_gives_the_deterministic_action(build):
    torch.manual_seed(0)
    actor = build(Composite(observation=Unbounded(4)), Unbounded(2), std=0.7)
    td = _obs(6)
    td["exploration"] = torch.randn(6, 2)  # what the Gaussian actor samples with
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        expected = actor(td.clone())["action"]
        assert torch.equal(mean_network(actor)(td["observation"]), expected)
        sampled = actor(td.clone())
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
        assert not torch.equal(actor(td.clone())["action"], sampled["action"])


def test_mean_network_refuses_a_fixed_policy():
    with pytest.raises(ValueError, match="actor has no mean network"):
        mean_network(policy_from_name("c-jm"))
