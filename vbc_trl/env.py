"""The TorchRL environment: a policy picks the Jacobian mix of an IBVS controller every cycle.

Description
    B holonomic robots (``batch_size=[B]``) servo an upward camera onto four ceiling markers
    with ``v = -phi pinv(x L(s) + (1 - x) L(s*)) (s - s*)`` (paper eq. 3); the agent chooses
    ``x`` each control cycle (0.1 s). See ``vbc_trl.simulator`` for the loop it wraps.
Action Space
    ``action``: ``(B, 1)`` float32, unbounded; ``x = atan(action) / pi + 0.5`` (eq. 16).
Observation Space
    ``observation``: ``(B, 4)`` float32, eq. 15: ``(e_x, de_x/dt, e_y, de_y/dt)``, the mean
    feature error along image x and y normalised by the image width and height, and its rate
    per second. For logging: ``s``, ``s_star`` ``(B, N, 2)`` px, ``depth`` ``(B, N)`` m,
    ``found`` ``(B, N)``, ``pose`` ``(B, 3)`` (x m, y m, yaw rad), ``twist`` ``(B, 3)``
    (vx m/s, vy m/s, wz rad/s, executed last cycle), ``mix`` ``(B, 1)`` (x used last cycle;
    NaN after a reset, before any action),
    ``error_px`` ``(B, 1)``, ``cycle`` ``(B, 1)``, ``success`` and ``lost`` ``(B, 1)``; with
    ``record_images``, ``pixels`` ``(B, H, W, 3)`` uint8.
Rewards
    Eq. 17 with ``R = reward_scale``: ``-R/2 * sum_i (|e_i| + |de_i/dt|) / (N * diag)``, pixels
    and pixels per second over the image diagonal; ``failure_reward`` (-10) replaces it on a
    failed step (a marker lost, or max steps reached).
Seeding
    Robot ``r`` of an env seeded ``seed`` owns the seed ``seed + r`` (its starts and all its
    noise), so it replays a batch-1 env seeded ``seed + r``; ``set_seed`` returns ``seed + B``.
Starting State
    A start drawn from the scenario (``envs/<name>.yaml``) that sees all markers with margin,
    or ``start_pose`` ``(B, 3)`` given in the reset tensordict.
Episode End
    ``terminated``: a marker lost (failure) or the error under ``success_threshold_px`` for
    ``success_hold_cycles`` cycles (success); ``truncated``: ``max_steps`` cycles;
    ``done = terminated | truncated``.
Arguments
    See ``make_env``; physical settings are ``SimConfig`` fields.
"""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import EnvBase

from .dynamics import DynamicsConfig
from .mix import action_to_mix
from .simulator import Measurement, ServoSimulator, SimConfig


