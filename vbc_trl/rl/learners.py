"""The three learners of the recipes, built from a recipe config: their models, losses and
learning-rate schedules.

* ``dspg`` (``recipes/dspg.py``), the paper's method: the sigmoid actor with a fixed,
  annealed exploration std, ``DSPGLoss`` (eq. 11) on whole episodes, SGD with eq. 13's cosine
  learning rate.
* ``reinforce`` (``recipes/reinforce.py``): TorchRL's ``ReinforceLoss`` with a learned value
  baseline. Its advantage is GAE with ``lambda = loss.gae_lambda`` (1 by default: the
  discounted return minus ``V(s)``, bootstrapped from ``V`` only where a collector batch cuts
  an episode), one gradient step per collector batch.
* ``ppo`` (``recipes/ppo.py``): TorchRL's ``ClipPPOLoss`` with GAE, ``loss.ppo_epochs``
  passes of minibatches of ``loss.mini_batch_size`` frames over each batch.

REINFORCE and PPO share the Gaussian actor with a learned std and the value network
(``vbc_trl.rl.actors``), Adam by default, and a learning rate decayed linearly to 0 over the
run when ``optim.anneal_lr``; their run length is ``collector.total_frames``. They train the
seeds of a job side by side (``make_seed_models``: a one-seed run is a job of one seed): their
losses keep each element's value (``reduction="none"``) on batches laid out ``[S, ...]``, and
normalise advantages per seed, so that the recipes take each seed's own means.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from torchrl.modules import ValueOperator
from torchrl.objectives import ClipPPOLoss, ReinforceLoss
from torchrl.objectives.utils import ValueEstimators
from torchrl.objectives.value import GAE

from .actors import actor_description, gaussian_actor_around, make_actor_of_kind, make_value_network
from .ensemble import SeedEnsemble
from .loss import DSPGLoss
from .seeds import SeedRNG, per_seed_mean
from .training import env_factory, env_kwargs, exploration_std

#: The actor kind of each learner (``vbc_trl.rl.actors.ACTORS``).
ACTOR_KINDS = {"dspg": "dspg", "reinforce": "gaussian", "ppo": "gaussian"}


@dataclass
class Models:
    """A learner's networks and the ``env`` part of its checkpoints (what
    ``actor_from_checkpoint`` needs to rebuild the actor and its env)."""

    actor: torch.nn.Module
    critic: torch.nn.Module | None
    meta: dict


def make_models(cfg: Mapping, learner: str) -> Models:
    """The actor (and for REINFORCE and PPO the value network) of ``learner``, sized from a
    throw-away proof env's specs."""
    kwargs = env_kwargs(cfg)
    proof = env_factory(kwargs, seed=0)()
    try:
        std = exploration_std(cfg, 0) if learner == "dspg" else float(cfg["policy"]["std"])
        description = actor_description(ACTOR_KINDS[learner], cfg["policy"]["hidden"], std)
        actor = make_actor_of_kind(proof.observation_spec, proof.action_spec, description)
        critic = None
        if learner != "dspg":
            critic = make_value_network(proof.observation_spec, hidden=tuple(cfg["critic"]["hidden"]))
        meta = {
            "learner": learner,
            "make_env": kwargs,
            "observation_dim": proof.observation_spec["observation"].shape[-1],
            "action_dim": proof.action_spec.shape[-1],
            **description,
            "std": float(cfg["policy"]["std"]),
        }
    finally:
        proof.close()
    return Models(actor, critic, meta)


@dataclass
class SeedModels:
    """The networks of a job that trains S seeds side by side: ``actor`` and ``critic`` run
    all seeds' networks at once (``SeedEnsemble``); ``solo[k]`` are seed ``k``'s own networks,
    initialised as a one-seed run of seed ``k`` initialises them, which its checkpoints hold
    (``write_solo`` copies the trained ones into them, ``read_solo`` the other way, for a
    resumed seed); ``rng`` each seed's generator state after its initialisation."""

    actor: torch.nn.Module
    critic: torch.nn.Module
    solo: list[Models]
    rng: SeedRNG
    seeds: list[int]

    @property
    def num_seeds(self) -> int:
        return len(self.seeds)

    @property
    def meta(self) -> dict:
        return self.solo[0].meta

    def _pairs(self, seed: int):
        """``(ensemble, one-seed network)`` of the actor's head and of the critic."""
        solo = self.solo[seed]
        return ((self.actor[0].module, solo.actor[0].module),
                (self.critic.module, solo.critic.module))

    def write_solo(self, seed: int) -> Models:
        for ensemble, network in self._pairs(seed):
            ensemble.write_into(seed, network)
        return self.solo[seed]

    def read_solo(self, seed: int) -> None:
        for ensemble, network in self._pairs(seed):
            ensemble.read_from(seed, network)


