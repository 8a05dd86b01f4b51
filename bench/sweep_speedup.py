"""The speed-up of a sweep on a Ray cluster: 2 short training jobs (seeds 0 and 1) on a
two-node cluster on loopback, against the same 2 jobs as a local sweep, one after the other.

The cluster is Ray's own test cluster (``ray.cluster_utils.Cluster``): a head and a second
node on 127.0.0.1, one CPU each, in a short temp folder (Ray's socket paths must stay short)
that also takes Ray's ``ray_current_cluster`` file (``RAY_TMPDIR``). Each repeat runs the
recipe twice through its real command line, ``-m seed=0,1`` with one local collector worker
(``collector.num_workers=1``): once with ``hydra/launcher=ray_cluster
hydra.launcher.address=<the cluster>`` (one job per node, at once), once with Hydra's own
launcher (one job after the other); the order alternates over the repeats, so a machine that
slows down during the bench does not favour one side. Every job runs with one thread
(``OMP_NUM_THREADS=1``), as a job of one declared CPU does on the cluster. What is printed and
written (``--out``): the wall time of each sweep, the ratio local / cluster of each repeat and
their median. At the end the cluster is stopped (``shutdown()``) and every process it started
is checked gone by PID.

    python bench/sweep_speedup.py --repeats 3 --out sweep_speedup.json
    python bench/sweep_speedup.py --learner reinforce --frames 20000 --repeats 1
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import cpu_ticks, descendants, machine_info, steal_percent

from vbc_trl.runs.cli import ArgumentParser, check_writable, fail, int_at_least

ROOT = Path(__file__).resolve().parents[1]
LEARNERS = ("ppo", "reinforce")
MODES = ("cluster", "local")
SEEDS = "0,1"
#: The job's sizes: one local collector worker of 16 robots and 64 steps a batch.
ROBOTS, STEPS = 16, 64
FRAMES_PER_EPOCH = ROBOTS * STEPS
#: Sized for 30 to 60 s a PPO job on an idle 2-core machine, from ``train_ppo_w2``'s frames per
#: second in docs/performance.md (one worker's batch, the same update per frame).
DEFAULT_FRAMES = 200_000
#: Seconds the cluster's processes get to end after ``shutdown()``.
EXIT_GRACE_S = 10.0


def job_overrides(frames: int) -> list[str]:
    """The overrides every job of both sweeps runs with."""
    return ["collector.num_workers=1", f"env.batch_size={ROBOTS}", f"collector.steps_per_batch={STEPS}",
            f"collector.total_frames={frames}", "eval.every=0", "checkpoint.every=1000000", "logger.backend=csv"]


def sweep_command(learner: str, frames: int, checkpoint_dir: Path, address: str | None) -> list[str]:
    """The recipe's command line of one sweep: on the cluster at ``address``, or local (``None``)."""
    launcher = [] if address is None else ["hydra/launcher=ray_cluster", f"hydra.launcher.address={address}"]
    return [sys.executable, str(ROOT / "recipes" / f"{learner}.py"), "-m", f"seed={SEEDS}", *launcher,
            *job_overrides(frames), f"checkpoint.dir={checkpoint_dir}"]


def orders(repeats: int) -> list[tuple[str, str]]:
    """The order of the two sweeps in each repeat: the cluster first, then the other way round."""
    return [MODES if r % 2 == 0 else MODES[::-1] for r in range(repeats)]


def summary(walls: list[dict[str, float]]) -> dict:
    """Each repeat's wall times (``{"cluster": s, "local": s}``) with its ratio local / cluster,
    and the median of the ratios."""
    rows = [{**wall, "ratio": wall["local"] / wall["cluster"]} for wall in walls]
    return {"repeats": rows, "median_ratio": statistics.median(row["ratio"] for row in rows)}


class SweepFailed(RuntimeError):
    """A sweep of the bench ended with an exit code other than 0."""


def timed_sweep(command: list[str], env: dict[str, str], log: Path) -> float:
    """Run one sweep to its end; its wall time in seconds (its output in ``log``)."""
    start = time.perf_counter()
    with log.open("w") as out:
        code = subprocess.run(command, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT).returncode
    elapsed = time.perf_counter() - start
    if code != 0:
        lines = log.read_text(errors="replace").strip().splitlines()
        raise SweepFailed(f"{' '.join(command[1:4])} ... exited {code}: {lines[-1] if lines else 'no output'} "
                          f"(log {log})")
    return elapsed


def _alive(pids: set[int]) -> list[int]:
    """Those of ``pids`` still running (not zombies)."""
    alive = []
    for pid in pids:
        try:
            state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state != "Z":
            alive.append(pid)
    return sorted(alive)


