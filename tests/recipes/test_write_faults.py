"""Writes the machine refuses, on real tmpfs mounts (``tmpfs`` of ``tests/conftest.py``;
skipped where this user may not mount): a disk that fills during training is one line naming
the checkpoint, the error and the last good checkpoint, exit 1, ``state.json`` failed with
that line, every checkpoint written whole; a read-only ``--out`` or ``--json``, or an ``--out``
with less room than the set needs, is refused in one line, exit 2, before any evaluation; an
``--out`` that is a mount point gets the whole set, its contents swapped inside it."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from recipe_runs import ROOT

from vbc_trl.rl.checkpoint import read_checkpoint

ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg", HYDRA_FULL_ERROR="0",
           PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
EVALUATE = [sys.executable, str(ROOT / "recipes" / "evaluate.py"), "--scenario", "random", "--episodes", "2",
            "--features", "analytic", "--policy", "c-jm", "--oracle-cache", "none"]
#: The files of a set of ``EVALUATE`` (with its MCAP rollout).
SET_FILES = ["episodes.csv", "fig4.png", "fig4.svg", "results.csv", "results.json", "results.md",
             "rollout_C-JM.mcap"]


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(argv, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=600)


def test_a_disk_that_fills_during_training_is_one_line_and_every_checkpoint_loads(tmp_path, tmpfs):
    disk = tmpfs.mount(tmp_path / "disk", size="3m")
    done = _run([sys.executable, str(ROOT / "recipes" / "dspg.py"), "optim.epochs=200", "collector.num_workers=1",
                 "checkpoint.every=1", f"checkpoint.dir={disk}"], tmp_path)
    assert done.returncode == 1, done.stderr[-3000:]
    assert "Traceback" not in done.stderr
    (run,) = [p for p in disk.iterdir() if p.is_dir()]
    written = sorted((run / "checkpoints").iterdir())
    assert [p.name for p in written] == [f"epoch_{n:06d}.ckpt" for n in range(1, len(written) + 1)]  # no leftover
    assert len(written) >= 1
    for path in written:
        assert read_checkpoint(path)["progress"]["epoch"] == int(path.stem.split("_")[1])
    refused = run / "checkpoints" / f"epoch_{len(written) + 1:06d}.ckpt"
    line = (f"cannot write {refused}: No space left on device (ENOSPC); "
            f"last checkpoint: {run / 'checkpoints' / written[-1].name}")
    assert re.findall(r"^error: .*$", done.stderr, flags=re.M) == [f"error: {line}"]
    state = json.loads((run / "state.json").read_text())
    assert (state["state"], state["error"]) == ("failed", line)


def _read_only_disk(tmp_path: Path, tmpfs) -> Path:
    """A read-only tmpfs holding an old result set."""
    disk = tmpfs.mount(tmp_path / "disk")
    (disk / "results.md").write_text("the old set")
    return tmpfs.read_only(disk)


@pytest.mark.parametrize("where", ["mount_point", "inside", "json"])
def test_a_read_only_out_or_json_is_refused_in_one_line_before_any_work(where, tmp_path, tmpfs):
    """``--out`` at a read-only mount point or inside one, ``--json`` in one: exit 2 and one
    line, with no evaluation run (no progress bar, no table: each rollout would report to the
    bar on stderr), the old set untouched."""
    disk = _read_only_disk(tmp_path, tmpfs)
    flag, target = {"mount_point": ("--out", disk), "inside": ("--out", disk / "set"),
                    "json": ("--json", disk / "out.json")}[where]
    done = _run([*EVALUATE, flag, str(target), "--overwrite"], tmp_path)
    assert done.returncode == 2
    assert done.stderr == (f"error: {flag} {str(target)!r} cannot be written: {disk} refuses new files: "
                           "Read-only file system (EROFS)\n")
    assert done.stdout == ""
    assert [(p.name, p.read_text()) for p in disk.iterdir()] == [("results.md", "the old set")]


def test_an_out_with_less_room_than_the_set_is_refused_before_any_work(tmp_path, tmpfs):
    """The estimate, by hand: one MCAP of at most 300 + 1 frames of a 320x240 JPEG (/16) and
    1 kB beside it, one figure of 500 kB, 3 rows (C-JM, oracle, floor) of 2 episodes of 1 kB."""
    small = tmpfs.mount(tmp_path / "small", size="1m")
    estimate = (300 + 1) * (320 * 240 // 16 + 1_000) + 500_000 + 3 * 2 * 1_000
    done = _run([*EVALUATE, "--out", str(small)], tmp_path)
    assert done.returncode == 2
    assert done.stderr == f"error: --out {str(small)!r} needs about {estimate / 1e6:.1f} MB and {small} has 1.0 MB free\n"
    assert (done.stdout, list(small.iterdir())) == ("", [])


def test_an_out_that_is_a_mount_point_gets_the_whole_set_and_keeps_its_nested_sets(tmp_path, tmpfs):
    """The set swapped inside the mount point over an old one (``--overwrite``): exactly its
    files, the nested set untouched, nothing of the swap left; its bytes under the estimate
    the room was checked against (``set_size``), within 4 times."""
    from vbc_trl.recipes.evaluate import parse_args, set_size

    out = tmpfs.mount(tmp_path / "out", size="64m")
    (out / "results.md").write_text("the old set")
    (out / "rollout_OLD.mcap").write_text("a rollout of the old set")
    (out / "preference").mkdir()
    (out / "preference" / "results.md").write_text("a nested set")
    done = _run([*EVALUATE, "--out", str(out), "--overwrite"], tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert sorted(p.name for p in out.iterdir()) == sorted([*SET_FILES, "preference"])
    assert (out / "preference" / "results.md").read_text() == "a nested set"
    assert json.loads((out / "results.json").read_text())["methods"][0]["method"] == "C-JM"
    written = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    estimate = set_size(parse_args([*EVALUATE[2:], "--out", str(out)]))
    assert written <= estimate <= 4 * written, (written, estimate)


def test_a_read_only_checkpoint_dir_is_refused_in_one_line_before_the_run(tmp_path, tmpfs):
    """``checkpoint.dir`` on a read-only disk: the run directory cannot be made, so the
    command ends in one line naming it and the error, exit 2, with nothing run or written."""
    disk = tmpfs.read_only(tmpfs.mount(tmp_path / "disk"))
    done = _run([sys.executable, str(ROOT / "recipes" / "dspg.py"), "optim.epochs=2", "collector.num_workers=1",
                 f"checkpoint.dir={disk / 'runs'}"], tmp_path)
    assert done.returncode == 2
    line, = done.stderr.splitlines()
    assert re.fullmatch(rf"error: the run directory '{re.escape(str(disk))}/runs/\w+_seed0_[\d-]+' \(from "
                        rf"checkpoint\.dir or hydra\.run\.dir\): cannot write {re.escape(str(disk))}/runs: "
                        r"Read-only file system \(EROFS\)", line), line
    assert list(disk.iterdir()) == []
