"""Evaluation through TorchRL: run policies (a trained checkpoint, the fixed-Jacobian
baselines) on the same seeded starts and the same noise, and return one ``EpisodeRecord`` per
episode.

Pairing: all episodes of a method run as one batched env (``batch_size = episodes``) built
with the same seed, and every robot keeps stepping until the last one is done. Episode ``i``
is robot ``i``, which draws its start and one fixed row of noise per cycle from the seed
``seed + i`` alone (``vbc_trl.sim.streams``), whatever the policy does, so it sees the same
start, pixel noise, depth noise and slip under every method, and the first 10 episodes of
an evaluation of 50 are those of an evaluation of 10. A numpy rollout of the same controller
(``vbc_trl.control.rollout``) gives the same episodes: both build their records with
``EpisodeRecorder``.

Methods can run in worker processes (``workers > 1``): each worker builds its own env with
the same seed and batch size, so the pairing is the same as in one process. A policy that
crosses a process boundary is given as a *spec* (``policy_from_spec``): a fixed policy name
(``c-jm``, ``d-jm``, ``a-jm``, ``const:<x>``), ``checkpoint:<path>``, or a checkpoint read
and verified before (``VerifiedArchive``, its bytes: the file is not read again). A method
reads its checkpoint once: its env options and its actor come from that one read.
"""

from __future__ import annotations

import multiprocessing
import queue as queue_module
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass

import cv2
import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from ..control.controllers import controller_from_name
from ..control.loop import make_loop
from ..control.record import FRAME_KEYS, EpisodeRecord, EpisodeRecorder
from ..control.rollout import rollout
from ..rl.env import ENV_ARGS, make_env
from ..sim.scenarios import load_scenario

PolicyLike = Callable[[TensorDictBase], TensorDictBase]
CHECKPOINT_PREFIX = "checkpoint:"


def _numpy(td: TensorDictBase, key) -> np.ndarray:
    return td.get(key).detach().cpu().numpy().astype(np.float64)


def rollout_episodes(
    env: EnvBase,
    policy: PolicyLike,
    method: str,
    *,
    starts: np.ndarray | None = None,
    record_images: int = 0,
    on_step: Callable[[int], None] | None = None,
) -> list[EpisodeRecord]:
    """One episode per robot of a batched env, each cut at its first ``done``. The policy
    runs deterministically (its mean action). ``starts`` ``(B, 3)`` overrides the scenario's
    start draws; ``record_images`` keeps JPEG frames of the first that many episodes (the
    env must have been made with ``record_images=True``); ``on_step(1)`` is called after each
    step of the batch."""
    reset_td = None
    if starts is not None:
        start_pose = torch.as_tensor(np.asarray(starts), dtype=torch.float64)
        reset_td = TensorDict({"start_pose": start_pose}, batch_size=env.batch_size)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = env.reset(reset_td)
        recorder = EpisodeRecorder(
            method, {k: _numpy(td, k) for k in ("s", "found", "pose", "error_px")},
            goal_pose=env.sim.scenario.goal, s_star=_numpy(td, "s_star")[0],
            dt=env.config.control_period, image_size=(env.config.width, env.config.height),
        )
        images = [[] for _ in range(record_images)]
        _keep_images(td, images)
        while not recorder.all_done:
            td = env.step(policy(td))
            step = td.get("next")
            recorder.add({k: _numpy(step, k) for k in FRAME_KEYS}, _numpy(step, "done") > 0)
            _keep_images(step, images)
            if on_step is not None:
                on_step(1)
            td = step_mdp(td)
    return recorder.records(images)


def _keep_images(td: TensorDictBase, images: list[list[bytes]]) -> None:
    if not images:
        return
    pixels = td.get("pixels").cpu().numpy()
    for b, frames in enumerate(images):
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(pixels[b], cv2.COLOR_RGB2BGR))
        frames.append(jpeg.tobytes())


# -- policies by spec ------------------------------------------------------------------------
#: The env options that are a trained policy's interface: what it observes and chooses.
POLICY_ENV_OPTIONS = ("action", "observation", "gain_min", "gain_max", "mix", "base", "residual_scale")


def read_policy(spec):
    """The checkpoint a spec names, read once and verified (``rl.checkpoint.open_checkpoint``):
    ``checkpoint:<path>`` read now, a ``VerifiedArchive`` read before handed back; any other
    spec (a classical controller's name) as it is."""
    from ..store.checkpoint_archive import VerifiedArchive

    if isinstance(spec, VerifiedArchive):
        return spec
    if spec.startswith(CHECKPOINT_PREFIX):
        from ..rl.checkpoint import open_checkpoint

        return open_checkpoint(spec[len(CHECKPOINT_PREFIX) :])
    return spec


