"""One robot of the closed servo loop as a Gymnasium env, for the bench's reference row: the
same loop, observation (eq. 15) and reward (eq. 17) as the TorchRL env, from
``vbc_trl.control.loop`` and ``vbc_trl.control.signals``."""

from __future__ import annotations

import gymnasium
import numpy as np

from vbc_trl.control.loop import make_loop
from vbc_trl.control.mix import action_to_mix


class ServoGymEnv(gymnasium.Env):
    """Observation ``(4,)`` float32, eq. 15; action ``(1,)`` unbounded, ``x = atan(a) / pi +
    0.5`` (eq. 16); reward eq. 17; terminated on success or a lost marker, truncated at the
    step limit."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "paper", features: str = "analytic", options=None, seed: int = 0):
        self.loop = make_loop(scenario, features, seed, **(options or {}))
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.action_space = gymnasium.spaces.Box(-np.inf, np.inf, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.loop.seed(seed)
        return self.loop.reset().observation[0].astype(np.float32), {}

    def step(self, action):
        cycle = self.loop.step(action_to_mix(np.asarray(action, dtype=np.float64).reshape(-1)[:1]))
        m = cycle.measurement
        return (cycle.observation[0].astype(np.float32), float(cycle.reward[0]),
                bool(cycle.terminated[0]), bool(m.truncated[0]), {})

    def close(self):
        self.loop.close()
