"""Rewinding a run directory to a checkpoint, on crafted files: CSV rows beyond the
checkpoint's frames dropped (the file rewritten whole, one left without rows removed, one
with nothing to drop left byte for byte), later checkpoints removed, what counts as in
place, and the refusals: a logger whose files cannot be rewound, a run whose trainer still
runs, a damaged checkpoint kept (the recipe runs: ``tests/recipes/test_resume_in_place.py``)."""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import pytest

from vbc_trl.runs.given_folders import resumed_dir
from vbc_trl.runs.rewind import (
    check_backend,
    check_in_place,
    continue_in_place,
    in_place,
    rewind_csv,
    rewind_run,
)
from vbc_trl.runs.run_state import process_identity
from vbc_trl.runs.session import record_state
from vbc_trl.store.checkpoint_archive import CheckpointDamaged


def _csv(path: Path, rows) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{step},{value}\n" for step, value in rows))
    return path


def _run(tmp_path: Path, epochs=(1, 2, 3, 4), frames_per_epoch=32) -> Path:
    """A run directory with checkpoints of ``epochs`` (their bytes are not read for the
    epochs removed) and two CSV logs of one row per epoch."""
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    for epoch in epochs:
        (run / "checkpoints" / f"epoch_{epoch:06d}.ckpt").write_bytes(b"not read")
    rows = [(frames_per_epoch * e, 0.5 * e) for e in epochs]
    _csv(run / "logs" / "scalars" / "train" / "return.csv", rows)
    _csv(run / "logs" / "scalars" / "eval" / "success_rate.csv", rows[1::2])  # epochs 2 and 4
    return run


def test_rows_beyond_the_frames_are_dropped(tmp_path):
    path = _csv(tmp_path / "a.csv", [(32, 1.0), (64, -2.5), (96, 3.0), (128, 0.25)])
    assert rewind_csv(path, 64)
    assert path.read_text() == "32,1.0\n64,-2.5\n"


def test_a_file_with_nothing_beyond_is_left_byte_for_byte(tmp_path):
    path = _csv(tmp_path / "a.csv", [(32, 1.0), (64, 0.1 + 0.2)])
    before, mtime = path.read_bytes(), path.stat().st_mtime_ns
    assert not rewind_csv(path, 64)
    assert path.read_bytes() == before
    assert path.stat().st_mtime_ns == mtime


def test_a_row_cut_short_is_dropped(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("32,1.0\n64,2.0\n96,3")  # a write the kill cut short
    assert rewind_csv(path, 96)
    assert path.read_text() == "32,1.0\n64,2.0\n"


def test_a_file_left_without_rows_is_removed(tmp_path):
    path = _csv(tmp_path / "a.csv", [(96, 1.0)])
    assert rewind_csv(path, 64)
    assert not path.exists()


def test_the_file_is_replaced_whole(tmp_path):
    """The rewound file is a new inode renamed onto the name (``atomic_output``): a reader
    holding the old file still reads it whole, and no temporary is left behind."""
    path = _csv(tmp_path / "a.csv", [(32, 1.0), (64, 2.0)])
    with path.open() as held:
        inode = os.fstat(held.fileno()).st_ino
        assert rewind_csv(path, 32)
        assert held.read() == "32,1.0\n64,2.0\n"
    assert path.stat().st_ino != inode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]


def test_a_run_is_rewound_to_its_checkpoint(tmp_path):
    run = _run(tmp_path)
    for epoch in (1, 2):  # the checkpoints kept are checked: make them real archives
        _archive(run / "checkpoints" / f"epoch_{epoch:06d}.ckpt")
    rewind_run(run, epoch=2, frames=64)
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["epoch_000001.ckpt", "epoch_000002.ckpt"]
    assert (run / "logs/scalars/train/return.csv").read_text() == "32,0.5\n64,1.0\n"
    assert (run / "logs/scalars/eval/success_rate.csv").read_text() == "64,1.0\n"


def test_a_damaged_checkpoint_kept_stops_the_rewind_before_any_change(tmp_path):
    run = _run(tmp_path)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    with pytest.raises(CheckpointDamaged, match="epoch_000001.ckpt"):
        rewind_run(run, epoch=2, frames=64)
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


def _archive(path: Path) -> None:
    """A real checkpoint archive at ``path`` (its parts plain data), by the writer's own
    integrity record."""
    import torch

    from vbc_trl.rl.checkpoint import save_checkpoint

    tmp = path.with_name("source.ckpt")
    save_checkpoint(tmp, actor=torch.nn.Linear(1, 1), optimizer=None, scheduler=None,
                    progress={"epoch": 1, "frames": 32, "history": []}, config={"seed": 0}, env={},
                    metrics={"train/return": 1.0})
    os.replace(tmp, path)


def test_what_counts_as_in_place(tmp_path):
    run = _run(tmp_path)
    checkpoint = run / "checkpoints" / "epoch_000002.ckpt"
    assert in_place(run, checkpoint)
    assert in_place(tmp_path / "." / "run", checkpoint)
    assert not in_place(tmp_path / "other", checkpoint)
    assert resumed_dir(checkpoint) == run.resolve()
    assert resumed_dir(run) == run.resolve()  # a batched job's folder
    assert resumed_dir(tmp_path / "loose.ckpt") is None


def test_resuming_into_a_new_directory_changes_nothing(tmp_path):
    run = _run(tmp_path)
    before = {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}
    progress = SimpleNamespace(epoch=2, frames=64)
    assert not continue_in_place("tensorboard", [tmp_path / "new"], [run / "checkpoints/epoch_000002.ckpt"],
                                 [progress])
    assert {p: p.read_bytes() for p in run.rglob("*") if p.is_file()} == before


@pytest.mark.parametrize("backend", ["tensorboard", "wandb", "mlflow"])
def test_a_logger_that_cannot_be_rewound_is_refused(backend, capsys):
    with pytest.raises(SystemExit) as exit_:
        check_backend(backend)
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: logger.backend={backend!r} is not allowed")
    assert "logger.backend=csv" in line


@pytest.mark.parametrize("backend", ["csv", "", None])
def test_csv_and_no_logger_are_allowed(backend):
    check_backend(backend)


def test_a_run_whose_trainer_still_runs_is_refused(tmp_path, capsys):
    run = _run(tmp_path)
    record_state(run, "running", **process_identity())  # this process: alive
    resume = str(run / "checkpoints" / "epoch_000002.ckpt")
    check_in_place(resume, [f"hydra.run.dir={tmp_path / 'new'}"], "csv", [run])  # a new directory: allowed
    with pytest.raises(SystemExit) as exit_:
        check_in_place(resume, [f"hydra.run.dir={run}"], "csv", [run])
    assert exit_.value.code == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert f"is still running (pid {os.getpid()})" in line
