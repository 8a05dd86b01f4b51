"""Ray's runtime on loopback: a local cluster stops every process it started and removes its
temp dir; an address that nothing answers is refused within seconds, naming it."""

from __future__ import annotations

import os
import socket
import time

import pytest

psutil = pytest.importorskip("psutil")
ray = pytest.importorskip("ray")

from vbc_trl.rl import ray_runtime  # noqa: E402
from vbc_trl.rl.errors import RayAddressError  # noqa: E402


def test_is_loopback():
    assert all(ray_runtime.is_loopback(h) for h in ("127.0.0.1", "localhost", "::1", "127.3.2.1"))
    assert not any(ray_runtime.is_loopback(h) for h in ("10.0.0.1", "example.org", "::2"))


def test_unreachable_address_is_refused_naming_it():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again below: nothing listens there
    start = time.monotonic()
    with pytest.raises(RayAddressError, match=rf"collector.ray_address='127.0.0.1:{port}' is unreachable"):
        ray_runtime.RayRuntime(f"127.0.0.1:{port}").start()
    assert time.monotonic() - start < 10
    assert not ray.is_initialized()


def test_local_cluster_stops_everything_it_started(tmp_path):
    runtime = ray_runtime.RayRuntime("", num_cpus=1, log_dir=tmp_path).start()
    try:
        pids = runtime.ray_pids()
        assert pids and all(psutil.pid_exists(p) for p in pids)
        assert (tmp_path / "ray").is_symlink() and os.path.isdir(runtime.temp_dir)
        assert ray.cluster_resources().get("CPU") == 1
    finally:
        runtime.stop()
    assert not ray.is_initialized()
    deadline = time.monotonic() + 10
    while any(psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE for p in pids):
        assert time.monotonic() < deadline, [p for p in pids if psutil.pid_exists(p)]
        time.sleep(0.1)
    assert not os.path.exists(runtime.temp_dir) and not (tmp_path / "ray").exists()
