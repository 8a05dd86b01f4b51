"""A real Ray cluster of two nodes on loopback for the tests (``ray.cluster_utils.Cluster``:
a head and a second node, each a real raylet on 127.0.0.1; with
``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` Ray's ``ray start --address`` refuses to add a node,
``ray.cluster_utils`` does not), the fixture ``two_nodes`` (``request.param``: the head's
CPUs) and the process helpers that check what it leaves."""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import time
from pathlib import Path

import psutil
import pytest
import ray
from ray.cluster_utils import Cluster

from vbc_trl.rl import ray_runtime


class TwoNodes:
    """A head of ``head_cpus`` CPUs and a second node of ``second_cpus`` on 127.0.0.1
    (``Cluster``), in a short temp dir. With ``hold_head``, the head's CPUs beyond one are held
    by a placeholder actor until :meth:`release_head`, so a run's workers see one free CPU per
    node."""

    def __init__(self, head_cpus: int, temp_dir: Path, second_cpus: int = 1, hold_head: bool = True) -> None:
        common = dict(node_ip_address="127.0.0.1", temp_dir=str(temp_dir))
        before = process_tree(os.getpid())
        self.cluster = Cluster(initialize_head=True, head_node_args=dict(
            num_cpus=head_cpus, include_dashboard=False, resources={"head": head_cpus}, **common))
        self.second = self.cluster.add_node(num_cpus=second_cpus, **common)
        self.started = process_tree(os.getpid()) - before
        self.address = self.cluster.address
        self._holder = None
        if hold_head and head_cpus > 1:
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
        for pid in process_tree(os.getpid()) - {os.getpid()}:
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
            leftover = still_alive(self.started)
            for pid in leftover:
                os.kill(pid, signal.SIGKILL)
        assert leftover == [], f"processes of the cluster left after cluster.shutdown(): {leftover}"


def process_tree(pid: int) -> set[int]:
    try:
        return {pid} | {p.pid for p in psutil.Process(pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()


def still_alive(pids, grace_s: float = 10.0) -> list[int]:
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
    """:class:`TwoNodes` with ``request.param`` head CPUs and a second node of one CPU (or, for
    ``(head, second)``, those CPUs and no CPU of the head held), in a short temp dir (Ray's unix
    socket paths must stay under ~107 characters) that also takes Ray's
    ``ray_current_cluster`` file (``RAY_TMPDIR``), removed afterwards."""
    ray_runtime.use_loopback()
    ray_runtime.no_auto_init()
    ray_runtime.use_private_token()  # the cluster, this process and the recipe share it
    temp_dir = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))
    try:
        (temp_dir / "ray").mkdir()
        monkeypatch.setenv("RAY_TMPDIR", str(temp_dir))
        split = isinstance(request.param, tuple)
        head, second = request.param if split else (request.param, 1)
        nodes = TwoNodes(head, temp_dir / "ray", second_cpus=second, hold_head=not split)
        try:
            yield nodes
        finally:
            nodes.shutdown()
    finally:
        shutil.rmtree(temp_dir, ignore_errors=True)
