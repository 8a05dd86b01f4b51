"""Episodes of any policy in the Gymnasium env as ``EpisodeRecord``s, so that a policy trained
outside TorchRL (Stable-Baselines3, CleanRL, a script) is scored by the metrics
``recipes/evaluate.py`` prints (``vbc_trl.evaluation.metrics.summarise``: cycles, success,
fluctuation, ...), and drawn or replayed like any other method's episodes.

    records = gym_episodes(env, lambda obs: model.predict(obs, deterministic=True)[0], 20, seed=0)
    summary = summarise(records, seed=0)
"""

from __future__ import annotations

from collections.abc import Callable

import gymnasium
import numpy as np

from ..control.record import EpisodeRecord
from ..control.rollout import cycle_frame, episode_recorder

Policy = Callable[[np.ndarray], np.ndarray]


def gym_episodes(env: gymnasium.Env, policy: Policy, episodes: int, *, seed: int | None = None,
                 method: str = "policy") -> list[EpisodeRecord]:
    """``episodes`` episodes of ``policy`` (observation -> action) in ``env`` (a
    ``VisualServoGymEnv``, wrapped or not), the first reset with ``seed`` and the others
    continuing its streams (as ``gymnasium.vector`` and SB3's ``VecEnv`` reset after a done);
    each one recorded until ``terminated`` or ``truncated``."""
    servo = env.unwrapped
    records = []
    for k in range(int(episodes)):
        observation, _ = env.reset(seed=seed if k == 0 else None)
        recorder = episode_recorder(servo.loop, method)
        done = False
        while not done:
            observation, _, terminated, truncated, _ = env.step(policy(observation))
            done = terminated or truncated
            recorder.add(cycle_frame(servo.loop.cycle), np.array([done]))
        records.extend(recorder.records())
    return records
