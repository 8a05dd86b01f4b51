"""One attempt at one job of a sweep on a Ray cluster, as it runs on the node Ray gave it
(``vbc_trl.runs.cluster_sweep`` submits it as a Ray task with the job's CPUs).

An attempt runs the job's recipe as a child process, ``python -m vbc_trl.recipes.<learner>``
with the job's overrides and ``hydra.run.dir=<job folder>``, so the job folder is laid out as
a local sweep's job. The first attempt starts the job; a later one (the node of the last one
died, or its recipe failed) continues it in place from the job's last checkpoint
(``resume=<checkpoint or job folder> hydra.run.dir=<job folder>``, the job's resumable
overrides kept: ``vbc_trl.runs.resume.resumable``), or, when the job left no checkpoint,
starts it again in a cleared folder.

The child is started in a session of its own (a Ctrl-C at the driver's terminal does not reach
it: the driver decides how jobs stop) and with a parent-death signal, so it never outlives the
Ray worker that waits for it: a retry elsewhere can then never meet a second writer of the
same folder. When the driver stops the sweep it cancels the task (``ray.cancel``): the
``KeyboardInterrupt`` Ray raises in the waiting loop is passed to the recipe as SIGTERM, which
ends it at its next epoch with its checkpoint written; the attempt waits for that and returns
the recipe's exit code.

A sweep folder must be one every node sees at the same path (a shared filesystem): the
attempt first looks for the driver's marker file in it and reports a node that cannot see it.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

#: The marker the driver writes in the sweep folder; an attempt that cannot read it runs on a
#: node that does not share the folder.
MARKER = ".sweep-marker"
#: Seconds an attempt gives a stopped recipe to finish its epoch and write its checkpoint.
STOP_GRACE_S = 300.0
#: Where each attempt's output goes: ``<sweep>/job_logs/<job>.attempt<k>.log``.
LOG_FOLDER = "job_logs"
POLL_S = 0.2
_PR_SET_PDEATHSIG = 1


def job_checkpoint(job_dir: Path) -> Path | None:
    """What a later attempt resumes from: the job folder itself for a batched job (its seeds'
    checkpoints of one epoch, ``vbc_trl.runs.seed_runs.job_checkpoints``), else the last
    checkpoint of its ``checkpoints/``; ``None`` when the job left none."""
    from .seed_runs import job_checkpoints

    if sorted(job_dir.glob("seed*/checkpoints/epoch_*.ckpt")):
        try:
            job_checkpoints(job_dir)
        except ValueError:
            return None
        return job_dir
    found = sorted((job_dir / "checkpoints").glob("epoch_*.ckpt"))
    return found[-1] if found else None


def attempt_command(learner: str, overrides: Sequence[str], job_dir: Path, resume_from: Path | None) -> list[str]:
    """The recipe's command line of an attempt: the job's overrides into ``job_dir`` for a
    fresh start; ``resume=`` with only the resumable overrides for a continuation."""
    from .resume import resumable

    head = [sys.executable, "-m", f"vbc_trl.recipes.{learner}"]
    place = f"hydra.run.dir={override_value(job_dir)}"
    if resume_from is None:
        return [*head, *overrides, place]
    kept = [o for o in overrides if resumable(o.split("=", 1)[0].lstrip("+~"))]
    return [*head, f"resume={override_value(resume_from)}", *kept, place]


def override_value(path: Path) -> str:
    """A path as a Hydra override's value: as it is, or quoted when Hydra's grammar would
    read it otherwise (a comma makes a sweep, brackets a list, ...)."""
    from .resume import hydra_value

    text = str(path)
    return text if re.fullmatch(r"[A-Za-z0-9_./@+-]+", text) else hydra_value(text)


def close_lost_attempt(job_dir: Path, reason: str) -> list[Path]:
    """Record the runs of ``job_dir`` that the last attempt left ``running`` as ``failed``
    with ``reason`` (the driver saw that attempt end: its worker is gone, and its recipe with
    it); the run directories changed. A record from another host cannot be judged from here
    (``vbc_trl.runs.run_state``), and a resume in place refuses a run still ``running``."""
    from .run_state import STATE_FILE, read_run_state
    from .session import record_state

    closed = []
    for state_file in [job_dir / STATE_FILE, *sorted(job_dir.glob(f"seed*/{STATE_FILE}"))]:
        run_dir = state_file.parent
        if state_file.is_file() and read_run_state(run_dir).state == "running":
            record_state(run_dir, "failed", error=reason)
            closed.append(run_dir)
    return closed


def _clear(job_dir: Path) -> None:
    """Remove what an attempt that left no checkpoint wrote (renamed aside first, so the
    folder is never seen half-removed; a removal that fails fails the attempt)."""
    if job_dir.exists():
        aside = job_dir.with_name(f".{job_dir.name}.{uuid.uuid4().hex}.cleared")
        os.replace(job_dir, aside)
        shutil.rmtree(aside)


def run_attempt(learner: str, overrides: Sequence[str], job_dir: str, sweep_dir: str, cwd: str,
                attempt: int, previous: str = "") -> dict:
    """Run one attempt of a job (the body of the Ray task; ``previous``: how the last attempt
    ended); returns its outcome: ``returncode`` (``None`` when the node cannot see the sweep
    folder), ``node`` (Ray's node id), ``resumed_from`` and ``log`` (the attempt's output
    file)."""
    import ray

    node = ray.get_runtime_context().get_node_id()
    sweep, job = Path(sweep_dir), Path(job_dir)
    if not (sweep / MARKER).is_file():
        return {"returncode": None, "node": node, "resumed_from": None, "log": None,
                "error": f"the sweep folder {sweep} is not visible on this node (a sweep folder must be shared)"}
    if attempt > 1:
        close_lost_attempt(job, f"attempt {attempt - 1} of its sweep job ended: {previous or 'lost'}")
    resume_from = job_checkpoint(job) if attempt > 1 else None
    if resume_from is None and attempt > 1:
        _clear(job)
    log = sweep / LOG_FOLDER / f"{job.name}.attempt{attempt}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    command = attempt_command(learner, overrides, job, resume_from)
    with open(log, "w") as out:
        out.write(f"$ {' '.join(command)}\n")
        out.flush()
        child = subprocess.Popen([sys.executable, "-m", __name__, str(os.getpid()), *command], cwd=cwd,
                                 stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        returncode = _wait(child)
    return {"returncode": returncode, "node": node, "resumed_from": str(resume_from) if resume_from else None,
            "log": str(log), "error": _last_line(log) if returncode else None}


def _wait(child: subprocess.Popen) -> int:
    """The child's exit code. Polled, not blocked on: Ray's cancel is raised between Python
    instructions, and then the child gets SIGTERM and ``STOP_GRACE_S`` to end (SIGKILL
    after)."""
    try:
        while child.poll() is None:
            time.sleep(POLL_S)
        return child.returncode
    except KeyboardInterrupt:
        child.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE_S
        while child.poll() is None:
            try:
                time.sleep(POLL_S)
            except KeyboardInterrupt:
                pass
            if time.monotonic() > deadline:
                child.kill()
        return child.wait()


def _last_line(log: Path) -> str:
    """The recipe's last ``error:``/``interrupted`` line, else its last line."""
    lines = [line.strip() for line in log.read_text(errors="replace").splitlines() if line.strip()]
    for line in reversed(lines):
        if line.startswith(("error:", "interrupted by")):
            return line
    return lines[-1] if lines else "no output"


def _exec_with_parent_death_signal(parent: int, command: Sequence[str]) -> None:
    """Ask the kernel for SIGKILL when the parent (the Ray worker) dies, then become the
    recipe (the request survives ``exec``). If the parent is already gone, do not start."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:
        sys.exit(1)
    os.execv(command[0], list(command))


if __name__ == "__main__":
    _exec_with_parent_death_signal(int(sys.argv[1]), sys.argv[2:])
