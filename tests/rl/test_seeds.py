"""What a batched job keeps per seed: the batch's layout by seed, each seed's gradient norm
and clipping (against ``clip_grad_norm_`` on the seed's own network), each seed's random
stream (against ``torch.manual_seed``), and each seed's share of Adam's state (against an
Adam on the seed's own network)."""

import pytest
import torch
from tensordict import TensorDict
from torch import nn

from vbc_trl.rl.ensemble import SeedEnsemble
from vbc_trl.rl.seeds import (
    SeedOptimizerState,
    SeedRNG,
    per_seed_mean,
    seed_gradient_norms,
    seed_gradient_step,
    seed_major,
)


def _batch(*shape) -> TensorDict:
    n = torch.arange(int(torch.tensor(shape).prod())).reshape(*shape)
    return TensorDict({"n": n, "x": n[..., None].float()}, batch_size=shape)


def test_seed_major_of_one_process():
    """``[S * B, T]``: seed k's robots are rows k*B .. (k+1)*B - 1."""
    batch = _batch(6, 4)
    laid = seed_major(batch, 3)
    assert laid.shape == (3, 2, 4)
    assert torch.equal(laid[1]["n"], batch["n"][2:4])


def test_seed_major_of_several_workers():
    """``[W, S * B, T]`` becomes ``[S, W, B, T]``: seed k's part is ``[W, B, T]``, worker
    w's rows of seed k, as a one-seed run of several workers stacks them."""
    batch = _batch(2, 6, 4)
    laid = seed_major(batch, 3)
    assert laid.shape == (3, 2, 2, 4)
    for k in range(3):
        for w in range(2):
            assert torch.equal(laid[k, w]["n"], batch["n"][w, 2 * k : 2 * k + 2])
            assert torch.equal(laid[k, w]["x"], batch["x"][w, 2 * k : 2 * k + 2])


def test_seed_major_refuses_another_layout():
    with pytest.raises(ValueError, match="expected"):
        seed_major(_batch(2, 2, 2, 2), 2)


def test_per_seed_mean():
    value = torch.arange(12.0).reshape(2, 3, 2)
    assert torch.equal(per_seed_mean(value), torch.tensor([2.5, 8.5]))


def _pair(seeds: int = 3):
    torch.manual_seed(1)
    networks = [nn.Sequential(nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, 2)) for _ in range(seeds)]
    return networks, SeedEnsemble(networks)


def _loss(output: torch.Tensor) -> torch.Tensor:
    return (output - 3.0).square().mean()


@pytest.mark.parametrize("max_norm", [None, 0.05])
def test_a_gradient_step_is_each_seeds_own(max_norm):
    """Norms, clipping and Adam's step per seed equal ``clip_grad_norm_`` and Adam on each
    seed's own network."""
    networks, ensemble = _pair()
    x = torch.randn(3, 16, 4)
    optimizer = torch.optim.Adam(ensemble.parameters(), lr=0.01)
    out = ensemble(x)
    norms = seed_gradient_step(per_seed_mean((out - 3.0).square()).sum(), list(ensemble.parameters()), optimizer,
                               max_norm, 3)
    for k, net in enumerate(networks):
        own = torch.optim.Adam(net.parameters(), lr=0.01)
        own.zero_grad()
        _loss(net(x[k])).backward()
        if max_norm:
            expected = torch.nn.utils.clip_grad_norm_(net.parameters(), max_norm)
        else:
            expected = torch.nn.utils.get_total_norm([p.grad for p in net.parameters()])
        torch.testing.assert_close(norms[k], expected, rtol=1e-5, atol=1e-7)
        own.step()
        after = ensemble.seed_parameters(k)
        for name, p in net.named_parameters():
            torch.testing.assert_close(after[name], p, rtol=1e-5, atol=1e-6)


def test_gradient_norms_skip_parameters_without_a_gradient():
    _, ensemble = _pair(2)
    ensemble(torch.randn(2, 3, 4)).sum().backward()
    params = list(ensemble.parameters())
    params[0].grad = None
    rest = torch.stack([torch.linalg.vector_norm(p.grad.reshape(2, -1), dim=1) for p in params[1:]], 1)
    torch.testing.assert_close(seed_gradient_norms(params, 2), torch.linalg.vector_norm(rest, dim=1))


def test_each_seed_draws_from_its_own_stream():
    """Seed k's permutations are those ``torch.randperm`` draws after ``torch.manual_seed(k)``,
    whatever the others draw, and the global generator is left as it was."""
    states = []
    for seed in (5, 6):
        torch.manual_seed(seed)
        states.append(torch.get_rng_state())
    rng = SeedRNG(states)
    torch.manual_seed(99)
    outside = torch.get_rng_state()
    first, second = rng.permutations(10), rng.permutations(10)
    assert torch.equal(torch.get_rng_state(), outside)
    for k, seed in enumerate((5, 6)):
        torch.manual_seed(seed)
        assert torch.equal(first[k], torch.randperm(10))
        assert torch.equal(second[k], torch.randperm(10))


def test_a_seeds_optimizer_state_is_a_one_seed_optimizers():
    """Seed k's ``state_dict`` loads into an Adam over seed k's own network, and the states
    written back into a fresh job's optimiser give it seed k's moments."""
    networks, ensemble = _pair(2)
    optimizer = torch.optim.Adam(ensemble.parameters(), lr=0.01)
    for _ in range(2):
        seed_gradient_step(ensemble(torch.randn(2, 8, 4)).square().sum(), list(ensemble.parameters()), optimizer,
                           None, 2)
    state = SeedOptimizerState(optimizer, 1, 2).state_dict()
    own = torch.optim.Adam(networks[1].parameters(), lr=0.01)
    own.load_state_dict(state)
    stacked = list(ensemble.parameters())
    for index, p in enumerate(networks[1].parameters()):
        assert torch.equal(own.state[p]["exp_avg"], optimizer.state[stacked[index]]["exp_avg"][1])
        assert float(own.state[p]["step"]) == 2.0
    _, fresh = _pair(2)
    fresh_optimizer = torch.optim.Adam(fresh.parameters(), lr=0.01)
    for k in range(2):
        SeedOptimizerState(fresh_optimizer, k, 2).load_state_dict(SeedOptimizerState(optimizer, k, 2).state_dict())
    for a, b in zip(fresh.parameters(), ensemble.parameters(), strict=True):
        assert torch.equal(fresh_optimizer.state[a]["exp_avg_sq"], optimizer.state[b]["exp_avg_sq"])