def make_seed_models(cfg: Mapping, learner: str, seeds) -> SeedModels:
    """The actor and critic of ``learner`` (REINFORCE or PPO) for each of ``seeds``, each
    built after ``torch.manual_seed(seed)`` as its one-seed run builds them, run side by
    side."""
    solo, states = [], []
    for seed in seeds:
        torch.manual_seed(int(seed))
        solo.append(make_models(cfg, learner))
        states.append(torch.get_rng_state())
    head = SeedEnsemble([models.actor[0].module for models in solo])
    actor = gaussian_actor_around(head, solo[0].actor.spec["action"])
    critic = ValueOperator(SeedEnsemble([models.critic.module for models in solo]), in_keys=["observation"])
    return SeedModels(actor, critic, solo, SeedRNG(states), [int(s) for s in seeds])


def make_dspg_loss(cfg: Mapping, actor) -> DSPGLoss:
    loss = cfg["loss"]
    return DSPGLoss(actor, gamma=float(loss["gamma"]), normalize_returns=bool(loss["normalize_returns"]),
                    baseline=loss["baseline"])


def make_reinforce_loss(cfg: Mapping, actor, critic) -> ReinforceLoss:
    """``ReinforceLoss`` whose advantage is GAE(``gamma``, ``gae_lambda``) of the critic."""
    loss = cfg["loss"]
    module = ReinforceLoss(actor, critic, loss_critic_type="l2", functional=False, reduction="none")
    module.make_value_estimator(ValueEstimators.GAE, gamma=float(loss["gamma"]),
                                lmbda=float(loss["gae_lambda"]))
    return module


class SeedClipPPOLoss(ClipPPOLoss):
    """TorchRL's ``ClipPPOLoss`` whose diagnostics are each seed's own: ``clip_fraction`` and
    ``kl_approx`` ``[S]``, the means over seed ``k``'s rows of a minibatch ``[S, ...]`` of
    what ``ClipPPOLoss`` averages over the whole minibatch (the ratio outside the clip range;
    ``log(pi_prox / pi_theta)``), so that each seed's log shows what its one-seed run shows."""

    def _log_weight(self, tensordict, adv_shape):
        log_weight, dist, kl_approx, log_is_weight = super()._log_weight(tensordict, adv_shape)
        self._diagnostics = log_weight.detach(), kl_approx.detach()
        return log_weight, dist, kl_approx, log_is_weight

    def forward(self, tensordict):
        out = super().forward(tensordict)
        log_weight, kl_approx = self._diagnostics
        del self._diagnostics
        clipped = log_weight.clamp(*self._clip_bounds) != log_weight
        out.set("clip_fraction", per_seed_mean(clipped.to(log_weight.dtype)))
        out.set("kl_approx", per_seed_mean(kl_approx))
        return out


def make_ppo_loss(cfg: Mapping, actor, critic) -> tuple[ClipPPOLoss, GAE]:
    """``SeedClipPPOLoss`` (advantages normalised per minibatch and seed, losses per element,
    diagnostics per seed) and
    the GAE module that writes the advantages and value targets of a batch before the passes
    over it."""
    loss = cfg["loss"]
    advantage = GAE(gamma=float(loss["gamma"]), lmbda=float(loss["gae_lambda"]), value_network=critic,
                    average_gae=False)
    module = SeedClipPPOLoss(
        actor, critic, clip_epsilon=float(loss["clip_epsilon"]),
        entropy_coeff=float(loss["entropy_coeff"]), critic_coeff=float(loss["critic_coeff"]),
        loss_critic_type="l2", normalize_advantage=True, normalize_advantage_exclude_dims=(0,),
        reduction="none",
    )
    return module, advantage


def make_linear_scheduler(cfg: Mapping, optimizer, total: int) -> torch.optim.lr_scheduler.LambdaLR:
    """The learning rate decayed linearly from ``optim.lr`` to 0 over ``total`` steps when
    ``optim.anneal_lr``, else constant."""
    anneal = bool(cfg["optim"]["anneal_lr"])
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: max(0.0, 1.0 - step / total) if anneal else 1.0
    )
