"""Sweeps on a real Ray cluster (``-m hydra/launcher=ray_cluster``): a two-node cluster on
loopback (``ray_nodes.TwoNodes``), tiny REINFORCE jobs of one local collector worker each,
the driver a real recipe command line.

* Four jobs on two nodes of two CPUs: all four finish, on both nodes; each job's folder is
  laid out file for file as the same job's in a local sweep, and ends with the same weights.
* *(long)* The second node killed while it runs a job: the job is tried again on the head,
  continues in place from its last checkpoint, and ends with the weights, the learning curve
  and the CSV rows of the same job run uninterrupted.
* *(long)* SIGTERM on the driver: each running job ends its epoch with its checkpoint written
  (its ``state.json`` ``interrupted``), the job not started is never started, exit 143, no
  recipe process left on any node.
* *(long)* A job whose recipe is killed on every attempt is reported by name with its last
  checkpoint and its log once the other job has finished, exit 1 (on a private local cluster).
* *(long)* Ctrl-C at the terminal (SIGINT to the driver's whole process group, a private
  local cluster's processes in it): every job stops with its checkpoint, exit 130.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

import ray_nodes  # noqa: E402
from recipe_runs import ROOT, Runs, checkpoints  # noqa: E402
from torchrl.checkpoint import Checkpoint  # noqa: E402

from vbc_trl.runs.sweep_check import LAUNCHER  # noqa: E402

two_nodes = ray_nodes.two_nodes

#: Each job: one worker of 2 robots, 8 steps a batch (16 frames an epoch), a checkpoint every 2 epochs.
TINY = ["collector.num_workers=1", "env.batch_size=2", "collector.steps_per_batch=8", "env.max_steps=12",
        "eval.every=0", "logger.backend=csv", "checkpoint.every=2"]
FRAMES_PER_EPOCH = 16
FINISHED = re.compile(r"job (\d+) \((\S+)\): finished on node (\w+) \(attempt (\d+)\): (\S+)")
WAIT_S = 300


@pytest.fixture
def runs(tmp_path):
    runs = Runs(tmp_path, ROOT / "recipes" / "reinforce.py")
    yield runs
    runs.kill_all()


def _on_cluster(address: str) -> list[str]:
    return ["-m", LAUNCHER, f"hydra.launcher.address={address}"]


def _layout(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _same_weights(a: Path, b: Path) -> None:
    expected, got = Checkpoint.read_component(a, "policy"), Checkpoint.read_component(b, "policy")
    assert expected.keys() == got.keys()
    for name in expected:
        assert expected[name].equal(got[name]), f"policy.{name} differs: {a} {b}"


def _scalar_rows(run_dir: Path) -> dict[str, str]:
    """The text of each CSV scalar of a run but the wall times (``time/*``)."""
    scalars = run_dir / "logs" / "scalars"
    return {str(p.relative_to(scalars)): p.read_text() for p in sorted(scalars.rglob("*.csv"))
            if p.parent.name != "time"}


def _recipes(node=None) -> dict[int, Path]:
    """``{pid: job folder}`` of the recipe processes a sweep's attempts run (under ``node``'s
    raylet, or anywhere)."""
    procs = psutil.Process(node.all_processes["raylet"][0].process.pid).children(recursive=True) \
        if node is not None else psutil.process_iter()
    found = {}
    for proc in procs:
        try:
            cmd = proc.cmdline()
        except psutil.Error:
            continue
        if any(part.startswith("vbc_trl.recipes.") for part in cmd) and "sweep_attempt" not in " ".join(cmd):
            folders = [part.split("=", 1)[1] for part in cmd if part.startswith("hydra.run.dir=")]
            if folders:
                found[proc.pid] = Path(folders[0])
    return found


def _wait_for(what, condition, proc):
    deadline = time.monotonic() + WAIT_S
    while not (found := condition()):
        assert proc.poll() is None, f"the sweep ended (exit {proc.returncode}) before {what}"
        assert time.monotonic() < deadline, f"no {what} within {WAIT_S} s"
        time.sleep(0.2)
    return found


@pytest.mark.parametrize("two_nodes", [(2, 2)], indirect=True, ids=["2+2_cpus"])
def test_four_jobs_run_on_both_nodes_laid_out_as_a_local_sweep(two_nodes, runs):
    frames = f"collector.total_frames={10 * FRAMES_PER_EPOCH}"
    runs.start("cluster", [*_on_cluster(two_nodes.address), *TINY, frames, "seed=0,1,2,3"])
    runs.start("local", ["-m", *TINY, frames, "seed=0"])
    cluster, local = runs.wait("cluster").check(), runs.wait("local").check()

    finished = FINISHED.findall(cluster.stdout)
    assert sorted(int(number) for number, *_ in finished) == [0, 1, 2, 3], cluster.stdout
    nodes = {node for _, _, node, _, _ in finished}
    assert nodes == {two_nodes.cluster.head_node.node_id[:8], two_nodes.second.node_id[:8]}, cluster.stdout
    sweep = cluster.run_dir
    assert sorted(p.name for p in sweep.iterdir()) == ["job_logs", "multirun.yaml", "seed0_0", "seed1_1",
                                                       "seed2_2", "seed3_3"]
    job, alone = sweep / "seed0_0", local.run_dir / "seed0_0"
    assert _layout(job) == _layout(alone)
    _same_weights(checkpoints(job)[10], checkpoints(alone)[10])
    for number in range(4):
        state = json.loads((sweep / f"seed{number}_{number}" / "state.json").read_text())
        assert state["state"] == "finished"
    assert _recipes(two_nodes.cluster.head_node) == _recipes(two_nodes.second) == {}


@pytest.mark.long
@pytest.mark.parametrize("two_nodes", [(1, 1)], indirect=True, ids=["1+1_cpus"])
def test_a_job_whose_node_dies_continues_on_the_head_and_ends_as_if_never_stopped(two_nodes, runs):
    epochs = 120
    frames = f"collector.total_frames={epochs * FRAMES_PER_EPOCH}"
    proc = runs.start("cluster", [*_on_cluster(two_nodes.address), *TINY, frames, "seed=0,1"])
    on_second = _wait_for("a job on the second node with a checkpoint",
                          lambda: [d for d in _recipes(two_nodes.second).values() if checkpoints(d)], proc)
    job = on_second[0]
    seed = int(job.name.removeprefix("seed").split("_")[0])
    runs.start("alone", [*TINY, frames, f"seed={seed}"])
    two_nodes.kill_second_node()
    cluster, alone = runs.wait("cluster").check(), runs.wait("alone").check()

    label = f"job {seed} ({job.name})"
    retried = [line for line in cluster.stderr.splitlines() if line.startswith(f"warning: {label}: attempt 1 failed")]
    assert len(retried) == 1, cluster.stderr[-3000:]
    assert re.search(r"trying again \(2/3\) from \S+epoch_\d{6}\.ckpt$", retried[0]), retried[0]
    finished = {int(n): (node, int(attempt)) for n, _, node, attempt, _ in FINISHED.findall(cluster.stdout)}
    assert finished[seed] == (two_nodes.cluster.head_node.node_id[:8], 2), cluster.stdout
    _same_weights(checkpoints(job)[epochs], checkpoints(alone.run_dir)[epochs])
    assert sorted(checkpoints(job)) == sorted(checkpoints(alone.run_dir))
    assert _scalar_rows(job) == _scalar_rows(alone.run_dir)
    history = [Checkpoint.read_component(checkpoints(d)[epochs], "progress")["history"] for d in (job, alone.run_dir)]
    assert history[0] == history[1]
    assert json.loads((job / "state.json").read_text())["state"] == "finished"


@pytest.mark.long
@pytest.mark.parametrize("two_nodes", [(1, 1)], indirect=True, ids=["1+1_cpus"])
def test_sigterm_on_the_driver_stops_every_job_with_its_checkpoint_and_nothing_is_left(two_nodes, runs):
    frames = f"collector.total_frames={100_000 * FRAMES_PER_EPOCH}"
    proc = runs.start("cluster", [*_on_cluster(two_nodes.address), *TINY, frames, "checkpoint.every=1",
                                  "seed=0,1,2"])
    running = _wait_for("two jobs with a checkpoint each", lambda: (lambda found: found if len(found) == 2 else [])(
        [d for d in _recipes().values() if checkpoints(d)]), proc)
    proc.send_signal(signal.SIGTERM)
    result = runs.wait("cluster")

    assert result.returncode == 128 + signal.SIGTERM, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert lines[-1].startswith("interrupted by SIGTERM: the sweep's jobs stopped each at its next epoch"), lines
    for job in running:
        number = int(job.name.split("_")[1])
        line = next(line for line in lines if line.startswith(f"job {number} ({job.name}): stopped"))
        last = Path(line.rsplit(" ", 1)[1])
        state = json.loads((job / "state.json").read_text())
        assert (state["state"], state["signal"], state["checkpoint"]) == ("interrupted", "SIGTERM", str(last))
        assert last == max(checkpoints(job).values())
    pending = ({0, 1, 2} - {int(job.name.split("_")[1]) for job in running}).pop()
    assert f"job {pending} (seed{pending}_{pending}): not started" in lines
    assert not (result.run_dir / f"seed{pending}_{pending}").exists()
    assert ray_nodes.still_alive(list(_recipes())) == []


@pytest.mark.long
def test_a_job_that_keeps_failing_is_named_with_its_last_checkpoint_once_the_others_end(runs):
    proc = runs.start("local_cluster", ["-m", LAUNCHER, "hydra.launcher.max_retries=1", "hydra.launcher.cpus_per_job=1",
                                        *TINY, "checkpoint.every=1", "seed=0,1",
                                        f"collector.total_frames={400 * FRAMES_PER_EPOCH}"])
    killed = []
    for attempt in (1, 2):
        pid, job = _wait_for(f"attempt {attempt} of job 1 with a checkpoint", lambda: next(
            ((p, d) for p, d in _recipes().items() if d.name == "seed1_1" and p not in killed and checkpoints(d)),
            None), proc)
        psutil.Process(pid).kill()
        killed.append(pid)
    result = runs.wait("local_cluster")

    assert result.returncode == 1, result.stderr[-3000:]
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.stderr[-3000:]
    found = re.fullmatch(r"error: job 1 \(seed1_1\) failed after 2 attempts: .+; last checkpoint: (\S+); "
                         r"log: (\S+seed1_1\.attempt2\.log)", errors[0])
    assert found, errors[0]
    assert Path(found[1]) == max(checkpoints(job).values())
    assert Path(found[2]).is_file()
    assert FINISHED.search(result.stdout)[1] == "0"
    assert json.loads((result.run_dir / "seed0_0" / "state.json").read_text())["state"] == "finished"


@pytest.mark.long
def test_ctrl_c_at_the_terminal_stops_a_private_cluster_s_jobs_with_their_checkpoints(runs):
    frames = f"collector.total_frames={100_000 * FRAMES_PER_EPOCH}"
    proc = runs.start("terminal", ["-m", LAUNCHER, "hydra.launcher.cpus_per_job=1", *TINY, frames,
                                   "checkpoint.every=1", "seed=0,1"], own_group=True)
    running = _wait_for("two jobs with a checkpoint each", lambda: (lambda found: found if len(found) == 2 else [])(
        [d for d in _recipes().values() if checkpoints(d)]), proc)
    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole foreground group
    result = runs.wait("terminal")

    assert result.returncode == 128 + signal.SIGINT, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert result.stderr.splitlines()[-1].startswith("interrupted by SIGINT"), result.stderr[-3000:]
    for job in running:
        state = json.loads((job / "state.json").read_text())
        assert (state["state"], state["checkpoint"]) == ("interrupted", str(max(checkpoints(job).values())))
    assert ray_nodes.still_alive(list(_recipes())) == []
