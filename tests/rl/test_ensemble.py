"""The seed ensemble: each seed's slice is the network it was stacked from (forward, and
written back and read in again), its numbers do not depend on how many seeds run (one-output
layers included), and its gradients are each seed's own."""

import pytest
import torch
from torch import nn
from torchrl.modules import MLP

from vbc_trl.rl.ensemble import SeedEnsemble


def _networks(count: int, out: int) -> list[nn.Module]:
    torch.manual_seed(0)
    return [MLP(in_features=5, out_features=out, num_cells=[16, 16], activation_class=nn.Tanh)
            for _ in range(count)]


@pytest.mark.parametrize("out", [1, 2, 16])
def test_each_slice_is_its_network(out):
    """Seed ``k``'s rows ``k*M .. (k+1)*M - 1`` of a seed-major input go through network
    ``k``: the result is the network's own, to float32 rounding (the one-output layer sums
    where ``nn.Linear`` calls a matrix product)."""
    networks = _networks(3, out)
    ensemble = SeedEnsemble(networks)
    x = torch.randn(3 * 7, 5)
    y = ensemble(x)
    assert y.shape == (21, out)
    for k, network in enumerate(networks):
        torch.testing.assert_close(y[7 * k : 7 * (k + 1)], network(x[7 * k : 7 * (k + 1)]), rtol=1e-6, atol=1e-6)
    laid_out = ensemble(x.reshape(3, 7, 5))  # a batch laid out [S, M, ...]
    assert torch.equal(laid_out.reshape(21, out), y)


@pytest.mark.parametrize("out", [1, 2])
def test_a_seeds_numbers_do_not_depend_on_the_other_seeds(out):
    """Seed 1 of a job of three, and the job of seed 1 alone, give the same bits, forward
    and backward, at a minibatch's size."""
    networks = _networks(3, out)
    three, one = SeedEnsemble(networks), SeedEnsemble(networks[1:2])
    x = torch.randn(3, 512, 5)
    y3, y1 = three(x), one(x[1:2])
    assert torch.equal(y3[1], y1[0])
    (g3,) = torch.autograd.grad(y3[1].square().sum(), [p for n, p in three.named_parameters() if n.endswith("4__bias")])
    (g1,) = torch.autograd.grad(y1[0].square().sum(), [p for n, p in one.named_parameters() if n.endswith("4__bias")])
    assert torch.equal(g3[1], g1[0])
    assert g3[0].abs().sum() == 0 and g3[2].abs().sum() == 0  # the other seeds' gradients are their own


def test_write_into_and_read_from_are_a_round_trip():
    networks = _networks(2, 2)
    ensemble = SeedEnsemble(networks)
    with torch.no_grad():
        for p in ensemble.parameters():
            p.add_(torch.randn_like(p))
    target = _networks(1, 2)[0]
    ensemble.write_into(1, target)
    x = torch.randn(4, 5)
    torch.testing.assert_close(target(x), ensemble(torch.cat([x, x]))[4:], rtol=1e-6, atol=1e-6)
    fresh = SeedEnsemble(_networks(2, 2))
    fresh.read_from(0, target)
    for (_, a), (_, b) in zip(fresh.named_parameters(), ensemble.named_parameters(), strict=True):
        assert torch.equal(a[0], b[1])
    assert not torch.equal(fresh.seed_parameters(1)["0.weight"], ensemble.seed_parameters(1)["0.weight"])


def test_an_empty_ensemble_is_refused():
    with pytest.raises(ValueError, match="at least one module"):
        SeedEnsemble([])
