"""A run's state as ``state.json`` records it, and ``died`` for a ``running`` record whose
process is gone: a PID that no longer exists, one that another program holds, a record of
another boot; the process identity against an independent reading of ``/proc``."""

import json
import os
import re
import socket
import subprocess
import sys
import time

import psutil
import pytest

from vbc_trl.runs.run_state import MAX_STATE_BYTES, process_identity, read_run_state


def _write(run_dir, record=None, **fields):
    (run_dir / "state.json").write_text(json.dumps({**(record or {}), **fields}))


def _exited_pid() -> int:
    """The PID of a process that ran and was reaped."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_the_identity_is_the_pid_its_start_time_and_the_boot():
    identity = process_identity()
    me = psutil.Process()
    ticks = (me.create_time() - psutil.boot_time()) * os.sysconf("SC_CLK_TCK")
    assert identity["pid"] == os.getpid()
    assert abs(identity["pid_start"] - ticks) < 2
    assert re.fullmatch(r"[0-9a-f]{8}(-[0-9a-f]{4}){3}-[0-9a-f]{12}", identity["boot_id"])
    assert identity["host"] == socket.gethostname()


def test_a_live_trainer_reads_running(tmp_path):
    _write(tmp_path, state="running", **process_identity())
    state = read_run_state(tmp_path)
    assert (state.state, state.finished, state.writer_gone) == ("running", False, False)
    assert state.describe() == f"is still running (pid {os.getpid()})"


def test_a_gone_pid_reads_died(tmp_path):
    pid = _exited_pid()
    _write(tmp_path, process_identity(), state="running", pid=pid)
    state = read_run_state(tmp_path)
    assert (state.state, state.writer_gone) == ("died", True)
    assert state.describe() == f"died (its process {pid} is gone)"


def test_a_pid_another_program_holds_reads_died(tmp_path):
    other = subprocess.Popen(["sleep", "60"])
    try:
        identity = process_identity(other.pid)
        _write(tmp_path, identity, state="running", pid_start=identity["pid_start"] - 1)
        assert read_run_state(tmp_path).reason == f"its PID {other.pid} is another program's now"
        _write(tmp_path, state="running", **identity)  # the same program: running
        assert read_run_state(tmp_path).state == "running"
    finally:
        other.kill()
        other.wait()


def test_a_record_of_another_boot_reads_died(tmp_path):
    _write(tmp_path, process_identity(), state="running", boot_id="0" * 8 + "-0000-0000-0000-" + "0" * 12)
    state = read_run_state(tmp_path)
    assert (state.state, state.reason) == ("died", "it ran in an earlier boot of this machine")


def test_an_exited_process_not_yet_reaped_reads_died(tmp_path):
    zombie = subprocess.Popen([sys.executable, "-c", "pass"])
    try:
        while psutil.Process(zombie.pid).status() != psutil.STATUS_ZOMBIE:
            time.sleep(0.05)
        _write(tmp_path, state="running", **process_identity(zombie.pid))
        assert read_run_state(tmp_path).reason == f"its process {zombie.pid} has exited"
    finally:
        zombie.wait()


def test_a_record_with_the_pid_alone_is_judged_by_it(tmp_path):
    """A ``running`` record without start time and boot id (an older trainer's)."""
    _write(tmp_path, state="running", pid=os.getpid(), started="2026-01-01T00:00:00Z", command="vbc-dspg")
    assert read_run_state(tmp_path).state == "running"
    pid = _exited_pid()
    _write(tmp_path, state="running", pid=pid, started="2026-01-01T00:00:00Z", command="vbc-dspg")
    assert read_run_state(tmp_path).state == "died"


def test_a_record_of_another_host_stays_running(tmp_path):
    _write(tmp_path, process_identity(), state="running", pid=_exited_pid(), host="elsewhere")
    assert read_run_state(tmp_path).state == "running"


@pytest.mark.parametrize(("record", "described", "finished"), [
    ({"state": "finished", "checkpoint": "c.ckpt"}, "finished", True),
    ({"state": "interrupted", "signal": "SIGTERM", "checkpoint": None}, "was interrupted by SIGTERM", False),
    ({"state": "failed", "error": "disk full"}, "failed (disk full)", False),
])
def test_an_ended_run_reads_as_recorded(tmp_path, record, described, finished):
    _write(tmp_path, **record, pid=_exited_pid())
    state = read_run_state(tmp_path)
    assert (state.state, state.describe(), state.finished, state.writer_gone) == (record["state"], described,
                                                                                   finished, True)


def test_a_folder_without_a_state_file_has_no_state(tmp_path):
    state = read_run_state(tmp_path)
    assert (state.state, state.finished, state.writer_gone) == (None, True, False)


@pytest.mark.parametrize("text", ["not json", "[1, 2]", '{"state": "resting"}', '{"pid": 1}',
                                  json.dumps({"state": "running", "pad": "x" * MAX_STATE_BYTES}),
                                  "[" * 30_000 + "]" * 30_000],
                         ids=["text", "list", "unknown_state", "no_state", "too_large", "nested_deep"])
def test_a_file_that_is_no_run_state_is_one_error_naming_it(tmp_path, text):
    (tmp_path / "state.json").write_text(text)
    with pytest.raises(ValueError, match="no run state vbc-trl writes") as err:
        read_run_state(tmp_path)
    assert str(err.value).startswith(f"{tmp_path / 'state.json'} is no run state")
