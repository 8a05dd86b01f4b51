"""collector.backend=ray against a real one-node Ray cluster on loopback.

The module fixture starts a Ray head (``ray start --head --block``) on 127.0.0.1 with a free
port, a short temp dir and no dashboard, and stops it, and every process under it, by PID.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

pytest.importorskip("ray")
psutil = pytest.importorskip("psutil")

import ray  # noqa: E402
import torch  # noqa: E402

from vbc_trl.rl import ray_runtime  # noqa: E402
from vbc_trl.rl.actors import make_dspg_actor  # noqa: E402
from vbc_trl.rl.collectors import make_collector  # noqa: E402
from vbc_trl.rl.env import make_env  # noqa: E402
from vbc_trl.rl.training import env_factory  # noqa: E402

ray_runtime.use_loopback()
ray_runtime.no_auto_init()  # a stray Ray call never starts a default cluster
ray_runtime.use_private_token()  # the head, the recipes and this process share it
REPO = Path(__file__).resolve().parents[2]
RAY_BIN = Path(sys.executable).with_name("ray")
ENV_KWARGS = dict(scenario="random", features="analytic", batch_size=4, dynamics="on", gain=0.35,
                  max_steps=300, reward_scale=10.0, failure_reward=-10.0)
LOOPBACK = ("127.0.0.1", "::1", "::ffff:127.0.0.1")

pytestmark = pytest.mark.skipif(not RAY_BIN.exists(), reason="no ray CLI next to the python")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _tree(pid: int) -> set[int]:
    try:
        return {pid} | {p.pid for p in psutil.Process(pid).children(recursive=True)}
    except psutil.NoSuchProcess:
        return set()


def _subprocess_env() -> dict:
    return {**os.environ, **ray_runtime.LOOPBACK_ENV, "PYTHONUNBUFFERED": "1"}


@pytest.fixture(scope="module")
def head():
    """A Ray head on loopback; yields ``(address, pid)``; stopped by PID afterwards."""
    temp_dir = tempfile.mkdtemp(prefix="rayt", dir="/tmp")
    port = _free_port()
    log = open(Path(temp_dir) / "head.log", "w")
    proc = subprocess.Popen(
        [str(RAY_BIN), "start", "--head", "--block", "--node-ip-address=127.0.0.1",
         f"--port={port}", f"--temp-dir={temp_dir}", "--include-dashboard=false",
         "--num-cpus=2", "--disable-usage-stats"],
        stdout=log, stderr=subprocess.STDOUT, env=_subprocess_env(),
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    raise RuntimeError(f"ray head did not start: {Path(log.name).read_text()}") from None
                time.sleep(0.3)
        yield f"127.0.0.1:{port}", proc.pid
    finally:
        pids = _tree(proc.pid)
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        for pid in pids - {proc.pid}:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        log.close()
        subprocess.run(["rm", "-rf", temp_dir], check=False)


@pytest.fixture(scope="class")
def ray_run(head):
    """A 2-worker Ray collector on the head, with its actor; shut down (freeing the head's 2
    CPUs) at the end of the class."""
    proof = make_env(**ENV_KWARGS)
    actor = make_dspg_actor(proof.observation_spec, proof.action_spec, std=0.5)
    proof.close()
    collector = make_collector(
        env_factory(ENV_KWARGS, seed=0), actor, num_workers=2, frames_per_batch=2 * 4 * 16,
        backend="ray", ray_address=head[0],
    )
    workers = [pid for pid, _ in collector.worker_info]
    try:
        yield collector, actor
    finally:
        collector.shutdown()
        assert not ray.is_initialized()
        deadline = time.monotonic() + 15  # the killed actors' processes exit soon after
        while any(psutil.pid_exists(pid) for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.1)


class TestCollectorInThisProcess:
    def test_weights_reach_the_workers(self, ray_run):
        collector, actor = ray_run
        collector.set_seed(1)
        collector.update_policy_weights_()
        batches = iter(collector)
        before = next(batches)
        assert before.batch_size[:2] == (2, 4)
        ids = before["collector", "traj_ids"]
        assert set(ids[0].unique().tolist()).isdisjoint(ids[1].unique().tolist())  # per-worker ids

        old = {k: v.clone() for k, v in actor.state_dict().items()}
        with torch.no_grad():
            for p in actor.parameters():
                p.add_(torch.randn_like(p))
        collector.update_policy_weights_()
        after = next(batches)

        def loc(batch, state=None):
            obs = batch.select("observation").clone()
            if state is None:
                return actor.module[0](obs)["loc"]
            current = {k: v.clone() for k, v in actor.state_dict().items()}
            actor.load_state_dict(state)
            try:
                return actor.module[0](obs)["loc"]
            finally:
                actor.load_state_dict(current)

        with torch.no_grad():
            # Each batch was collected by the policy the trainer had when it was pushed...
            torch.testing.assert_close(before["loc"], loc(before, old), rtol=1e-5, atol=1e-6)
            torch.testing.assert_close(after["loc"], loc(after), rtol=1e-5, atol=1e-6)
            # ... and the update changed what the workers do.
            assert not torch.allclose(after["loc"], loc(after, old), atol=1e-3)

    def test_ray_listens_on_loopback_only(self, head, ray_run):
        collector, _ = ray_run
        pids = _tree(head[1]) | {os.getpid()}
        workers = {pid for pid, _ in collector.worker_info}
        assert workers <= pids  # the worker actors run under our head
        out = subprocess.run(["ss", "-ltnpH"], capture_output=True, text=True, check=True).stdout
        seen = []
        for line in out.splitlines():
            owners = {int(p) for p in re.findall(r"pid=(\d+)", line)}
            if owners & pids:
                local = line.split()[3]
                host = local.rsplit(":", 1)[0].strip("[]")
                seen.append((host, line))
        assert seen, "no listening socket found for the Ray processes"
        assert all(host in LOOPBACK for host, _ in seen), [line for host, line in seen if host not in LOOPBACK]


def _recipe(*overrides: str, tmp_path: Path, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, str(REPO / "recipes" / "dspg.py"), f"checkpoint.dir={tmp_path}",
         "env.batch_size=4", "env.max_steps=40", "collector.steps_per_batch=16", "collector.episodes_per_epoch=4",
         "eval.every=0", *overrides],
        cwd=REPO, env=_subprocess_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, **kwargs,
    )


def test_unreachable_address_is_one_line_exit_2(tmp_path):
    start = time.monotonic()
    proc = _recipe("collector.backend=ray", f"collector.ray_address=127.0.0.1:{_free_port()}",
                   tmp_path=tmp_path)
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    elapsed = time.monotonic() - start
    assert proc.returncode == 2, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: collector.ray_address="), err
    assert "unreachable" in lines[0]
    assert elapsed < 30, elapsed


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_dead_worker_stops_the_run_naming_it(head, tmp_path):
    proc = _recipe("collector.backend=ray", "collector.num_workers=2", "optim.epochs=10000",
                   "checkpoint.every=1", f"collector.ray_address={head[0]}", tmp_path=tmp_path)
    try:
        deadline = time.monotonic() + 240  # start-up only; slow on a loaded 2-core box
        while not list(tmp_path.glob("*/checkpoints/epoch_000001.ckpt")):
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "no checkpoint within 240 s"
            time.sleep(0.2)
        victims = sorted(p.pid for p in psutil.Process(head[1]).children(recursive=True)
                         if p.name().startswith("ray::Collector"))
        assert len(victims) == 2, victims
        victim = victims[-1]
        os.kill(victim, signal.SIGKILL)
        killed = time.monotonic()
        _, err = proc.communicate(timeout=60)
        elapsed = time.monotonic() - killed
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode not in (0, None), err
    assert elapsed < 30, elapsed
    line = [x for x in err.splitlines() if x.startswith("error: ")]
    assert line, err
    assert re.search(rf"collector worker \d \(pid {victim} ", line[-1]), line[-1]
    kept = sorted(tmp_path.glob("*/checkpoints/epoch_*.ckpt"))
    assert kept and f"last checkpoint: {kept[-1]}" in line[-1]
    assert not list(tmp_path.glob("*/checkpoints/epoch_010000.ckpt"))
