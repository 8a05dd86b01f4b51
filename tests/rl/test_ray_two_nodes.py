"""A Ray worker lost with its node: a two-node cluster on loopback, its second node killed in
the middle of a training run.

The cluster is Ray's own test cluster (``ray.cluster_utils.Cluster``): a head and a second
node, each a real raylet on 127.0.0.1 (with ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` Ray's
``ray start --address`` refuses to add a node, ``ray.cluster_utils`` does not). A tiny
REINFORCE run with two Ray workers of one CPU each joins it through ``collector.ray_address``;
with one free CPU on each node, one worker lands on each. Once the run's checkpoint of epoch 1
is on disk, the second node's raylet and every process under it (its agents and the worker
actor) are killed with SIGKILL. What is checked: without restarts, one line naming the dead
worker (its index and PID) and the last checkpoint, exit 1 within 30 s, ``state.json``
``failed``, no worker process of the run left; with ``collector.max_restarts=1``, the worker
replaced on the head and the run finished. The cluster is stopped with ``cluster.shutdown()``
and every process it started is checked gone by PID.

Each test takes one to two minutes (a cluster, a recipe importing torch, two worker actors):
marked ``long``, run with ``python -m pytest tests/rl/test_ray_two_nodes.py -m long``.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

import ray  # noqa: E402
from ray.cluster_utils import Cluster  # noqa: E402
from recipe_runs import ROOT, Runs  # noqa: E402

from vbc_trl.rl import ray_runtime  # noqa: E402
from vbc_trl.rl.checkpoint import read_checkpoint  # noqa: E402

pytestmark = pytest.mark.long

TINY = ["collector.backend=ray", "collector.num_workers=2", "collector.cpus_per_worker=1",
        "env.batch_size=2", "collector.steps_per_batch=8", "env.max_steps=12", "eval.every=0",
        "logger.backend=csv", "checkpoint.every=1"]
STARTUP_S = 240   # the recipe imports torch, joins the cluster and starts two worker actors
EXIT_S = 30       # from the node's loss to the run's exit
LOOPBACK = ("127.0.0.1", "::ffff:127.0.0.1", "::1")


class TwoNodes:
    """A head of ``head_cpus`` CPUs and a second node of one CPU on 127.0.0.1 (``Cluster``), in
    a short temp dir. The head's CPUs beyond one are held by a placeholder actor until
    :meth:`release_head`, so the run's workers see one free CPU per node."""

    def __init__(self, head_cpus: int, temp_dir: Path) -> None:
        common = dict(node_ip_address="127.0.0.1", temp_dir=str(temp_dir))
        before = _tree(os.getpid())
        self.cluster = Cluster(initialize_head=True, head_node_args=dict(
            num_cpus=head_cpus, include_dashboard=False, resources={"head": head_cpus}, **common))
        self.second = self.cluster.add_node(num_cpus=1, **common)
        self.started = _tree(os.getpid()) - before
        self.address = self.cluster.address
        self._holder = None
        if head_cpus > 1:
            self._hold_head(head_cpus - 1)

    def _hold_head(self, cpus: int) -> None:
        ray.init(address=self.address, _node_ip_address="127.0.0.1", log_to_driver=False,
                 configure_logging=True, logging_level="warning")

        @ray.remote
        class Placeholder:
            def pid(self) -> int:
                return os.getpid()

        self._holder = Placeholder.options(num_cpus=cpus, resources={"head": cpus}).remote()
        ray.get(self._holder.pid.remote(), timeout=60)

    def release_head(self) -> None:
        """Free the CPUs the placeholder held (the run's replacement worker needs one)."""
        if self._holder is not None:
            ray.kill(self._holder, no_restart=True)
            self._holder = None
            ray.shutdown()

    def raylet(self, node) -> int:
        return node.all_processes["raylet"][0].process.pid

    def collectors(self, node) -> list[int]:
        """PIDs of the run's worker actors under ``node``'s raylet."""
        return [p.pid for p in psutil.Process(self.raylet(node)).children(recursive=True)
                if p.name().startswith("ray::Collector")]

    def kill_second_node(self) -> None:
        """SIGKILL the second node's raylet and every process under it, as a lost machine."""
        raylet = psutil.Process(self.raylet(self.second))
        for proc in [raylet, *raylet.children(recursive=True)]:
            try:
                proc.kill()
            except psutil.NoSuchProcess:
                pass

    def listening(self) -> list[tuple[int, str]]:
        """``(pid, address)`` of every listening socket of the cluster's processes."""
        seen = []
        for pid in _tree(os.getpid()) - {os.getpid()}:
            try:
                conns = psutil.Process(pid).net_connections(kind="inet")
            except psutil.Error:
                continue
            seen += [(pid, c.laddr.ip) for c in conns if c.status == psutil.CONN_LISTEN]
        return seen

    def shutdown(self) -> None:
        self.release_head()
        if ray.is_initialized():
            ray.shutdown()
        try:
            self.cluster.shutdown()
        finally:
            leftover = _alive(self.started)
            for pid in leftover:
                os.kill(pid, signal.SIGKILL)
        assert leftover == [], f"processes of the cluster left after cluster.shutdown(): {leftover}"


