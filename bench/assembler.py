"""Microbenchmark of :class:`vbc_trl.episodes.EpisodeAssembler`: milliseconds of ``add`` plus
``pop`` per DSPG epoch, the version before its rewrite (``--ref``, default ``e96c83e^``)
against the working tree.

The batches are shaped like the recipe's ``MultiSyncCollector`` batches, ``[workers, robots,
steps]`` (time last), with the exact entries of a real one: a single ``Collector`` batch of the
training env (``make_env(scenario="random", features="analytic")``) and the DSPG actor is the
template, copied once per worker. Only the trajectory ids and the done flags are synthetic:
every robot runs episodes back to back, of lengths drawn uniformly from
``[--min-length, --max-length]``, with ids from one pool in order of their start, as torchrl's
shared trajectory pool hands them out. Each epoch adds batches until ``--episodes`` episodes are
complete and pops them, as ``recipes/dspg.py`` does. The batches are built before the clock
starts; both versions see the same ones and their outputs are checked equal once.

    python bench/assembler.py                       # 25 epochs, 2 workers x 8 robots x 96 steps
    python bench/assembler.py --repeats 11 --workers 1
    python bench/assembler.py --ref HEAD            # against another revision
"""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
import types
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from vbc_trl.rl.actors import make_dspg_actor
from vbc_trl.rl.env import make_env
from vbc_trl.rl.episodes import EpisodeAssembler

REPO = Path(__file__).resolve().parent.parent


