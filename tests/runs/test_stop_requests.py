"""The trainer's handler of SIGINT and SIGTERM: signals recorded until it is armed, then a
second one a ``KeyboardInterrupt``; the previous handlers given back; and worker processes
started inside ``spawning`` with SIGINT blocked (a Ctrl-C held pending in them) but SIGTERM
not, while the trainer still records the SIGINT."""

import multiprocessing
import os
import signal
import time
from pathlib import Path

import pytest

from vbc_trl.runs.stop_requests import StopRequests, spawning


@pytest.fixture
def handler():
    previous = {signum: signal.getsignal(signum) for signum in (signal.SIGINT, signal.SIGTERM)}
    stop = StopRequests().install()
    yield stop
    stop.restore()
    assert {signum: signal.getsignal(signum) for signum in previous} == previous


def _mask(pid: int, field: str) -> set[int]:
    """The signals of the ``SigBlk``-like ``field`` of ``/proc/<pid>/status``."""
    line = next(row for row in Path(f"/proc/{pid}/status").read_text().splitlines() if row.startswith(f"{field}:"))
    bits = int(line.split()[1], 16)
    return {n for n in range(1, 65) if bits >> (n - 1) & 1}


def test_signals_are_recorded_until_armed_then_a_second_one_interrupts(handler):
    os.kill(os.getpid(), signal.SIGTERM)
    os.kill(os.getpid(), signal.SIGINT)
    assert (handler.requested, handler.signal_name) == (True, "SIGTERM")
    handler.arm()
    with pytest.raises(KeyboardInterrupt, match="Received SIGINT twice"):
        os.kill(os.getpid(), signal.SIGINT)
    assert handler.signal_name == "SIGTERM"


def test_a_new_handler_takes_both_signals_and_gives_them_back():
    previous = signal.getsignal(signal.SIGINT)
    stop = StopRequests().install()
    try:
        assert signal.getsignal(signal.SIGINT) is stop
        assert signal.getsignal(signal.SIGTERM) is stop
    finally:
        stop.restore()
    assert signal.getsignal(signal.SIGINT) == previous


def test_a_new_handler_does_not_see_what_an_earlier_one_recorded(handler):
    """A run's handler is its own: a signal recorded by an earlier one (a run before it in
    this process, left installed) is not a request to the new one."""
    handler.arm()
    os.kill(os.getpid(), signal.SIGTERM)
    fresh = StopRequests().install()
    try:
        assert (handler.signal_name, fresh.requested) == ("SIGTERM", False)
        os.kill(os.getpid(), signal.SIGINT)
        assert (handler.signal_name, fresh.signal_name) == ("SIGTERM", "SIGINT")
    finally:
        fresh.restore()


def test_workers_spawned_inside_hold_sigint_while_the_trainer_records_it(handler):
    context = multiprocessing.get_context("spawn")
    with spawning():
        held = context.Process(target=time.sleep, args=(60,), daemon=True)
        held.start()
        os.kill(os.getpid(), signal.SIGINT)
    assert handler.signal_name == "SIGINT"
    free = context.Process(target=time.sleep, args=(60,), daemon=True)
    free.start()
    try:
        assert signal.SIGINT in _mask(held.pid, "SigBlk")
        assert signal.SIGTERM not in _mask(held.pid, "SigBlk")
        assert signal.SIGINT not in _mask(free.pid, "SigBlk")
        os.kill(held.pid, signal.SIGINT)
        assert signal.SIGINT in _mask(held.pid, "ShdPnd")  # the Ctrl-C held pending, never raised
        held.terminate()  # SIGTERM still ends it
        held.join(timeout=30)
        assert held.exitcode == -signal.SIGTERM
    finally:
        for proc in (held, free):
            proc.kill()
            proc.join()
