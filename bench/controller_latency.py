"""Per-cycle latency of an exported controller against the torch policy it came from.

The checkpoint is exported (``vbc_trl.rl.policy_export``) and its ``ServoController`` drives
the simulator of the env it was trained on, closed loop, episode after episode, until
``--cycles`` cycles are timed; then each policy call is timed alone on the observations those
cycles gave the policy:

* ``controller_step``: ``ServoController.step``, the whole cycle on numpy and onnxruntime
  (observation, ONNX policy, eq. 16, servo law);
* ``onnx_policy``: the ONNX policy's ``InferenceSession.run`` alone (one thread);
* ``torch_actor``: the TorchRL actor on a batch-1 ``TensorDict``, deterministic, under
  ``torch.no_grad()``, as the env's rollouts call it (policy only, one thread);
* ``torch_program``: the ``torch.export`` program (``policy.pt2``) on a ``(1, O)`` tensor.

Each row gives the median and the 99th percentile over the calls (``time.perf_counter_ns``,
after 500 untimed calls).

    python bench/controller_latency.py --checkpoint docs/results/dspg_seed0_epoch_001000.ckpt
    python bench/controller_latency.py --checkpoint CKPT --cycles 10000 --json latency.json
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type

from vbc_trl.control.loop import make_loop
from vbc_trl.deploy.controller import ServoController
from vbc_trl.rl.checkpoint import actor_from_checkpoint
from vbc_trl.rl.env import ENV_ARGS
from vbc_trl.rl.policy_export import PROGRAM_FILE, export_checkpoint
from vbc_trl.runs.cli import ArgumentParser, fail, int_at_least

WARMUP = 500


def timed(call, inputs, cycles: int) -> np.ndarray:
    """Nanoseconds of ``call(x)`` for ``cycles`` inputs taken in turn from ``inputs``."""
    for k in range(WARMUP):
        call(inputs[k % len(inputs)])
    out = np.empty(cycles)
    for k in range(cycles):
        x = inputs[k % len(inputs)]
        start = time.perf_counter_ns()
        call(x)
        out[k] = time.perf_counter_ns() - start
    return out


def closed_loop(controller: ServoController, make_env_kwargs: dict, cycles: int, seed: int):
    """``ServoController.step`` nanoseconds of ``cycles`` closed-loop cycles on the
    checkpoint's simulator (the first ``WARMUP`` included), and the observations the policy
    saw."""
    sim_kwargs = {k: v for k, v in make_env_kwargs.items() if k not in ENV_ARGS and k != "batch_size"}
    loop = make_loop(seed=seed, batch_size=1, **sim_kwargs)
    sim = loop.sim
    nanoseconds, observations = [], []
    try:
        m = sim.reset()
        controller.reset()
        for _ in range(cycles):
            start = time.perf_counter_ns()
            command = controller.step(m.s[0], m.depth[0], found=m.found[0], twist=m.twist[0])
            nanoseconds.append(time.perf_counter_ns() - start)
            observations.append(command.observation[None].copy())
            m = sim.step(command.twist[None])
            if (m.lost | m.success | m.truncated)[0]:
                m = sim.reset()
                controller.reset()
    finally:
        loop.close()
    return np.asarray(nanoseconds), observations


def summary(nanoseconds: np.ndarray) -> dict:
    return {"median_us": float(np.median(nanoseconds)) / 1e3,
            "p99_us": float(np.percentile(nanoseconds, 99)) / 1e3, "calls": int(len(nanoseconds))}


def measure(checkpoint: str, cycles: int, seed: int) -> dict:
    torch.set_num_threads(1)
    actor, meta = actor_from_checkpoint(checkpoint)
    with tempfile.TemporaryDirectory() as tmp:
        folder = export_checkpoint(checkpoint, Path(tmp) / "exported")
        controller = ServoController.load(folder)
        program = torch.export.load(folder / PROGRAM_FILE).module()
        step_ns, observations = closed_loop(controller, meta["make_env"], cycles + WARMUP, seed)
        tensors = [torch.from_numpy(o) for o in observations]
        tensordicts = [TensorDict(observation=t, batch_size=[1]) for t in tensors]
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            rows = {
                "controller_step": summary(step_ns[WARMUP:]),
                "onnx_policy": summary(timed(controller.act, observations, cycles)),
                "torch_actor": summary(timed(actor, tensordicts, cycles)),
                "torch_program": summary(timed(program, tensors, cycles)),
            }
    spec = controller.spec
    return {"checkpoint": str(checkpoint), "scenario": spec.source["scenario"],
            "observation": spec.observation, "action": spec.action, "hidden": meta["hidden"],
            "twist_dim": spec.twist_dim, "rows": rows}


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", action="append", required=True, help="a checkpoint (repeatable)")
    parser.add_argument("--cycles", type=int_at_least(1), default=10_000, help="timed calls per row")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", default=None, metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    for checkpoint in args.checkpoint:
        if not Path(checkpoint).exists():
            fail(f"checkpoint {checkpoint!r} does not exist")
    results = [measure(c, args.cycles, args.seed) for c in args.checkpoint]
    for result in results:
        print(f"{result['checkpoint']}: {result['scenario']}, observation {result['observation']}, "
              f"action {result['action']}, hidden {result['hidden']}")
        for row, numbers in result["rows"].items():
            print(f"  {row:16s} median {numbers['median_us']:8.1f} us   p99 {numbers['p99_us']:8.1f} us"
                  f"   ({numbers['calls']} calls)")
    if args.json:
        from vbc_trl.store.files import atomic_output

        with atomic_output(args.json) as tmp:
            tmp.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
