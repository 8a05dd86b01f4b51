"""TorchRL's own cost per env step: a ``Collector`` over a batch-1 env that does no simulation.

``ReplayEnv`` has the specs of the real ``VisualServoEnv`` (the same entries, shapes and
dtypes) and hands back, on every step and reset, a copy of one output the real env produced;
so what the collector costs per step here is what TorchRL adds to any step of ours, whatever
the simulator costs: the collector loop, ``EnvBase.step`` and its checks, ``step_mdp``, the
trajectory ids, the stacking of the batch. ``--keys training`` keeps only the entries the DSPG
recipe reads (``observation``, ``success``, ``lost``, the done flags, the reward) to show how
the cost grows with the number of entries. The collector options and the policy are those of
``bench/throughput.py``.

Against the raw loop of ``--results`` (a ``bench/throughput.py`` output) it prints the budget
that ``collector_b1 / raw >= 0.9`` leaves per step, ``t_raw / 0.9 - t_raw``.

    python bench/collector_floor.py                   # all entries and the training entries
    python bench/collector_floor.py --keys all --seconds 10 --repeats 5
"""

from __future__ import annotations

import json
import statistics
import time

import torch
from rows import COLLECTOR_OPTIONS, MODES, SCENARIO, make_policy
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import Composite
from torchrl.envs import EnvBase

from vbc_trl.rl.collectors import SINGLE_COLLECTOR_OPTIONS
from vbc_trl.rl.env import make_env
from vbc_trl.runs.cli import ArgumentParser, int_at_least, names_arg, positive_float

KEY_SETS = ("all", "training")
#: the observation entries the DSPG recipe reads (with the done flags and the reward)
TRAINING_KEYS = ("observation", "success", "lost")
STEPS_PER_BATCH = 64


class ReplayEnv(EnvBase):
    """The specs of a real batch-1 ``VisualServoEnv``; every step returns a copy of one of its
    step outputs, every reset a copy of its reset output."""

    _has_dynamic_specs = False

    def __init__(self, keys: str = "all") -> None:
        super().__init__(device="cpu", batch_size=torch.Size([1]))
        real = make_env(SCENARIO, "analytic", 0, batch_size=1)
        observation = real.observation_spec.clone()
        if keys == "training":
            observation = Composite(
                {k: observation[k] for k in TRAINING_KEYS}, shape=real.batch_size
            )
        self.observation_spec = observation
        self.action_spec = real.action_spec.clone()
        self.reward_spec = real.reward_spec.clone()
        self.done_spec = real.done_spec.clone()
        wanted = [*observation.keys(), *real.done_spec.keys()]
        self.num_entries = len(wanted) + 1  # and the reward
        reset = real.reset()
        reset["action"] = torch.zeros(1, 1)
        self._reset_output = reset.select(*wanted)
        self._step_output = real.step(reset).get("next").select(*wanted, "reward")
        self._step_output.set("done", torch.zeros(1, 1, dtype=torch.bool))  # never ends
        self._step_output.set("terminated", torch.zeros(1, 1, dtype=torch.bool))
        self._step_output.set("truncated", torch.zeros(1, 1, dtype=torch.bool))
        real.close()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        return self._reset_output.clone()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._step_output.clone()

    def _set_seed(self, seed: int | None) -> None:
        """Nothing is random here."""


def ms_per_step(env: ReplayEnv, seconds: float) -> float:
    """Milliseconds per env step of a ``Collector`` over ``env``, after a warm-up."""
    collector = Collector(
        env, make_policy(), frames_per_batch=STEPS_PER_BATCH, **COLLECTOR_OPTIONS,
        **SINGLE_COLLECTOR_OPTIONS,
    )
    try:
        batches = iter(collector)
        for _ in range(10):
            next(batches)
        steps, t0 = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - t0) < seconds:
            steps += next(batches).numel()
    finally:
        collector.shutdown()
    return 1e3 * elapsed / steps


def raw_ms(results_path: str, mode: str) -> float:
    """Milliseconds per step of the raw loop in ``mode`` of a throughput results file; a
    ``ValueError`` names the file if it has none."""
    try:
        with open(results_path) as f:
            rows = json.load(f)["rows"]
    except (OSError, ValueError, KeyError) as err:
        raise ValueError(f"--results {results_path!r} is not a readable bench/throughput.py "
                         f"output: {err}") from None
    speeds = [r.get("steps_per_s") for r in rows if r.get("name") == "raw" and r.get("mode") == mode]
    if not speeds or not speeds[0]:
        raise ValueError(f"--results {results_path!r} has no raw row in mode {mode!r}")
    return 1e3 / speeds[0]


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--keys", type=names_arg(KEY_SETS, "key set", all_word=False), default=list(KEY_SETS),
        help=f"entry sets to measure, comma-separated: {', '.join(KEY_SETS)}",
    )
    parser.add_argument("--seconds", type=positive_float, default=5.0, help="timed seconds")
    parser.add_argument("--repeats", type=int_at_least(1), default=3, help="runs per key set")
    parser.add_argument("--results", default="bench/results.json", help="throughput results")
    parser.add_argument("--mode", choices=list(MODES), default="rendered_320x240",
                        help="mode of the raw loop")
    args = parser.parse_args(argv)
    try:
        raw = raw_ms(args.results, args.mode)
    except ValueError as err:
        parser.error(str(err))

    for keys in args.keys:
        envs = [ReplayEnv(keys) for _ in range(args.repeats)]  # a collector closes its env
        runs = [ms_per_step(env, args.seconds) for env in envs]
        print(
            f"Collector over ReplayEnv, {keys} entries ({envs[0].num_entries}): median "
            f"{statistics.median(runs):.3f} ms/step (runs {', '.join(f'{r:.3f}' for r in runs)})"
        )
    print(
        f"raw loop {args.mode} from {args.results}: {raw:.3f} ms/step; "
        f"collector_b1/raw >= 0.9 leaves {raw / 0.9 - raw:.3f} ms/step for TorchRL and the env"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