class TwoNodes:
    """A head and a second node on 127.0.0.1, one CPU each, in ``temp_dir``; :meth:`stop`
    shuts them down and checks by PID that every process they started is gone."""

    def __init__(self, temp_dir: Path) -> None:
        from ray.cluster_utils import Cluster

        common = dict(node_ip_address="127.0.0.1", temp_dir=str(temp_dir), num_cpus=1)
        self.before = set(descendants(os.getpid()))
        self.cluster = Cluster(initialize_head=True, head_node_args=dict(include_dashboard=False, **common))
        try:
            self.cluster.add_node(**common)
            self.cluster.wait_for_nodes(timeout=60)
        except BaseException:
            self.stop()
            raise
        self.address = self.cluster.address

    def stop(self) -> list[int]:
        """Shut the cluster down; the PIDs of the processes it started (its nodes' and their
        Ray workers') that it left running, killed then: none if all is well."""
        started = set(descendants(os.getpid())) - self.before
        try:
            self.cluster.shutdown()
        finally:
            deadline = time.monotonic() + EXIT_GRACE_S
            while (left := _alive(started)) and time.monotonic() < deadline:
                time.sleep(0.2)
            for pid in left:
                os.kill(pid, signal.SIGKILL)
        return left


def measure(learner: str, frames: int, repeats: int, work: Path, nodes: TwoNodes) -> list[dict[str, float]]:
    """The wall times of both sweeps in each repeat, printed as they come."""
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", PYTHONPATH=str(ROOT), HYDRA_FULL_ERROR="0")
    walls = []
    for r, order in enumerate(orders(repeats)):
        wall = {}
        for mode in order:
            address = nodes.address if mode == "cluster" else None
            command = sweep_command(learner, frames, work / f"repeat{r}_{mode}", address)
            wall[mode] = timed_sweep(command, env, work / f"repeat{r}_{mode}.log")
            print(f"repeat {r + 1}/{repeats}: {mode} sweep of 2 jobs {wall[mode]:.1f} s", flush=True)
        walls.append(wall)
    return walls


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--learner", choices=LEARNERS, default="ppo", help="the recipe of the 2 jobs")
    parser.add_argument("--frames", type=int_at_least(FRAMES_PER_EPOCH), default=DEFAULT_FRAMES,
                        help=f"collector.total_frames of each job (at least one epoch, {FRAMES_PER_EPOCH})")
    parser.add_argument("--repeats", type=int_at_least(1), default=3, help="pairs of sweeps, order alternating")
    parser.add_argument("--out", help="write the result as JSON to this file")
    args = parser.parse_args(argv)
    if args.out and Path(args.out).is_dir():
        fail(f"--out {args.out!r} is a folder: give a file to write the result to")
    if args.out:
        check_writable(args.out, "--out")

    from vbc_trl.rl import ray_runtime

    ray_runtime.use_loopback()
    ray_runtime.no_auto_init()
    ray_runtime.use_private_token()  # the cluster, the recipes and their Ray workers share it
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
    os.environ["RAY_TMPDIR"] = str(temp)
    (temp / "ray").mkdir()
    (temp / "work").mkdir()
    ticks = cpu_ticks()
    nodes = None
    try:
        nodes = TwoNodes(temp / "ray")
        print(f"two nodes of 1 CPU on loopback at {nodes.address}; {args.learner}, 2 jobs of {args.frames} frames",
              flush=True)
        walls = measure(args.learner, args.frames, args.repeats, temp / "work", nodes)
    except SweepFailed as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    finally:
        left = nodes.stop() if nodes is not None else []
        if left:
            print(f"error: processes of the cluster left after shutdown(), killed: {left}", file=sys.stderr)
        shutil.rmtree(temp, ignore_errors=True)
    command = shlex.join(["python", "bench/sweep_speedup.py", *(sys.argv[1:] if argv is None else argv)])
    result = {"command": command, "learner": args.learner, "frames_per_job": args.frames, "jobs": 2, "nodes": 2, "cpus_per_node": 1,
              **summary(walls), "steal_percent": steal_percent(ticks, cpu_ticks()), "machine": machine_info()}
    for r, row in enumerate(result["repeats"]):
        print(f"repeat {r + 1}: local {row['local']:.1f} s, cluster {row['cluster']:.1f} s, "
              f"local / cluster {row['ratio']:.2f}")
    print(f"median local / cluster over {args.repeats} repeats: {result['median_ratio']:.2f}")
    if args.out:
        from vbc_trl.store.files import atomic_output

        with atomic_output(args.out) as tmp:
            tmp.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 1 if left else 0


if __name__ == "__main__":
    raise SystemExit(main())
