"""The rows of ``bench/throughput.py``: each runs the same servo loop with the same policy, the
constant action ``0.0`` (the Jacobian mix ``x = 0.5``, A-JM), one way, and returns its
robot-steps, seconds and peak RSS. A robot-step is one control cycle of one robot.

A row gets everything it needs in one ``RowSettings``; a ``Timing`` starts and stops the
clock (and, when asked, a profiler) around the timed part. The training rows are in
``training_rows``.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from machine import peak_rss_mb

#: mode -> (features, motion, width, height)
MODES = {
    "analytic": ("analytic", "kinematic", 320, 240),
    "rendered_160x120": ("rendered", "pybullet", 160, 120),
    "rendered_320x240": ("rendered", "pybullet", 320, 240),
    "rendered_640x480": ("rendered", "pybullet", 640, 480),
}
SCENARIO = "paper"
SEED = 0
WARMUP_S = 1.0
#: What every collector row passes besides its env, policy and batch size (the one-process
#: rows add the recipes' ``vbc_trl.rl.collectors.SINGLE_COLLECTOR_OPTIONS``)
COLLECTOR_OPTIONS = {
    "total_frames": -1,
    "auto_register_policy_transforms": False,
    "device": "cpu",  # env, policy and storage: no per-step device cast
    "trust_policy": True,  # the constant policy has no parameters to read a device from
}


@dataclass(frozen=True)
class RowSettings:
    """One row's run: its mode, timed seconds, robots per batched env, env steps per worker
    per collector batch, how much of the image the renderer draws (``None``: the
    simulator's default), the training rows' epochs and the Hydra overrides they add to the
    recipes' defaults."""

    mode: str
    seconds: float
    batch: int
    steps_per_batch: int
    render_window: str | None = None
    train_epochs: int = 50
    train_overrides: tuple[str, ...] = ()

    @property
    def features(self) -> str:
        return MODES[self.mode][0]

    def sim_options(self) -> dict:
        """The ``SimConfig`` fields of the mode besides the scenario and the features."""
        _, motion, width, height = MODES[self.mode]
        options = {"motion": motion, "width": width, "height": height}
        if self.render_window is not None and self.features == "rendered":
            options["render_window"] = self.render_window
        return options

    def env_factory(self, batch_size: int, seed: int = SEED):
        """The collector rows' env, with the entries the recipes' collectors write
        (``entries="training"``)."""
        from vbc_trl.rl.env import make_env

        return functools.partial(make_env, SCENARIO, self.features, seed, batch_size=batch_size,
                                 entries="training", **self.sim_options())


class Timing:
    """Starts and stops the clock of a row's timed part, and a ``cProfile`` profile of it
    when ``profile``."""

    def __init__(self, profile: bool = False) -> None:
        import cProfile

        self.profiler = cProfile.Profile() if profile else None

    def start(self) -> float:
        if self.profiler is not None:
            self.profiler.enable()
        return time.perf_counter()

    def stop(self) -> None:
        if self.profiler is not None:
            self.profiler.disable()

    def loop(self, step: Callable[[], int], seconds: float) -> tuple[int, float]:
        """Call ``step() -> robot-steps`` for ``WARMUP_S`` untimed, then for ``seconds`` timed."""
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < WARMUP_S:
            step()
        n, t0 = 0, self.start()
        while (elapsed := time.perf_counter() - t0) < seconds:
            n += step()
        self.stop()
        return n, elapsed

    def batches(self, iterator, seconds: float) -> tuple[int, float]:
        """Consume collector batches: the first one and ``WARMUP_S`` after it untimed, then
        full batches until ``seconds`` have passed."""
        next(iterator)
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < WARMUP_S:
            next(iterator)
        n, t0 = 0, self.start()
        while (elapsed := time.perf_counter() - t0) < seconds:
            n += next(iterator).numel()
        self.stop()
        return n, elapsed


def constant_action(observation):
    """The TorchRL policy body: action 0.0 (x = 0.5) for every robot."""
    import torch

    return torch.zeros(*observation.shape[:-1], 1, dtype=torch.float32)


def constant_action_np(observation: np.ndarray) -> np.ndarray:
    """The plain policy of the raw and gymnasium rows: action 0.0 (x = 0.5)."""
    return np.zeros((*np.shape(observation)[:-1], 1), dtype=np.float32)


def make_policy():
    from tensordict.nn import TensorDictModule

    return TensorDictModule(constant_action, in_keys=["observation"], out_keys=["action"])


def row_raw(settings: RowSettings, timing: Timing) -> tuple[int, float, float]:
    """``ServoLoop`` of one robot, reset on done, no TorchRL."""
    from vbc_trl.control.loop import make_loop
    from vbc_trl.control.mix import action_to_mix

    loop = make_loop(SCENARIO, settings.features, SEED, **settings.sim_options())
    state = {"cycle": loop.reset()}

    def step() -> int:
        action = constant_action_np(state["cycle"].observation)
        cycle = loop.step(action_to_mix(action[:, 0]))
        state["cycle"] = loop.reset() if cycle.done[0] else cycle
        return 1

    n, elapsed = timing.loop(step, settings.seconds)
    rss = peak_rss_mb()
    loop.close()
    return n, elapsed, rss


def row_raw_batched(settings: RowSettings, timing: Timing) -> tuple[int, float, float]:
    """``ServoLoop`` of ``settings.batch`` robots stepped together, each reset on its own
    done, no TorchRL: the simulator core the collector rows wrap."""
    from vbc_trl.control.loop import make_loop
    from vbc_trl.control.mix import action_to_mix

    loop = make_loop(SCENARIO, settings.features, SEED, batch_size=settings.batch, **settings.sim_options())
    state = {"cycle": loop.reset()}

    def step() -> int:
        action = constant_action_np(state["cycle"].observation)
        cycle = loop.step(action_to_mix(action[:, 0]))
        state["cycle"] = loop.reset(cycle.done) if cycle.done.any() else cycle
        return settings.batch

    n, elapsed = timing.loop(step, settings.seconds)
    rss = peak_rss_mb()
    loop.close()
    return n, elapsed, rss


#: The plain numpy model of the planar loop the bench runs as a reference row, where the
#: project's ``shared/`` folder sits beside the checkout.
TWIN_REF = Path(__file__).resolve().parents[2] / "shared" / "bench" / "twin_ref.py"


class RowSkipped(Exception):
    """A row that cannot run here; its message says why."""


def row_twin_ref(settings: RowSettings, timing: Timing) -> tuple[int, float, float]:
    """``shared/bench/twin_ref.py`` at ``settings.batch`` robots for ``settings.seconds``, in a
    subprocess on one core (it prints robot-steps per second); skipped without it."""
    import resource
    import subprocess

    if not TWIN_REF.is_file():
        raise RowSkipped(f"{TWIN_REF} is not here")
    out = subprocess.run([sys.executable, str(TWIN_REF), str(settings.batch), repr(settings.seconds)],
                         capture_output=True, text=True, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    rate = float(out.stdout.split()[-1])  # its last line: robot-steps per second
    rss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    return round(rate * settings.seconds), settings.seconds, rss


def _time_collector(collector, settings: RowSettings, timing: Timing) -> tuple[int, float, float]:
    try:
        n, elapsed = timing.batches(iter(collector), settings.seconds)
        rss = peak_rss_mb()
    finally:
        collector.shutdown()
    return n, elapsed, rss


def _single_collector(settings: RowSettings, timing: Timing, batch_size: int):
    from torchrl.collectors import Collector

    from vbc_trl.rl.collectors import SINGLE_COLLECTOR_OPTIONS

    collector = Collector(settings.env_factory(batch_size), make_policy(),
                          frames_per_batch=batch_size * settings.steps_per_batch,
                          **COLLECTOR_OPTIONS, **SINGLE_COLLECTOR_OPTIONS)
    return _time_collector(collector, settings, timing)


def row_collector_b1(settings: RowSettings, timing: Timing):
    """``torchrl.collectors.Collector`` over a batch-1 env."""
    return _single_collector(settings, timing, 1)


def row_collector_batched(settings: RowSettings, timing: Timing):
    """``Collector`` over one batched env."""
    return _single_collector(settings, timing, settings.batch)


def row_multisync2_batched(settings: RowSettings, timing: Timing):
    """``MultiSyncCollector``, two workers, each with its own batched env: 2 * batch robots."""
    from torchrl.collectors import MultiSyncCollector
    from torchrl.weight_update import SharedMemWeightSyncScheme

    workers, batch = 2, settings.batch
    collector = MultiSyncCollector(
        [settings.env_factory(batch, seed=SEED + i * batch) for i in range(workers)],
        make_policy(),
        # total over the workers; each worker collects frames_per_batch / num_workers
        frames_per_batch=workers * batch * settings.steps_per_batch,
        cat_results="stack",
        **COLLECTOR_OPTIONS,
        # the policy has no parameters: nothing to sync, but say how
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
    )
    return _time_collector(collector, settings, timing)


def row_gym_async2(settings: RowSettings, timing: Timing):
    """``gymnasium.vector.AsyncVectorEnv``, two worker processes of one robot each."""
    from gymnasium.vector import AsyncVectorEnv, AutoresetMode

    from vbc_trl.gymnasium_env.servo_env import VisualServoGymEnv

    workers = 2
    envs = AsyncVectorEnv(  # reset(seed=SEED) seeds worker i with SEED + i
        [functools.partial(VisualServoGymEnv, SCENARIO, settings.features, **settings.sim_options())
         for _ in range(workers)],
        context="spawn",
        autoreset_mode=AutoresetMode.SAME_STEP,  # reset inside the done step, like the others
    )
    state = {"obs": envs.reset(seed=SEED)[0]}

    def step() -> int:
        state["obs"] = envs.step(constant_action_np(state["obs"]))[0]
        return workers

    try:
        n, elapsed = timing.loop(step, settings.seconds)
        rss = peak_rss_mb()
    finally:
        envs.close()
    return n, elapsed, rss


ROWS = {
    "twin_ref": row_twin_ref,
    "raw": row_raw,
    "raw_batched": row_raw_batched,
    "collector_b1": row_collector_b1,
    "collector_batched": row_collector_batched,
    "multisync2_batched": row_multisync2_batched,
    "gym_async2": row_gym_async2,
}
