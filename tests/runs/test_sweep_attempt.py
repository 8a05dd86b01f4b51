"""What an attempt at a sweep job runs on its node: the recipe's command line (a fresh start,
or a continuation in place keeping only the resumable overrides), what it continues from, and
the child that never outlives the Ray worker waiting for it. The attempt inside a Ray task is
tested on a real cluster in ``test_cluster_sweep.py``."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

from vbc_trl.runs.run_state import read_run_state
from vbc_trl.runs.sweep_attempt import (
    _last_line,
    attempt_command,
    close_lost_attempt,
    job_checkpoint,
)

OVERRIDES = ["seed=3", "env.scenario=hard", "checkpoint.dir=runs/study", "logger.backend=csv",
             "checkpoint.every=2", "collector.total_frames=160"]


def test_a_first_attempt_runs_the_job_s_overrides_into_its_folder(tmp_path):
    job = tmp_path / "seed3_0"
    assert attempt_command("ppo", OVERRIDES, job, None) == [
        sys.executable, "-m", "vbc_trl.recipes.ppo", *OVERRIDES, f"hydra.run.dir={job}"]


def test_a_later_attempt_resumes_in_place_with_the_resumable_overrides_only(tmp_path):
    job = tmp_path / "seed3_0"
    checkpoint = job / "checkpoints" / "epoch_000004.ckpt"
    assert attempt_command("reinforce", OVERRIDES, job, checkpoint) == [
        sys.executable, "-m", "vbc_trl.recipes.reinforce", f"resume={checkpoint}", "checkpoint.dir=runs/study",
        "logger.backend=csv", "checkpoint.every=2", f"hydra.run.dir={job}"]


def _checkpoints(folder: Path, *epochs: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for epoch in epochs:
        (folder / f"epoch_{epoch:06d}.ckpt").write_bytes(b"")


def test_a_one_seed_job_continues_from_its_last_checkpoint(tmp_path):
    _checkpoints(tmp_path / "checkpoints", 2, 10, 4)
    assert job_checkpoint(tmp_path) == tmp_path / "checkpoints" / "epoch_000010.ckpt"


def test_a_job_without_a_checkpoint_starts_again(tmp_path):
    (tmp_path / "logs").mkdir()
    assert job_checkpoint(tmp_path) is None


def _batched(job: Path, seeds: list[int]) -> None:
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "config.yaml").write_text(f"seed: 0\nseeds: {seeds}\n")


def test_a_batched_job_continues_from_its_folder_when_its_seeds_share_an_epoch(tmp_path):
    _batched(tmp_path, [0, 1])
    _checkpoints(tmp_path / "seed0" / "checkpoints", 2, 4)
    _checkpoints(tmp_path / "seed1" / "checkpoints", 2)
    assert job_checkpoint(tmp_path) == tmp_path


def test_a_batched_job_whose_seeds_share_no_epoch_starts_again(tmp_path):
    _batched(tmp_path, [0, 1])
    _checkpoints(tmp_path / "seed0" / "checkpoints", 4)
    _checkpoints(tmp_path / "seed1" / "checkpoints", 2)
    assert job_checkpoint(tmp_path) is None


@pytest.mark.parametrize(("text", "expected"), [
    ("a\nerror: cannot write x: No space left on device (ENOSPC)\nb\n",
     "error: cannot write x: No space left on device (ENOSPC)"),
    ("epoch 1\ninterrupted by SIGTERM: checkpoint c (epoch 3)\n", "interrupted by SIGTERM: checkpoint c (epoch 3)"),
    ("one\nTraceback\n  last line  \n\n", "last line"),
    ("", "no output"),
])
def test_an_attempt_is_summed_up_by_the_recipe_s_last_error_line(tmp_path, text, expected):
    log = tmp_path / "attempt.log"
    log.write_text(text)
    assert _last_line(log) == expected


#: A parent that starts ``sleep`` through the attempt's exec wrapper, prints its PID, and waits.
_PARENT = """
import os, subprocess, sys, time
child = subprocess.Popen([sys.executable, "-m", "vbc_trl.runs.sweep_attempt", str(os.getpid()), "/bin/sleep", "120"])
print(child.pid, flush=True)
time.sleep(120)
"""


def test_the_recipe_dies_with_the_worker_that_waits_for_it():
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdout=subprocess.PIPE, text=True)
    try:
        child = psutil.Process(int(parent.stdout.readline()))
        deadline = time.monotonic() + 30
        while child.name() != "sleep":  # the wrapper has become the command
            assert time.monotonic() < deadline, child.cmdline()
            time.sleep(0.05)
        assert child.ppid() == parent.pid
        parent.kill()
        parent.wait()
        child.wait(timeout=10)  # raises TimeoutExpired if the child outlives its parent
        assert not child.is_running()
    finally:
        parent.kill()
        parent.wait()


def test_a_wrapper_whose_parent_is_already_gone_does_not_start_the_command(tmp_path):
    marker = tmp_path / "ran"
    done = subprocess.run([sys.executable, "-m", "vbc_trl.runs.sweep_attempt", str(os.getpid() + 10**6),
                           "/usr/bin/touch", str(marker)], timeout=60)
    assert done.returncode == 1
    assert not marker.exists()


def _state(run_dir: Path, **recorded) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "state.json").write_text(json.dumps(recorded))


def test_runs_a_lost_attempt_left_running_on_another_host_are_closed_as_failed(tmp_path):
    _state(tmp_path / "seed0", state="running", pid=4321, host="a-node-that-died")
    _state(tmp_path / "seed1", state="finished", checkpoint="c")
    _state(tmp_path / "seed2", state="running", pid=2**22 + 7, host=socket.gethostname())  # gone: died
    closed = close_lost_attempt(tmp_path, "attempt 1 of its sweep job ended: NodeDiedError")

    assert closed == [tmp_path / "seed0"]
    states = {d.name: read_run_state(d) for d in sorted(tmp_path.iterdir())}
    assert (states["seed0"].state, states["seed0"].recorded["error"]) == (
        "failed", "attempt 1 of its sweep job ended: NodeDiedError")
    assert states["seed1"].state == "finished"
    assert states["seed2"].state == "died"


@pytest.mark.parametrize("name", ["plain_0", "my runs, 2026", "a'b[c]=d", "tab\tand:colon"])
def test_a_folder_s_name_reaches_the_recipe_as_hydra_reads_it(tmp_path, name):
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from vbc_trl.runs.given_folders import flag_value

    job = tmp_path / name / "seed0_0"
    command = attempt_command("ppo", [], job, job / "checkpoints" / "epoch_000002.ckpt")
    parsed = OverridesParser.create().parse_overrides(command[3:])
    assert [(o.key_or_group, o.value()) for o in parsed] == [
        ("resume", str(job / "checkpoints" / "epoch_000002.ckpt")), ("hydra.run.dir", str(job))]
    assert flag_value(command[4:], "hydra.run.dir") == str(job)
