"""Throughput benchmark: robot-steps per second and peak RSS of the servo loop, raw and through
TorchRL collectors, gymnasium's AsyncVectorEnv for reference.

Every row drives the same simulator with the same policy, the constant action ``0.0`` (the
Jacobian mix ``x = 0.5``, A-JM): a ``TensorDictModule`` for the TorchRL rows, a plain function
for the raw and gymnasium rows. A robot-step is one control cycle of one robot, so a batched
step of B robots counts B. Each row runs in a fresh subprocess (this script with the hidden
``--row NAME MODE`` flag) so that its peak RSS is its own; for multi-process rows the peak RSS
is the sum of the peak RSS (``VmHWM``) of the row process and of all its descendants, read
just before they are shut down (shared pages, e.g. the torch libraries, count once per
process). A warm-up (construction, first reset, first batch plus ``WARMUP_S``) is excluded
from the timing.

The training rows ``train_w1`` and ``train_w2`` (mode ``analytic`` only) run the real DSPG
recipe, ``recipes/dspg.py``, with 1 and 2 collector workers for ``--train-epochs`` epochs and
read its CSV log: robot-steps (frames) per second of training, collection plus updates, over
epochs 2..E (epoch 1 includes the start-up). ``--seconds`` and ``--batch`` do not apply to
them; the recipe's own config does. Their peak RSS is the sum of ``VmHWM`` over the recipe's
process tree, sampled while it runs.

With ``--repeats N`` the plan runs N times interleaved; a row reports its median, and the
targets are also given per repeat, beside the CPU steal of each repeat (time the hypervisor
took: on a shared host, a slow spell shows there).

    python bench/throughput.py                       # every mode, results in bench/results.json
    python bench/throughput.py --modes analytic --seconds 3 --batch 64
    python bench/throughput.py --modes analytic --rows train_w1,train_w2 --out /tmp/train.json
"""

from __future__ import annotations

import argparse
import functools
import glob
import json
import os
import platform
import resource
import signal
import subprocess
import sys
import tempfile
import time
from importlib import metadata

import gymnasium
import numpy as np

ROW_NAMES = ("raw", "collector_b1", "collector_batched", "multisync2_batched", "gym_async2")
#: DSPG training through recipes/dspg.py with 1 and 2 collector workers (analytic only)
TRAIN_ROW_NAMES = ("train_w1", "train_w2")
#: mode -> (features, motion, width, height)
MODES = {
    "analytic": ("analytic", "kinematic", 320, 240),
    "rendered_160x120": ("rendered", "pybullet", 160, 120),
    "rendered_320x240": ("rendered", "pybullet", 320, 240),
    "rendered_640x480": ("rendered", "pybullet", 640, 480),
}
#: rows run for each mode (the 640x480 mode is too slow for the batched rows to be useful)
MODE_ROWS = {mode: ROW_NAMES for mode in MODES}
MODE_ROWS["rendered_640x480"] = ("raw", "collector_b1")
MODE_ROWS["analytic"] = ROW_NAMES + TRAIN_ROW_NAMES
DEFAULT_SECONDS = {"analytic": 5.0}  # rendered modes: RENDERED_SECONDS
RENDERED_SECONDS = 8.0
DEFAULT_BATCH = {"analytic": 256}  # rendered modes: RENDERED_BATCH
RENDERED_BATCH = 4
#: env steps (time dimension) per collector batch and per worker
STEPS_PER_BATCH = {"analytic": 64}  # rendered modes: RENDERED_STEPS_PER_BATCH
RENDERED_STEPS_PER_BATCH = 8
WARMUP_S = 1.0
SCENARIO = "paper"
SEED = 0
ROW_MARKER = "THROUGHPUT_ROW "
#: The targets of issue 6 and issue 3, each measured in one run: key of ``ratios`` -> minimum.
#: "One worker" is one collector process over a batched env, as the recipe runs it, in both
#: rendered targets: 2 workers >= 1.8x one worker, and one worker >= 0.9x the raw loop.
TARGETS = {
    "analytic multisync2_batched steps/s": 50_000,
    "analytic multisync2_batched/gym_async2": 20.0,
    "rendered_320x240 multisync2_batched/collector_batched": 1.8,
    "rendered_320x240 multisync2_batched/gym_async2": 1.2,
    "rendered_320x240 collector_batched/raw": 0.9,
    "analytic train_w2/train_w1": 1.7,
}
#: Levels of the issue's prototype, reported beside the targets: its batch-1 collector kept
#: 0.9x the raw loop rendered, when a raw step took ~11 ms (``bench/collector_floor.py``
#: measures why a 3.4 ms step cannot: TorchRL alone costs more than 0.1 / 0.9 of it).
REFERENCES = {"rendered_320x240 collector_b1/raw": 0.9}
DEFAULT_TRAIN_EPOCHS = 50
REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RSS_POLL_S = 0.5


