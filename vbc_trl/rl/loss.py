"""Discounted sampling policy gradient (DSPG), the paper's eq. 11, as a TorchRL loss.

DSPG is REINFORCE weighted by the discounted reward-to-go ``G_t``. It scores whole episodes,
so the loss takes ``N`` trajectories padded to ``[N, T]`` (``split_trajectories`` or
:class:`vbc_trl.rl.episodes.EpisodeAssembler`) rather than a flat collector batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import ProbabilisticTensorDictSequential
from tensordict.utils import NestedKey
from torchrl.objectives import LossModule

from ..store import options

_EPS = 1e-8


def reward_to_go(
    reward: torch.Tensor,
    done: torch.Tensor,
    gamma: float,
    mask: torch.Tensor | None = None,
) -> torch.Tensor:
    """Discounted reward-to-go ``G_t = sum_{t' >= t} gamma^(t' - t) r_t'`` within each episode.

    Time is the last dim of ``[*B, T]`` tensors, or the one before a trailing singleton
    feature dim for ``[*B, T, 1]`` ones (so a ``T == 1`` rollout must be given as
    ``[*B, 1, 1]``). ``done[t]`` marks step ``t`` as the last of its episode, so the sum stops
    there (``G_t = r_t``); a trajectory not done at its end is summed up to its end.
    Steps where ``mask`` (shaped ``[*B, T]`` or like ``reward``) is ``False`` are padding:
    their ``G`` is ``0`` and they end the sum like a ``done`` does, whatever their values.

    Returns:
        ``G``, shaped like ``reward``.
    """
    options.gamma(gamma, "gamma")
    if done.shape != reward.shape:
        raise ValueError(
            f"done {tuple(done.shape)} must be shaped like reward {tuple(reward.shape)}"
        )
    steps_shape = reward.shape[:-1] if reward.ndim >= 2 and reward.shape[-1] == 1 else reward.shape
    if mask is None:
        mask = torch.ones(steps_shape, dtype=torch.bool, device=reward.device)
    elif mask.shape not in (reward.shape, steps_shape):
        raise ValueError(
            f"mask {tuple(mask.shape)} must be shaped [*B, T] = {tuple(steps_shape)} or like reward"
        )
    rewards = reward.reshape(steps_shape).unbind(-1)
    continues = (~done).reshape(steps_shape).unbind(-1)
    valid = mask.reshape(steps_shape).unbind(-1)

    g = torch.zeros_like(rewards[0])
    returns = []
    for r_t, c_t, m_t in zip(reversed(rewards), reversed(continues), reversed(valid), strict=True):
        g = torch.where(m_t, r_t + gamma * torch.where(c_t, g, 0.0), 0.0)
        returns.append(g)
    return torch.stack(returns[::-1], -1).reshape(reward.shape)


class DSPGLoss(LossModule):
    """The paper's eq. 11: ``grad J ~ 1/N sum_j sum_t grad log pi(a_tj | s_tj) G_tj``.

    ``G_tj = sum_{t' >= t} gamma^(t' - t) r_t'j`` is the discounted reward-to-go of
    trajectory ``j`` (:func:`reward_to_go`). The paper prints ``gamma^(t - t')``, a typo: with
    ``t' >= t`` and ``gamma < 1`` that weight would grow without bound along the episode.
    The loss minimised is ``loss_objective = -1/N sum_j sum_t log pi(a_tj | s_tj) G_tj`` over
    the valid steps: summed over time, averaged over the ``N`` trajectories, so its gradient
    is minus eq. 11 (gradient ascent on ``J`` with eq. 12's update).

    The log-probabilities of the stored actions are recomputed through
    ``actor_network.get_dist`` so that gradients flow; the log-prob written at collection time
    is not read. ``G`` is a fixed weight (no gradient). Episodes ended by truncation and by
    termination are treated alike: there is no critic to bootstrap from, so
    ``("next", "terminated")`` is not read either.

    Args:
        actor_network: the policy, e.g. :func:`vbc_trl.rl.actors.make_dspg_actor`. It is used
            as is (no functional copy): updating its parameters or its exploration std is seen
            by the loss.

    Keyword Args:
        gamma: discount factor (0.95 in the paper, section 4.2).
        normalize_returns: if ``True``, standardise ``G`` over the valid steps of the batch
            (zero mean, unit std) before weighting. Off by default, as in the paper.
        baseline: ``None`` or ``""`` (the paper) or ``"mean"``: subtract from ``G_tj`` the mean of
            ``G_t`` over the trajectories valid at time index ``t``, a simple
            variance-reducing baseline (so with one trajectory the gradient is zero).
            Applied before normalisation.

    Input: a ``[N, T]`` tensordict with ``"action"`` ``[N, T, A]``, ``("next", "reward")`` and
    ``("next", "done")`` ``[N, T, 1]``, ``("collector", "mask")`` ``[N, T]`` and the actor's
    in_keys. Keys can be renamed with :meth:`set_keys` (reward and done are read under
    ``"next"``).

    Output: ``loss_objective`` and the detached diagnostics ``return_mean`` (undiscounted
    episode return, averaged over trajectories), ``G_mean`` and ``log_prob_mean`` (averaged
    over valid steps, ``G`` before baseline and normalisation) and ``episode_length_mean``.
    """

    @dataclass
    class _AcceptedKeys:
        """Configurable input keys (see :meth:`set_keys`).

        Attributes:
            action: the taken action, written by the collector's policy. Defaults to ``"action"``.
            reward: the reward, read under ``"next"``. Defaults to ``"reward"``.
            done: the end-of-episode flag, read under ``"next"``. Defaults to ``"done"``.
            mask: the valid-step mask of the padded batch. Defaults to ``("collector", "mask")``.
        """

        action: NestedKey = "action"
        reward: NestedKey = "reward"
        done: NestedKey = "done"
        mask: NestedKey = ("collector", "mask")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    out_keys = ["loss_objective", "return_mean", "G_mean", "log_prob_mean", "episode_length_mean"]

    def __init__(
        self,
        actor_network: ProbabilisticTensorDictSequential,
        *,
        gamma: float = 0.95,
        normalize_returns: bool = False,
        baseline: str | None = None,
    ) -> None:
        options.gamma(gamma, "gamma")
        baseline = options.loss_baseline(baseline, "baseline")
        super().__init__()
        self.actor_network = actor_network
        self.gamma = gamma
        self.normalize_returns = normalize_returns
        self.baseline = baseline

    @property
    def functional(self) -> bool:
        """``False``: the actor's own parameters are used, not a functional copy."""
        return False

    @property
    def in_keys(self) -> list[NestedKey]:
        keys = self.tensor_keys
        return [
            keys.action,
            ("next", keys.reward),
            ("next", keys.done),
            keys.mask,
            *self.actor_network.in_keys,
        ]

    def _producers(self) -> dict[NestedKey, str]:
        """Which upstream module writes each input key, for the missing-key error."""
        keys = self.tensor_keys
        producers = dict.fromkeys(self.actor_network.in_keys, "the env (the actor's input)")
        producers.update(
            {
                keys.action: "the collector's policy",
                ("next", keys.reward): "the env (stored under 'next' by the collector)",
                ("next", keys.done): "the env (stored under 'next' by the collector)",
                keys.mask: "split_trajectories or EpisodeAssembler.pop (padding into [N, T] episodes)",
            }
        )
        return producers

    def _check_keys(self, tensordict: TensorDictBase) -> None:
        for key, producer in self._producers().items():
            if tensordict.get(key, None) is None:
                raise KeyError(
                    f"DSPGLoss input has no key {key!r}: it should have been written by {producer}"
                )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._check_keys(tensordict)
        if tensordict.batch_dims != 2:
            raise ValueError(
                f"DSPGLoss expects [N, T] padded trajectories, got batch size {tuple(tensordict.batch_size)}"
            )
        steps = tensordict.batch_size
        keys = self.tensor_keys
        mask = _per_step(tensordict.get(keys.mask), "mask", steps)
        reward = _per_step(tensordict.get(("next", keys.reward)), "reward", steps)
        done = _per_step(tensordict.get(("next", keys.done)), "done", steps)

        returns = reward_to_go(reward, done, self.gamma, mask)
        weights = self._weights(returns, mask)
        log_prob = self._log_prob(tensordict, steps)

        num_traj = steps[0]
        objective = torch.where(mask, log_prob * weights, 0.0).sum() / num_traj
        num_valid = mask.sum().clamp_min(1)
        diagnostics = {
            "return_mean": torch.where(mask, reward, 0.0).sum(-1).mean(),
            "G_mean": returns[mask].sum() / num_valid,
            "log_prob_mean": torch.where(mask, log_prob, 0.0).sum() / num_valid,
            "episode_length_mean": mask.sum(-1, dtype=reward.dtype).mean(),
        }
        return TensorDict(
            {
                "loss_objective": -objective,
                **{name: value.detach() for name, value in diagnostics.items()},
            },
            batch_size=[],
        )

    def _weights(self, returns: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """``G`` after the optional per-time-index baseline and standardisation, zero on padding."""
        weights = returns.detach()
        if self.baseline == "mean":
            per_time = weights.sum(0) / mask.sum(0).clamp_min(1)
            weights = torch.where(mask, weights - per_time, 0.0)
        if self.normalize_returns:
            valid = weights[mask]
            weights = torch.where(
                mask, (weights - valid.mean()) / (valid.std(unbiased=False) + _EPS), 0.0
            )
        return weights

    def _log_prob(self, tensordict: TensorDictBase, steps: torch.Size) -> torch.Tensor:
        """``log pi(a_t | s_t)`` per step, ``[N, T]``, with gradients through the actor.

        An elementwise distribution (``torch.distributions.Normal``) gives ``[N, T, A]``,
        summed over the action dim. Anything else that is not ``[N, T]`` is a broadcasting
        bug (e.g. an ``[N, T]`` action against an ``[N, T, 1]`` loc gives ``[N, T, T]``).
        """
        action = tensordict.get(self.tensor_keys.action)
        # select: get_dist writes the distribution parameters into its input
        inputs = tensordict.select(*self.actor_network.in_keys)
        log_prob = self.actor_network.get_dist(inputs).log_prob(action)
        if log_prob.shape == action.shape and action.ndim == len(steps) + 1:
            log_prob = log_prob.sum(-1)
        if log_prob.shape != steps:
            raise ValueError(
                f"log-prob of the actions has shape {tuple(log_prob.shape)}, expected [N, T] = "
                f"{tuple(steps)}; is the action {tuple(action.shape)} missing its action dim?"
            )
        return log_prob


def _per_step(value: torch.Tensor, name: str, steps: torch.Size) -> torch.Tensor:
    """``value`` as ``[N, T]``, accepting ``[N, T]`` or ``[N, T, 1]`` and nothing else."""
    if value.shape == steps:
        return value
    if value.shape == (*steps, 1):
        return value.squeeze(-1)
    raise ValueError(f"{name} has shape {tuple(value.shape)}, expected {tuple(steps)} or [N, T, 1]")
