"""Traces of ``ServoLoop`` runs with every disturbance on, to compare two versions of the
simulator core bit for bit: the numbers of the committed results depend on every draw and
every rounding, so a change that is meant to make the loop faster must leave each array of
each cycle exactly as it was.

Each case steps a loop for its cycles, resets the robots that are done (some resets from
given starts, one re-seeding mid-run) and keeps every array a cycle returns: the
measurement, the observation, the mix, the gain, the reward and its terms. The mixes and
gains come from a driver generator of their own, so both versions see the same commands.

    PYTHONPATH=<checkout A> python tests/control/loop_trace.py dump /tmp/a.json
    PYTHONPATH=<checkout B> python tests/control/loop_trace.py dump /tmp/b.json
    python tests/control/loop_trace.py compare /tmp/a.json /tmp/b.json

A dump holds each array's dtype, shape and SHA-256 (``--arrays`` keeps the arrays too);
``compare`` exits with 1 unless both dumps agree on every array.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vbc_trl.control.gains import AdaptiveGain
from vbc_trl.control.loop import Cycle, make_loop

MEASUREMENT_KEYS = ("s", "depth", "found", "pose", "twist", "error_px", "cycle", "lost", "success",
                    "truncated")
TERM_KEYS = ("error", "rate", "fluctuation", "time", "failure")


@dataclass(frozen=True)
class Case:
    """One traced run: the loop's options, its batch, its cycles and how it is commanded
    (``mix``: ``"a-jm"`` the constant 0.5, ``"random"`` per robot and cycle; ``gain``:
    ``None`` the loop's, ``"random"`` per robot and cycle up to 8 1/s (enough to lose the
    target now and then), ``"adaptive"`` ViSP's law with
    continuous sequencing)."""

    name: str
    scenario: str
    batch_size: int
    cycles: int
    features: str = "analytic"
    mix: str = "random"
    gain: str | None = None
    options: dict = field(default_factory=dict)


CASES = (
    Case("paper_b256", "paper", 256, 2000, mix="a-jm", options={"motion": "kinematic"}),
    Case("paper_b1", "paper", 1, 2000, mix="a-jm"),
    Case("hard_b256", "hard", 256, 2000, gain="random",
         options={"observation": "full", "w_fluctuation": 0.1, "step_cost": 0.01}),
    Case("hard_b1", "hard", 1, 2000, gain="random", options={"observation": "full", "w_fluctuation": 0.1}),
    Case("random_b256", "random", 256, 2000, gain="adaptive",
         options={"observation": "preference", "w_fluctuation_max": 0.5,
                  "dynamics": {"lag_s": 0.05, "depth_error": 0.2, "latency_cycles": 3}}),
    Case("random_b1", "random", 1, 2000, gain="adaptive",
         options={"observation": "preference", "w_fluctuation_max": 0.5,
                  "dynamics": {"lag_s": 0.05, "depth_error": 0.2, "latency_cycles": 3}}),
    Case("dspg_default_b8", "random", 8, 2000),  # the training recipes' env: paper observation, mix action
    Case("random_norm2_b64", "random", 64, 2000,
         options={"success_error": "norm2", "success_threshold": 1e-4, "dynamics": "off", "max_steps": 40}),
    Case("visp_random_b64", "visp_random", 64, 2000, gain="adaptive", options={"observation": "full"}),
    Case("visp_random_b1", "visp_random", 1, 2000, gain="random"),
    Case("paper_rendered_b2", "paper", 2, 60, features="rendered"),
    Case("visp_rendered_b1", "visp_random", 1, 40, features="rendered"),
)


def _command(case: Case, driver: np.random.Generator, B: int):
    """The mix, gain and ``mu`` of one step of ``case``."""
    mix = 0.5 if case.mix == "a-jm" else driver.uniform(0.0, 1.0, B)
    if case.gain == "random":
        return mix, driver.uniform(0.05, 8.0, B), None
    if case.gain == "adaptive":
        return mix, AdaptiveGain(4.0, 0.4, 30.0), 4.0
    return mix, None, None


def _keep(trace: dict[str, list], prefix: str, cycle: Cycle) -> None:
    m = cycle.measurement
    arrays = {k: getattr(m, k) for k in MEASUREMENT_KEYS}
    arrays.update(observation=cycle.observation, mix=cycle.mix)
    if cycle.reward is not None:
        arrays.update(reward=cycle.reward, gain=cycle.gain)
        arrays.update({f"terms_{k}": getattr(cycle.terms, k) for k in TERM_KEYS})
    for key, value in arrays.items():
        trace.setdefault(f"{prefix}/{key}", []).append(np.array(value))


def run_case(case: Case) -> dict[str, np.ndarray]:
    """Every array of every cycle of ``case``, stacked over cycles: ``step/...`` of the
    steps, ``reset/...`` of the resets."""
    loop = make_loop(case.scenario, case.features, 3, batch_size=case.batch_size, **case.options)
    B = loop.batch_size
    driver = np.random.default_rng(12345)
    trace: dict[str, list] = {}
    _keep(trace, "reset", loop.reset())
    given = loop.sim.scenario.goal if loop.sim.scenario.fixed_start else None
    resets = 0
    for t in range(case.cycles):
        if t == case.cycles // 2:  # another seed mid-run, every robot restarted
            loop.seed(11)
            _keep(trace, "reset", loop.reset())
        cycle = loop.step(*_command(case, driver, B))
        _keep(trace, "step", cycle)
        if cycle.done.any():
            resets += 1
            starts = None
            if resets % 4 == 0:  # some resets from given starts: drawn for every robot, or the goal
                starts = loop.sim.draw_starts(np.arange(B)) if given is None else np.tile(given, (B, 1))
            _keep(trace, "reset", loop.reset(cycle.done, starts=starts))
    loop.close()
    return {f"{case.name}/{k}": np.stack(v) for k, v in trace.items()}


def digest(array: np.ndarray) -> str:
    """The dtype, shape and SHA-256 of the bytes of ``array``."""
    return f"{array.dtype.str} {array.shape} {hashlib.sha256(array.tobytes()).hexdigest()}"


def dump(path: str, names: list[str] | None, arrays_path: str | None) -> None:
    digests, kept = {}, {}
    for case in CASES:
        if names and case.name not in names:
            continue
        t0 = time.perf_counter()
        arrays = run_case(case)
        counts = {k: int(arrays[f"{case.name}/step/{k}"].sum()) for k in ("lost", "success", "truncated")}
        print(f"{case.name}: {case.cycles} cycles x {case.batch_size} robots, robot-cycles "
              + ", ".join(f"{v} {k}" for k, v in counts.items()) + f", {time.perf_counter() - t0:.1f} s")
        digests.update({k: digest(v) for k, v in arrays.items()})
        if arrays_path:
            kept.update(arrays)
    Path(path).write_text(json.dumps(digests, indent=1, sort_keys=True))
    if arrays_path:
        np.savez(arrays_path, **kept)
    print(f"wrote the digests of {len(digests)} arrays to {path}")


def compare(path_a: str, path_b: str) -> int:
    a, b = json.loads(Path(path_a).read_text()), json.loads(Path(path_b).read_text())
    differ = sorted(set(a) ^ set(b)) + sorted(k for k in set(a) & set(b) if a[k] != b[k])
    if differ:
        print(f"{len(differ)} of {len(a)} arrays differ: {', '.join(differ[:20])}")
        return 1
    print(f"identical: {len(a)} arrays, byte for byte (SHA-256 of each)")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    d = sub.add_parser("dump", help="run the cases and write their arrays to an .npz file")
    d.add_argument("out", help="the digests, JSON")
    d.add_argument("--arrays", help="also keep the arrays in this .npz file (large)")
    d.add_argument("--cases", nargs="*", help=f"only these, from {', '.join(c.name for c in CASES)}")
    c = sub.add_parser("compare", help="exit 1 unless two dumps' arrays are the same, byte for byte")
    c.add_argument("a")
    c.add_argument("b")
    args = parser.parse_args(argv)
    if args.command == "dump":
        dump(args.out, args.cases, args.arrays)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
