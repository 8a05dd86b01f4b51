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
import re
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")
pytest.importorskip("psutil")

import ray_nodes  # noqa: E402
from ray_nodes import TwoNodes, still_alive  # noqa: E402
from recipe_runs import ROOT, Runs  # noqa: E402

from vbc_trl.rl.checkpoint import read_checkpoint  # noqa: E402

two_nodes = ray_nodes.two_nodes

pytestmark = pytest.mark.long

TINY = ["collector.backend=ray", "collector.num_workers=2", "collector.cpus_per_worker=1",
        "env.batch_size=2", "collector.steps_per_batch=8", "env.max_steps=12", "eval.every=0",
        "logger.backend=csv", "checkpoint.every=1"]
STARTUP_S = 240   # the recipe imports torch, joins the cluster and starts two worker actors
EXIT_S = 30       # from the node's loss to the run's exit
LOOPBACK = ("127.0.0.1", "::ffff:127.0.0.1", "::1")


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
    assert still_alive(on_head) == []  # the run's worker on the head is stopped with the run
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
    assert still_alive(replaced) == []  # the run's workers are stopped when it ends
    print(f"worker replaced on the head {replaced_s:.1f} s and the run finished {elapsed:.1f} s after the node "
          "was killed")
