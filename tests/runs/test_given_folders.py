"""An output folder the command line names (``hydra.run.dir=``, ``hydra.sweep.dir=`` with
``-m``) that already holds something is refused in one line, exit 2, and left as it was; a
missing, empty or fresh folder and a resume in place are not (``vbc_trl.runs.given_folders``).
Through the recipes' real command lines (``recipe_runs.run_in_turn``) and the check itself."""

from __future__ import annotations

import pytest
from recipe_runs import run_in_turn, snapshot

from vbc_trl.recipes import CONFIG_DIR
from vbc_trl.runs.given_folders import check_given_folders


def _held(folder):
    """``folder`` holding a run: its checkpoint and state file."""
    (folder / "checkpoints").mkdir(parents=True)
    (folder / "checkpoints" / "epoch_000004.ckpt").write_bytes(b"another run's checkpoint")
    (folder / "state.json").write_text('{"state": "finished"}')
    return folder


def _refusal(argv, capsys, learner="ppo") -> str:
    with pytest.raises(SystemExit) as done:
        check_given_folders(CONFIG_DIR, learner, argv)
    assert done.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    return line


def test_a_run_into_a_folder_that_holds_a_run_is_refused_and_the_folder_left_as_it_was(tmp_path, capsys):
    folder = _held(tmp_path / "run")
    before = snapshot(folder)
    line = _refusal([f"hydra.run.dir={folder}", "seed=1"], capsys)
    assert line.startswith(f"error: hydra.run.dir={str(folder)!r} already holds results (2 entries, e.g. "
                           "checkpoints)"), line
    assert "resume=" in line
    assert snapshot(folder) == before


def test_a_local_sweep_into_a_folder_that_holds_results_is_refused(tmp_path, capsys):
    folder = tmp_path / "study"
    _held(folder / "seed0_0")
    line = _refusal(["-m", "seed=0,1", f"hydra.sweep.dir={folder}"], capsys, "reinforce")
    assert line.startswith(f"error: hydra.sweep.dir={str(folder)!r} already holds results (1 entry, e.g. seed0_0)")


def test_an_interpolated_folder_is_judged_where_it_resolves(tmp_path, capsys):
    _held(tmp_path / "runs" / "mine")
    line = _refusal([f"checkpoint.dir={tmp_path / 'runs'}", "hydra.run.dir=${checkpoint.dir}/mine"], capsys)
    assert f"hydra.run.dir={str(tmp_path / 'runs' / 'mine')!r}" in line


def test_a_resume_into_another_runs_folder_is_refused(tmp_path, capsys):
    ours = tmp_path / "ours" / "checkpoints" / "epoch_000002.ckpt"
    theirs = _held(tmp_path / "theirs")
    line = _refusal([f"resume={ours}", f"hydra.run.dir={theirs}"], capsys)
    assert f"hydra.run.dir={str(theirs)!r} already holds results" in line


@pytest.mark.parametrize("case", ["missing", "empty", "fresh", "in_place", "job_in_place"])
def test_a_folder_a_run_may_write_is_let_through_and_not_made(tmp_path, case):
    run = _held(tmp_path / "run")
    argv = {
        "missing": [f"hydra.run.dir={tmp_path / 'new'}"],
        "empty": [f"hydra.run.dir={tmp_path}/empty"],
        "fresh": [f"hydra.run.dir='${{vbc_unique_dir:{run}}}'"],
        "in_place": [f"resume={run / 'checkpoints' / 'epoch_000004.ckpt'}", f"hydra.run.dir={run}"],
        "job_in_place": [f"resume={run}", f"hydra.run.dir={run}"],
    }[case]
    if case == "empty":
        (tmp_path / "empty").mkdir()
    before = snapshot(tmp_path)
    check_given_folders(CONFIG_DIR, "ppo", argv)
    assert snapshot(tmp_path) == before


def test_the_recipes_refuse_a_held_folder_before_torch_loads_and_write_nothing(tmp_path):
    held = _held(tmp_path / "held")
    before = snapshot(held)
    (tmp_path / "cases").mkdir()
    results = run_in_turn(tmp_path / "cases", {
        "run": ("dspg", [f"hydra.run.dir={held}"]),
        "sweep": ("ppo", ["-m", "seed=0,1", f"hydra.sweep.dir={held}"]),
    })
    assert sorted(results) == ["run", "sweep"]
    for name, result in results.items():
        assert result["code"] == 2, (name, result)
        (line,) = result["stderr"].splitlines()
        assert line.startswith("error: hydra.") and "already holds results" in line, line
        assert not result["torch"], name
        assert result["written"] == [], (name, result["written"])
    assert snapshot(held) == before
