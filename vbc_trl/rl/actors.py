"""Policies and value networks on the env's ``"observation"`` -> ``"action"`` interface, so an
env and a collector can run any of them:

* the fixed baselines of the paper (current, desired and average Jacobian: ``x = 1, 0, 0.5``)
  and any constant mix, which write the action whose eq. 16 image is that mix;
* the DSPG actor (section 3.3): a 4 -> 20 -> 40 -> 1 sigmoid network giving the mean of a
  Normal with a fixed exploration std (eq. 14, ``a_t = pi(s_t) + N``);
* the Gaussian actor of REINFORCE and PPO: a tanh network for the mean and a learned
  state-independent std, as TorchRL's PPO recipes build it, and the value network ``V(s)``
  they learn beside it. It samples ``mean + std * eps`` with ``eps`` the env's
  ``exploration`` entry (each robot's own stream, ``vbc_trl.sim.streams``), so that the
  actions a robot explores follow from its seed alone: a seed trained alone or beside
  others, in any worker, draws the same ones.

``ACTORS`` names the actor kinds; ``make_actor_of_kind`` builds one from the description a
checkpoint stores (``actor_description``); ``mean_network`` is the network of either kind's
deterministic action, what an exported policy runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.nn import InteractionType, TensorDictModule
from tensordict.nn.distributions import AddStateIndependentNormalScale
from torch import nn
from torchrl.data import Composite, TensorSpec
from torchrl.modules import MLP, IndependentNormal, ProbabilisticActor, ValueOperator

from ..control.mix import mix_from_name, mix_to_action


class _ConstantAction(nn.Module):
    """Returns one fixed float32 action of shape ``[*batch, 1]`` for an observation ``[*batch, obs]``."""

    def __init__(self, action: float) -> None:
        super().__init__()
        self.register_buffer("action", torch.tensor([action], dtype=torch.float32))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        # clone: callers (collectors) may write into the returned tensor
        return self.action.expand(*observation.shape[:-1], 1).clone()


def fixed_mix_policy(mix: float, *, action_key="action") -> TensorDictModule:
    """A policy that always picks the Jacobian mix ``mix`` (in ``[0, 1]``).

    The action written is ``mix_to_action(mix)`` in float32, so eq. 16 maps it back to
    ``mix`` up to float32 resolution (``vbc_trl.control.mix.applied_mix`` gives the value).
    """
    return TensorDictModule(
        _ConstantAction(mix_to_action(mix)), in_keys=["observation"], out_keys=[action_key]
    )


def policy_from_name(name: str) -> TensorDictModule:
    """The fixed policy called ``name`` (``vbc_trl.control.mix.mix_from_name``: ``c-jm``, ``d-jm``,
    ``a-jm`` or ``const:<x>``); raises ``ValueError`` on a bad name."""
    return fixed_mix_policy(mix_from_name(name))


class _FixedStdGaussianHead(nn.Module):
    """Maps an observation to ``(loc, scale)``: ``loc = net(obs)``, ``scale`` a constant buffer.

    The std is a buffer, not a parameter: the policy gradient never trains it, but
    :func:`set_exploration_std` can anneal it, and it is saved in the state dict.
    """

    def __init__(self, net: nn.Module, std: float) -> None:
        super().__init__()
        self.net = net
        self.register_buffer("exploration_std", torch.tensor(_check_std(std)))

    def forward(self, observation: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.net(observation)
        return loc, self.exploration_std.expand_as(loc)


def _check_std(std: float) -> float:
    if not (math.isfinite(std) and std > 0):
        raise ValueError(f"exploration std must be a finite positive number, got {std!r}")
    return float(std)


def _last_dim(spec: TensorSpec, key: str) -> int:
    """Feature size of ``spec``, or of ``spec[key]`` when ``spec`` is a :class:`Composite`."""
    if isinstance(spec, Composite):
        spec = spec[key]
    return spec.shape[-1]


def make_dspg_actor(
    observation_spec: TensorSpec,
    action_spec: TensorSpec,
    *,
    hidden: Sequence[int] = (20, 40),
    std: float = 0.5,
) -> ProbabilisticActor:
    """The paper's DSPG policy network, as a TorchRL actor.

    An MLP ``obs -> hidden... -> action`` with Sigmoid hidden activations (4 -> 20 -> 40 -> 1 in
    the paper; sizes are read from the specs, which may be the env's composite specs or the leaf
    specs of ``"observation"`` and ``"action"``) outputs the mean of a Normal whose std is fixed
    (eq. 14). The actor samples (``RANDOM``) by default, returns the mean under
    ``set_exploration_type(ExplorationType.DETERMINISTIC)``, and writes ``"action"`` and its
    log-prob (``"action_log_prob"`` in tensordict 0.15).
    """
    net = MLP(
        in_features=_last_dim(observation_spec, "observation"),
        out_features=_last_dim(action_spec, "action"),
        num_cells=list(hidden),
        activation_class=nn.Sigmoid,
    )
    return _normal_actor(_FixedStdGaussianHead(net, std), action_spec, torch.distributions.Normal)


def _normal_actor(head: nn.Module, action_spec: TensorSpec, distribution_class,
                  in_keys=("loc", "scale")) -> ProbabilisticActor:
    """A Normal policy around ``head`` (observation -> ``(loc, scale)``): samples by default,
    the mean under ``ExplorationType.DETERMINISTIC``, and writes its log-prob."""
    return ProbabilisticActor(
        TensorDictModule(head, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=in_keys if isinstance(in_keys, dict) else list(in_keys),
        out_keys=["action"],
        spec=action_spec,
        distribution_class=distribution_class,
        return_log_prob=True,
        default_interaction_type=InteractionType.RANDOM,
    )


class ExploringNormal(IndependentNormal):
    """``IndependentNormal(loc, scale)`` whose sample is ``loc + scale * exploration``:
    ``exploration`` holds the standard normals to use (the env's ``exploration`` entry), so
    the draw comes from the robot's own stream, not from torch's global generator."""

    def __init__(self, loc: torch.Tensor, scale: torch.Tensor, exploration: torch.Tensor | None, **kwargs) -> None:
        super().__init__(loc, scale, **kwargs)
        self.exploration = exploration

    def _noise(self) -> torch.Tensor:
        if self.exploration is None:
            raise KeyError("the Gaussian actor samples with the env's 'exploration' entry, which the tensordict "
                           "lacks: step it in a VisualServoEnv (vbc_trl.rl.env), or act deterministically")
        return self.exploration.to(self.base_dist.loc.dtype)

    def rsample(self, sample_shape=()) -> torch.Tensor:
        if len(sample_shape):
            raise ValueError("an exploring Normal draws one sample per exploration row")
        return self.base_dist.loc + self.base_dist.scale * self._noise()

    def sample(self, sample_shape=()) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)


#: The distribution inputs of the Gaussian actor: its head's mean and std, and the env's
#: exploration rows.
EXPLORING_KEYS = {"loc": "loc", "scale": "scale", "exploration": "exploration"}


def gaussian_actor_around(head: nn.Module, action_spec: TensorSpec) -> ProbabilisticActor:
    """The Gaussian actor of REINFORCE and PPO around ``head`` (observation -> ``(loc,
    scale)``, one network's or a ``SeedEnsemble``'s), sampling from the env's exploration
    rows (``ExploringNormal``)."""
    return _normal_actor(head, action_spec, ExploringNormal, in_keys=EXPLORING_KEYS)


def make_gaussian_actor(
    observation_spec: TensorSpec,
    action_spec: TensorSpec,
    *,
    hidden: Sequence[int] = (64, 64),
    std: float = 1.0,
) -> ProbabilisticActor:
    """The policy of REINFORCE and PPO: a tanh MLP ``obs -> hidden... -> action`` for the mean
    of a Normal whose std, one per action entry and independent of the state, is learned
    (TorchRL's ``AddStateIndependentNormalScale``; ``exp`` of a parameter that starts at
    ``log(std)``). The entries are one multivariate draw (``IndependentNormal``): one
    log-prob per step, as the PPO ratio needs. The last layer starts small, so the first actions are about 0, the middle
    of eq. 16's map. Samples are drawn from the env's exploration rows
    (``gaussian_actor_around``)."""
    action_dim = _last_dim(action_spec, "action")
    net = MLP(
        in_features=_last_dim(observation_spec, "observation"),
        out_features=action_dim,
        num_cells=list(hidden),
        activation_class=nn.Tanh,
    )
    last = net[-1]
    with torch.no_grad():
        last.weight.mul_(0.01)
        last.bias.zero_()
    scale = AddStateIndependentNormalScale(action_dim, init_value=math.log(_check_std(std)))
    return gaussian_actor_around(nn.Sequential(net, scale), action_spec)


def make_value_network(observation_spec: TensorSpec, *, hidden: Sequence[int] = (64, 64)) -> ValueOperator:
    """``V(s)``: a tanh MLP ``obs -> hidden... -> 1`` writing ``"state_value"``, the critic of
    REINFORCE's baseline and of PPO's GAE."""
    net = MLP(
        in_features=_last_dim(observation_spec, "observation"),
        out_features=1,
        num_cells=list(hidden),
        activation_class=nn.Tanh,
    )
    return ValueOperator(net, in_keys=["observation"])


#: The actor kinds a checkpoint can hold.
ACTORS = ("dspg", "gaussian")


def actor_description(kind: str, hidden: Sequence[int], std: float) -> dict:
    """What a checkpoint stores to rebuild an actor (``make_actor_of_kind``)."""
    if kind not in ACTORS:
        raise ValueError(f"actor kind {kind!r} is not known: choose from {', '.join(ACTORS)}")
    return {"actor": kind, "hidden": [int(h) for h in hidden], "std": float(std)}


def make_actor_of_kind(observation_spec: TensorSpec, action_spec: TensorSpec, description: dict):
    """The actor ``description`` names (``actor_description``; no ``actor`` entry: DSPG's)."""
    kind = description.get("actor", "dspg")
    build = {"dspg": make_dspg_actor, "gaussian": make_gaussian_actor}.get(kind)
    if build is None:
        raise ValueError(f"actor kind {kind!r} is not known: choose from {', '.join(ACTORS)}")
    return build(observation_spec, action_spec, hidden=tuple(description["hidden"]),
                 std=float(description["std"]))


def mean_network(actor: ProbabilisticActor) -> nn.Module:
    """The network ``observation -> action`` of an actor's deterministic action (the mean of
    its Normal, what ``ExplorationType.DETERMINISTIC`` writes), without the std and the
    distribution: the part of a policy that leaves TorchRL (``vbc_trl.rl.policy_export``)."""
    head = actor[0].module if isinstance(actor, ProbabilisticActor) else None
    if isinstance(head, _FixedStdGaussianHead):
        return head.net
    if isinstance(head, nn.Sequential) and isinstance(head[-1], AddStateIndependentNormalScale):
        return head[0]
    raise ValueError("actor has no mean network: build it with make_dspg_actor or make_gaussian_actor")


def set_exploration_std(actor: nn.Module, std: float) -> None:
    """Set, in place, the exploration std of an actor built by :func:`make_dspg_actor`."""
    heads = [m for m in actor.modules() if isinstance(m, _FixedStdGaussianHead)]
    if not heads:
        raise ValueError("actor has no fixed-std Gaussian head; build it with make_dspg_actor")
    std = _check_std(std)
    for head in heads:
        head.exploration_std.fill_(std)
