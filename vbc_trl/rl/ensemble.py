"""S copies of one network trained side by side: the networks of a job that trains S seeds
at once.

``SeedEnsemble`` holds the parameters of S modules of one architecture stacked along a
leading seed dimension (``torch.func.stack_module_state``) and runs them with one
``functional_call`` under ``vmap``, as PyTorch's model-ensembling tutorial and TorchRL's
``MultiAgentMLP(share_params=False)`` do: every op of a forward or backward pass serves all S
seeds at once. Slice ``k`` of every parameter is seed ``k``'s network, entry for entry the
module it was stacked from (``write_into`` copies it back into such a module, ``read_from``
the other way), so that each seed's checkpoint holds an ordinary actor or critic.

A seed's numbers do not depend on how many seeds run: the slice of a seed in a job of S
seeds is bit for bit the one-seed job's. Batched matrix products round every batch of two or
more alike, slice by slice, but a batch of one otherwise (PyTorch hands it to another kernel,
a matrix-vector product for a one-output layer), so a job of one seed runs its networks beside
an idle copy of them: a batch of two, of which only the first slice is used and trained.

Inputs are seed-major: their first dimension is ``S * M`` (seed ``k``'s rows ``k*M`` to
``(k+1)*M - 1``, as a collector's env of S groups of robots gives them) or ``S`` (a batch laid
out ``[S, ...]``); the other batch dimensions are flattened into ``M`` and restored on the
way out.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
from torch import nn


def _attribute(name: str) -> str:
    """A registered name for the parameter or buffer ``name`` of the stacked module."""
    return "s__" + name.replace(".", "__")


class SeedEnsemble(nn.Module):
    """S modules of one architecture as one, their parameters stacked ``[S, ...]``; see the
    module doc."""

    def __init__(self, modules: Sequence[nn.Module]) -> None:
        super().__init__()
        modules = list(modules)
        if not modules:
            raise ValueError("a seed ensemble needs at least one module")
        self.num_seeds = len(modules)
        params, buffers = torch.func.stack_module_state(modules)
        # the architecture, kept out of the registered modules: its own tensors are never used
        object.__setattr__(self, "_template", copy.deepcopy(modules[0]))
        self._param_names = list(params)
        self._buffer_names = list(buffers)
        for name, value in params.items():
            self.register_parameter(_attribute(name), nn.Parameter(value.detach().clone()))
        for name, value in buffers.items():
            self.register_buffer(_attribute(name), value.clone())

    def stacked(self) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """The stacked parameters and buffers, by the stacked module's own names."""
        return ({name: getattr(self, _attribute(name)) for name in self._param_names},
                {name: getattr(self, _attribute(name)) for name in self._buffer_names})

    def _one(self, params: dict, buffers: dict, *inputs):
        return torch.func.functional_call(self._template, (params, buffers), inputs)

    def forward(self, *inputs: torch.Tensor):
        S = self.num_seeds
        lead = inputs[0].shape[:-1]
        shaped = [x.reshape(S, -1, x.shape[-1]) for x in inputs]
        params, buffers = self.stacked()
        if S == 1:  # beside an idle copy (the module doc): no gradient reaches the copy
            params = {name: torch.cat([p, p.detach()]) for name, p in params.items()}
            buffers = {name: torch.cat([b, b]) for name, b in buffers.items()}
            shaped = [torch.cat([x, x]) for x in shaped]
        out = torch.func.vmap(self._one, in_dims=(0, 0, *[0] * len(shaped)))(params, buffers, *shaped)
        if isinstance(out, tuple):
            return tuple(y[:S].reshape(*lead, *y.shape[2:]) for y in out)
        return out[:S].reshape(*lead, *out.shape[2:])

    def seed_parameters(self, seed: int) -> dict[str, torch.Tensor]:
        """Seed ``seed``'s parameters and buffers (views), by the stacked module's names."""
        params, buffers = self.stacked()
        return {name: value[seed] for name, value in {**params, **buffers}.items()}

    @torch.no_grad()
    def write_into(self, seed: int, module: nn.Module) -> nn.Module:
        """Copy seed ``seed``'s parameters and buffers into ``module`` (of the stacked
        architecture); returns it."""
        module.load_state_dict(self.seed_parameters(seed))
        return module

    @torch.no_grad()
    def read_from(self, seed: int, module: nn.Module) -> None:
        """Copy ``module``'s parameters and buffers into seed ``seed``'s slice."""
        for name, value in module.state_dict().items():
            self.seed_parameters(seed)[name].copy_(value)
