"""The TorchRL environment: a policy picks the Jacobian mix of an IBVS controller every cycle.

Description
    B holonomic robots (``batch_size=[B]``) servo an upward camera onto four ceiling markers
    with ``v = -phi pinv(x L(s) + (1 - x) L(s*)) (s - s*)`` (paper eq. 3); the agent chooses
    ``x`` each control cycle (0.1 s). It wraps the closed loop of ``vbc_trl.control.loop``.
Action Space
    ``action``: float32, unbounded, by ``action`` (``options.ACTIONS``): ``mix`` ``(B, 1)``,
    ``x = atan(a) / pi + 0.5`` (eq. 16), the gain the loop's; ``gain`` ``(B, 1)``, the gain
    ``gain_min + (gain_max - gain_min) (atan(a) / pi + 0.5)`` (1/s) with the mix ``mix``;
    ``mix_gain`` ``(B, 2)``, both; ``residual`` ``(B, 2)``, both as a correction of the
    classical controller ``base`` (``a = 0`` is that controller) by up to ``residual_scale``
    times its gain (``vbc_trl.control.actions``, which the Gymnasium env shares with its
    bounded action ``u = 2 atan(a) / pi``).
Observation Space
    ``observation``: float32, by ``observation`` (``options.OBSERVATIONS``): ``paper``
    ``(B, 4)``, eq. 15: ``(e_x, de_x/dt, e_y, de_y/dt)``, the mean feature error along image x
    and y normalised by the image width and height, and its rate per second; ``full``
    ``(B, 7 + D)``, eq. 15 and ``||L^+ e||_inf``, ``log(||e|| / diag)``, the executed twist and
    the executed share of the last command (``vbc_trl.control.signals``). For logging: ``s``,
    ``s_star`` ``(B, N, 2)`` px, ``depth`` ``(B, N)`` m, ``found`` ``(B, N)``, ``pose``
    ``(B, P)`` (planar: x m, y m, yaw rad; free camera: ``wMc`` translation and theta-u),
    ``twist`` ``(B, D)`` (executed last cycle), ``mix`` and ``gain`` ``(B, 1)`` (used last
    cycle; NaN after a reset, before any action), ``reward_terms`` ``(B, 4)`` (the reward's
    error, rate, fluctuation and time terms; zero after a reset), ``error_px`` ``(B, 1)``,
    ``cycle`` ``(B, 1)``, ``success`` and ``lost`` ``(B, 1)``; with ``record_images``,
    ``pixels`` ``(B, H, W, 3)`` uint8. ``exploration`` ``(B, A)``: standard normals from each
    robot's own exploration stream, one row per cycle, from which a sampling policy draws its
    action (``vbc_trl.rl.actors``). With ``entries="training"`` only ``TRAINING_ENTRIES``
    (what the learners read: ``observation``, ``exploration``, ``cycle``, ``success``,
    ``lost``), which the recipes' collectors use: every entry costs TorchRL time per step.
Rewards
    Eq. 17 with ``R = reward_scale``: ``-R/2 * sum_i (|e_i| + |de_i/dt|) / (N * diag)``, pixels
    and pixels per second over the image diagonal, plus ``-w_fluctuation * ||v_t -
    v_(t-1)||_1``, minus ``step_cost`` per cycle; ``failure_reward`` (-10) replaces it on a failed step (a marker lost, or
    max steps reached). Observation and reward are computed by ``vbc_trl.control.signals``.
Seeding
    Robot ``r`` of an env seeded ``seed`` owns the seed ``seed + r`` (its starts, all its
    noise and its exploration), so it replays a batch-1 env seeded ``seed + r``; ``set_seed``
    returns ``seed + B``. With ``group_seeds`` (one per group of ``B / G`` robots, the training
    seeds of a batched job), robot ``r`` of group ``k`` owns ``group_seeds[k] + (seed -
    group_seeds[0]) + r`` and ``set_seed`` returns ``seed + B / G``: group ``k`` of a chain of
    envs (a collector's workers) seeded from ``group_seeds[0]`` replays the same chain of
    ``B / G``-robot envs seeded from ``group_seeds[k]``.
Starting State
    A start drawn from the scenario (``vbc_trl.sim.scenarios``) that sees all markers with margin,
    or ``start_pose`` ``(B, 3)`` given in the reset tensordict.
Episode End
    ``terminated``: a marker lost (failure) or the error under ``success_threshold`` for
    ``success_hold_cycles`` cycles (success); ``truncated``: ``max_steps`` cycles;
    ``done = terminated | truncated``.
Arguments
    See ``make_env``; physical settings are ``SimConfig`` fields, the gain is the loop's.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Composite, Unbounded
from torchrl.envs import EnvBase

from ..control.actions import ActionMap
from ..control.loop import Cycle, ServoLoop, make_loop
from ..control.mix import action_to_mix
from ..control.signals import observation_size
from ..sim.streams import robot_seeds
from ..store import options


class VisualServoEnv(EnvBase):
    """IBVS with a learned Jacobian mix; see the module docstring for its sections."""

    _has_dynamic_specs = False

    def __init__(
        self,
        loop: ServoLoop,
        *,
        seed: int = 0,
        action: str = "mix",
        gain_min: float = 0.05,
        gain_max: float = 8.0,
        mix: float = 1.0,
        base: str = "",
        residual_scale: float = 4.0,
        group_seeds: tuple[int, ...] = (),
        record_images: bool = False,
        entries: str = "all",
        device: str = "cpu",
    ) -> None:
        super().__init__(device=device, batch_size=torch.Size([loop.batch_size]))
        self.actions = ActionMap(action, gain_min, gain_max, mix, base, residual_scale)
        self.loop = loop
        self.sim = loop.sim
        self.config = config = loop.config
        self.record_images = bool(record_images)
        self.entries = options.choice("entries", entries, options.ENV_ENTRIES)
        if record_images and config.features != "rendered":
            raise ValueError("record_images=True needs features='rendered'")
        if record_images and config.render_window == "markers":
            raise ValueError(
                "record_images=True with render_window='markers' is not allowed: the board would "
                "be cut at the markers' window; use render_window='target' or 'full'"
            )
        self._num_markers = self.sim.scenario.num_markers
        B = loop.batch_size
        self.group_seeds = tuple(int(s) for s in group_seeds)
        if self.group_seeds and B % len(self.group_seeds):
            raise ValueError(f"{B} robots do not split into {len(self.group_seeds)} seed groups")
        self._s_star_rows = np.broadcast_to(self.sim.s_star, (B, *self.sim.s_star.shape))
        self._no_gain = np.full(B, np.nan)  # the gain and reward terms of a reset
        self._no_terms = np.zeros((B, 4))
        self._make_specs()
        self.sim.streams.set_exploration_width(self.actions.size)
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
            "observation": unbounded(observation_size(self.loop.signals.observation,
                                                      self.sim.motion.twist_dim)),
            "s": unbounded(N, 2),
            "s_star": unbounded(N, 2),
            "depth": unbounded(N),
            "found": flag(N),
            "pose": unbounded(self.sim.motion.pose_dim),
            "twist": unbounded(self.sim.motion.twist_dim),
            "mix": unbounded(1),
            "gain": unbounded(1),
            "reward_terms": unbounded(4),
            "error_px": unbounded(1),
            "exploration": unbounded(self.actions.size),
            "cycle": unbounded(1, dtype=torch.int64),
            "success": flag(1),
            "lost": flag(1),
        }
        if self.entries == "training":
            observation = {key: observation[key] for key in TRAINING_ENTRIES}
        if self.record_images:
            observation["pixels"] = unbounded(
                self.config.height, self.config.width, 3, dtype=torch.uint8
            )
        self.observation_spec = Composite(observation, shape=B, device=self.device)
        self.action_spec = unbounded(self.actions.size)
        self.reward_spec = unbounded(1)
        self.done_spec = Composite(
            done=flag(1), terminated=flag(1), truncated=flag(1), shape=B, device=self.device
        )
        self._packing = _packing(self.observation_spec, self.done_spec, B)

    # -- seeding ---------------------------------------------------------------------------
    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Robot ``r`` draws from ``seed + r`` (by seed group: the module doc). Returns ``seed +
        B`` (``seed + B / G``), the first seed none of these robots uses, so envs seeded in a
        chain (the workers of a collector) never share a stream; with ``static_seed`` returns
        ``seed``."""
        self._set_seed(seed)
        if seed is None or static_seed:
            return seed
        return int(seed) + self.batch_size[0] // max(1, len(self.group_seeds))

    def _set_seed(self, seed: int | None) -> None:
        if seed is None or not self.group_seeds:
            self.loop.seed(seed)
            return
        per_group = self.batch_size[0] // len(self.group_seeds)
        offset = int(seed) - self.group_seeds[0]
        self.sim.seed_robots(np.concatenate([robot_seeds(base + offset, per_group) for base in self.group_seeds]))

    def _exploration(self, mask: np.ndarray | None) -> np.ndarray:
        """The next exploration rows of the robots in ``mask`` (all: ``None``), zeros in the
        others' rows."""
        B = self.batch_size[0]
        robots = np.arange(B) if mask is None else np.flatnonzero(mask)
        if mask is None:
            return self.sim.streams.exploration(robots)
        rows = np.zeros((B, self.actions.size))
        rows[robots] = self.sim.streams.exploration(robots)
        return rows

    # -- output ------------------------------------------------------------------------------
    def _make_tensordict(self, cycle: Cycle, explored: np.ndarray | None = None,
                         keep: tuple[TensorDictBase, np.ndarray] | None = None) -> TensorDict:
        """The env's output. The entries of each dtype are written into one fresh numpy array
        (cast on the way in) and handed out as views of it (numpy views: cheaper than
        torch's). ``explored``: the robots (``(B,)`` bool; all: ``None``) that draw their next
        exploration row. ``keep = (tensordict, rows)``: the rows ``rows`` (``(B,)`` bool) of
        every entry but the images are copied from that (CPU) tensordict's instead."""
        B = self.batch_size[0]
        m, terms = cycle.measurement, cycle.terms
        terminated = cycle.terminated
        values = {
            "observation": cycle.observation,
            "s": m.s, "s_star": self._s_star_rows, "depth": m.depth, "found": m.found,
            "pose": m.pose, "twist": m.twist, "mix": cycle.mix, "exploration": self._exploration(explored),
            "gain": self._no_gain if cycle.gain is None else cycle.gain,
            "reward_terms": self._no_terms if terms is None
            else (terms.error, terms.rate, terms.fluctuation, terms.time),
            "error_px": m.error_px, "cycle": m.cycle, "success": m.success, "lost": m.lost,
            "terminated": terminated, "truncated": m.truncated, "done": terminated | m.truncated,
            "reward": cycle.reward,  # None after a reset
        }
        out = {}
        for dtype, width, group in self._packing:
            packed = np.empty((B, width), dtype)
            for key, columns, shape in group:
                value = values[key]
                if value is None:
                    continue
                if type(value) is tuple:  # columns given one by one
                    for column, part in zip(range(columns.start, columns.stop), value, strict=True):
                        packed[:, column] = part
                else:
                    packed[:, columns] = value.reshape(B, -1)
                if keep is not None:
                    np.copyto(packed[:, columns], keep[0].get(key).numpy().reshape(B, -1),
                              where=keep[1][:, None])
                out[key] = torch.from_numpy(packed[:, columns].reshape(shape))
        if self.record_images:  # every robot's newest image: a reset leaves the others' as they are
            out["pixels"] = torch.from_numpy(np.stack(self.sim.last_rgb))
        return self._as_tensordict(out)

    def _as_tensordict(self, entries: dict) -> TensorDict:
        """The output tensordict. On the CPU it is built without TensorDict's per-entry checks,
        as TorchRL's ``GymLikeEnv`` builds its own once its output is known to match: every
        entry here has its spec's dtype and shape (``check_env_specs`` verifies it); on
        another device the checked constructor moves the entries there."""
        if self.device.type == "cpu":
            return TensorDict._new_unsafe(entries, batch_size=self.batch_size, device=self.device)
        return TensorDict(entries, batch_size=self.batch_size, device=self.device)

    # -- the EnvBase contract --------------------------------------------------------------
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.batch_size[0]
        mask = None
        starts = None
        if tensordict is not None:
            if "_reset" in tensordict.keys():
                mask = tensordict.get("_reset").reshape(B).cpu().numpy().astype(bool)
            if "start_pose" in tensordict.keys():
                starts = tensordict.get("start_pose").reshape(B, -1).cpu().double().numpy()
        return self._make_tensordict(self.loop.reset(mask, starts), explored=mask)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu().double().numpy()
        mix, gain = self.actions.command(action_to_mix(action.reshape(self.batch_size[0], -1)))
        return self._make_tensordict(self.loop.step(mix, gain))

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``EnvBase.maybe_reset``: the robots done in ``tensordict`` (a ``step_mdp`` output)
        get a fresh start, the others keep their entries. TorchRL's version writes a
        ``_reset`` mask, merges the whole tensordict entry by entry with ``where`` and
        re-checks the done flags, which at 256 robots costs about what resetting them does;
        here the kept rows are copied while the reset output is packed, the same values
        (``tests/rl/test_env.py`` checks a collector's batches against TorchRL's version).
        Entries the reset does not write (the action) are left as they are, where TorchRL's
        version writes zeros into the reset robots' rows. With ``run_type_checks`` or off the
        CPU, TorchRL's version runs."""
        if self.run_type_checks or self.device.type != "cpu":
            return super().maybe_reset(tensordict)
        done = tensordict.get("done", None)
        if done is None:
            return tensordict
        mask = done.numpy().reshape(-1)
        if not mask.any():
            return tensordict
        return tensordict.update(self._make_tensordict(self.loop.reset(mask), explored=mask, keep=(tensordict, ~mask)))

    def _step_proc_data(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        """TorchRL reshapes the reward and fills missing done entries here; ``_make_tensordict``
        gives every done entry and the reward in their specs' shapes, so only the type checks
        of ``run_type_checks`` remain to run."""
        if self.run_type_checks:
            return super()._step_proc_data(next_tensordict)
        return next_tensordict

    def close(self, *, raise_if_closed: bool = True) -> None:
        self.loop.close()
        super().close(raise_if_closed=raise_if_closed)


_NUMPY_DTYPES = {torch.float32: np.float32, torch.bool: np.bool_, torch.int64: np.int64}


def _packing(observation_spec: Composite, done_spec: Composite, B: torch.Size) -> list:
    """How ``_make_tensordict`` packs the env's entries: ``[(numpy dtype, columns, [(key,
    columns, shape)])]``, in spec order, the reward last; images stay apart."""
    entries = [
        (key, spec.dtype, tuple(spec.shape[len(B) :]))
        for specs in (observation_spec, done_spec)
        for key, spec in specs.items()
        if key != "pixels"
    ] + [("reward", torch.float32, (1,))]
    packing = []
    for dtype in dict.fromkeys(d for _, d, _ in entries):
        start, group = 0, []
        for key, _, shape in (e for e in entries if e[1] == dtype):
            group.append((key, slice(start, start + math.prod(shape)), (B[0], *shape)))
            start += math.prod(shape)
        packing.append((_NUMPY_DTYPES[dtype], start, group))
    return packing


ENV_ARGS = ("action", "gain_min", "gain_max", "mix", "base", "residual_scale", "group_seeds", "record_images",
            "entries", "device")
#: The entries of an env made with ``entries="training"``, besides the done flags and the reward.
TRAINING_ENTRIES = ("observation", "exploration", "cycle", "success", "lost")


def make_env(
    scenario: str = "paper",
    features: str = "rendered",
    seed: int = 0,
    *,
    batch_size: int = 1,
    **overrides,
) -> VisualServoEnv:
    """Build the env. ``overrides`` are env arguments (``action``, ``gain_min``, ``gain_max``,
    ``mix``, ``base``, ``residual_scale``, ``record_images``, ``entries``, ``device``) or ``make_loop`` options: the loop's ``gain``,
    ``reward_scale``, ``failure_reward``, ``w_fluctuation``, ``step_cost`` and ``observation``, and
    ``SimConfig`` fields (``width``, ``dynamics`` as ``"on"``/``"off"``/dict, ``motion``, ...).
    ``render_window`` defaults to ``target`` when images are recorded (they show the whole
    target), to the simulator's otherwise."""
    env_kwargs = {k: overrides.pop(k) for k in ENV_ARGS if k in overrides}
    if env_kwargs.get("record_images"):
        overrides.setdefault("render_window", "target")
    loop = make_loop(scenario, features, seed, batch_size=batch_size, **overrides)
    try:
        return VisualServoEnv(loop, seed=seed, **env_kwargs)
    except BaseException:
        loop.close()
        raise
