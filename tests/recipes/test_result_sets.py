"""Whole result sets: every command that writes a result folder refuses one that holds files
unless ``--overwrite`` (one line, exit 2, nothing changed); with it the new set replaces the old
one whole, stale files gone and the folders inside (other sets) kept; ``evaluate.py`` killed
(SIGKILL) at random moments leaves the folder holding one complete set, old or new, once the
next write's recovery has run.

The kill test runs ``KILLS`` kills: 3 in CI, 36 with ``HYPOTHESIS_PROFILE=long`` (the project's
long profile, as for the property tests); ``-s`` prints what each kill left."""

from __future__ import annotations

import csv
import json
import os
import random
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from recipe_runs import ROOT, load_recipe, run_recipe_main, snapshot

from vbc_trl.evaluation.report import fmt
from vbc_trl.store.files import recover_folder

SCRIPT = ROOT / "recipes" / "evaluate.py"
FAST = ["--scenario", "random", "--episodes", "2", "--features", "analytic", "--policy", "c-jm",
        "--oracle-cache", "none"]
#: The files of a set of ``FAST`` (with its MCAP rollout).
SET_FILES = ["episodes.csv", "fig4.png", "fig4.svg", "results.csv", "results.json", "results.md",
             "rollout_C-JM.mcap"]
KILLS = 36 if os.environ.get("HYPOTHESIS_PROFILE") == "long" else 3
ENV = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg",
           PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def whole_set_seed(out: Path) -> int:
    """The seed of the one complete set in ``out``, checked: exactly its files (and folders,
    other sets), the list of files in ``results.md`` the files there, each method's row of
    ``results.md`` and its mean cycles in ``results.json`` the mean over ``episodes.csv``'s
    converged episodes of that method, the command in ``results.md`` the seed of
    ``results.json``, and the MCAP rollout readable to its summary."""
    files = sorted(p.name for p in out.iterdir() if p.is_file())
    assert files == SET_FILES, files
    md = (out / "results.md").read_text()
    assert sorted(re.findall(r"^- `([^`]+)`$", md, flags=re.M)) == SET_FILES
    doc = json.loads((out / "results.json").read_text())
    seed = doc["config"]["seed"]
    assert f"--seed {seed} " in md
    with (out / "episodes.csv").open(newline="") as f:
        episodes = list(csv.DictReader(f))
    assert len(episodes) == doc["config"]["episodes"] * len(doc["methods"])
    for method in doc["methods"]:
        cycles = [float(e["convergence_cycles"]) for e in episodes
                  if e["method"] == method["method"] and e["success"] == "True"]
        assert method["cycles_mean"] == pytest.approx(sum(cycles) / len(cycles))
        assert f"| {method['method']} | {method['episodes']} | {fmt(method['cycles_mean'])} |" in md
    with (out / "rollout_C-JM.mcap").open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count > 0
    return seed


def siblings(out: Path) -> list[str]:
    """What lies beside ``out`` under a name made from its own: the temporaries of writes."""
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


def evaluate(out: Path, seed: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(SCRIPT), *FAST, "--seed", str(seed), "--out", str(out),
                             "--overwrite"], cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)


# ------------------------------------------------------------------------------------------
# A folder that holds files is refused without --overwrite, by every command that writes one


def _old_set(out: Path) -> dict:
    (out / "nested").mkdir(parents=True)
    (out / "results.md").write_text("the previous set\n")
    (out / "rollout_OLD.mcap").write_bytes(b"a rollout of a method the new set does not have")
    (out / "nested" / "results.md").write_text("a set of its own\n")
    return snapshot(out)


REFUSERS = {  # recipe: (argv before the folder, the folder's flag)
    "evaluate": ([*FAST, "--out"], "--out"),
    "compare_learners": (["runs/", "--tune-baselines", "tuned.json", "--out"], "--out"),
    "preference_front": (["policy.ckpt", "--ladder", "results.json", "--out"], "--out"),
    "export": (["policy.ckpt"], "OUT_DIR"),
}


@pytest.mark.parametrize("recipe", list(REFUSERS))
def test_a_folder_with_files_is_refused_without_overwrite(recipe, tmp_path, capsys):
    out = tmp_path / "out"
    before = _old_set(out)
    argv, flag = REFUSERS[recipe]
    code, stdout, stderr = run_recipe_main(load_recipe(recipe), [*argv, out], capsys)
    assert code == 2 and stdout == ""
    assert stderr == f"error: {flag} '{out}' exists and is not empty: pass --overwrite to replace it\n"
    assert snapshot(out) == before and siblings(out) == []


@pytest.mark.parametrize("recipe", list(REFUSERS))
def test_a_file_is_refused_as_the_folder(recipe, tmp_path, capsys):
    out = tmp_path / "out"
    out.write_text("not a folder")
    argv, flag = REFUSERS[recipe]
    code, _, stderr = run_recipe_main(load_recipe(recipe), [*argv, out, "--overwrite"], capsys)
    assert code == 2 and stderr == f"error: {flag} '{out}' is a file: give a folder\n"
    assert out.read_text() == "not a folder"


