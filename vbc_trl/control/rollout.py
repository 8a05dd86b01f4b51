"""Numpy rollouts: a controller closes the servo loop of B robots, one episode each, and
every episode becomes an ``EpisodeRecord``. No TorchRL, no torch.

A controller is any callable ``controller(cycle) -> Command`` (``vbc_trl.control.controllers``):
given the current ``Cycle`` of the loop it returns each robot's Jacobian mix and the gain law.
Every robot keeps stepping until the last one is done (or ``max_cycles``), so a robot's noise
never depends on when the others end (``vbc_trl.sim.streams``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .controllers import Command
from .loop import Cycle, ServoLoop
from .record import EpisodeRecord, EpisodeRecorder

Controller = Callable[[Cycle], Command]


def cycle_frame(cycle: Cycle) -> dict:
    """The ``EpisodeRecorder`` entries of one cycle."""
    m = cycle.measurement
    return {"s": m.s, "found": m.found, "pose": m.pose, "twist": m.twist, "mix": cycle.mix,
            "gain": cycle.gain, "reward": cycle.reward, "error_px": m.error_px, "success": m.success, "lost": m.lost,
            "truncated": m.truncated}


def episode_recorder(loop: ServoLoop, method: str) -> EpisodeRecorder:
    """A recorder of the episodes ``loop`` has just been reset into, for ``method``."""
    sim = loop.sim
    return EpisodeRecorder(
        method, cycle_frame(loop.cycle),
        goal_pose=sim.scenario.goal, s_star=sim.s_star, dt=sim.config.control_period,
        image_size=(sim.config.width, sim.config.height),
    )


def rollout(
    loop: ServoLoop, controller: Controller, *, method: str = "controller",
    starts: np.ndarray | None = None, max_cycles: int | None = None, record_images: int = 0,
    on_step: Callable[[int], None] | None = None,
) -> list[EpisodeRecord]:
    """One episode per robot of ``loop`` under ``controller``, from ``starts`` ``(B, P)`` or
    from the loop's scenario draws; each record ends at its robot's first done, or after
    ``max_cycles`` cycles (a record with none of success, lost, truncated). With rendered
    features, ``record_images`` keeps JPEG frames of the first that many robots;
    ``on_step(1)`` is called after each step of the batch."""
    cycle = loop.reset(starts=starts)
    sim = loop.sim
    recorder = episode_recorder(loop, method)
    images = [[] for _ in range(record_images)]
    _keep_images(sim, images)
    limit = np.inf if max_cycles is None else int(max_cycles)
    while not recorder.all_done and len(recorder.frames) < limit:
        command = controller(cycle)
        cycle = loop.step(command.mix, command.gain, command.mu)
        recorder.add(cycle_frame(cycle), cycle.done)
        _keep_images(sim, images)
        if on_step is not None:
            on_step(1)
    return recorder.records(images)


def _keep_images(sim, images: list[list[bytes]]) -> None:
    """Append the newest camera image of the first ``len(images)`` robots, JPEG-encoded."""
    if not images:
        return
    import cv2

    for b, frames in enumerate(images):
        ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(sim.last_rgb[b], cv2.COLOR_RGB2BGR))
        frames.append(jpeg.tobytes())
