"""The run browser on real runs made by the real recipes: a finished DSPG run (the session's
``small_run``), a two-seed REINFORCE job stopped by SIGTERM (listed as a job with its two
interrupted seeds) and a DSPG run whose trainer was killed with SIGKILL (``died``), each row
checked against the run's own files (``state.json``, the CSV log, the checkpoints' names and
the metrics and progress each checkpoint holds); ``--json`` agreeing with the table; an
unreadable and a foreign folder; bad ``DIR``."""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import time
from pathlib import Path

import pytest
import yaml
from recipe_runs import ROOT, Runs, read_scalar

from vbc_trl.rl.checkpoint import read_checkpoint
from vbc_trl.runs import browser

ENDLESS = ["env.batch_size=2", "env.max_steps=12", "collector.num_workers=1", "eval.every=0",
           "logger.backend=csv", "checkpoint.every=2", "checkpoint.keep_last=0"]
STARTUP_S = 300   # torch imported and the first epochs done, on a loaded machine
EXIT_S = 60


def _wait_for(proc, folder: Path, pattern: str, count: int) -> list[Path]:
    deadline = time.monotonic() + STARTUP_S
    while time.monotonic() < deadline:
        found = sorted(folder.glob(pattern))
        if len(found) >= count:
            return found
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before {pattern}"
        time.sleep(0.2)
    pytest.fail(f"no {pattern} within {STARTUP_S} s")


@pytest.fixture(scope="module")
def listed(tmp_path_factory, small_run):
    """A folder of runs: ``finished`` (a copy of ``small_run``), the two-seed REINFORCE job
    stopped by SIGTERM once both seeds have their checkpoint of epoch 2, and the DSPG run
    killed with SIGKILL (its process group) once it has its checkpoint of epoch 2. Yields
    the folder and the killed trainer's PID."""
    root = tmp_path_factory.mktemp("browser")
    folder = root / "listed"
    job = Runs(root, ROOT / "recipes" / "reinforce.py")
    dspg = Runs(root, ROOT / "recipes" / "dspg.py")
    try:
        term = job.start("job", [*ENDLESS, "seeds=[0,1]", "collector.steps_per_batch=8",
                                 "collector.total_frames=3200000"], folder, own_group=True)
        kill = dspg.start("killed", [*ENDLESS, "collector.episodes_per_epoch=2", "optim.epochs=100000"], folder,
                          own_group=True)
        _wait_for(kill, folder, "random_seed0_*/checkpoints/epoch_000002.ckpt", 1)
        os.killpg(kill.pid, signal.SIGKILL)
        kill.wait(timeout=EXIT_S)
        _wait_for(term, folder, "reinforce_*/seed*/checkpoints/epoch_000002.ckpt", 2)
        os.kill(term.pid, signal.SIGTERM)
        assert job.wait("job").returncode == 128 + signal.SIGTERM
    finally:
        job.kill_all()
        dspg.kill_all()
    shutil.copytree(small_run, folder / "finished")
    yield folder, kill.pid


