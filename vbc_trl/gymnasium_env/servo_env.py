"""One robot of the closed servo loop as a Gymnasium env, ``vbc_trl/VisualServo-v0``.

Description
    A robot (a holonomic base under a ceiling target, or ViSP's free-flying camera, by
    scenario) servos its camera onto four markers with ``v = -lambda pinv(x L(s) + (1 - x)
    L(s*)) (s - s*)`` (paper eq. 3); the agent picks the Jacobian mix ``x``, the gain
    ``lambda`` or both every control cycle (0.1 s). It steps the same ``ServoLoop`` as the
    TorchRL env (``vbc_trl.rl.env``), and its observation and reward are the same
    (``vbc_trl.control.signals``): for one seed, scenario, options and actions, both give the
    same episodes. No torch is imported.
Action Space
    ``Box(-1, 1, (k,), float32)``, by ``action`` (``options.ACTIONS``); a component ``u``
    stands for the share ``(1 + u) / 2`` of its range (values outside ``[-1, 1]`` are clipped):
    ``mix`` ``(1,)``, the mix ``x = (1 + u) / 2`` (-1: the desired features' Jacobian, D-JM;
    0: the mean, A-JM; 1: the current, C-JM), the gain the loop's; ``gain`` ``(1,)``, the
    gain ``gain_min + (gain_max - gain_min) (1 + u) / 2`` (1/s) with the mix ``mix``;
    ``mix_gain`` ``(2,)``, mix then gain; ``residual`` ``(2,)``, both as a correction of the
    classical controller ``base`` (``u = 0`` is that controller, ``vbc_trl.control.actions``).
    The TorchRL env's unbounded action ``a`` with
    ``atan(a) / pi + 0.5`` (eq. 16) is the same command as ``u = 2 atan(a) / pi``.
Observation Space
    ``Box(-inf, inf, (n,), float32)``, by ``observation`` (``options.OBSERVATIONS``):
    ``paper`` ``(4,)``, eq. 15, ``(e_x, de_x/dt, e_y, de_y/dt)``, the mean feature error
    along image x and y over the image width and height, and its rate per second; ``full``
    ``(7 + D,)``, eq. 15, ``||L^+ e||_inf``, ``log(||e|| / diag)``, the executed twist (``D``
    = 3 planar, 6 free camera) and the executed share of the last command; ``preference``
    ``(8 + D,)``, ``full`` and the episode's fluctuation weight.
Rewards
    Eq. 17 with ``R = reward_scale``: ``-R/2 * sum_i (|e_i| + |de_i/dt|) / (N * diag)`` (pixels
    and pixels per second over the image diagonal), ``-w_fluctuation * ||v_t - v_(t-1)||_1``,
    and ``-step_cost`` per cycle; ``failure_reward`` (-10) replaces it on a failed step (a
    marker lost, or the step limit). ``info`` reports the terms one by one:
    ``reward_error``, ``reward_rate``, ``reward_fluctuation``, ``reward_time``.
Starting State
    A start drawn from the scenario (``envs/<name>.yaml``) that sees every marker with
    margin, or ``reset(options={"start_pose": pose})``: planar ``(x m, y m, yaw rad)``, free
    camera ``wMc`` ``(tx, ty, tz m, theta-u rad)``.
Episode End
    ``terminated``: the mean feature error under the scenario's ``success_threshold`` for
    ``success_hold_cycles`` cycles (``info["success"]``, and ``info["is_success"]``, the name
    SB3's ``EvalCallback`` reads), or a marker lost (``info["lost"]``);
    ``truncated``: ``max_steps`` cycles (the scenario's; the env counts them itself, no
    ``TimeLimit`` wrapper). ``info`` also holds ``cycles`` (control cycles so far),
    ``error_px`` (mean feature error, px), ``fluctuation`` (``sum_t ||v_t - v_(t-1)||_1`` of
    the executed twists so far, ``vbc_trl.evaluation.metrics.velocity_fluctuation`` at the
    episode's end) and, after a step, the ``mix`` and ``gain`` applied.
Arguments
    ``scenario`` (``options.scenario_names()`` or a ``.yaml`` path), ``features``
    (``analytic``: the pinhole projection, fast; ``rendered``: PyBullet camera and OpenCV),
    ``action``, ``observation``, ``gain_min``, ``gain_max``, ``mix``, ``base``,
    ``residual_scale``; and any ``make_loop``
    option: the loop's ``gain``, ``reward_scale``, ``failure_reward``, ``w_fluctuation``,
    ``w_fluctuation_max``, ``step_cost``, or a ``SimConfig`` field (``dynamics`` ``on``/``off``,
    ``max_steps``, ``width``, ...). A bad value raises a ``ValueError`` naming it and what is
    allowed.

Rendering: ``render_mode="rgb_array"`` draws the image plane, current against desired
features (``render``), in either feature mode.

Seeding: ``reset(seed=s)`` seeds ``np_random`` and restarts the loop's streams from ``s``
(its start and all its noise, ``vbc_trl.sim.streams``), as the TorchRL env seeded ``s``;
the first reset without a seed seeds them from ``np_random``; later resets continue them.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from ..control.actions import ActionMap
from ..control.loop import Cycle, make_loop
from ..control.signals import observation_size

#: What ``reset(options=...)`` accepts.
RESET_OPTIONS = ("start_pose",)
#: How ``render`` draws the image plane.
RENDER_BACKGROUND, RENDER_RADIUS_PX = 230, 4
CURRENT_RGB, DESIRED_RGB = (200, 30, 30), (30, 160, 30)


class VisualServoGymEnv(gymnasium.Env):
    """IBVS with a learned Jacobian mix and gain; see the module docstring for its sections."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: str = "paper", features: str = "analytic", action: str = "mix",
                 observation: str = "paper", *, gain_min: float = 0.05, gain_max: float = 8.0,
                 mix: float = 1.0, base: str = "", residual_scale: float = 4.0,
                 render_mode: str | None = None, **overrides) -> None:
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode={render_mode!r} is not allowed: choose None or "
                             f"{', '.join(self.metadata['render_modes'])}")
        self.render_mode = render_mode
        self.actions = ActionMap(action, gain_min, gain_max, mix, base, residual_scale)
        self.loop = make_loop(scenario, features, 0, observation=observation, **overrides)
        if self.loop.batch_size != 1:
            self.loop.close()
            raise ValueError("batch_size is not an option of the Gymnasium env: it is one robot; "
                             "use gymnasium.vector or the TorchRL env for batches")
        twist_dim = self.loop.sim.motion.twist_dim
        self.observation_space = spaces.Box(-np.inf, np.inf, (observation_size(observation, twist_dim),),
                                            np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (self.actions.size,), np.float32)
        self._streams_seeded = False
        self._fluctuation = 0.0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.loop.seed(seed)
        elif not self._streams_seeded:
            self.loop.seed(int(self.np_random.integers(2**63 - 1)))
        self._streams_seeded = True
        cycle = self.loop.reset(starts=_start(options))
        self._fluctuation = 0.0
        return self._observation(cycle), self._info(cycle)

    def step(self, action):
        u = np.asarray(action, dtype=np.float64)
        if u.shape != self.action_space.shape:
            raise ValueError(f"an action of shape {u.shape} is not allowed: "
                             f"must be {self.action_space.shape} (action={self.actions.action!r})")
        previous = self.loop.cycle.measurement.twist[0].copy()
        cycle = self.loop.step(*self.actions.command((np.clip(u, -1.0, 1.0)[None] + 1.0) / 2.0))
        if cycle.measurement.cycle[0] > 1:
            self._fluctuation += float(np.abs(cycle.measurement.twist[0] - previous).sum())
        info = self._info(cycle)
        terms = cycle.terms
        info.update(mix=float(cycle.mix[0]), gain=float(cycle.gain[0]),
                    reward_error=float(terms.error[0]), reward_rate=float(terms.rate[0]),
                    reward_fluctuation=float(terms.fluctuation[0]), reward_time=float(terms.time[0]))
        return (self._observation(cycle), float(cycle.reward[0]), bool(cycle.terminated[0]),
                bool(cycle.measurement.truncated[0]), info)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``, the image plane ``(H, W, 3)`` uint8: the desired
        features as green rings, the found current ones as red discs (ViSP's display of a
        point-feature task); otherwise ``None``."""
        if self.render_mode != "rgb_array":
            return None
        import cv2

        config, m = self.loop.config, self.loop.cycle.measurement
        image = np.full((config.height, config.width, 3), RENDER_BACKGROUND, dtype=np.uint8)
        for u, v in self.loop.sim.s_star:
            cv2.circle(image, (round(u), round(v)), RENDER_RADIUS_PX, DESIRED_RGB, 1, cv2.LINE_8)
        for (u, v), found in zip(m.s[0], m.found[0], strict=True):
            if found and np.isfinite(u) and np.isfinite(v):
                cv2.circle(image, (round(u), round(v)), RENDER_RADIUS_PX, CURRENT_RGB, -1, cv2.LINE_8)
        return image

    def _observation(self, cycle: Cycle) -> np.ndarray:
        return cycle.observation[0].astype(np.float32)

    def _info(self, cycle: Cycle) -> dict[str, Any]:
        m = cycle.measurement
        success = bool(m.success[0])
        return {"success": success, "is_success": success, "lost": bool(m.lost[0]),
                "cycles": int(m.cycle[0]), "error_px": float(m.error_px[0]),
                "fluctuation": self._fluctuation}

    def close(self) -> None:
        self.loop.close()


def _start(options: dict[str, Any] | None) -> np.ndarray | None:
    """The ``(1, P)`` start pose of ``reset``'s options, or ``None`` for a drawn start."""
    unknown = sorted(set(options or {}) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"reset option(s) {', '.join(map(repr, unknown))} not allowed: "
                         f"allowed are {', '.join(RESET_OPTIONS)}")
    if not options or options.get("start_pose") is None:
        return None
    return np.asarray(options["start_pose"], dtype=np.float64).reshape(1, -1)