def test_overwrite_replaces_the_set_whole_and_keeps_the_sets_inside(tmp_path, capsys):
    out = tmp_path / "out"
    _old_set(out)
    code, _, _ = run_recipe_main(load_recipe("evaluate"), [*FAST, "--seed", "3", "--out", out, "--overwrite"],
                                 capsys)
    assert code == 0
    assert whole_set_seed(out) == 3  # rollout_OLD.mcap and the old results.md are gone
    assert (out / "nested" / "results.md").read_text() == "a set of its own\n"
    assert siblings(out) == []


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_tuning_file_inside_the_folder_belongs_to_the_set(tmp_path, capsys, monkeypatch):
    """``scripts/make_results.sh`` keeps ``tuned.json`` beside the ladder's results: it is tuned
    into the set being written when missing or with ``--retune``, else read from the set it
    replaces and carried into the new one; the old set keeps its own until the swap."""
    from vbc_trl.evaluation import tuning

    for name, value in (("GAIN_GRID", 2), ("CEM_ROUNDS", 1), ("CEM_POPULATION", 2), ("CEM_ELITE", 1)):
        monkeypatch.setattr(tuning, name, value)
    out = tmp_path / "ladder"
    _old_set(out)
    argv = ["--scenario", "hard", "--policy", "c-jm", "--episodes", "2", "--tune-baselines", out / "tuned.json",
            "--tune-episodes", "2", "--out", out, "--overwrite", "--features", "analytic", "--oracle-cache", "none",
            "--no-mcap"]
    recipe = load_recipe("evaluate")
    texts = []
    for extra, tuned_now in (([], True), ([], False), (["--retune", "--seed", "1"], True)):
        code, _, err = run_recipe_main(recipe, [*argv, *extra], capsys)
        assert code == 0 and ("tuning the baselines of hard" in err) == tuned_now
        texts.append((out / "tuned.json").read_text())
        assert json.loads((out / "results.json").read_text())["tuning"] == json.loads(texts[-1])
        assert not (out / "rollout_OLD.mcap").exists() and siblings(out) == []
    assert texts[1] == texts[0]  # carried over, byte for byte
    assert json.loads(texts[2])["scenario"] == "hard"


# ------------------------------------------------------------------------------------------
# Killed mid-evaluation or mid-write: one whole set, old or new


def _staging(proc: subprocess.Popen, out: Path) -> list[Path]:
    return list(out.parent.glob(f".{out.name}.tmp-{proc.pid}-*"))


def _staged_files(proc: subprocess.Popen, out: Path) -> list[int]:
    """How many files of the set the staging folder of ``proc`` holds (``[]``: none there)."""
    for staging in _staging(proc, out):
        try:
            return [len([f for f in staging.iterdir() if f.name in SET_FILES])]
        except FileNotFoundError:  # swapped in meanwhile
            return []
    return []


def _wait_for_writing(proc: subprocess.Popen, out: Path) -> bool:
    """Wait until the process has started writing its set (its ``results.json`` is in the
    staging folder); ``False`` if it ended first."""
    while proc.poll() is None:
        if any((staging / "results.json").exists() for staging in _staging(proc, out)):
            return True
        time.sleep(0.001)
    return False


def _phases(proc: subprocess.Popen, out: Path) -> tuple[float, float, float]:
    """Seconds from the start of ``proc`` (just started) to its writing of the set, from there
    to the swap (its staging folder gone), and from there to its exit."""
    started = time.monotonic()
    assert _wait_for_writing(proc, out)
    writing = time.monotonic()
    while _staging(proc, out):
        time.sleep(0.001)
    swapped = time.monotonic()
    assert proc.wait(timeout=300) == 0
    return writing - started, swapped - writing, time.monotonic() - swapped


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_kill_at_any_moment_leaves_one_whole_set(tmp_path):
    """The first run's phases set the kill times (a third at any moment of the run, the rest
    from the start of the writing of the set to twice its length, past the swap); after each kill the folder holds one whole set,
    the previous one or the killed run's, and nothing is left beside it."""
    out = tmp_path / "results"
    to_writing, writing, to_exit = _phases(evaluate(out, seed=0), out)
    assert whole_set_seed(out) == 0 and siblings(out) == []

    rng = random.Random(0)
    current, seen = 0, []
    for kill in range(1, KILLS + 1):
        proc = evaluate(out, seed=kill)
        if kill % 3 == 1:
            time.sleep(rng.uniform(0, to_writing + writing + to_exit))
        elif _wait_for_writing(proc, out):
            time.sleep(rng.uniform(0, 2 * writing))
        staged = _staged_files(proc, out)
        proc.kill()
        code = proc.wait(timeout=300)
        left = siblings(out)
        missing = not out.exists()
        recover_folder(out)  # what the next write does first
        seed = whole_set_seed(out)
        assert seed in (current, kill) and siblings(out) == []
        outcome = "new set (finished)" if code == 0 else ("new set" if seed == kill else "old set")
        seen.append((kill, outcome, missing, left, staged))
        current = seed
    print(f"\nphases of a run: {to_writing:.2f} s to the writing of the set, {writing:.2f} s of writing, "
          f"{to_exit:.2f} s to the exit")
    for kill, outcome, missing, left, staged in seen:
        left = ", ".join(_kind(name) for name in left) or "nothing"
        staged = f"{staged[0]} of {len(SET_FILES)} files staged" if staged else "no staging folder"
        print(f"kill {kill}: {staged} at the kill; {outcome}; folder missing before recovery: {missing}; "
              f"beside it: {left}")


def _kind(sibling: str) -> str:
    """A sibling's name without its PID and random part: ``.results.tmp``, ``.results.old``."""
    return re.sub(r"-\d+-[0-9a-f]+$", "", sibling)