def default_seconds(mode: str) -> float:
    return DEFAULT_SECONDS.get(mode, RENDERED_SECONDS)


def default_batch(mode: str) -> int:
    return DEFAULT_BATCH.get(mode, RENDERED_BATCH)


def steps_per_batch(mode: str) -> int:
    return STEPS_PER_BATCH.get(mode, RENDERED_STEPS_PER_BATCH)


#: ``--render-window``: how much of the image rendered modes draw (None: the SimConfig default)
RENDER_WINDOW: str | None = None


def sim_options(mode: str) -> dict:
    """The ``SimConfig`` fields of ``mode`` besides the scenario and the features."""
    _, motion, width, height = MODES[mode]
    options = {"motion": motion, "width": width, "height": height}
    if RENDER_WINDOW is not None and MODES[mode][0] == "rendered":
        options["render_window"] = RENDER_WINDOW
    return options


# -- peak RSS ---------------------------------------------------------------------------------
def _descendants(pid: int) -> list[int]:
    """Live descendants of ``pid``, from ``/proc/*/stat``."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def _vm_hwm_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def rss_method() -> str:
    return "proc_vmhwm_tree" if os.path.exists("/proc/self/status") else "getrusage"


def peak_rss_mb() -> float:
    """Peak RSS of this process plus that of its live descendants, in MB (1e6 bytes)."""
    if rss_method() == "proc_vmhwm_tree":
        pids = [os.getpid(), *_descendants(os.getpid())]
        return sum(_vm_hwm_kb(p) for p in pids) * 1024 / 1e6
    # Fallback: ru_maxrss (kB on Linux, bytes on macOS); RUSAGE_CHILDREN is the largest
    # waited-for child only, so this undercounts multi-process rows.
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    kb += resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return kb * scale / 1e6


# -- policies ---------------------------------------------------------------------------------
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


# -- the gymnasium wrapper --------------------------------------------------------------------
class ServoGymEnv(gymnasium.Env):
    """One robot of ``ServoSimulator`` as a gymnasium env.

    Observation: eq. 15-like ``(e_x, de_x/dt, e_y, de_y/dt)``, the mean of ``s - s_star`` over
    the found markers normalised by the image size, and its rate per second. Action: ``(1,)``
    unbounded, ``x = atan(a) / pi + 0.5``. Reward: minus the mean pixel error over the image
    diagonal (simpler than the env's eq. 17; only the loop cost matters here).
    """

    metadata = {"render_modes": []}

    def __init__(self, features="analytic", options=None, seed=0):
        from vbc_trl.simulator import ServoSimulator, SimConfig

        config = SimConfig(scenario=SCENARIO, features=features, **(options or {}))
        self.sim = ServoSimulator(config, batch_size=1, seed=seed)
        self.scale = np.array([config.width, config.height], dtype=np.float64)
        self.dt = self.sim.config.control_period
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        self.action_space = gymnasium.spaces.Box(-np.inf, np.inf, (1,), np.float32)
        self._previous = np.zeros(2)

    def _mean_error(self, m) -> np.ndarray:
        e = m.s[0] - self.sim.s_star
        found = m.found[0]
        if not found.any():
            return np.zeros(2)
        return np.nan_to_num(e[found].mean(0), nan=0.0) / self.scale

    def _obs(self, mean_error, rate) -> np.ndarray:
        return np.array((mean_error[0], rate[0], mean_error[1], rate[1]), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self.sim.seed(seed)
        m = self.sim.reset()
        self._previous = self._mean_error(m)
        return self._obs(self._previous, np.zeros(2)), {}

    def step(self, action):
        from vbc_trl.mix import action_to_mix

        m = self.sim.step(action_to_mix(float(np.asarray(action).reshape(-1)[0])))
        mean_error = self._mean_error(m)
        rate = (mean_error - self._previous) / self.dt
        self._previous = mean_error
        reward = -float(np.nan_to_num(m.error_px[0], nan=0.0)) / self.sim.camera.diagonal
        terminated = bool(m.lost[0] or m.success[0])
        return self._obs(mean_error, rate), reward, terminated, bool(m.truncated[0]), {}

    def close(self):
        self.sim.close()


# -- rows -------------------------------------------------------------------------------------
def _env_factory(mode: str, batch_size: int, seed: int = SEED):
    from vbc_trl.env import make_env

    return functools.partial(
        make_env, SCENARIO, MODES[mode][0], seed, batch_size=batch_size, **sim_options(mode)
    )


#: with ``--row ... --profile FILE``: a ``cProfile.Profile`` enabled for the timed part only
_PROFILER = None


def _start_timing() -> float:
    if _PROFILER is not None:
        _PROFILER.enable()
    return time.perf_counter()


def _stop_timing() -> None:
    if _PROFILER is not None:
        _PROFILER.disable()


def _timed_loop(step, seconds: float) -> tuple[int, float]:
    """Call ``step() -> robot-steps`` for ``WARMUP_S`` untimed, then for ``seconds`` timed."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < WARMUP_S:
        step()
    n, t0 = 0, _start_timing()
    while (elapsed := time.perf_counter() - t0) < seconds:
        n += step()
    _stop_timing()
    return n, elapsed


def _timed_batches(iterator, seconds: float) -> tuple[int, float]:
    """Consume collector batches: the first one and ``WARMUP_S`` after it untimed, then full
    batches until ``seconds`` have passed."""
    next(iterator)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < WARMUP_S:
        next(iterator)
    n, t0 = 0, _start_timing()
    while (elapsed := time.perf_counter() - t0) < seconds:
        n += next(iterator).numel()
    _stop_timing()
    return n, elapsed


#: (label, path suffix, function name) whose cumulative time the profile summary reports
PROFILE_POINTS = (
    ("collector rollout (all)", "torchrl/collectors/_single.py", "rollout"),
    ("  EnvBase.step_and_maybe_reset", "torchrl/envs/common.py", "_step_and_maybe_reset"),
    ("    VisualServoEnv._step", "vbc_trl/env.py", "_step"),
    ("    VisualServoEnv._reset", "vbc_trl/env.py", "_reset"),
    ("      ServoSimulator.step", "vbc_trl/simulator.py", "step"),
    ("      ServoSimulator.reset", "vbc_trl/simulator.py", "reset"),
    ("        features (render + extract)", "vbc_trl/simulator.py", "_measure"),
    ("          PyBulletScene.render", "vbc_trl/scene.py", "render"),
    ("            pybullet.getCameraImage", "~", "<built-in method pybullet.getCameraImage>"),
    ("          ContourExtractor.extract", "vbc_trl/features.py", "extract"),
    ("        PyBulletScene.apply_twist", "vbc_trl/scene.py", "apply_twist"),
    ("        control_law", "vbc_trl/servo.py", "control_law"),
    ("      env obs/reward (_make_tensordict)", "vbc_trl/env.py", "_make_tensordict"),
    ("  policy (TensorDictModule)", "tensordict/nn/common.py", "forward"),
    ("raw loop step (bench)", "bench/throughput.py", "step"),
)


def profile_summary(stats_path: str, steps: int) -> str:
    """Cumulative time of ``PROFILE_POINTS`` in a saved profile, per robot-step."""
    import pstats

    stats = pstats.Stats(stats_path).stats
    total = sum(tt for _, _, tt, _, _ in stats.values())
    lines = [
        f"profiled {total:.2f} s of own time over {steps} robot-steps (cProfile inflates "
        "Python-heavy code):",
        f"{'':<40} {'cum s':>7} {'ms/step':>8} {'%':>6}",
    ]
    for label, suffix, func in PROFILE_POINTS:
        cum = sum(
            ct
            for (path, _, name), (_, _, _, ct, _) in stats.items()
            if name == func and path.replace(os.sep, "/").endswith(suffix)
        )
        if cum:
            lines.append(
                f"{label:<40} {cum:7.2f} {1e3 * cum / max(steps, 1):8.2f} {100 * cum / total:6.1f}"
            )
    return "\n".join(lines)


def row_raw(mode: str, seconds: float, batch: int) -> tuple[int, float, float]:
    from vbc_trl.mix import action_to_mix
    from vbc_trl.simulator import ServoSimulator, SimConfig

    sim = ServoSimulator(
        SimConfig(scenario=SCENARIO, features=MODES[mode][0], **sim_options(mode)),
        batch_size=1,
        seed=SEED,
    )
    state = {"m": sim.reset()}

    def step() -> int:
        m = state["m"]
        action = constant_action_np((m.s - sim.s_star).reshape(1, -1))
        m = sim.step(action_to_mix(action[:, 0]))
        if (m.lost | m.success | m.truncated)[0]:
            m = sim.reset()
        state["m"] = m
        return 1

    n, elapsed = _timed_loop(step, seconds)
    rss = peak_rss_mb()
    sim.close()
    return n, elapsed, rss


#: What every collector row passes besides its env, policy and batch size
COLLECTOR_OPTIONS = {
    "total_frames": -1,
    "auto_register_policy_transforms": False,
    "device": "cpu",  # env, policy and storage: no per-step device cast
    "trust_policy": True,  # the constant policy has no parameters to read a device from
}


def _time_collector(collector, seconds: float) -> tuple[int, float, float]:
    """Robot-steps, seconds and peak RSS of ``collector`` timed as ``_timed_batches``."""
    try:
        n, elapsed = _timed_batches(iter(collector), seconds)
        rss = peak_rss_mb()
    finally:
        collector.shutdown()
    return n, elapsed, rss


def _single_collector(mode: str, seconds: float, batch_size: int) -> tuple[int, float, float]:
    from torchrl.collectors import Collector

    collector = Collector(
        _env_factory(mode, batch_size),
        make_policy(),
        frames_per_batch=batch_size * steps_per_batch(mode),
        **COLLECTOR_OPTIONS,
    )
    return _time_collector(collector, seconds)


def row_collector_b1(mode: str, seconds: float, batch: int) -> tuple[int, float, float]:
    return _single_collector(mode, seconds, 1)


def row_collector_batched(mode: str, seconds: float, batch: int) -> tuple[int, float, float]:
    return _single_collector(mode, seconds, batch)


def row_multisync2_batched(mode: str, seconds: float, batch: int) -> tuple[int, float, float]:
    """Two workers, each with its own batch-``batch`` env: 2 * batch robots in all."""
    from torchrl.collectors import MultiSyncCollector
    from torchrl.weight_update import SharedMemWeightSyncScheme

    workers = 2
    collector = MultiSyncCollector(
        [_env_factory(mode, batch, seed=SEED + i * batch) for i in range(workers)],
        make_policy(),
        # total over the workers; each worker collects frames_per_batch / num_workers
        frames_per_batch=workers * batch * steps_per_batch(mode),
        cat_results="stack",
        **COLLECTOR_OPTIONS,
        # the policy has no parameters: nothing to sync, but say how (the v0.16 default)
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
    )
    return _time_collector(collector, seconds)


def row_gym_async2(mode: str, seconds: float, batch: int) -> tuple[int, float, float]:
    from gymnasium.vector import AsyncVectorEnv, AutoresetMode

    workers = 2
    envs = AsyncVectorEnv(
        [
            functools.partial(ServoGymEnv, MODES[mode][0], sim_options(mode), SEED + i)
            for i in range(workers)
        ],
        context="spawn",
        autoreset_mode=AutoresetMode.SAME_STEP,  # reset inside the done step, like the others
    )
    state = {"obs": envs.reset(seed=SEED)[0]}

    def step() -> int:
        state["obs"] = envs.step(constant_action_np(state["obs"]))[0]
        return workers

    try:
        n, elapsed = _timed_loop(step, seconds)
        rss = peak_rss_mb()
    finally:
        envs.close()
    return n, elapsed, rss


def train_timeout(epochs: int) -> float:
    """Seconds a training row's recipe run may take before it is killed."""
    return 240.0 + 20.0 * epochs


def _read_scalar_csv(path: str) -> list[tuple[int, float]]:
    """Rows ``step,value`` (no header) of a torchrl ``CSVLogger`` scalar file."""
    rows = []
    with open(path) as f:
        for line in f:
            if line.strip():
                step, value = line.strip().split(",")
                rows.append((int(float(step)), float(value)))
    return rows


def _tree_rss_mb() -> float:
    """Sum of ``VmHWM`` over the live descendants of this process (not itself), in MB."""
    return sum(_vm_hwm_kb(p) for p in _descendants(os.getpid())) * 1024 / 1e6


def _children_maxrss_mb() -> float:
    scale = 1.0 if sys.platform == "darwin" else 1024.0
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * scale / 1e6


def _train_row(mode: str, workers: int, epochs: int) -> tuple[int, float, float]:
    """Run ``recipes/dspg.py`` for ``epochs`` epochs with ``workers`` collector workers; return
    the frames and seconds of epochs 2..epochs (from its CSV log) and the peak RSS of its
    process tree."""
    if mode != "analytic":
        raise ValueError(f"training rows run in mode analytic only, not {mode}")
    if epochs < 2:
        raise ValueError("training rows need at least 2 epochs (epoch 1 is excluded)")
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        cmd = [
            sys.executable,
            os.path.join("recipes", "dspg.py"),
            f"optim.epochs={epochs}",
            f"collector.num_workers={workers}",
            f"checkpoint.dir={tmp}",
            "checkpoint.every=100000",
            "logger.backend=csv",
            "env.features=analytic",
        ]
        log_path = os.path.join(tmp, "recipe.log")
        rss = 0.0
        with open(log_path, "w") as log:
            # own session: a timeout or Ctrl-C kills the recipe and its workers as a group
            proc = subprocess.Popen(
                cmd, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
            )
            deadline = time.monotonic() + train_timeout(epochs)
            try:
                while proc.poll() is None:
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"recipe timed out after {train_timeout(epochs):.0f} s")
                    if rss_method() == "proc_vmhwm_tree":
                        rss = max(rss, _tree_rss_mb())
                    time.sleep(RSS_POLL_S)
            finally:
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
        rss = max(rss, _children_maxrss_mb())
        if proc.returncode != 0:
            with open(log_path) as f:
                lines = [ln for ln in f.read().replace("\r", "\n").splitlines() if ln.strip()]
            tail = lines[-1] if lines else "no output"
            raise RuntimeError(f"recipe exit {proc.returncode}: {tail}")
        found = glob.glob(os.path.join(tmp, "*", "logs", "scalars", "time", "elapsed_s.csv"))
        if len(found) != 1:
            raise RuntimeError(f"expected one run with a CSV log under {tmp}, found {len(found)}")
        scalars = os.path.dirname(os.path.dirname(found[0]))
        elapsed = _read_scalar_csv(found[0])
        returns = _read_scalar_csv(os.path.join(scalars, "train", "return.csv"))
    if len(elapsed) != epochs or [s for s, _ in returns] != [s for s, _ in elapsed]:
        raise RuntimeError(
            f"CSV log has {len(elapsed)} elapsed rows and {len(returns)} return rows with "
            f"{'equal' if len(returns) == len(elapsed) else 'different'} steps, not {epochs}"
        )
    (frames_1, t_1), (frames_e, t_e) = elapsed[0], elapsed[-1]
    return frames_e - frames_1, t_e - t_1, rss