class VisualServoEnv(EnvBase):
    """IBVS with a learned Jacobian mix; see the module docstring for its sections."""

    _has_dynamic_specs = False

    def __init__(
        self,
        config: SimConfig,
        *,
        batch_size: int = 1,
        seed: int = 0,
        reward_scale: float = 10.0,
        failure_reward: float = -10.0,
        record_images: bool = False,
        device: str = "cpu",
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([int(batch_size)]))
        self.config = config
        self.reward_scale = float(reward_scale)
        self.failure_reward = float(failure_reward)
        self.record_images = bool(record_images)
        if record_images and config.features != "rendered":
            raise ValueError("record_images=True needs features='rendered'")
        self.sim = ServoSimulator(config, batch_size=int(batch_size), seed=seed)
        self._num_markers = self.sim.scenario.target.num_markers
        self._scale = np.array([config.width, config.height], dtype=np.float64)
        self._s_star = torch.as_tensor(self.sim.s_star, dtype=torch.float32, device=self.device)
        self._previous_mean_error = np.zeros((int(batch_size), 2))
        self._previous_s = None
        self._make_specs()
        self.set_seed(seed)

    # -- specs -----------------------------------------------------------------------------
    def _make_specs(self) -> None:
        B, N = self.batch_size, self._num_markers
        f32 = torch.float32

        def unbounded(*shape, dtype=f32):
            return Unbounded(shape=(*B, *shape), dtype=dtype, device=self.device)

        def flag(*shape):
            return Binary(shape=(*B, *shape), dtype=torch.bool, device=self.device)

        observation = {
            "observation": unbounded(4),
            "s": unbounded(N, 2),
            "s_star": unbounded(N, 2),
            "depth": unbounded(N),
            "found": flag(N),
            "pose": unbounded(3),
            "twist": unbounded(3),
            "mix": unbounded(1),
            "error_px": unbounded(1),
            "cycle": unbounded(1, dtype=torch.int64),
            "success": flag(1),
            "lost": flag(1),
        }
        if self.record_images:
            observation["pixels"] = unbounded(
                self.config.height, self.config.width, 3, dtype=torch.uint8
            )
        self.observation_spec = Composite(observation, shape=B, device=self.device)
        self.action_spec = unbounded(1)
        self.reward_spec = unbounded(1)
        self.done_spec = Composite(
            done=flag(1), terminated=flag(1), truncated=flag(1), shape=B, device=self.device
        )

    # -- seeding ---------------------------------------------------------------------------
    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Robot ``r`` draws from ``seed + r``. Returns ``seed + B``, the first seed none of
        these robots uses, so envs seeded in a chain (the workers of a collector) never share
        a stream; with ``static_seed`` returns ``seed``."""
        self._set_seed(seed)
        if seed is None or static_seed:
            return seed
        return int(seed) + self.batch_size[0]

    def _set_seed(self, seed: int | None) -> None:
        self.sim.seed(seed)

    # -- observation and reward hooks ------------------------------------------------------
    def _mean_error(self, m: Measurement) -> np.ndarray:
        """Mean feature error along x and y, over the found markers, normalised by image size."""
        found = m.found[..., None]
        count = found.sum(axis=-2)
        total = np.where(found, m.s - self.sim.s_star, 0.0).sum(axis=-2)
        mean = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
        return mean / self._scale

    def _compute_reward(self, m: Measurement, rate_px: np.ndarray) -> np.ndarray:
        """Eq. 17, per robot; failure steps get ``failure_reward``."""
        e = np.nan_to_num(np.linalg.norm(m.s - self.sim.s_star, axis=-1), nan=0.0)
        de = np.nan_to_num(np.linalg.norm(rate_px, axis=-1), nan=0.0)
        shaped = -self.reward_scale / 2.0 * (e + de).sum(-1) / (
            self._num_markers * self.sim.camera.diagonal
        )
        failed = m.lost | m.truncated
        return np.where(failed, self.failure_reward, shaped)

    def _make_tensordict(
        self, m: Measurement, mix: np.ndarray, mean_error: np.ndarray, rate: np.ndarray
    ) -> TensorDict:
        obs = np.stack(
            (mean_error[:, 0], rate[:, 0], mean_error[:, 1], rate[:, 1]), axis=-1
        )
        B = self.batch_size

        def t(x, dtype=torch.float32):
            return torch.as_tensor(np.asarray(x), dtype=dtype, device=self.device)

        out = {
            "observation": t(obs),
            "s": t(m.s),
            "s_star": self._s_star.expand(*B, *self._s_star.shape).clone(),
            "depth": t(m.depth),
            "found": t(m.found, torch.bool),
            "pose": t(m.pose),
            "twist": t(m.twist),
            "mix": t(mix).reshape(*B, 1),
            "error_px": t(m.error_px).reshape(*B, 1),
            "cycle": t(m.cycle, torch.int64).reshape(*B, 1),
            "success": t(m.success, torch.bool).reshape(*B, 1),
            "lost": t(m.lost, torch.bool).reshape(*B, 1),
        }
        if self.record_images:
            out["pixels"] = t(np.stack(self.sim.last_rgb), torch.uint8)
        terminated = m.lost | m.success
        out["terminated"] = t(terminated, torch.bool).reshape(*B, 1)
        out["truncated"] = t(m.truncated, torch.bool).reshape(*B, 1)
        out["done"] = t(terminated | m.truncated, torch.bool).reshape(*B, 1)
        return TensorDict(out, batch_size=B, device=self.device)

    # -- the EnvBase contract --------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = np.ones(B, dtype=bool)
        starts = None
        if tensordict is not None:
            if "_reset" in tensordict.keys():
                mask = tensordict.get("_reset").reshape(B).cpu().numpy().astype(bool)
            if "start_pose" in tensordict.keys():
                starts = tensordict.get("start_pose").reshape(B, 3).cpu().double().numpy()
        m = self.sim.reset(mask, starts)
        self._previous_s = m.s.copy() if self._previous_s is None else self._previous_s
        self._previous_s[mask] = m.s[mask]
        mean_error = self._mean_error(m)
        self._previous_mean_error[mask] = mean_error[mask]
        rate = np.zeros((B, 2))
        mix = np.full(B, np.nan)
        return self._make_tensordict(m, mix, mean_error, rate)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").reshape(-1).detach().cpu().double().numpy()
        mix = action_to_mix(action)
        m = self.sim.step(mix)
        dt = self.config.control_period
        mean_error = self._mean_error(m)
        rate = (mean_error - self._previous_mean_error) / dt
        rate_px = (m.s - self._previous_s) / dt
        self._previous_mean_error = mean_error
        self._previous_s = m.s.copy()
        out = self._make_tensordict(m, mix, mean_error, rate)
        reward = self._compute_reward(m, rate_px)
        out.set("reward", torch.as_tensor(reward, dtype=torch.float32).reshape(*self.batch_size, 1))
        return out

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.sim.close()
        super().close(raise_if_closed=raise_if_closed)


_ENV_ARGS = ("reward_scale", "failure_reward", "record_images", "device")


def _dynamics_from(value) -> DynamicsConfig:
    if isinstance(value, DynamicsConfig):
        return value
    if value in ("ideal", "off", False):
        return DynamicsConfig.ideal()
    if value in ("default", "on", True, None):
        return DynamicsConfig()
    if isinstance(value, dict):
        return DynamicsConfig(**value)
    raise ValueError(
        f"dynamics={value!r} is not allowed: 'on', 'off', a dict of DynamicsConfig fields "
        "or a DynamicsConfig"
    )


def make_env(
    scenario: str = "paper",
    features: str = "rendered",
    seed: int = 0,
    *,
    batch_size: int = 1,
    **overrides,
) -> VisualServoEnv:
    """Build the env. ``overrides`` are ``SimConfig`` fields (``gain``, ``width``,
    ``dynamics`` as ``"on"``/``"off"``/dict, ``motion``, ...) or env arguments
    (``reward_scale``, ``failure_reward``, ``record_images``, ``device``). ``motion``
    defaults to ``pybullet`` for rendered features and to the kinematic twin for analytic."""
    sim_fields = {f.name for f in fields(SimConfig)}
    unknown = set(overrides) - sim_fields - set(_ENV_ARGS)
    if unknown:
        allowed = ", ".join(sorted(sim_fields | set(_ENV_ARGS)))
        raise ValueError(f"unknown env option(s) {', '.join(sorted(unknown))}: allowed are {allowed}")
    env_kwargs = {k: overrides.pop(k) for k in _ENV_ARGS if k in overrides}
    if "dynamics" in overrides:
        overrides["dynamics"] = _dynamics_from(overrides["dynamics"])
    overrides.setdefault("motion", "pybullet" if features == "rendered" else "kinematic")
    config = SimConfig(scenario=scenario, features=features, **overrides)
    return VisualServoEnv(config, batch_size=batch_size, seed=seed, **env_kwargs)