def policy_from_spec(spec):
    """What a spec names: a checkpoint (``checkpoint:<path>`` or a ``VerifiedArchive``), the
    trained actor (TorchRL), or a classical controller by name
    (``vbc_trl.control.controllers.controller_from_name``, numpy). Raises ``ValueError`` on a
    bad name or an unreadable checkpoint."""
    spec = read_policy(spec)
    if isinstance(spec, str):
        return controller_from_name(spec)
    from ..rl.checkpoint import actor_from_checkpoint

    return actor_from_checkpoint(spec)[0]


def policy_env_options(spec) -> dict:
    """The env options a checkpoint's policy was trained with (``POLICY_ENV_OPTIONS``), so it
    is evaluated with the observation and action it knows; none for other specs."""
    spec = read_policy(spec)
    if isinstance(spec, str):
        return {}
    from ..rl.checkpoint import read_checkpoint

    trained = read_checkpoint(spec)["env"]["make_env"]
    return {k: trained[k] for k in POLICY_ENV_OPTIONS if k in trained}


# -- running methods -------------------------------------------------------------------------
@dataclass
class MethodResult:
    """What one method left: its paired episodes and, if asked for, one extra rendered
    single-episode rollout with camera images (for the MCAP export)."""

    records: list[EpisodeRecord]
    image_record: EpisodeRecord | None = None


def work_units(methods: int, image_rollouts: int = 0, scenario: str = "paper", **env_overrides) -> int:
    """The total ``evaluate_methods`` reports to ``on_cycles``: ``max_steps`` cycles per
    batched rollout and per image rollout."""
    from ..sim.sim_config import SimConfig

    steps = SimConfig(scenario=scenario, features="analytic", max_steps=env_overrides.get("max_steps")).max_steps
    return (methods + image_rollouts) * int(steps)


def _reporting(on_cycles, max_steps: int):
    """``(on_step, finish)``: ``on_step`` reports each step to ``on_cycles``, ``finish`` the rest
    of ``max_steps`` when a batch is done early."""
    steps = [0]

    def on_step(n):
        steps[0] += n
        on_cycles(n)

    def finish():
        if on_cycles is not None and max_steps > steps[0]:
            on_cycles(max_steps - steps[0])

    return (on_step if on_cycles is not None else None), finish


def _rollout_env(env, policy, name, on_cycles, **kwargs) -> list[EpisodeRecord]:
    """``rollout_episodes`` reporting ``max_steps`` cycles in all to ``on_cycles``."""
    on_step, finish = _reporting(on_cycles, env.config.max_steps)
    records = rollout_episodes(env, policy, name, on_step=on_step, **kwargs)
    finish()
    return records


def _rollout_numpy(controller, name, scenario, features, seed, batch_size, overrides, on_cycles,
                   **kwargs) -> list[EpisodeRecord]:
    """A classical controller's episodes through the numpy loop, the same episodes as through
    the env (``vbc_trl.control.rollout``)."""
    loop_options = {k: v for k, v in overrides.items() if k not in ENV_ARGS}
    loop = make_loop(scenario, features, seed, batch_size=batch_size, **loop_options)
    try:
        on_step, finish = _reporting(on_cycles, loop.config.max_steps)
        records = rollout(loop, controller, method=name, on_step=on_step, **kwargs)
        finish()
        return records
    finally:
        loop.close()


def _run_method(
    name: str,
    policy,
    scenario: str,
    features: str,
    episodes: int,
    seed: int,
    starts,
    overrides: dict,
    image_rollout: bool,
    on_cycles: Callable[[int], None] | None,
) -> MethodResult:
    """One method's paired episodes and its image rollout: a classical controller through the
    numpy loop, a TorchRL policy (or checkpoint) through the env, with its own interface."""
    if _is_spec(policy):  # a checkpoint is read once here, its options and its actor from that read
        policy = read_policy(policy)
        overrides = {**overrides, **policy_env_options(policy)}
        policy = policy_from_spec(policy)
    image_options = {"render_window": "target"} if load_scenario(scenario).kind == "planar" else {
        "render_window": "full"}
    if not isinstance(policy, torch.nn.Module):  # a classical controller
        records = _rollout_numpy(policy, name, scenario, features, seed, episodes, overrides,
                                 on_cycles, starts=starts)
        image_record = None
        if image_rollout:
            image_record = _rollout_numpy(policy, name, scenario, "rendered", seed, 1,
                                          {**overrides, **image_options}, on_cycles,
                                          starts=records[0].start_pose[None], record_images=1)[0]
        return MethodResult(records, image_record)
    env = make_env(scenario, features, seed, batch_size=episodes, **overrides)
    try:
        records = _rollout_env(env, policy, name, on_cycles, starts=starts)
    finally:
        env.close()
    image_record = None
    if image_rollout:
        env = make_env(scenario, "rendered", seed, batch_size=1, record_images=True,
                       **{**overrides, **image_options})
        try:
            image_record = _rollout_env(env, policy, name, on_cycles,
                                        starts=records[0].start_pose[None], record_images=1)[0]
        finally:
            env.close()
    return MethodResult(records, image_record)