def row_train_w1(mode: str, seconds: float, batch: int, epochs: int = DEFAULT_TRAIN_EPOCHS):
    return _train_row(mode, 1, epochs)


def row_train_w2(mode: str, seconds: float, batch: int, epochs: int = DEFAULT_TRAIN_EPOCHS):
    return _train_row(mode, 2, epochs)


ROWS = {
    "raw": row_raw,
    "collector_b1": row_collector_b1,
    "collector_batched": row_collector_batched,
    "multisync2_batched": row_multisync2_batched,
    "gym_async2": row_gym_async2,
    "train_w1": row_train_w1,
    "train_w2": row_train_w2,
}


def run_row(
    name: str,
    mode: str,
    seconds: float,
    batch: int,
    profile: str | None = None,
    train_epochs: int = DEFAULT_TRAIN_EPOCHS,
) -> dict:
    global _PROFILER
    if profile:
        import cProfile

        _PROFILER = cProfile.Profile()
    if name in TRAIN_ROW_NAMES:
        n, elapsed, rss = ROWS[name](mode, seconds, batch, epochs=train_epochs)
    else:
        n, elapsed, rss = ROWS[name](mode, seconds, batch)
    if profile:
        _PROFILER.dump_stats(profile)
        print(profile_summary(profile, n), file=sys.stderr)
    return {
        "name": name,
        "mode": mode,
        "steps_per_s": round(n / elapsed, 2),
        "peak_rss_mb": round(rss, 1),
    }


