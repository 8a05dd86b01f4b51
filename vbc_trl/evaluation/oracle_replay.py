"""The oracle's bound as records of an evaluation, and the share of its gain a learned policy
achieves (``vbc_trl.evaluation.oracle`` finds the schedules).

``oracle_records`` replays the found schedules in an ordinary TorchRL evaluation env (the
``mix`` space: ``schedule_policy``; the ``mix_gain`` space, whose gain laws no env action
holds, through the numpy evaluation) and checks that every episode reproduces the searched
cycles, so neither a change in the simulator's draws nor a difference between the two paths
can silently break the pairing. ``share_of_gain`` compares a learned policy's gain over a
baseline with the bound's, on the episodes where all three converged.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from ..control.controllers import ValueSchedule
from ..control.mix import applied_mix, mix_to_action
from ..control.record import EpisodeRecord
from .metrics import convergence_cycles
from .oracle import SEGMENT
from .statistics import bootstrap_mean_ci


class _ScheduleAction(nn.Module):
    """Per robot, the float32 action of its schedule's segment ``cycle // segment``."""

    def __init__(self, schedules: np.ndarray, segment: int) -> None:
        super().__init__()
        actions = np.vectorize(mix_to_action, otypes=[np.float64])(np.asarray(schedules))
        self.register_buffer("actions", torch.as_tensor(actions, dtype=torch.float32))
        self.segment = int(segment)

    def forward(self, cycle: torch.Tensor) -> torch.Tensor:
        index = torch.clamp(cycle.long() // self.segment, max=self.actions.shape[1] - 1)
        return self.actions.gather(1, index.reshape(-1, 1)).reshape(*cycle.shape[:-1], 1)


def schedule_policy(schedules: np.ndarray, segment: int = SEGMENT) -> TensorDictModule:
    """A policy for a batch of ``len(schedules)`` robots: robot ``b`` follows ``schedules[b]``."""
    return TensorDictModule(_ScheduleAction(schedules, segment), in_keys=["cycle"], out_keys=["action"])


def oracle_records(result: dict, *, scenario: str, seed: int, episodes: int,
                   starts: np.ndarray | None = None, method: str = "oracle (bound)",
                   **overrides) -> list[EpisodeRecord]:
    """Replay the found schedules in an evaluation env (analytic, ``episodes`` robots, the
    evaluation's seed and starts) and return the records of the searched episodes. Raises
    ``RuntimeError`` if a replay does not reproduce the searched cycles (broken pairing)."""
    from .rollouts import evaluate

    found = result["episodes"]
    if starts is not None:
        episodes = len(starts)
    first = np.asarray(found[0]["schedule"], dtype=np.float64)
    schedules = np.broadcast_to(first, (episodes, *first.shape)).copy()  # unsearched: any schedule
    for row in found:
        schedules[row["episode"]] = row["schedule"]
    if result.get("space", "mix") == "mix_gain":  # through the numpy evaluation
        schedules[..., 0] = applied_mix(schedules[..., 0])
        policy = ValueSchedule(schedules, result["segment"])
    else:  # through a TorchRL env, a second path
        policy = schedule_policy(schedules, result["segment"])
    records = evaluate(
        {method: policy}, scenario=scenario, features="analytic", episodes=episodes, seed=seed,
        starts=starts, **overrides,
    )[method][: len(found)]
    for record, row in zip(records, found, strict=True):
        if record.cycles != row["cycles"] or bool(record.success) != row["success"]:
            raise RuntimeError(
                f"oracle: episode {row['episode']} replays in {record.cycles} cycles "
                f"(success={record.success}), the search found {row['cycles']} "
                f"(success={row['success']}): the noise pairing is broken"
            )
    return records


def share_of_gain(learned: list[EpisodeRecord], baseline: list[EpisodeRecord],
                  bound: list[EpisodeRecord], seed: int) -> dict:
    """How much of the bound's gain in cycles over ``baseline`` the learned policy achieves,
    on the episodes where all three converged: ``mean(base - learned) / mean(base - bound)``."""
    n = len(bound)
    rows = [(convergence_cycles(b), convergence_cycles(x), convergence_cycles(o))
            for b, x, o in zip(baseline[:n], learned[:n], bound, strict=True)]
    rows = np.array([r for r in rows if all(np.isfinite(r))], dtype=np.float64).reshape(-1, 3)
    if not len(rows):
        return {"pairs": 0, "bound_gain": float("nan"), "learned_gain": float("nan"), "share": float("nan")}
    bound_gain = bound_mean = float((rows[:, 0] - rows[:, 2]).mean())
    learned_gain = float((rows[:, 0] - rows[:, 1]).mean())
    _, lo, hi = bootstrap_mean_ci(rows[:, 0] - rows[:, 2], seed)
    return {
        "pairs": int(len(rows)),
        "baseline_cycles": float(rows[:, 0].mean()),
        "learned_cycles": float(rows[:, 1].mean()),
        "bound_cycles": float(rows[:, 2].mean()),
        "bound_gain": bound_gain,
        "bound_gain_ci": [lo, hi],
        "learned_gain": learned_gain,
        "share": learned_gain / bound_mean if bound_mean > 0 else float("nan"),
    }
