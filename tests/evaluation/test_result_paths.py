"""How a results file names a path: relative to the current directory below it, ``RUNS/...``
below the run root, ``~/...`` below the home folder, else relative with ``..``; never
absolute, and each name resolves back to the path it names."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from vbc_trl.evaluation.result_paths import RUNS, PathNamer, run_root


@pytest.fixture()
def layout(tmp_path):
    """A clone and a run root beside it, with a sweep of two runs and their checkpoints."""
    clone, runs = tmp_path / "clone", tmp_path / "scratch" / "runs"
    for seed in (0, 1):
        (runs / "ppo_sweep" / str(seed) / "checkpoints").mkdir(parents=True)
        (runs / "ppo_sweep" / str(seed) / "checkpoints" / "epoch_000002.ckpt").write_bytes(b"")
    (clone / "docs").mkdir(parents=True)
    return clone, runs


def test_each_rule_names_its_path_and_the_name_resolves_back(layout):
    clone, runs = layout
    names = PathNamer(clone, runs)
    checkpoint = runs / "ppo_sweep" / "1" / "checkpoints" / "epoch_000002.ckpt"
    cases = {clone / "docs" / "tuned.json": "docs/tuned.json",
             checkpoint: "RUNS/ppo_sweep/1/checkpoints/epoch_000002.ckpt",
             runs: RUNS,
             Path.home() / ".cache" / "vbc-trl" / "oracle.json": "~/.cache/vbc-trl/oracle.json",
             clone.parent / "scratch" / "starts.csv": os.path.join("..", "scratch", "starts.csv")}
    for path, name in cases.items():
        assert names.name(path) == name
        assert names.resolve(name, runs) == Path(os.path.normpath(path)), name


def test_the_current_directory_wins_over_a_run_root_below_it(layout):
    clone, _ = layout
    inside = clone / "runs"
    assert PathNamer(clone, inside).name(inside / "ppo" / "a.ckpt") == "runs/ppo/a.ckpt"


def test_the_run_root_is_the_deepest_folder_holding_every_run_given(layout):
    _, runs = layout
    sweep = runs / "ppo_sweep"
    assert run_root([sweep]) == runs  # a sweep folder: its parent
    assert run_root([sweep / "0", sweep / "1"]) == sweep
    assert run_root([sweep / "0" / "checkpoints" / "epoch_000002.ckpt"]) == sweep  # a checkpoint's run
    assert run_root([sweep / "0", runs.parent / "other_runs" / "x"]) == runs.parent
    assert run_root([]) is None
    assert run_root([Path("/top")]) is None  # the file system's root stands for nothing


def test_a_command_names_its_paths_and_keeps_everything_else(layout):
    clone, runs = layout
    names = PathNamer(clone, runs)
    argv = [str(runs / "ppo_sweep"), "--tune-baselines", "docs/tuned.json", "--episodes", "50",
            f"--out={clone.parent / 'results'}", "../scratch/starts.csv", "--policy", "c-jm@adaptive:4:0.4:30"]
    assert names.arguments(argv) == ["RUNS/ppo_sweep", "--tune-baselines", "docs/tuned.json", "--episodes", "50",
                                     "--out=../results", "../scratch/starts.csv", "--policy",
                                     "c-jm@adaptive:4:0.4:30"]
    for name in names.arguments(argv):
        assert not os.path.isabs(name.partition("=")[2] or name), name