# -- driver -----------------------------------------------------------------------------------
def cpu_ticks() -> tuple[int, int] | None:
    """(all, steal) CPU ticks since boot, from ``/proc/stat`` (None where there is none)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return sum(fields[:8]), fields[7]  # user .. steal (guest time is inside user)


def steal_percent(before, after) -> float | None:
    """The share of CPU time the hypervisor took between two ``cpu_ticks`` readings: a slow
    spell of the host shows here."""
    if before is None or after is None or after[0] == before[0]:
        return None
    return round(100.0 * (after[1] - before[1]) / (after[0] - before[0]), 2)


def machine_info() -> dict:
    def version(dist: str) -> str | None:
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            return None

    cpu_model = None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu_model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu_count": os.cpu_count(),
        "cpu_affinity": affinity,
        "cpu_model": cpu_model,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "torch": version("torch"),
        "torchrl": version("torchrl"),
        "tensordict": version("tensordict"),
        "gymnasium": version("gymnasium"),
        "numpy": version("numpy"),
        "pybullet": version("pybullet"),
        "rss_method": rss_method(),
    }


def spawn_row(
    name: str,
    mode: str,
    seconds: float,
    batch: int,
    timeout: float,
    train_epochs: int = DEFAULT_TRAIN_EPOCHS,
) -> dict:
    cmd = [
        sys.executable,
        os.path.abspath(__file__),
        "--row",
        name,
        mode,
        "--seconds",
        repr(seconds),
        "--batch",
        str(batch),
        "--train-epochs",
        str(train_epochs),
    ]
    if RENDER_WINDOW is not None:
        cmd += ["--render-window", RENDER_WINDOW]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {
            "name": name,
            "mode": mode,
            "steps_per_s": None,
            "peak_rss_mb": None,
            "error": f"timed out after {timeout:.0f} s",
        }
    for line in proc.stdout.splitlines()[::-1]:
        if line.startswith(ROW_MARKER):
            return json.loads(line[len(ROW_MARKER) :])
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return {
        "name": name,
        "mode": mode,
        "steps_per_s": None,
        "peak_rss_mb": None,
        "error": f"exit {proc.returncode}: {tail}",
    }


def median_row(runs: list[dict]) -> dict:
    """One row from its repeats: the median steps/s and the largest peak RSS; every repeat's
    steps/s is kept under ``samples``. A failed repeat fails the row."""
    failed = [r for r in runs if r.get("error")]
    if failed:
        return failed[0]
    speeds = [r["steps_per_s"] for r in runs]
    row = dict(runs[0])
    row["steps_per_s"] = round(float(np.median(speeds)), 2)
    row["peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs)
    if len(runs) > 1:
        row["samples"] = speeds
    return row


def ratios(rows: list[dict]) -> dict:
    speed = {(r["name"], r["mode"]): r["steps_per_s"] for r in rows}

    def ratio(a, b, mode):
        x, y = speed.get((a, mode)), speed.get((b, mode))
        return round(x / y, 3) if x and y else None

    out = {}
    if speed.get(("multisync2_batched", "analytic")):
        out["analytic multisync2_batched steps/s"] = speed[("multisync2_batched", "analytic")]
    for mode in MODES:
        for a in ("collector_b1", "collector_batched"):
            if (a, mode) in speed and ("raw", mode) in speed:
                out[f"{mode} {a}/raw"] = ratio(a, "raw", mode)
    for mode in MODES:
        for a, b in (
            ("multisync2_batched", "collector_batched"),
            ("multisync2_batched", "gym_async2"),
        ):
            if (a, mode) in speed and (b, mode) in speed:
                out[f"{mode} {a}/{b}"] = ratio(a, b, mode)
    for mode in MODES:
        if ("train_w2", mode) in speed and ("train_w1", mode) in speed:
            out[f"{mode} train_w2/train_w1"] = ratio("train_w2", "train_w1", mode)
    return out


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def print_table(rows: list[dict]) -> None:
    raw = {r["mode"]: r["steps_per_s"] for r in rows if r["name"] == "raw"}
    print(f"{'name':<20} {'mode':<18} {'steps/s':>10} {'x raw':>7} {'RSS MB':>8}")
    for r in rows:
        base = raw.get(r["mode"])
        rel = r["steps_per_s"] / base if r["steps_per_s"] and base else None
        print(
            f"{r['name']:<20} {r['mode']:<18} {_fmt(r['steps_per_s'], '10.1f')} "
            f"{_fmt(rel, '7.2f')} {_fmt(r['peak_rss_mb'], '8.0f')}"
            + (f"  ERROR {r['error']}" if r.get("error") else "")
        )


def write_json_atomic(path: str, data: dict) -> None:
    """Write ``data`` as JSON through a temporary file and a rename (``atomic_output``)."""
    from vbc_trl.records import atomic_output

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


def parse_args(argv=None) -> argparse.Namespace:
    from vbc_trl.cli import ArgumentParser, int_at_least, names_arg, positive_float
    from vbc_trl.scene import RENDER_WINDOWS

    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--modes",
        type=names_arg(MODES, "mode", all_word=True),
        action="extend",
        default=None,
        help=f"comma- or space-separated, from {', '.join(MODES)} (default: all)",
    )
    parser.add_argument(
        "--seconds",
        type=positive_float,
        default=None,
        help="timed seconds per row (default: 5 analytic, 8 rendered)",
    )
    parser.add_argument(
        "--batch",
        type=int_at_least(1),
        default=None,
        help="robots per batched env (default: 256 analytic, 4 rendered)",
    )
    parser.add_argument(
        "--rows",
        type=names_arg(ROWS, "row"),
        action="extend",
        default=None,
        help=f"comma- or space-separated, from {', '.join(ROWS)} (default: all of each mode's)",
    )
    parser.add_argument(
        "--train-epochs",
        type=int_at_least(2),
        default=DEFAULT_TRAIN_EPOCHS,
        help=f"DSPG epochs of the training rows, timed over epochs 2..E "
        f"(default: {DEFAULT_TRAIN_EPOCHS})",
    )
    parser.add_argument(
        "--repeats",
        type=int_at_least(1),
        default=1,
        help="run every row this many times, interleaved, and report the median (default: 1)",
    )
    parser.add_argument(
        "--render-window",
        choices=RENDER_WINDOWS,
        default=None,
        help="how much of the image rendered modes draw (default: the simulator's, markers)",
    )
    parser.add_argument("--out", default=os.path.join("bench", "results.json"))
    parser.add_argument("--row", nargs=2, metavar=("NAME", "MODE"), help=argparse.SUPPRESS)
    parser.add_argument("--profile", metavar="FILE", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.profile and args.row is None:
        parser.error("--profile needs --row NAME MODE")
    if args.row is not None:
        name, mode = args.row
        if name not in ROWS or mode not in MODES:
            parser.error(f"--row {name} {mode}: unknown row or mode")
        if name in TRAIN_ROW_NAMES and name not in MODE_ROWS[mode]:
            parser.error(f"--row {name} {mode}: row {name} does not run in mode {mode}")
        if args.profile and name in TRAIN_ROW_NAMES:
            parser.error("--profile does not apply to the training rows")
    return args


def main(argv=None) -> int:
    global RENDER_WINDOW
    args = parse_args(argv)
    RENDER_WINDOW = args.render_window
    if args.row is not None:
        name, mode = args.row
        seconds = args.seconds or default_seconds(mode)
        batch = args.batch or default_batch(mode)
        result = run_row(name, mode, seconds, batch, args.profile, args.train_epochs)
        print(ROW_MARKER + json.dumps(result), flush=True)
        return 0

    modes = list(dict.fromkeys(args.modes or MODES))
    selected = set(args.rows) if args.rows else None
    epochs = args.train_epochs
    plan = [
        (name, mode)
        for mode in modes
        for name in MODE_ROWS[mode]
        if selected is None or name in selected
    ]
    samples: dict[tuple[str, str], list[dict]] = {key: [] for key in plan}
    steal = []
    for repeat in range(args.repeats):  # interleaved, so that a slow spell hits every row
        before = cpu_ticks()
        for name, mode in plan:
            seconds = args.seconds or default_seconds(mode)
            batch = args.batch or default_batch(mode)
            if name in TRAIN_ROW_NAMES:
                what, timeout = f"{epochs} epochs", train_timeout(epochs) + 60
            else:
                what, timeout = f"{seconds:g} s", 120 + 4 * seconds
            print(
                f"running {name} / {mode} ({what}, repeat {repeat + 1}/{args.repeats}) ...",
                file=sys.stderr,
                flush=True,
            )
            samples[(name, mode)].append(spawn_row(name, mode, seconds, batch, timeout, epochs))
        steal.append(steal_percent(before, cpu_ticks()))
    rows = [median_row(samples[key]) for key in plan]
    if not rows:
        print("no rows selected: see --modes and --rows", file=sys.stderr)
        return 2
    print_table(rows)
    tracked = ratios(rows)
    per_repeat = [ratios([samples[key][i] for key in plan]) for i in range(args.repeats)]
    targets_per_repeat = {
        key: [r.get(key) for r in per_repeat] for key in tracked if key in TARGETS
    }
    for key, value in tracked.items():
        check = ""
        if key in TARGETS and value is not None:
            check = "  OK" if value >= TARGETS[key] else f"  BELOW {TARGETS[key]:g}"
        elif key in REFERENCES and value is not None:
            check = f"  (prototype level {REFERENCES[key]:g}, not a target)"
        print(f"{key}: {_fmt(value, '.3f')}{check}")
    if args.repeats > 1:
        for key, values in targets_per_repeat.items():
            print(f"  {key} per repeat: {', '.join(_fmt(v, '.3f') for v in values)}")
    print(f"CPU steal per repeat (% of all CPU time, /proc/stat): {', '.join(_fmt(v, '.1f') for v in steal)}")
    settings = {
        "seconds": {m: args.seconds or default_seconds(m) for m in modes},
        "batch": {m: args.batch or default_batch(m) for m in modes},
        "steps_per_batch": {m: steps_per_batch(m) for m in modes},
        "train_epochs": epochs,
        "train_timed_epochs": f"2..{epochs}",
        "warmup_s": WARMUP_S,
        "repeats": args.repeats,
        "scenario": SCENARIO,
        "render_window": args.render_window or "markers (SimConfig default)",
        "action": 0.0,
        "mix": 0.5,
    }
    write_json_atomic(
        args.out,
        {
            "rows": rows,
            "machine": machine_info(),
            "ratios": tracked,
            "targets": TARGETS,
            "targets_per_repeat": targets_per_repeat,
            "references": REFERENCES,
            "cpu_steal_percent_per_repeat": steal,
            "settings": settings,
        },
    )
    print(f"wrote {args.out}")
    return 1 if any(r.get("error") for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
