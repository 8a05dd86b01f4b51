"""What a job that trains S seeds side by side keeps apart per seed, beside its networks
(``vbc_trl.rl.ensemble``): the layout of a collector batch by seed, each seed's gradient norm
and its clipping, each seed's random stream, and each seed's share of the optimiser's state.

A one-seed run is the same job with S = 1: nothing here knows how many seeds run, as in
PureJaxRL's ``vmap`` over seeds. Per-seed statistics are taken over every dimension but the
seed's (dimension 0).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence

import torch
from tensordict import TensorDictBase


def seed_major(batch: TensorDictBase, num_seeds: int) -> TensorDictBase:
    """A collector batch laid out ``[S, ...]``: seed ``k``'s part is what a one-seed run of
    seed ``k`` collects, in its layout. A one-process collector gives ``[S * B, T]`` (the
    env's robots seed-major), several workers ``[W, S * B, T]``; the latter becomes ``[S, W,
    B, T]``."""
    S = int(num_seeds)
    if batch.ndim == 2:
        return batch.reshape(S, -1, batch.shape[-1])
    if batch.ndim == 3:
        W, robots, T = batch.shape
        return batch.apply(lambda x: x.unflatten(1, (S, robots // S)).transpose(0, 1).contiguous(),
                           batch_size=[S, W, robots // S, T])
    raise ValueError(f"a collector batch of shape {tuple(batch.shape)}: expected [robots, steps] or "
                     "[workers, robots, steps]")


def per_seed_mean(value: torch.Tensor) -> torch.Tensor:
    """The mean of ``value`` ``[S, ...]`` over all but its seed dimension: ``[S]``."""
    return value.reshape(value.shape[0], -1).mean(-1)


def seed_gradient_norms(params: Sequence[torch.Tensor], num_seeds: int) -> torch.Tensor:
    """Each seed's gradient norm ``[S]`` over stacked parameters ``[S, ...]``: the norm of the
    per-parameter norms, as ``torch.nn.utils.clip_grad_norm_`` takes a network's."""
    norms = [torch.linalg.vector_norm(p.grad.reshape(num_seeds, -1), dim=1) for p in params if p.grad is not None]
    return torch.linalg.vector_norm(torch.stack(norms, dim=1), dim=1)


def seed_gradient_step(loss: torch.Tensor, params: Sequence[torch.Tensor], optimizer, max_grad_norm,
                       num_seeds: int) -> torch.Tensor:
    """One optimiser step on ``loss`` (the sum of the seeds' losses, so that each seed's
    gradient is its own): zero the gradients, backpropagate, scale each seed's gradient to a
    norm of at most ``max_grad_norm`` (empty or 0: no clipping), step; returns each seed's
    norm before clipping ``[S]``."""
    params = list(params)
    optimizer.zero_grad()
    loss.backward()
    norms = seed_gradient_norms(params, num_seeds)
    if max_grad_norm:
        scale = (float(max_grad_norm) / (norms + 1e-6)).clamp(max=1.0)
        for p in params:
            if p.grad is not None:
                p.grad.mul_(scale.reshape(-1, *[1] * (p.grad.ndim - 1)))
    optimizer.step()
    return norms


class SeedRNG:
    """Each seed's torch global-RNG state: seed ``k``'s random draws (the shuffles of its
    minibatches) are made inside ``active(k)``, and its checkpoint records its state, so that
    seed ``k`` draws what a one-seed run of seed ``k`` draws from the global generator."""

    def __init__(self, states: Sequence[torch.Tensor]) -> None:
        self.states = [state.clone() for state in states]

    @contextlib.contextmanager
    def active(self, seed: int) -> Iterator[None]:
        """The global generator holds seed ``seed``'s state inside; what was drawn is kept
        for it after."""
        outside = torch.get_rng_state()
        torch.set_rng_state(self.states[seed])
        try:
            yield
        finally:
            self.states[seed] = torch.get_rng_state()
            torch.set_rng_state(outside)

    def capture(self, seed: int) -> None:
        """Take the global generator's state as seed ``seed``'s (a resumed seed's, loaded
        from its checkpoint)."""
        self.states[seed] = torch.get_rng_state()

    def permutations(self, n: int) -> torch.Tensor:
        """A random permutation of ``range(n)`` per seed, each from its own state: ``[S, n]``."""
        rows = []
        for seed in range(len(self.states)):
            with self.active(seed):
                rows.append(torch.randperm(n))
        return torch.stack(rows)


class SeedOptimizerState:
    """Seed ``seed``'s part of an optimiser over stacked parameters, as the state of the
    same optimiser over one seed's parameters (``state_dict`` / ``load_state_dict``): what a
    one-seed run's checkpoint holds. Tensors with a leading seed dimension are sliced; the
    rest (Adam's step count, the parameter groups) is shared by the seeds. (A parameter is
    never a stacked scalar here: a slice of none dimensions would read as shared.)"""

    def __init__(self, optimizer: torch.optim.Optimizer, seed: int, num_seeds: int) -> None:
        self.optimizer, self.seed, self.num_seeds = optimizer, int(seed), int(num_seeds)
        self._shapes = [tuple(p.shape) for group in optimizer.param_groups for p in group["params"]]

    def _stacked(self, index: int, value) -> bool:
        return isinstance(value, torch.Tensor) and tuple(value.shape) == self._shapes[index]

    def state_dict(self) -> dict:
        full = self.optimizer.state_dict()
        state = {index: {key: value[self.seed].clone() if self._stacked(index, value) else value
                         for key, value in entry.items()}
                 for index, entry in full["state"].items()}
        return {"state": state, "param_groups": full["param_groups"]}

    def load_state_dict(self, state_dict: dict) -> None:
        full = self.optimizer.state_dict()
        for index, entry in state_dict["state"].items():
            index = int(index)
            merged = full["state"].setdefault(index, {})
            for key, value in entry.items():
                if isinstance(value, torch.Tensor) and value.ndim and tuple(value.shape) == self._shapes[index][1:]:
                    stacked = merged.get(key)
                    if not isinstance(stacked, torch.Tensor) or tuple(stacked.shape) != self._shapes[index]:
                        stacked = torch.zeros(self._shapes[index], dtype=value.dtype)
                    stacked[self.seed] = value
                    merged[key] = stacked
                else:
                    merged[key] = value
        full["param_groups"] = state_dict["param_groups"]
        self.optimizer.load_state_dict(full)
