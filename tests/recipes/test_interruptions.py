"""A training run stopped from outside, through its real command line: SIGTERM, a Ctrl-C (SIGINT
to the whole process group, as a terminal sends it) and a local worker killed with SIGKILL.

Each run is a tiny REINFORCE (two local workers, 32 frames a batch) that would go on for
minutes; the fault is injected once its checkpoint of epoch 2 is on disk. What is checked: the
exit code, the one line that says what happened, no traceback, the checkpoint of the last
complete epoch (its epoch against the rows of the run's CSV log), no process of the run left,
and the run's ``state.json``."""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import psutil
import pytest
from recipe_runs import ROOT, Runs, read_scalar

from vbc_trl.rl.checkpoint import read_checkpoint

TINY = ["collector.num_workers=2", "env.batch_size=2", "collector.steps_per_batch=8", "env.max_steps=12",
        "eval.every=0", "logger.backend=csv", "checkpoint.every=2"]
ENDLESS = "collector.total_frames=3200000"   # 100,000 epochs: only a fault ends it
STARTUP_S = 180   # torch imported and two workers spawned, on a loaded machine
EXIT_S = 30       # from the fault to the run's exit


@pytest.fixture
def runs(tmp_path):
    runs = Runs(tmp_path, ROOT / "recipes" / "reinforce.py")
    yield runs
    runs.kill_all()


def _wait_for_checkpoint(proc, checkpoint_dir: Path, epoch: int = 2) -> Path:
    """The run directory, once its checkpoint of ``epoch`` is written."""
    deadline = time.monotonic() + STARTUP_S
    while time.monotonic() < deadline:
        found = list(checkpoint_dir.glob(f"*/checkpoints/epoch_{epoch:06d}.ckpt"))
        if found:
            return found[0].parents[1]
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before epoch {epoch}"
        time.sleep(0.2)
    pytest.fail(f"no checkpoint of epoch {epoch} within {STARTUP_S} s")


def _workers(pid: int) -> list[psutil.Process]:
    """The collector's worker processes of the run ``pid`` (multiprocessing spawns them)."""
    return [p for p in psutil.Process(pid).children(recursive=True)
            if any("spawn_main" in part for part in p.cmdline())]


def _ended(runs: Runs, name: str, proc) -> tuple:
    proc.wait(timeout=EXIT_S)
    return runs.wait(name)


def _alive(processes: list[psutil.Process], grace_s: float = 10.0) -> list[int]:
    """Those of ``processes`` still running after ``grace_s`` (multiprocessing's resource
    tracker, for one, exits only once it sees the run's end)."""
    deadline = time.monotonic() + grace_s
    while True:
        alive = []
        for p in processes:
            try:
                if p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(p.pid)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.2)


def _state(run_dir: Path) -> dict:
    return json.loads((run_dir / "state.json").read_text())


@pytest.mark.parametrize(("signum", "to_group", "backend"), [
    pytest.param(signal.SIGTERM, False, "local", id="sigterm"),
    pytest.param(signal.SIGINT, True, "local", id="ctrl_c", marks=pytest.mark.long),
    pytest.param(signal.SIGINT, True, "ray", id="ctrl_c_ray", marks=pytest.mark.long)])
def test_a_signal_saves_the_last_complete_epoch_and_exits_with_its_code(runs, tmp_path, signum, to_group,
                                                                        backend):
    """With ``collector.backend=ray`` the run's private Ray cluster (its GCS, raylet and
    worker actors) is stopped too."""
    proc = runs.start("run", [*TINY, ENDLESS, f"collector.backend={backend}"], own_group=to_group)
    run_dir = _wait_for_checkpoint(proc, tmp_path / "run")
    assert _state(run_dir)["state"] == "running" and _state(run_dir)["pid"] == proc.pid
    spawned = psutil.Process(proc.pid).children(recursive=True)
    if backend == "local":
        assert len(_workers(proc.pid)) == 2
    else:
        assert any(p.name() == "raylet" for p in spawned)
    if to_group:
        os.killpg(proc.pid, signum)
    else:
        os.kill(proc.pid, signum)
    result = _ended(runs, "run", proc)

    name = signal.Signals(signum).name
    assert result.returncode == 128 + signum, result.stderr[-2000:]
    lines = re.findall(rf"interrupted by {name}: checkpoint (\S+) \(epoch (\d+)\)", result.stderr)
    assert len(lines) == 1, result.stderr[-2000:]
    path, epoch = Path(lines[0][0]), int(lines[0][1])
    for text in (result.stdout, result.stderr):
        assert "Traceback" not in text and "KeyboardInterrupt" not in text
    saved = read_checkpoint(path)
    assert saved["progress"]["epoch"] == epoch == saved["metrics"]["epoch"]
    assert len(read_scalar(run_dir, "train/return")) == epoch  # one log row per complete epoch
    assert _alive(spawned) == []
    state = _state(run_dir)
    assert (state["state"], state["signal"], state["checkpoint"], state["epoch"]) == ("interrupted", name,
                                                                                     str(path), epoch)


def test_a_killed_worker_is_one_line_naming_it_and_the_last_checkpoint(runs, tmp_path):
    proc = runs.start("run", [*TINY, ENDLESS])
    run_dir = _wait_for_checkpoint(proc, tmp_path / "run")
    spawned = psutil.Process(proc.pid).children(recursive=True)
    victim = _workers(proc.pid)[1]
    victim.kill()
    result = _ended(runs, "run", proc)

    assert result.returncode == 1, result.stderr[-2000:]
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, result.stderr[-2000:]
    line = errors[0][errors[0].index("error:"):]
    found = re.fullmatch(r"error: collector worker (\d) \(pid (\d+)\) died: killed by SIGKILL; "
                         r"last checkpoint: (\S+)", line)
    assert found and int(found[2]) == victim.pid, line
    last = Path(found[3])
    assert last == max((run_dir / "checkpoints").glob("epoch_*.ckpt"))
    assert read_checkpoint(last)["progress"]["epoch"] >= 2
    assert "Traceback" not in result.stderr + result.stdout
    assert _alive(spawned) == []
    state = _state(run_dir)
    assert state["state"] == "failed" and state["error"] == line.removeprefix("error: ")


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_killed_worker_is_replaced_while_max_restarts_allows_and_the_run_finishes(runs, tmp_path):
    epochs = 400
    proc = runs.start("run", [*TINY, f"collector.total_frames={epochs * 32}", "collector.max_restarts=1"])
    run_dir = _wait_for_checkpoint(proc, tmp_path / "run")
    victim = _workers(proc.pid)[0]
    victim.kill()
    result = runs.wait("run").check()

    warnings = re.findall(r"warning: collector worker 0 \(pid (\d+)\) died: killed by SIGKILL; "
                          r"restarting the collector \(1/1\)", result.stderr)
    assert warnings == [str(victim.pid)], result.stderr[-2000:]
    final = run_dir / "checkpoints" / f"epoch_{epochs:06d}.ckpt"
    assert read_checkpoint(final)["progress"]["epoch"] == epochs
    assert len(read_scalar(run_dir, "train/return")) == epochs
    state = _state(run_dir)
    assert (state["state"], state["checkpoint"]) == ("finished", str(final))