def _json(folder: Path, capsys) -> dict:
    assert browser.main([str(folder), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _table(folder: Path, capsys) -> str:
    assert browser.main([str(folder)]) == 0
    out = capsys.readouterr().out
    assert "\r" not in out
    return out


def _runs_by_name(document: dict) -> dict[str, dict]:
    found = {}
    for entry in document["entries"]:
        for run in entry.get("runs", [entry]):
            found[str(Path(run["path"]).relative_to(document["root"]))] = run
    return found


def _best_by_return(run_dir: Path) -> Path:
    """The checkpoint with the highest ``train/return`` by the metrics each one holds (the
    earliest of equals), as the run's writer ranks a run without evaluation."""
    held = {path: read_checkpoint(path)["metrics"]["train/return"]
            for path in sorted((run_dir / "checkpoints").glob("epoch_*.ckpt"))}
    return max(held, key=lambda path: (held[path], -int(path.stem.split("_")[1])))


def _check_against_files(run: dict, run_dir: Path) -> None:
    """The row's epoch, frames, last metrics and checkpoints, from the run's own files."""
    returns = read_scalar(run_dir, "train/return")
    checkpoints = sorted((run_dir / "checkpoints").glob("epoch_*.ckpt"))
    assert run["frames"] == returns[-1][0]
    last = returns[-1][1]  # NaN for an epoch in which no episode ended: null in the JSON
    assert run["metrics"]["train/return"] == (pytest.approx(last) if math.isfinite(last) else None)
    assert run["last_checkpoint"] == str(checkpoints[-1])
    assert run["best_checkpoint"]["checkpoint"] == str(_best_by_return(run_dir))
    assert run["best_by"] == ["train/return"]
    config = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())
    assert (run["scenario"], run["seed"]) == (config["env"]["scenario"], config["seed"])


def test_a_finished_run_is_listed_from_its_files(listed, capsys):
    folder, _ = listed
    run = _runs_by_name(_json(folder, capsys))["finished"]
    run_dir = folder / "finished"
    state = json.loads((run_dir / "state.json").read_text())
    assert (run["kind"], run["learner"], run["state"]) == ("run", "dspg", "finished")
    assert run["epoch"] == state["epoch"] == 2
    final = read_checkpoint(run_dir / "checkpoints" / "epoch_000002.ckpt")
    assert run["frames"] == final["progress"]["frames"]
    _check_against_files(run, run_dir)


def test_a_job_stopped_by_sigterm_is_listed_with_its_interrupted_seeds(listed, capsys):
    folder, _ = listed
    document = _json(folder, capsys)
    (job,) = [entry for entry in document["entries"] if entry["kind"] == "job"]
    job_dir = Path(job["path"])
    assert (job["learner"], job["seeds"]) == ("reinforce", [0, 1])
    assert [Path(run["path"]) for run in job["runs"]] == [job_dir / "seed0", job_dir / "seed1"]
    for seed, run in enumerate(job["runs"]):
        run_dir = job_dir / f"seed{seed}"
        state = json.loads((run_dir / "state.json").read_text())
        assert (run["state"], run["recorded"]["signal"]) == ("interrupted", "SIGTERM")
        assert (run["learner"], run["seed"]) == ("reinforce", seed)
        assert run["epoch"] == state["epoch"] == len(read_scalar(run_dir, "train/return"))
        assert run["last_checkpoint"] == state["checkpoint"]
        assert run["frames"] == read_checkpoint(state["checkpoint"])["progress"]["frames"]
        _check_against_files(run, run_dir)
    assert job["runs"][0]["epoch"] == job["runs"][1]["epoch"]  # one job: every seed stopped at one epoch


def test_a_sigkilled_run_is_listed_died_from_its_files(listed, capsys):
    folder, pid = listed
    runs = _runs_by_name(_json(folder, capsys))
    (name,) = [n for n in runs if n.startswith("random_seed0_")]
    run, run_dir = runs[name], folder / name
    assert json.loads((run_dir / "state.json").read_text())["state"] == "running"
    assert (run["state"], run["state_detail"]) == ("died", f"died (its process {pid} is gone)")
    assert run["learner"] == "dspg"
    assert run["epoch"] == len(read_scalar(run_dir, "train/return"))  # a fresh run: one log row an epoch
    _check_against_files(run, run_dir)
    table = _table(folder, capsys)
    assert f"{name}: the run died (its process {pid} is gone)" in table.splitlines()


def _parse(table: str) -> dict[str, dict[str, str]]:
    """The table's rows by their RUN cell (a job's seeds as ``<job>/seed<k>``), each cell
    under its column's name."""
    lines = table.split("\n\n")[0].splitlines()
    header = lines[0].split()
    assert tuple(header) == browser.COLUMNS
    rows, job = {}, None
    for line in lines[1:]:
        cells = line.split()
        assert len(cells) == len(header), line
        if line.startswith("  "):
            cells[0] = f"{job}/{cells[0]}"
        elif cells[4] == "job":
            job = cells[0]
        rows[cells[0]] = dict(zip(header, cells, strict=True))
    return rows


def _cell(value) -> str:
    if value is None:
        return "-"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def test_the_json_says_what_the_table_says(listed, capsys):
    folder, _ = listed
    document = _json(folder, capsys)
    assert (document["schema"], document["schema_version"], document["root"]) == ("vbc-runs", 1, str(folder))
    rows = _parse(_table(folder, capsys))
    runs = _runs_by_name(document)
    assert set(runs) <= set(rows)
    assert len(runs) == 4
    for name, run in runs.items():
        row = rows[name]
        assert [row[c] for c in ("LEARNER", "SCENARIO", "SEED", "STATE", "EPOCH", "FRAMES")] == [
            run["learner"], run["scenario"], str(run["seed"]), run["state"], str(run["epoch"]), str(run["frames"])]
        assert [row[c] for c in browser.TABLE_METRICS] == [_cell(run["metrics"].get(k))
                                                           for k in browser.TABLE_METRICS.values()]
        assert row["LAST"] == Path(run["last_checkpoint"]).name
        assert row["BEST"] == Path(run["best_checkpoint"]["checkpoint"]).name


def test_a_damaged_and_a_foreign_folder_are_listed_unreadable_with_the_reason(small_run, tmp_path, capsys):
    shutil.copytree(small_run, tmp_path / "damaged")
    (tmp_path / "damaged" / "state.json").write_text('{"state": "runn')
    (tmp_path / "notes" / "old").mkdir(parents=True)
    (tmp_path / "notes" / "old" / "todo.txt").write_text("a folder of something else")
    shutil.copytree(small_run, tmp_path / "good")
    document = _json(tmp_path, capsys)
    kinds = {Path(e["path"]).name: (e["kind"], e.get("reason")) for e in document["entries"]}
    assert kinds["good"] == ("run", None)
    assert kinds["damaged"] == ("unreadable", f"{tmp_path / 'damaged' / 'state.json'} is no run state vbc-trl "
                                              "writes: a JSON object of at most 65536 bytes whose state is one of "
                                              "running, finished, interrupted, failed")
    assert kinds["notes"] == ("unreadable", browser.NO_RUN)
    lines = _table(tmp_path, capsys).splitlines()
    assert f"notes: unreadable: {browser.NO_RUN}" in lines
    assert re.fullmatch(r"damaged +- +- +- +unreadable( +-)+", lines[1])


@pytest.mark.parametrize("make", ["missing", "file"])
def test_a_bad_dir_is_one_line_naming_it_and_exit_2(tmp_path, capsys, make):
    path = tmp_path / "runs"
    if make == "file":
        path.write_text("not a folder")
    with pytest.raises(SystemExit) as exit_:
        browser.main([str(path)])
    what = "does not exist" if make == "missing" else "is not a folder"
    assert exit_.value.code == 2
    assert capsys.readouterr().err == (f"error: DIR {str(path)!r} {what}: give a folder of training runs (default: "
                                       "runs, the recipes' checkpoint.dir)\n")


def test_without_dir_the_folder_the_recipes_write_to(small_run, tmp_path, monkeypatch, capsys):
    common = yaml.safe_load((ROOT / "vbc_trl" / "recipes" / "config" / "common.yaml").read_text())
    assert browser.DEFAULT_DIR == common["checkpoint"]["dir"]
    shutil.copytree(small_run, tmp_path / browser.DEFAULT_DIR / "a_run")
    monkeypatch.chdir(tmp_path)
    assert browser.main([]) == 0
    assert _parse(capsys.readouterr().out)["a_run"]["STATE"] == "finished"


def test_a_dir_that_is_a_run_lists_that_run(small_run, capsys):
    (entry,) = _json(small_run, capsys)["entries"]
    assert (entry["kind"], entry["path"], entry["state"], entry["learner"]) == ("run", str(small_run), "finished",
                                                                               "dspg")
    assert _parse(_table(small_run, capsys))["."]["STATE"] == "finished"
