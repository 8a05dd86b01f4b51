"""The closed servo loop of B robots, without TorchRL: the simulator measures the features,
the servo law turns them and the controller's choice of mix ``x`` (and gain) into a twist,
the simulator moves the robots, and the cycle's eq. 15 observation and eq. 17 reward are
computed (``vbc_trl.control.signals``).

``ServoLoop`` is the one episode layer: the TorchRL env, the Gymnasium env, the numpy
rollouts (``vbc_trl.control.rollout``), the oracle and the bench all step it. A loop without
PyBullet scenes gives its state as arrays and JSON scalars and goes on from them
(``ServoLoop.state_dict``; ``vbc_trl.sim.state`` cuts and joins the states of robots), which
is how a resumed run takes up its collector's robots.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..sim.sim_config import SIM_FIELDS
from ..sim.simulator import Measurement, ServoSimulator, make_sim
from ..sim.state import array, check_state, part, prefixed
from ..store import options
from .law import DIRECTIONS, check_gain
from .signals import RewardTerms, Scheduling, ServoSignals, observation_size

#: The ``make_loop`` options that belong to the loop (the rest are simulator options).
LOOP_FIELDS = frozenset({"gain", "reward_scale", "failure_reward", "w_fluctuation", "w_fluctuation_max",
                         "step_cost", "observation"})
DEFAULT_GAIN = 0.35  # the paper's phi, 1/s


@dataclass
class Cycle:
    """One control cycle of B robots: what was measured, what a learner observes and earns,
    and the mix that was applied to get there."""

    measurement: Measurement
    observation: np.ndarray  # (B, 4) eq. 15
    mix: np.ndarray  # (B,) the Jacobian mix of the step that led here; NaN after a reset
    reward: np.ndarray | None  # (B,) eq. 17; None after a reset
    gain: np.ndarray | None = None  # (B,) the gain of that step (NaN: no command); None after a reset
    terms: RewardTerms | None = None  # the reward's terms; None after a reset

    @property
    def terminated(self) -> np.ndarray:
        return self.measurement.lost | self.measurement.success

    @property
    def done(self) -> np.ndarray:
        return self.terminated | self.measurement.truncated


class ServoLoop:
    """A simulator closed by the servo law of eq. 3 with gain ``gain`` (1/s) unless a step
    gives its own: a number, one per robot, or a gain law of ``||e1||_inf``
    (``vbc_trl.control.gains``), optionally with continuous sequencing (``mu``). With
    ``w_fluctuation_max``, each episode draws its fluctuation weight uniformly from
    ``[w_fluctuation, w_fluctuation_max]`` (from the robot's per-episode stream), which the
    ``preference`` observation shows; without it every episode weighs ``w_fluctuation``."""

    def __init__(self, sim: ServoSimulator, *, gain: float = DEFAULT_GAIN,
                 reward_scale: float = 10.0, failure_reward: float = -10.0,
                 w_fluctuation: float = 0.0, w_fluctuation_max: float | None = None,
                 step_cost: float = 0.0, observation: str = "paper") -> None:
        self.sim = sim
        self.gain = float(check_gain(gain))
        self.direction = DIRECTIONS[sim.config.motion]
        self._e1_initial = np.zeros((sim.batch_size, sim.motion.twist_dim))
        config = sim.config
        options.choice("observation", observation, options.OBSERVATIONS)
        options.number("w_fluctuation", w_fluctuation, low=0.0)
        if w_fluctuation_max is not None:
            options.number("w_fluctuation_max", w_fluctuation_max, low=w_fluctuation)
        self.weight_range = None if w_fluctuation_max is None else (float(w_fluctuation), float(w_fluctuation_max))
        options.number("step_cost", step_cost, low=0.0)
        self.signals = ServoSignals(
            sim.s_star, (config.width, config.height), config.control_period,
            reward_scale=reward_scale, failure_reward=failure_reward,
            w_fluctuation=w_fluctuation, step_cost=step_cost, observation=observation,
        )
        #: whether the signals need the step's twists (the full observation, the fluctuation term)
        self._scheduling = observation != "paper" or w_fluctuation > 0 or w_fluctuation_max is not None
        self.cycle: Cycle | None = None

    @property
    def batch_size(self) -> int:
        return self.sim.batch_size

    @property
    def config(self):
        return self.sim.config

    def seed(self, seed: int | None) -> None:
        self.sim.seed(seed)

    def reset(self, mask: np.ndarray | None = None, starts: np.ndarray | None = None) -> Cycle:
        """New episodes for the robots in ``mask`` (default: all), from ``starts`` ``(B, 3)``
        or from the scenario (``ServoSimulator.reset``)."""
        B = self.batch_size
        mask = np.ones(B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        m = self.sim.reset(mask, starts)
        zeros = np.zeros((B, self.sim.motion.twist_dim))
        obs = self.signals.reset(m.s, m.found, mask, self._describe(m, zeros, zeros), self._weights(mask))
        self.cycle = Cycle(m, obs, np.full(B, np.nan), None)
        return self.cycle

    def _weights(self, mask: np.ndarray) -> np.ndarray | None:
        """The fluctuation weights ``(B,)`` of the new episodes of ``mask`` (others: zero), each
        drawn after the robot's start; ``None`` without ``w_fluctuation_max``."""
        if self.weight_range is None:
            return None
        weights = np.zeros(self.batch_size)
        for r in np.flatnonzero(mask):
            weights[r] = self.sim.streams.episode_generator(r).uniform(*self.weight_range)
        return weights

    def _describe(self, m: Measurement, twist: np.ndarray, command: np.ndarray) -> Scheduling | None:
        """The step's twists for the signals, and ``||L^+ e||_inf`` of the current matrix
        (zero for a robot without all its features), when they need them."""
        if not self._scheduling:
            return None
        sim = self.sim
        e1_inf = np.zeros(self.batch_size)
        ok = m.measured
        if ok.any():
            e1 = self.direction(m.s[ok], sim.s_star, m.depth[ok], sim.camera, 1.0, depth_star=sim.depth_star)
            e1_inf[ok] = np.abs(e1).max(axis=-1)
        return Scheduling(e1_inf, twist, command)

    def command(self, mix, gain=None, mu: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The commanded twists ``(B, D)`` of eq. 3 for the current measurement and the gain of
        each robot ``(B,)``: zero and NaN for a robot whose features are not all measured.
        ``gain``: ``None`` (the loop's), a number or one per robot, or a gain law called with
        ``||e1||_inf``; ``mu``: continuous sequencing, ``v = -lambda (e1 - e1(0) exp(-mu t))``
        with ``e1(0)`` the robot's first command of its episode and ``t`` its time in it."""
        sim = self.sim
        m = sim.measurement
        B = self.batch_size
        mix = np.broadcast_to(np.asarray(mix, dtype=np.float64), (B,))
        command = np.zeros((B, sim.motion.twist_dim))
        lam = np.full(B, np.nan)
        ok = m.measured
        if ok.any():
            # every robot measured (the rule while episodes run): whole arrays, no gathers
            sel = slice(None) if ok.all() else ok
            e1 = self.direction(m.s[sel], sim.s_star, m.depth[sel], sim.camera, mix[sel],
                                depth_star=sim.depth_star)
            if gain is None or not callable(gain):
                g = check_gain(self.gain if gain is None else gain)
                g = g if g.ndim == 0 else np.broadcast_to(g, (B,))[sel]
                v = -g[..., None] * e1
                lam[sel] = g
            else:
                lam[sel] = gain(np.abs(e1).max(axis=-1), np.flatnonzero(ok))
                v = -lam[sel][:, None] * e1
            if mu is not None:
                first = ok & (m.cycle == 0)
                self._e1_initial[first] = e1[first[sel]]
                t = m.cycle[sel] * sim.config.control_period
                v = v + (lam[sel][:, None] * self._e1_initial[sel]) * np.exp(-mu * t)[:, None]
            command[sel] = v
        return command, lam

    def step(self, mix, gain=None, mu: float | None = None) -> Cycle:
        """One control cycle with the Jacobian mix ``mix`` (scalar or ``(B,)``) and the gain
        ``gain`` (``command``)."""
        mix = np.array(np.broadcast_to(np.asarray(mix, dtype=np.float64), (self.batch_size,)))
        command, lam = self.command(mix, gain, mu)
        m = self.sim.step(command)
        obs, reward = self.signals.step(m.s, m.found, m.lost | m.truncated,
                                        self._describe(m, m.twist, command))
        self.cycle = Cycle(m, obs, mix, reward, lam, self.signals.terms)
        return self.cycle

    # -- state -----------------------------------------------------------------------------
    def state_spec(self) -> dict:
        """The entries of ``state_dict``: the loop's own (``e1_initial``, the first command of
        each robot's episode; ``cycle.*``, the last cycle's output, ``cycle.stepped`` whether
        it was a step), its signals' (``signals.*``) and its simulator's (``sim.*``)."""
        B, D = self.batch_size, self.sim.motion.twist_dim
        per_robot = array(np.float64, B)
        spec = {
            "e1_initial": array(np.float64, B, D),
            "cycle.observation": array(np.float64, B, observation_size(self.signals.observation, D)),
            "cycle.mix": per_robot, "cycle.stepped": array(np.bool_, B), "cycle.reward": per_robot,
            "cycle.gain": per_robot, "cycle.terms": array(np.float64, B, len(fields(RewardTerms))),
        }
        spec.update(prefixed("signals", self.signals.state_spec(B, D if self._scheduling else None)))
        spec.update(prefixed("sim", self.sim.state_spec()))
        return spec

    def state_dict(self) -> dict:
        """The loop's state (``vbc_trl.sim.state``): numpy arrays with the robot as their leading
        axis and JSON scalars, from which a loop of the same options goes on bit-identically.
        Only after the first reset, and only for a simulator without PyBullet scenes."""
        if self.cycle is None:
            raise ValueError("a loop has no state before its first reset: reset it first")
        c, B = self.cycle, self.batch_size
        stepped = c.reward is not None
        unset = np.full(B, np.nan)
        state = {
            "e1_initial": self._e1_initial.copy(), "cycle.observation": c.observation.copy(),
            "cycle.mix": c.mix.copy(), "cycle.stepped": np.full(B, stepped),
            "cycle.reward": c.reward.copy() if stepped else unset, "cycle.gain": c.gain.copy() if stepped else unset,
            "cycle.terms": np.stack([getattr(c.terms, f.name) for f in fields(RewardTerms)], axis=-1) if stepped
            else np.full((B, len(fields(RewardTerms))), np.nan),
        }
        state.update(prefixed("sim", self.sim.state_dict()))
        state.update(prefixed("signals", self.signals.state_dict()))
        return state

    def load_state_dict(self, state: dict) -> None:
        """Go on from ``state``, a ``state_dict`` of a loop of the same options and batch size;
        raises ``ValueError`` naming the first entry whose name, dtype, shape or values are
        not this loop's, before anything changes."""
        check_state(state, self.state_spec(), "loop state")
        stepped = state["cycle.stepped"]
        if stepped.any() != stepped.all():
            raise ValueError("loop state entry 'cycle.stepped' mixes steps and resets: the last cycle of a loop "
                             "is one or the other for every robot")
        self.sim.load_state_dict(part(state, "sim"))
        self.signals.load_state_dict(part(state, "signals"))
        self._e1_initial = state["e1_initial"].copy()
        terms = None
        if stepped.all():
            terms = RewardTerms(*(column.copy() for column in state["cycle.terms"].T))
        self.signals.terms = terms
        self.cycle = Cycle(self.sim.measurement, state["cycle.observation"].copy(), state["cycle.mix"].copy(),
                           None if terms is None else state["cycle.reward"].copy(),
                           None if terms is None else state["cycle.gain"].copy(), terms)

    def close(self) -> None:
        self.sim.close()


def make_loop(
    scenario: str = "paper", features: str = "rendered", seed: int | None = 0, *,
    batch_size: int = 1, **overrides,
) -> ServoLoop:
    """A closed loop of ``batch_size`` robots. ``overrides`` are the loop's ``gain``,
    ``reward_scale`` and ``failure_reward``, or ``make_sim`` options."""
    unknown = set(overrides) - LOOP_FIELDS - SIM_FIELDS
    if unknown:
        raise options.OptionError(
            f"unknown option(s) {', '.join(sorted(unknown))}: allowed are "
            f"{', '.join(sorted(LOOP_FIELDS | SIM_FIELDS))}"
        )
    loop_kwargs = {k: overrides.pop(k) for k in LOOP_FIELDS if k in overrides}
    sim = make_sim(scenario, features, seed, batch_size=batch_size, **overrides)
    return ServoLoop(sim, **loop_kwargs)
