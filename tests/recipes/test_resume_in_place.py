"""A run killed mid-run and resumed in its own run directory (``resume=<its last checkpoint>
hydra.run.dir=<its run dir>``, a batched job ``resume=<job> hydra.run.dir=<job>``) ends as
the run never stopped, in the same folder: every tensor of the final checkpoint, every CSV
log row for row (the wall times aside), the same checkpoint names (rotation keeps the same
best) and ``state.json`` finished. A logger whose files cannot be rewound is refused in one
line with nothing written (the rewinding itself: ``tests/runs/test_rewind.py``).

REINFORCE, one local worker (so that runs are bit-identical), six epochs of 4 robots and 8
steps, a checkpoint every two epochs and the last one kept with the best: the kill leaves
the log rows of an epoch after the last checkpoint."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from recipe_runs import ROOT, Runs, checkpoint_tensors, checkpoints, snapshot

from vbc_trl.rl.checkpoint import read_checkpoint
from vbc_trl.store.checkpoint_archive import read_verified

EPOCHS, FRAMES = 6, 32  # frames per epoch and seed: 4 robots x 8 steps
ARGS = ["collector.num_workers=1", "env.batch_size=4", "collector.steps_per_batch=8", "env.max_steps=12",
        f"collector.total_frames={EPOCHS * FRAMES}", "checkpoint.every=2", "checkpoint.keep_last=1",
        "eval.every=2", "eval.episodes=2", "logger.backend=csv"]
#: What a checkpoint's ``rng`` component holds of torch's generator (numpy's and Python's
#: start from the system's entropy in every process).
TORCH_STATE = ".torch_cpu"


def _rows(path: Path) -> list[str]:
    return [line for line in path.read_text().splitlines(keepends=True) if line.endswith("\n")]


def _resume_in_place(checkpoint: Path, run_dir: Path, *overrides: str) -> subprocess.CompletedProcess:
    """REINFORCE resumed from ``checkpoint`` in ``run_dir``, in the foreground."""
    return subprocess.run([sys.executable, str(ROOT / "recipes" / "reinforce.py"), f"resume={checkpoint}",
                           f"hydra.run.dir={run_dir}", *overrides], cwd=ROOT, capture_output=True, text=True,
                          timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))


def _kill_after_a_logged_epoch(proc: subprocess.Popen, runs: Runs, name: str, seed_dir: str = "") -> None:
    """SIGKILL run ``name`` once it has logged an epoch after its last checkpoint (in its
    ``seed_dir``, for a job; frozen with SIGSTOP first, so that it dies there, mid-run)."""
    deadline = time.monotonic() + 300
    while True:
        assert proc.poll() is None, f"{name} ended before it was killed:\n{runs.wait(name).stderr[-2000:]}"
        assert time.monotonic() < deadline, f"{name} logged no epoch after a checkpoint"
        logs = list((runs.root / name).glob(f"*/{seed_dir}logs/scalars/train/return.csv"))
        if logs and len(_rows(logs[0])) % 2 == 1:  # an odd epoch logged: the last checkpoint is the one before
            os.kill(proc.pid, signal.SIGSTOP)
            ckpts = checkpoints(logs[0].parents[3])
            if ckpts and len(_rows(logs[0])) > max(ckpts):
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait()
                return
            os.kill(proc.pid, signal.SIGCONT)
        time.sleep(0.01)


@pytest.fixture(scope="module")
def one_seed(tmp_path_factory) -> dict:
    """The run never stopped and the killed run resumed in place: their run directories,
    and what the killed run left before it was resumed."""
    root = tmp_path_factory.mktemp("in_place")
    runs = Runs(root, ROOT / "recipes" / "reinforce.py")
    try:
        runs.start("whole", [*ARGS, "seed=3"])
        killed = runs.start("killed", [*ARGS, "seed=3"])
        _kill_after_a_logged_epoch(killed, runs, "killed")
        run_dir = runs.wait("killed").run_dir
        left = {"state": json.loads((run_dir / "state.json").read_text())["state"],
                "checkpoints": sorted(checkpoints(run_dir)), "rows": len(_rows(run_dir / "logs/scalars/train/return.csv"))}
        last = checkpoints(run_dir)[max(checkpoints(run_dir))]
        before = snapshot(run_dir)
        left["refused"] = _resume_in_place(last, run_dir, "logger.backend=tensorboard")
        left["unchanged"] = snapshot(run_dir) == before
        runs.start("resumed", [f"resume={last}", f"hydra.run.dir={run_dir}"], root / "killed")
        resumed = runs.wait("resumed").check()
        return {"whole": runs.wait("whole").check().run_dir, "run": run_dir, "left": left, "resumed": resumed}
    finally:
        runs.kill_all()


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory) -> dict:
    """A job of two seeds never stopped, and one killed and resumed in place (``resume=<job>``)."""
    root = tmp_path_factory.mktemp("in_place_job")
    runs = Runs(root, ROOT / "recipes" / "reinforce.py")
    try:
        runs.start("whole", [*ARGS, "seeds=[0,1]"])
        killed = runs.start("killed", [*ARGS, "seeds=[0,1]"])
        _kill_after_a_logged_epoch(killed, runs, "killed", "seed1/")
        job = runs.wait("killed").run_dir
        runs.start("resumed", [f"resume={job}", f"hydra.run.dir={job}"], root / "killed")
        runs.wait("resumed").check()
        return {"whole": runs.wait("whole").check().run_dir, "run": job}
    finally:
        runs.kill_all()


def _assert_same_end(whole: Path, run: Path) -> None:
    """``run`` ends as ``whole``: checkpoint names, every tensor of the final checkpoint bit for
    bit (NaN where ``whole`` has NaN; of ``rng``, the torch generator's), its progress and metrics (the wall times aside), every
    CSV log (``time/*``: the steps only), ``state.json`` finished at the final checkpoint."""
    assert sorted(checkpoints(run)) == sorted(checkpoints(whole))
    final, expected = checkpoints(run)[EPOCHS], checkpoints(whole)[EPOCHS]
    components = read_verified(expected, ()).manifest["components"]
    assert sorted(read_verified(final, ()).manifest["components"]) == sorted(components)
    for component in sorted(set(components) - {"progress", "config", "env", "metrics"}):
        ours, theirs = (checkpoint_tensors(path, component, TORCH_STATE) for path in (final, expected))
        assert ours.keys() == theirs.keys(), component
        for key in theirs:
            torch.testing.assert_close(ours[key], theirs[key], rtol=0, atol=0, equal_nan=True,
                                       msg=f"{component}{key} differs")
    ours, theirs = read_checkpoint(final), read_checkpoint(expected)
    assert ours["progress"] == theirs["progress"]
    assert _untimed(ours["metrics"]) == _untimed(theirs["metrics"])
    logs = {p.relative_to(whole): p for p in (whole / "logs" / "scalars").rglob("*.csv")}
    assert sorted(p.relative_to(run) for p in (run / "logs" / "scalars").rglob("*.csv")) == sorted(logs)
    for relative, path in logs.items():
        ours_rows, theirs_rows = _rows(run / relative), _rows(path)
        if relative.parts[2] == "time":
            ours_rows, theirs_rows = ([row.split(",")[0] for row in rows] for rows in (ours_rows, theirs_rows))
        assert ours_rows == theirs_rows, relative
    state = json.loads((run / "state.json").read_text())
    assert (state["state"], state["checkpoint"], state["epoch"]) == ("finished", str(final), EPOCHS)


def _untimed(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if not k.startswith("time/")}


def test_the_kill_left_a_died_run_with_rows_beyond_its_checkpoint(one_seed):
    left = one_seed["left"]
    assert left["state"] == "running"  # its process gone: read as died
    assert left["rows"] > max(left["checkpoints"])
    assert "died" in one_seed["resumed"].stderr


def test_a_died_run_is_not_touched_when_its_logger_is_refused(one_seed):
    refused = one_seed["left"]["refused"]
    assert refused.returncode == 2, refused.stderr[-2000:]
    (line,) = refused.stderr.splitlines()  # no note of the died run: nothing is looked at further
    assert line.startswith("error: logger.backend='tensorboard' is not allowed")
    assert one_seed["left"]["unchanged"]


def test_a_run_resumed_in_place_ends_as_the_run_never_stopped(one_seed):
    assert one_seed["resumed"].run_dir == one_seed["run"]  # no other folder
    _assert_same_end(one_seed["whole"], one_seed["run"])


@pytest.mark.long
def test_a_job_resumed_in_place_ends_as_the_job_never_stopped(two_seeds):
    for seed in (0, 1):
        _assert_same_end(two_seeds["whole"] / f"seed{seed}", two_seeds["run"] / f"seed{seed}")


@pytest.mark.long
def test_a_finished_dspg_run_resumed_in_place_from_an_earlier_checkpoint_ends_as_it_was(tmp_path):
    """DSPG: a finished run's copy resumed in place from its checkpoint of epoch 3 (those of
    epochs 4 to 6 and the log rows after it removed first) ends as the run itself."""
    runs = Runs(tmp_path, ROOT / "recipes" / "dspg.py")
    try:
        runs.start("whole", [f"optim.epochs={EPOCHS}", "collector.episodes_per_epoch=4", "eval.every=2",
                             "eval.episodes=2", "collector.num_workers=1", "env.batch_size=4", "logger.backend=csv",
                             "checkpoint.every=1", "checkpoint.keep_last=4", "seed=3"])
        whole = runs.wait("whole").check().run_dir
        copy = tmp_path / "copy" / whole.name
        shutil.copytree(whole, copy)
        assert 3 in checkpoints(copy)
        runs.start("resumed", [f"resume={checkpoints(copy)[3]}", f"hydra.run.dir={copy}"], tmp_path / "copy")
        runs.wait("resumed").check()
    finally:
        runs.kill_all()
    _assert_same_end(whole, copy)


@pytest.mark.parametrize("backend", ["tensorboard", "wandb", "mlflow"])
def test_a_logger_that_cannot_be_rewound_is_refused_in_place(one_seed, backend):
    run = one_seed["whole"]
    before = snapshot(run)
    last = checkpoints(run)[EPOCHS]
    proc = _resume_in_place(last, run, f"logger.backend={backend}")
    assert proc.returncode == 2, proc.stderr[-2000:]
    (line,) = proc.stderr.splitlines()
    assert line.startswith(f"error: logger.backend={backend!r} is not allowed")
    assert "logger.backend=csv" in line
    assert snapshot(run) == before