def load_reference(ref: str) -> type:
    """``EpisodeAssembler`` as ``vbc_trl/episodes.py`` is at git revision ``ref``."""
    source = subprocess.run(
        ["git", "show", f"{ref}:vbc_trl/episodes.py"],
        cwd=REPO,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    module = types.ModuleType(f"episodes_at_{ref}")
    exec(compile(source, f"{ref}:vbc_trl/episodes.py", "exec"), module.__dict__)
    return module.EpisodeAssembler


def template_batch(*, robots: int, steps: int, seed: int) -> TensorDictBase:
    """One real ``[robots, steps]`` collector batch of the training env and the DSPG actor."""
    env = make_env(scenario="random", features="analytic", batch_size=robots, seed=seed)
    actor = make_dspg_actor(env.observation_spec, env.action_spec)
    collector = Collector(
        env,
        actor,
        frames_per_batch=robots * steps,
        total_frames=robots * steps,
        auto_register_policy_transforms=False,
    )
    try:
        (batch,) = list(collector)
    finally:
        collector.shutdown()
        env.close()
    return batch.clone()


def synthetic_batches(
    template: TensorDictBase,
    *,
    workers: int,
    num_batches: int,
    min_length: int,
    max_length: int,
    seed: int,
) -> list[TensorDictBase]:
    """``num_batches`` fresh ``[workers, robots, steps]`` batches with synthetic episodes
    (``[robots, steps]`` for one worker, as ``Collector`` yields)."""
    rng = np.random.default_rng(seed)
    robots, steps = template.shape
    rows, frames = workers * robots, num_batches * steps
    episodes = []  # (start, row, length)
    for row in range(rows):
        t = 0
        while t < frames:
            length = int(rng.integers(min_length, max_length + 1))
            episodes.append((t, row, length))
            t += length
    traj_ids = torch.empty(rows, frames, dtype=torch.int64)
    done = torch.zeros(rows, frames, dtype=torch.bool)
    for traj_id, (t, row, length) in enumerate(sorted(episodes)):  # one pool, by start time
        traj_ids[row, t : t + length] = traj_id
        if t + length <= frames:
            done[row, t + length - 1] = True
    batches = []
    for b in range(num_batches):
        batch = torch.stack([template] * workers, 0) if workers > 1 else template.clone()
        window = slice(b * steps, (b + 1) * steps)
        batch.set(("collector", "traj_ids"), traj_ids[:, window].reshape(batch.shape).clone())
        batch.set(("next", "done"), done[:, window].reshape(*batch.shape, 1).clone())
        batches.append(batch)
    return batches


def run(assembler_cls: type, batches: list, *, epochs: int, episodes: int, keep: bool = False):
    """Seconds for ``epochs`` epochs of add-until-complete then pop, and the popped episodes."""
    assembler = assembler_cls()
    stream = iter(batches)
    popped = []
    start = time.perf_counter()
    for _ in range(epochs):
        while assembler.num_complete < episodes:
            assembler.add(next(stream))
        out = assembler.pop(episodes)
        if keep:
            popped.append(out)
    return time.perf_counter() - start, popped


def check_equal(old: list, new: list) -> None:
    """The two versions popped the same episodes: keys in order, dtypes, shapes, values."""
    for epoch, (a, b) in enumerate(zip(old, new, strict=True)):
        keys = list(a.keys(True, True))
        if keys != list(b.keys(True, True)) or a.batch_size != b.batch_size:
            sys.exit(f"epoch {epoch}: different keys or batch size")
        for key in keys:
            x, y = a.get(key), b.get(key)
            try:  # exact; "mix" is NaN on reset frames
                torch.testing.assert_close(x, y, rtol=0, atol=0, equal_nan=True)
            except AssertionError as err:
                sys.exit(f"epoch {epoch}: entry {key!r} differs: {err}")


def main(argv: list[str] | None = None) -> None:
    from vbc_trl.runs.cli import ArgumentParser, int_at_least

    count, natural = int_at_least(1), int_at_least(0)
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epochs", type=count, default=25, help="epochs per timed run")
    parser.add_argument("--repeats", type=count, default=7, help="timed runs of each version")
    parser.add_argument("--workers", type=count, default=2, help="collector workers")
    parser.add_argument("--robots", type=count, default=8, help="env.batch_size")
    parser.add_argument("--steps", type=count, default=96, help="collector.steps_per_batch")
    parser.add_argument("--episodes", type=count, default=16, help="collector.episodes_per_epoch")
    parser.add_argument("--min-length", type=count, default=60, help="shortest episode, steps")
    parser.add_argument("--max-length", type=count, default=300, help="longest episode, steps")
    parser.add_argument(
        "--ref", default="e96c83e^", help="git revision of the reference version (default: the "
        "assembler before its rewrite)",
    )
    parser.add_argument("--threads", type=natural, default=0, help="torch threads; 0: torch's default")
    parser.add_argument("--seed", type=natural, default=0)
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    if not 1 <= args.min_length <= args.max_length:
        parser.error(f"--min-length={args.min_length} and --max-length={args.max_length}: need min <= max")

    reference = load_reference(args.ref)
    template = template_batch(robots=args.robots, steps=args.steps, seed=args.seed)
    frames_per_epoch = args.episodes * args.max_length  # an upper bound
    robot_steps = args.workers * args.robots * args.steps
    num_batches = (
        args.epochs * -(-frames_per_epoch // robot_steps) + args.max_length // args.steps + 2
    )
    batches = synthetic_batches(
        template,
        workers=args.workers,
        num_batches=num_batches,
        min_length=args.min_length,
        max_length=args.max_length,
        seed=args.seed,
    )
    print(
        f"batches [{args.workers}, {args.robots}, {args.steps}] with "
        f"{len(list(template.keys(True, True)))} entries; {args.episodes} episodes per epoch of "
        f"{args.min_length}-{args.max_length} steps; {args.epochs} epochs x {args.repeats} repeats; "
        f"torch threads {torch.get_num_threads()}"
    )

    _, old = run(reference, batches, epochs=args.epochs, episodes=args.episodes, keep=True)
    _, new = run(EpisodeAssembler, batches, epochs=args.epochs, episodes=args.episodes, keep=True)
    check_equal(old, new)
    print("outputs identical")

    times = {args.ref: [], "working tree": []}
    for _ in range(args.repeats):  # interleaved, so that load from other work hits both alike
        for name, cls in ((args.ref, reference), ("working tree", EpisodeAssembler)):
            seconds, _ = run(cls, batches, epochs=args.epochs, episodes=args.episodes)
            times[name].append(1e3 * seconds / args.epochs)
    for name, ms in times.items():
        print(
            f"{name:>12}: median {statistics.median(ms):7.2f} ms/epoch  "
            f"(min {min(ms):.2f}, max {max(ms):.2f})"
        )
    ratio = statistics.median(times[args.ref]) / statistics.median(times["working tree"])
    print(f"speed-up: {ratio:.1f}x")


if __name__ == "__main__":
    main()
