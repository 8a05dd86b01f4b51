"""What a control cycle tells a learner, as pure numpy: the observation and the reward. The
TorchRL env, the Gymnasium env and the numpy rollouts all take them from here.

Observations (``options.OBSERVATIONS``):

* ``paper``, eq. 15, ``(e_x, de_x/dt, e_y, de_y/dt)``: the mean feature error along image x and
  y over the found markers, normalised by the image width and height, and its rate per second;
* ``full``: eq. 15 and what a gain scheduler needs, ``||L^+ e||_inf`` (of the current matrix,
  velocity units), ``log(||e|| / diag)``, the previous executed twist, and how much of the
  last command was executed (``||v_executed|| / ||v_commanded||``, 1 unsaturated);
* ``preference``: ``full`` and the episode's fluctuation weight, so that one policy can serve
  every trade-off between speed and smoothness (each robot's weight is set at its reset).

The reward is eq. 17 with ``R = reward_scale``, ``-R/2 * sum_i (|e_i| + |de_i/dt|) / (N * diag)``
(pixels and pixels per second over the image diagonal), plus ``-w_fluctuation * ||v_t -
v_(t-1)||_1`` of the executed twists (``w_fluctuation`` per robot), minus ``step_cost`` per
cycle (so that the return counts the cycles, which eq. 17 barely does once the error is
small); ``failure_reward`` replaces it on a failed step (a marker lost, or the step limit
reached). Its terms are reported apart (``RewardTerms``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim.reductions import axis_all, axis_norm, axis_sum
from ..sim.state import array


def observation_size(observation: str, twist_dim: int) -> int:
    """Entries of an observation: eq. 15's four; for ``full`` three more plus the twist; for
    ``preference`` one more still, the weight."""
    return {"paper": 4, "full": 7 + int(twist_dim), "preference": 8 + int(twist_dim)}[observation]


def norm_or_zero(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis, 0 where undefined (a lost marker's NaN)."""
    return np.fmax(axis_norm(v), 0.0)  # a norm is >= +0.0; fmax takes 0.0 for NaN


