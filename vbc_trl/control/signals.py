"""What a control cycle tells a learner, as pure numpy: the paper's eq. 15 observation and its
eq. 17 reward. The TorchRL env, the Gymnasium env and the numpy rollouts all take them from
here.

Eq. 15, ``(e_x, de_x/dt, e_y, de_y/dt)``: the mean feature error along image x and y over the
found markers, normalised by the image width and height, and its rate per second.

Eq. 17 with ``R = reward_scale``: ``-R/2 * sum_i (|e_i| + |de_i/dt|) / (N * diag)``, pixels and
pixels per second over the image diagonal; ``failure_reward`` replaces it on a failed step (a
marker lost, or the step limit reached).
"""

from __future__ import annotations

import numpy as np


def norm_or_zero(v: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis, 0 where undefined (a lost marker's NaN)."""
    norm = np.sqrt((v * v).sum(-1))
    return np.where(np.isnan(norm), 0.0, norm)


def mean_feature_error(s: np.ndarray, found: np.ndarray, s_star: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``(B, 2)``: the mean of ``s - s_star`` over the found markers of each robot, divided by
    the image size ``scale = (W, H)``; zero when no marker is found."""
    total = np.where(found[..., None], s - s_star, 0.0).sum(axis=-2)
    count = found.sum(axis=-1, keepdims=True)
    return total / np.maximum(count, 1) / scale


def observation(mean_error: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """Eq. 15 from the mean error and its rate, each ``(B, 2)``: ``(B, 4)``."""
    return np.stack((mean_error[:, 0], rate[:, 0], mean_error[:, 1], rate[:, 1]), axis=-1)


class ServoSignals:
    """Eq. 15 and eq. 17 of B robots, with the previous cycle's features they need.

    Args:
        s_star: ``(N, 2)`` desired features (px).
        image_size: ``(W, H)`` px.
        dt: control period (s).
        reward_scale: ``R`` of eq. 17.
        failure_reward: the reward of a failed step.
    """

    def __init__(self, s_star: np.ndarray, image_size, dt: float, *, reward_scale: float = 10.0,
                 failure_reward: float = -10.0) -> None:
        self.s_star = np.asarray(s_star, dtype=np.float64)
        self.scale = np.array(image_size, dtype=np.float64)
        self.diagonal = float(np.hypot(*image_size))
        self.dt = float(dt)
        self.reward_scale = float(reward_scale)
        self.failure_reward = float(failure_reward)
        self._previous_mean_error: np.ndarray | None = None
        self._previous_s: np.ndarray | None = None

    def reset(self, s: np.ndarray, found: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """The observation after a reset of the robots in ``mask``: their rate is zero."""
        if self._previous_s is None:
            self._previous_s = s.copy()
            self._previous_mean_error = np.zeros((len(s), 2))
        self._previous_s[mask] = s[mask]
        mean_error = mean_feature_error(s, found, self.s_star, self.scale)
        self._previous_mean_error[mask] = mean_error[mask]
        return observation(mean_error, np.zeros((len(s), 2)))

    def step(self, s: np.ndarray, found: np.ndarray, failed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(observation (B, 4), reward (B,))`` of a step that measured ``s``, ``found``;
        ``failed`` ``(B,)`` marks the failed steps."""
        mean_error = mean_feature_error(s, found, self.s_star, self.scale)
        rate = (mean_error - self._previous_mean_error) / self.dt
        rate_px = (s - self._previous_s) / self.dt
        self._previous_mean_error = mean_error
        self._previous_s = s.copy()
        return observation(mean_error, rate), self.reward(s, rate_px, failed)

    def reward(self, s: np.ndarray, rate_px: np.ndarray, failed: np.ndarray) -> np.ndarray:
        """Eq. 17 per robot from the features and their rate (px/s); ``failure_reward`` where
        ``failed``."""
        e = norm_or_zero(s - self.s_star)
        de = norm_or_zero(rate_px)
        shaped = -self.reward_scale / 2.0 * (e + de).sum(-1) / (len(self.s_star) * self.diagonal)
        return np.where(failed, self.failure_reward, shaped)