def _is_spec(policy) -> bool:
    """Whether ``policy`` is a spec (a name, ``checkpoint:<path>``, a ``VerifiedArchive``):
    plain data that crosses a process boundary, not a live policy."""
    from ..store.checkpoint_archive import VerifiedArchive

    return isinstance(policy, str | VerifiedArchive)


class _QueueCounter:
    """Picklable ``on_cycles`` for a worker: reports through a manager queue."""

    def __init__(self, queue) -> None:
        self.queue = queue

    def __call__(self, n: int) -> None:
        self.queue.put(n)


def _worker_main(name, spec, scenario, features, episodes, seed, starts, overrides, image_rollout, queue):
    torch.set_num_threads(1)  # the workers share the machine's cores
    on_cycles = _QueueCounter(queue) if queue is not None else None
    return _run_method(
        name, spec, scenario, features, episodes, seed, starts, overrides, image_rollout, on_cycles
    )


def evaluate_methods(
    policies: Mapping[str, PolicyLike | str],
    *,
    scenario: str = "paper",
    features: str = "rendered",
    episodes: int = 50,
    seed: int = 0,
    starts: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
    on_cycles: Callable[[int], None] | None = None,
    image_rollouts: Sequence[str] = (),
    workers: int = 1,
    **env_overrides,
) -> dict[str, MethodResult]:
    """Every policy on the same starts and noise (see the module doc), in the order given.

    ``policies`` maps a method name to a policy or a spec; with ``workers > 1`` the
    specs run in a pool of that many spawned processes (the others in this process).
    ``image_rollouts`` names the methods that also get one rendered single-episode rollout
    with camera images from their first episode's start. ``progress(name)`` is called when a
    method is done; ``on_cycles(n)`` as the rollouts advance, ``work_units(...)`` in all.
    """
    if int(episodes) < 1:
        raise ValueError(f"episodes={episodes!r} is not allowed: must be >= 1")
    if int(workers) < 1:
        raise ValueError(f"workers={workers!r} is not allowed: must be >= 1")
    if starts is not None:
        starts = np.asarray(starts, dtype=np.float64).reshape(-1, 3)
        if len(starts) == 0:
            raise ValueError("starts holds no start pose")
        episodes = len(starts)
    unknown = set(image_rollouts) - set(policies)
    if unknown:
        raise ValueError(f"image_rollouts names unknown methods: {', '.join(sorted(unknown))}")
    args = (scenario, features, int(episodes), seed, starts, dict(env_overrides))
    results: dict[str, MethodResult] = {}
    remote = [n for n, p in policies.items() if _is_spec(p)] if workers > 1 else []
    local = [n for n in policies if n not in remote]

    def run_local() -> None:
        for name in local:
            results[name] = _run_method(name, policies[name], *args, name in image_rollouts, on_cycles)
            if progress is not None:
                progress(name)

    if remote:
        context = multiprocessing.get_context("spawn")
        with context.Manager() as manager, ProcessPoolExecutor(
            max_workers=min(int(workers), len(remote)), mp_context=context
        ) as pool:
            counts = manager.Queue() if on_cycles is not None else None
            futures = {
                pool.submit(_worker_main, n, policies[n], *args, n in image_rollouts, counts): n
                for n in remote
            }
            pending = set(futures)
            run_local()  # meanwhile, run the in-process policies here
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(counts, on_cycles)
                for future in finished:
                    results[futures[future]] = future.result()
                    if progress is not None:
                        progress(futures[future])
            _drain(counts, on_cycles)
    else:
        run_local()
    return {name: results[name] for name in policies}


def _drain(counts, on_cycles) -> None:
    if counts is None:
        return
    while True:
        try:
            on_cycles(counts.get_nowait())
        except queue_module.Empty:
            return


def evaluate(policies: Mapping[str, PolicyLike | str], **options) -> dict[str, list[EpisodeRecord]]:
    """Per-episode records of every policy on the same starts and noise (see the module doc);
    ``options`` are those of ``evaluate_methods``."""
    results = evaluate_methods(policies, **options)
    return {name: result.records for name, result in results.items()}


def eval_metrics(actor: PolicyLike, options: Mapping, seed: int) -> dict:
    """``eval/cycles_mean`` and ``eval/success_rate`` of ``actor`` under the ``evaluate``
    ``options``: the recipes' evaluation during training."""
    from .metrics import summarise

    summary = summarise(evaluate({"policy": actor}, **options)["policy"], seed=seed)
    return {"eval/cycles_mean": summary["cycles_mean"], "eval/success_rate": summary["success_rate"]}