def _tree(pid: int) -> set[int]:
    try:
        return {pid} | {p.pid for p in psutil.Process(pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()


def _alive(pids, grace_s: float = 10.0) -> list[int]:
    """Those of ``pids`` still running (not zombies) after ``grace_s``."""
    deadline = time.monotonic() + grace_s
    while True:
        alive = []
        for pid in pids:
            try:
                if psutil.Process(pid).status() != psutil.STATUS_ZOMBIE:
                    alive.append(pid)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return sorted(alive)
        time.sleep(0.2)


@pytest.fixture
def two_nodes(request, monkeypatch):
    """:class:`TwoNodes` with ``request.param`` head CPUs, in a short temp dir (Ray's unix
    socket paths must stay under ~107 characters) that also takes Ray's
    ``ray_current_cluster`` file (``RAY_TMPDIR``), removed afterwards."""
    ray_runtime.use_loopback()
    ray_runtime.no_auto_init()
    ray_runtime.use_private_token()  # the cluster, this process and the recipe share it
    temp_dir = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
    try:
        (temp_dir / "ray").mkdir()
        monkeypatch.setenv("RAY_TMPDIR", str(temp_dir))
        nodes = TwoNodes(request.param, temp_dir / "ray")
        try:
            yield nodes
        finally:
            nodes.shutdown()
    finally:
        shutil.rmtree(temp_dir, ignore_errors=True)


@pytest.fixture
def runs(tmp_path):
    runs = Runs(tmp_path, ROOT / "recipes" / "reinforce.py")
    yield runs
    runs.kill_all()


def _placed(proc, nodes: TwoNodes, checkpoint_dir: Path) -> tuple[Path, list[int], list[int]]:
    """The run directory once its checkpoint of epoch 1 is on disk, and the PIDs of the run's
    workers on the head and on the second node."""
    deadline = time.monotonic() + STARTUP_S
    while not (found := list(checkpoint_dir.glob("*/checkpoints/epoch_000001.ckpt"))):
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before epoch 1"
        assert time.monotonic() < deadline, f"no checkpoint of epoch 1 within {STARTUP_S} s"
        time.sleep(0.2)
    return found[0].parents[1], nodes.collectors(nodes.cluster.head_node), nodes.collectors(nodes.second)


def _state(run_dir: Path) -> dict:
    return json.loads((run_dir / "state.json").read_text())


@pytest.mark.parametrize("two_nodes", [1], indirect=True, ids=["head_1_cpu"])
def test_a_lost_node_stops_the_run_naming_its_worker_and_the_last_checkpoint(two_nodes, runs, tmp_path):
    proc = runs.start("run", [*TINY, "collector.total_frames=3200000", f"collector.ray_address={two_nodes.address}"])
    run_dir, on_head, on_second = _placed(proc, two_nodes, tmp_path / "run")
    assert len(on_head) == len(on_second) == 1, (on_head, on_second)
    listening = two_nodes.listening()  # GCS, raylets, agents and the run's workers
    assert {pid for pid, _ in listening} >= {*on_head, *on_second}, listening
    assert all(host in LOOPBACK for _, host in listening), listening
    two_nodes.kill_second_node()
    killed = time.monotonic()
    proc.wait(timeout=EXIT_S)
    elapsed = time.monotonic() - killed
    result = runs.wait("run")

    assert result.returncode == 1, result.stderr[-2000:]
    assert elapsed < EXIT_S
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, result.stderr[-2000:]
    found = re.fullmatch(r"error: collector worker (\d) \(pid (\d+) on 127\.0\.0\.1\) died: .+; "
                         r"last checkpoint: (\S+)", errors[0])
    assert found and int(found[2]) == on_second[0], errors[0]
    last = Path(found[3])
    assert last == max((run_dir / "checkpoints").glob("epoch_*.ckpt"))
    assert read_checkpoint(last)["progress"]["epoch"] >= 1
    assert "Traceback" not in result.stderr + result.stdout
    assert _alive(on_head) == []  # the run's worker on the head is stopped with the run
    state = _state(run_dir)
    assert state["state"] == "failed" and state["error"] == errors[0].removeprefix("error: ")
    print(f"exit {result.returncode} {elapsed:.1f} s after the node was killed")


@pytest.mark.parametrize("two_nodes", [2], indirect=True, ids=["head_2_cpus"])
def test_a_lost_node_s_worker_is_replaced_on_the_head_and_the_run_finishes(two_nodes, runs, tmp_path):
    epochs = 60
    proc = runs.start("run", [*TINY, f"collector.total_frames={epochs * 32}", "collector.max_restarts=1",
                              f"collector.ray_address={two_nodes.address}"])
    run_dir, on_head, on_second = _placed(proc, two_nodes, tmp_path / "run")
    assert len(on_head) == len(on_second) == 1, (on_head, on_second)
    two_nodes.release_head()
    two_nodes.kill_second_node()
    killed = time.monotonic()
    replaced = []
    while proc.poll() is None and len(replaced) < 2:
        replaced = two_nodes.collectors(two_nodes.cluster.head_node)
        time.sleep(0.2)
    replaced_s = time.monotonic() - killed
    result = runs.wait("run").check()
    elapsed = time.monotonic() - killed

    warnings = re.findall(r"warning: collector worker (\d) \(pid (\d+) on 127\.0\.0\.1\) died: .+; "
                          r"restarting it \(1/1\)", result.stdout + result.stderr)
    assert [int(pid) for _, pid in warnings] == on_second, result.stdout[-2000:] + result.stderr[-2000:]
    assert len(replaced) == 2 and on_head[0] in replaced, replaced  # the new worker runs on the head
    final = run_dir / "checkpoints" / f"epoch_{epochs:06d}.ckpt"
    assert read_checkpoint(final)["progress"]["epoch"] == epochs
    state = _state(run_dir)
    assert (state["state"], state["checkpoint"]) == ("finished", str(final))
    assert _alive(replaced) == []  # the run's workers are stopped when it ends
    print(f"worker replaced on the head {replaced_s:.1f} s and the run finished {elapsed:.1f} s after the node "
          "was killed")
