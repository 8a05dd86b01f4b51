"""What state a training run's directory is in: the state its ``state.json`` records, and
``died`` for a run recorded ``running`` whose process is gone.

A trainer records ``running`` with the identity of its process (``process_identity``): its
PID, the process's start time (field 22 of ``/proc/<pid>/stat``, clock ticks since boot) and
the machine's boot id (``/proc/sys/kernel/random/boot_id``). A reader on the same machine
(``host``) decides from them whether that process still runs: a PID that no longer exists,
or that another program holds (another start time), or a file written in another boot reads
as ``died``. A file without start time and boot id is judged by its PID alone; one written on
another host keeps ``running`` (its process cannot be seen from here). The standard library
only: the commands read run states before torch loads.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass, field
from pathlib import Path

STATE_FILE = "state.json"
#: The states a trainer records, then ``died``, the one a reader finds.
RECORDED_STATES = ("running", "finished", "interrupted", "failed")
#: The largest ``state.json`` read (a trainer writes some hundred bytes).
MAX_STATE_BYTES = 1 << 16
BOOT_ID_FILE = Path("/proc/sys/kernel/random/boot_id")


def process_identity(pid: int | None = None) -> dict:
    """What tells the process ``pid`` (default: this one) from any other, for the ``running``
    record: ``pid``, ``pid_start``, ``boot_id`` and ``host`` (the last three ``None`` where
    ``/proc`` does not give them)."""
    pid = os.getpid() if pid is None else int(pid)
    return {"pid": pid, "pid_start": _start_ticks(pid), "boot_id": _boot_id(), "host": socket.gethostname()}


def _boot_id() -> str | None:
    try:
        return BOOT_ID_FILE.read_text().strip() or None
    except OSError:
        return None


def _stat_fields(pid: int) -> list[str] | None:
    """The fields of ``/proc/<pid>/stat`` from the third (the state) on; the second, the
    program's name, is in parentheses and may hold spaces and parentheses itself."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return text[text.rindex(")") + 2:].split()


def _start_ticks(pid: int) -> int | None:
    fields = _stat_fields(pid)
    return int(fields[22 - 3]) if fields else None


@dataclass(frozen=True)
class RunState:
    """The state of a run directory: ``state`` (one of ``RECORDED_STATES``, or ``died``;
    ``None`` for a directory without ``state.json``), what the file records, and for
    ``died`` why (``reason``)."""

    state: str | None
    recorded: dict = field(default_factory=dict)
    reason: str = ""

    @property
    def finished(self) -> bool:
        """Whether the run ended with its final checkpoint (a directory without a state
        file, written before trainers recorded one, counts as finished)."""
        return self.state in (None, "finished")

    @property
    def writer_gone(self) -> bool:
        """Whether no process writes the run any more (every state but ``running``)."""
        return self.state not in (None, "running")

    def describe(self) -> str:
        """The state in a few words, to follow "the run": ``died (its process 4321 is
        gone)``, ``is still running (pid 4321)``, ``was interrupted by SIGTERM``, ..."""
        if self.state == "died":
            return f"died ({self.reason})"
        if self.state == "running":
            return f"is still running (pid {self.recorded.get('pid')})"
        if self.state == "interrupted":
            return f"was interrupted by {self.recorded.get('signal')}"
        if self.state == "failed":
            return f"failed ({self.recorded.get('error')})"
        return "finished" if self.state else "has no state.json"


def read_run_state(run_dir: str | Path) -> RunState:
    """The state of the run in ``run_dir``, its ``state.json`` read as data. Raises
    ``ValueError`` naming the file when it is larger than ``MAX_STATE_BYTES``, not a JSON
    object or records no known state."""
    path = Path(run_dir) / STATE_FILE
    if not path.is_file():
        return RunState(None)
    with path.open("rb") as file:
        data = file.read(MAX_STATE_BYTES + 1)
    try:
        recorded = json.loads(data) if len(data) <= MAX_STATE_BYTES else None
    except (ValueError, UnicodeDecodeError, RecursionError):  # RecursionError: arrays nested some 30,000 deep
        recorded = None
    if not isinstance(recorded, dict) or recorded.get("state") not in RECORDED_STATES:
        raise ValueError(f"{path} is no run state vbc-trl writes: a JSON object of at most {MAX_STATE_BYTES} "
                         f"bytes whose state is one of {', '.join(RECORDED_STATES)}")
    reason = _gone(recorded) if recorded["state"] == "running" else ""
    return RunState("died" if reason else recorded["state"], recorded, reason)


def _gone(recorded: dict) -> str:
    """Why the process of a ``running`` record is gone, or ``""`` while it runs (or cannot
    be seen from here)."""
    pid = recorded.get("pid")
    if isinstance(pid, bool) or not isinstance(pid, int) or pid <= 0:
        return ""
    if recorded.get("host") not in (None, socket.gethostname()):
        return ""
    boot = recorded.get("boot_id")
    if boot is not None and _boot_id() not in (None, boot):
        return "it ran in an earlier boot of this machine"
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return f"its process {pid} is gone"
    except PermissionError:  # alive, another user's
        pass
    fields = _stat_fields(pid)
    if fields is None:
        return ""
    if fields[0] in ("Z", "X"):
        return f"its process {pid} has exited"
    start = recorded.get("pid_start")
    if start is not None and start != int(fields[22 - 3]):
        return f"its PID {pid} is another program's now"
    return ""