def mean_feature_error(s: np.ndarray, found: np.ndarray, s_star: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``(B, 2)``: the mean of ``s - s_star`` over the found markers of each robot that have a
    measurement, divided by the image size ``scale = (W, H)``; zero when there is none. (With
    latency a marker found in the newest image can still have the NaN of an older loss.)"""
    finite = np.isfinite(s)
    if found.all() and finite.all():  # every marker counts: the same sums, without the masking
        return axis_sum(s - s_star, -2) / found.shape[-1] / scale
    valid = found & axis_all(finite, -1)
    total = axis_sum(np.where(valid[..., None], s - s_star, 0.0), -2)
    count = axis_sum(valid, -1)[..., None]
    return total / np.maximum(count, 1) / scale


def observation(mean_error: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Eq. 15 from the mean error and its rate, each ``(B, 2)``: ``(B, 4)``."""
    out = np.empty((len(mean_error), 4))
    out[:, 0::2] = mean_error
    out[:, 1::2] = rate
    return out


@dataclass
class Scheduling:
    """What the ``full`` observation adds, per robot: ``e1_inf`` ``(B,)`` (``||L^+ e||_inf``),
    the executed twist ``(B, D)`` and the commanded one."""

    e1_inf: np.ndarray
    twist: np.ndarray
    command: np.ndarray


@dataclass
class RewardTerms:
    """The terms of the reward ``(B,)``, each zero on a failed step, where ``failure`` holds
    ``failure_reward``: error, rate, fluctuation and time sum to the shaped reward."""

    error: np.ndarray
    rate: np.ndarray
    fluctuation: np.ndarray
    time: np.ndarray
    failure: np.ndarray


class ServoSignals:
    """Eq. 15 and eq. 17 of B robots, with the previous cycle's features they need.

    Args:
        s_star: ``(N, 2)`` desired features (px).
        image_size: ``(W, H)`` px.
        dt: control period (s).
        reward_scale: ``R`` of eq. 17.
        failure_reward: the reward of a failed step.
        w_fluctuation: weight of the fluctuation term, of every robot until ``reset`` sets
            its own.
        step_cost: the cost of a cycle that did not fail.
    """

    def __init__(self, s_star: np.ndarray, image_size, dt: float, *, reward_scale: float = 10.0,
                 failure_reward: float = -10.0, w_fluctuation: float = 0.0,
                 step_cost: float = 0.0, observation: str = "paper") -> None:
        self.s_star = np.asarray(s_star, dtype=np.float64)
        self.scale = np.array(image_size, dtype=np.float64)
        self.diagonal = float(np.hypot(*image_size))
        self.dt = float(dt)
        self.reward_scale = float(reward_scale)
        self.failure_reward = float(failure_reward)
        self.w_fluctuation = float(w_fluctuation)
        self.weights: np.ndarray | None = None  # (B,) each robot's weight, once reset
        self.step_cost = float(step_cost)
        self.observation = observation
        self._previous_mean_error: np.ndarray | None = None
        self._previous_s: np.ndarray | None = None
        self._previous_twist: np.ndarray | None = None  # NaN: no twist yet this episode
        self.terms: RewardTerms | None = None

    def state_spec(self, batch_size: int, twist_dim: int | None) -> dict:
        """The entries of ``state_dict`` for B robots: the previous cycle's features and mean
        error, each robot's fluctuation weight, and its previous twist when the signals are
        given the steps' twists (``twist_dim``; ``None``: they are not)."""
        B = batch_size
        spec = {"previous_s": array(np.float64, B, *self.s_star.shape),
                "previous_mean_error": array(np.float64, B, 2), "weights": array(np.float64, B)}
        if twist_dim is not None:
            spec["previous_twist"] = array(np.float64, B, twist_dim)
        return spec

    def state_dict(self) -> dict:
        """What the next cycle's signals depend on (after the first ``reset``)."""
        if self._previous_s is None:
            raise ValueError("servo signals have no state before their first reset")
        state = {"previous_s": self._previous_s.copy(), "previous_mean_error": self._previous_mean_error.copy(),
                 "weights": self.weights.copy()}
        if self._previous_twist is not None:
            state["previous_twist"] = self._previous_twist.copy()
        return state

    def load_state_dict(self, state: dict) -> None:
        """Go on from ``state``, a ``state_dict`` checked against ``state_spec``."""
        self._previous_s = state["previous_s"].copy()
        self._previous_mean_error = state["previous_mean_error"].copy()
        self.weights = state["weights"].copy()
        twist = state.get("previous_twist")
        self._previous_twist = None if twist is None else twist.copy()

    def reset(self, s: np.ndarray, found: np.ndarray, mask: np.ndarray,
              scheduling: Scheduling | None = None, weights: np.ndarray | None = None) -> np.ndarray:
        """The observation after a reset of the robots in ``mask``: their rate is zero; their
        fluctuation weight ``weights[mask]`` (default: ``w_fluctuation``)."""
        if self._previous_s is None:
            self._previous_s = s.copy()
            self._previous_mean_error = np.zeros((len(s), 2))
            self.weights = np.full(len(s), self.w_fluctuation)
        if weights is not None:
            self.weights[mask] = np.asarray(weights, dtype=np.float64)[mask]
        self._previous_s[mask] = s[mask]
        mean_error = mean_feature_error(s, found, self.s_star, self.scale)
        self._previous_mean_error[mask] = mean_error[mask]
        if scheduling is not None:
            if self._previous_twist is None:
                self._previous_twist = np.full(scheduling.twist.shape, np.nan)
            self._previous_twist[mask] = np.nan
        return self._observation(s, mean_error, np.zeros((len(s), 2)), scheduling)

    def step(self, s: np.ndarray, found: np.ndarray, failed: np.ndarray,
             scheduling: Scheduling | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(observation, reward (B,))`` of a step that measured ``s``, ``found``; ``failed``
        ``(B,)`` marks the failed steps. ``scheduling`` (needed by the ``full`` observation
        and the fluctuation term) describes the step's twists; ``terms`` keeps the reward's."""
        mean_error = mean_feature_error(s, found, self.s_star, self.scale)
        rate = (mean_error - self._previous_mean_error) / self.dt
        rate_px = (s - self._previous_s) / self.dt
        self._previous_mean_error = mean_error
        self._previous_s = s.copy()
        fluctuation = np.zeros(len(s))
        if scheduling is not None:
            previous = self._previous_twist
            change = axis_sum(np.abs(scheduling.twist - previous))
            fluctuation = -self.weights * np.nan_to_num(change, nan=0.0)
            self._previous_twist = scheduling.twist.copy()
        reward = self.reward(s, rate_px, failed, fluctuation)
        return self._observation(s, mean_error, rate, scheduling), reward

    def _observation(self, s, mean_error, rate, scheduling: Scheduling | None) -> np.ndarray:
        obs = observation(mean_error, rate)
        if self.observation == "paper":
            return obs
        error = norm_or_zero((s - self.s_star).reshape(len(s), -1)) / self.diagonal
        executed = axis_norm(scheduling.twist)
        commanded = axis_norm(scheduling.command)
        executed_share = np.where(commanded > 0, executed / np.where(commanded > 0, commanded, 1.0), 1.0)
        columns = [obs, scheduling.e1_inf[:, None], np.log(error + 1e-9)[:, None], scheduling.twist,
                   executed_share[:, None]]
        if self.observation == "preference":
            columns.append(self.weights[:, None])
        return np.concatenate(columns, axis=-1)

    def reward(self, s: np.ndarray, rate_px: np.ndarray, failed: np.ndarray,
               fluctuation: np.ndarray | None = None) -> np.ndarray:
        """Eq. 17 per robot from the features and their rate (px/s), plus the ``fluctuation``
        term (``(B,)``, default none), minus ``step_cost``; ``failure_reward`` where ``failed``.
        Sets ``terms``."""
        e = norm_or_zero(s - self.s_star)
        de = norm_or_zero(rate_px)
        scale = -self.reward_scale / 2.0
        denominator = len(self.s_star) * self.diagonal
        shaped = scale * axis_sum(e + de) / denominator
        fluctuation = np.zeros(len(s)) if fluctuation is None else fluctuation
        shaped = shaped + fluctuation
        if self.step_cost:
            shaped = shaped - self.step_cost
        ok = ~np.asarray(failed, dtype=bool)
        self.terms = RewardTerms(error=np.where(ok, scale * axis_sum(e) / denominator, 0.0),
                                 rate=np.where(ok, scale * axis_sum(de) / denominator, 0.0),
                                 fluctuation=np.where(ok, fluctuation, 0.0),
                                 time=np.where(ok, -self.step_cost, 0.0),
                                 failure=np.where(ok, 0.0, self.failure_reward))
        return np.where(failed, self.failure_reward, shaped)
