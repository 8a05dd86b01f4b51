"""recipes/evaluate.py: bad input is one line and exit 2; results.{json,csv,md} hold the
methods, the paired comparison and the command; starts not visible are reported, not fatal;
the set is written before the report is printed, so a stdout closed early (``| true``,
``| head -2``) or in ASCII (``PYTHONIOENCODING=ascii``) ends with exit 0 and the set whole."""

from __future__ import annotations

import functools
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from recipe_runs import ROOT, load_recipe, run_recipe_main
from torchrl.data import Unbounded

from vbc_trl.recipes import CONFIG_DIR
from vbc_trl.rl.actors import make_dspg_actor
from vbc_trl.rl.checkpoint import save_checkpoint
from vbc_trl.store.options import ENVS_DIR

SCRIPT = ROOT / "recipes" / "evaluate.py"
run_main = functools.partial(run_recipe_main, load_recipe("evaluate"))  # (code, stdout, stderr)

FAST = ["--features", "analytic", "--no-mcap", "--oracle-cache", "none"]



@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    actor = make_dspg_actor(Unbounded(shape=(4,)), Unbounded(shape=(1,)), hidden=(20, 40))
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    env = {"make_env": {"scenario": "random", "features": "analytic", "dynamics": "on", "gain": 0.35},
           "observation_dim": 4, "action_dim": 1, "hidden": [20, 40], "std": 0.5}
    path = tmp_path_factory.mktemp("ckpt") / "epoch_000001.ckpt"
    return save_checkpoint(path, actor=actor, optimizer=optimizer, scheduler=scheduler,
                           progress={"epoch": 1}, config={}, env=env, metrics={})


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--scenario", "moon"], "scenario 'moon' is not known"),
        (["--policy", "x-jm"], "unknown policy name 'x-jm'"),
        (["--episodes", "0"], "argument --episodes: '0' is not allowed: must be an integer >= 1"),
        (["--checkpoint", "/nonexistent/epoch.ckpt"], "does not exist"),
        (["--policy", "", "--episodes", "1"], "no policy"),
        (["--starts", "/nonexistent/starts.csv"], "cannot read starts file"),
        (["--policy", "c-jm@fast"], "cannot parse the gain 'fast'"),
        (["--policy", "c-jm@-0.5"], "is not allowed: must be >= 0"),
        (["--policy", "c-jm@adaptive:0.4:4:30"], "L0=0.4 < LINF=4"),
        (["--policy", "c-jm@0.5+turbo"], "cannot parse '+turbo'"),
        (["--policy", "a-jm@adaptive:4:0.4"], "needs three numbers"),
        (["--tune-baselines", "/dev/null"], "cannot read the tuned baselines file"),
        (["--run", "/nonexistent/run"], "--run /nonexistent/run: no such run directory or checkpoint"),
        (["--features", "pixels"], "argument --features: invalid choice: 'pixels'"),
        (["--retune"], "--retune needs --tune-baselines FILE.json"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    code, out, err = run_main([*argv, *FAST], capsys)
    assert code == 2
    assert err.startswith("error: ") and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (bytes(range(256)), "line 2: byte 0x80 is not UTF-8 text; expected a CSV file with columns x_m,y_m,yaw_deg"),
        (b"x_m,y_m,yaw_deg\n0,0,1e308\n", "line 2: yaw_deg='1e308' is not allowed: must be a number in [-180, 180]"),
    ],
)
def test_a_binary_or_out_of_range_start_file_is_one_line_naming_it(tmp_path, capsys, data, message):
    starts = tmp_path / "starts.csv"
    starts.write_bytes(data)
    code, _, err = run_main(["--starts", str(starts), *FAST], capsys)
    assert code == 2
    assert err.strip() == f"error: {starts} {message}"


def test_a_folder_or_file_that_is_not_a_run_exits_2(tmp_path, capsys):
    (tmp_path / "checkpoints").mkdir()
    code, _, err = run_main(["--run", str(tmp_path), *FAST], capsys)
    assert code == 2 and err == f"error: --run {tmp_path}: no .hydra/config.yaml, not a training run's directory\n"
    (tmp_path / "notes.txt").write_text("not a checkpoint\n")
    code, _, err = run_main(["--run", str(tmp_path / "notes.txt"), *FAST], capsys)
    assert code == 2 and "is not a readable vbc-trl checkpoint" in err and len(err.splitlines()) == 1


def test_help_documents_every_flag_with_trainings_names_and_defaults():
    """Every flag has a help text; the settings a run gives name their training key and
    their default, which is training's own evaluation's (``config/common.yaml``)."""
    evaluate = load_recipe("evaluate")
    parser = evaluate.make_parser(evaluate.training_defaults())
    assert all(action.help for action in parser._actions)
    proc = subprocess.run([sys.executable, "-m", "vbc_trl.recipes.evaluate", "--help"], capture_output=True,
                          text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0
    text = " ".join(proc.stdout.split())
    common = yaml.safe_load((Path(CONFIG_DIR) / "common.yaml").read_text())
    for key in ("scenario", "features"):
        assert f"--{key}" in text and f"env.{key}:" in text
        assert f"else {common['eval'][key]}, training's eval.{key}" in text
    assert "env.gain:" in text and "env.dynamics:" in text and "--run RUN" in text


def test_bad_csv_row_names_its_line_from_the_command_line(tmp_path):
    starts = tmp_path / "starts.csv"
    starts.write_text("x_m,y_m,yaw_deg\n0.0289,0.062,0.07\n0.1,oops,3\n")
    proc = subprocess.run([sys.executable, str(SCRIPT), "--starts", str(starts), *FAST],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {starts} line 3: y_m='oops' is not a number"


def test_results_files_hold_methods_comparison_and_command(tmp_path, checkpoint, capsys):
    out = tmp_path / "out"
    argv = ["--checkpoint", str(checkpoint), "--policy", "c-jm,a-jm", "--episodes", "2",
            "--scenario", "random", "--out", str(out), *FAST]
    code, stdout, _ = run_main(argv, capsys)
    assert code == 0
    assert "VBC-DSPG" in stdout and "C-JM" in stdout and "P(improvement)" in stdout
    doc = json.loads((out / "results.json").read_text())
    assert [m["method"] for m in doc["methods"]] == ["VBC-DSPG", "C-JM", "A-JM"]
    assert {(c["method"], c["baseline"]) for c in doc["comparisons"]} == {
        ("VBC-DSPG", "C-JM"), ("VBC-DSPG", "A-JM")}
    for c in doc["comparisons"]:
        assert {"mean", "ci_low", "ci_high", "prob_improvement", "pairs"} <= c.keys()
    assert len(doc["episodes"]) == 6
    csv_text = (out / "results.csv").read_text()
    assert all(m in csv_text for m in ("VBC-DSPG", "C-JM", "A-JM"))
    md = (out / "results.md").read_text()
    assert "python recipes/evaluate.py --checkpoint" in md and "| A-JM |" in md
    assert "Paired comparison" in md
    for name in ("fig4", "mix"):
        assert (out / f"{name}.png").is_file() and (out / f"{name}.svg").is_file()
    assert not list(out.glob("*.mcap"))  # --no-mcap


def test_json_and_out_write_one_schema_with_the_floor_and_the_oracle_as_method_rows(tmp_path, checkpoint, capsys):
    from vbc_trl.evaluation.report import SCHEMA_VERSION

    out, single = tmp_path / "out", tmp_path / "single.json"
    argv = ["--checkpoint", str(checkpoint), "--policy", "a-jm", "--episodes", "2", "--scenario", "random",
            "--floor", "--oracle", "--oracle-episodes", "1", "--oracle-beam", "1", "--out", str(out),
            "--json", str(single), *FAST]
    code, _, err = run_main(argv, capsys)
    assert code == 0, err
    written, alone = json.loads((out / "results.json").read_text()), json.loads(single.read_text())
    assert written["schema_version"] == SCHEMA_VERSION
    assert alone["schema_version"] == SCHEMA_VERSION
    assert alone["methods"] == written["methods"]
    assert [(m["kind"], m["method"].split(":")[0]) for m in alone["methods"]] == [
        ("method", "VBC-DSPG"), ("method", "A-JM"), ("bound", "oracle (bound)"), ("floor", "floor")]
    assert alone == written  # one document: the comparisons, the oracle, the episodes too


def test_results_name_the_checkpoints_from_the_run_root_not_the_machine(tmp_path, checkpoint, capsys, monkeypatch):
    """A run root outside the current directory: the files name its checkpoints ``RUNS/...``
    (in the settings, the command and the method names of several checkpoints), which resolve
    back to them with the root put in place, and no path of the machine."""
    from vbc_trl.evaluation.result_paths import PathNamer

    monkeypatch.chdir(ROOT)
    runs = tmp_path / "scratch" / "runs"
    placed = [runs / f"ppo_random_seed{seed}" / "checkpoints" / "epoch_000001.ckpt" for seed in (0, 1)]
    for path in placed:
        path.parent.mkdir(parents=True)
        path.write_bytes(checkpoint.read_bytes())
    out = tmp_path / "out"
    argv = ["--checkpoint", str(placed[0]), "--checkpoint", str(placed[1]), "--policy", "", "--episodes", "1",
            "--scenario", "random", "--out", str(out), "--json", str(tmp_path / "single.json"), *FAST]
    code, _, err = run_main(argv, capsys)
    assert code == 0, err
    absolute = re.compile(r"(?<![\w.])(" + re.escape(str(tmp_path)) + "|" + re.escape(str(ROOT)) + ")")
    for path in (out / "results.json", out / "results.md", tmp_path / "single.json"):
        assert not absolute.search(path.read_text()), path  # "../../tmp/...": relative, from the clone
    doc = json.loads((out / "results.json").read_text())
    named = doc["config"]["checkpoints"]
    assert named == [f"RUNS/ppo_random_seed{seed}/checkpoints/epoch_000001.ckpt" for seed in (0, 1)]
    assert [m["method"] for m in doc["methods"]] == [f"VBC-DSPG:{name}" for name in named]
    for name, path in zip(named, placed, strict=True):
        assert PathNamer(ROOT).resolve(name, runs).samefile(path)
    command = shlex.split(doc["command"])
    assert [command[i + 1] for i, token in enumerate(command) if token == "--checkpoint"] == named
    assert (ROOT / command[command.index("--out") + 1]).resolve() == out.resolve()  # relative to the clone


@pytest.mark.parametrize("scenario", ["paper", "visp_tutorial"])
def test_scenario_whose_start_does_not_see_the_target_exits_2(scenario, tmp_path, capsys):
    """A scenario file whose own start sees no target is an error of the input, not a skip."""
    spec = yaml.safe_load((ENVS_DIR / f"{scenario}.yaml").read_text())
    if "translation_m" in spec["start"]:
        spec["start"]["translation_m"] = [3.0, 0.0, 1.0]
    else:
        spec["start"].update(x_m=6.0, y_m=6.0)
    path = tmp_path / f"{scenario}_blind.yaml"
    path.write_text(yaml.safe_dump(spec))
    code, out, err = run_main(["--scenario", str(path), "--policy", "c-jm", "--episodes", "1", *FAST], capsys)
    assert code == 2, err
    assert err.startswith("error: ") and "does not see all" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_start_not_visible_is_reported_not_fatal(tmp_path, capsys):
    starts = tmp_path / "starts.csv"
    starts.write_text("x_m,y_m,yaw_deg\n0.0289,0.062,0.07\n5.0,5.0,0\n0.1,0.1,5\n")
    out = tmp_path / "out"
    code, stdout, err = run_main(["--policy", "a-jm", "--starts", str(starts), "--out", str(out),
                                  *FAST], capsys)
    assert code == 0
    assert f"{starts} line 3" in err and "not visible" in err
    doc = json.loads((out / "results.json").read_text())
    assert doc["methods"][0]["episodes"] == 2
    assert doc["skipped_starts"] == [
        {"line": 3, "x_m": 5.0, "y_m": 5.0, "yaw_deg": 0.0, "reason": "not visible"}]
    assert "| 3 | 5 | 5 | 0 | not visible |" in (out / "results.md").read_text()


def test_sweep_oracle_and_mcap(tmp_path, checkpoint, capsys):
    """--sweep adds the constant-x policies and the Pareto plot, --oracle the bound row and
    the learned share, and the MCAP rollout is rendered even in an analytic evaluation."""
    out = tmp_path / "out"
    argv = ["--checkpoint", str(checkpoint), "--policy", "a-jm", "--episodes", "2",
            "--scenario", "paper", "--sweep", "--oracle", "--oracle-episodes", "1",
            "--oracle-beam", "1", "--oracle-cache", str(tmp_path / "cache"),
            "--features", "analytic", "--out", str(out)]
    code, stdout, _ = run_main(argv, capsys)
    assert code == 0
    doc = json.loads((out / "results.json").read_text())
    names = [m["method"] for m in doc["methods"]]
    from vbc_trl.evaluation.compare import sweep_families

    families = sweep_families()
    assert names[:2] == ["VBC-DSPG", "A-JM"] and "const:0.3" in names and "c-jm@0.35" in names
    assert len(names) == 2 + sum(len(m) for m in families.values()) + 1
    assert set(doc["frontier"]["families"]) == set(families)
    assert doc["methods"][-1]["method"].startswith("oracle (bound)")
    assert doc["methods"][-1]["kind"] == "bound"
    assert "share" in doc["oracle"]["share_of_gain"]["VBC-DSPG"]
    assert (out / "pareto.png").is_file()
    for name in ("VBC-DSPG", "A-JM"):
        assert (out / f"rollout_{name}.mcap").stat().st_size > 10_000  # JPEG frames inside
    assert list((tmp_path / "cache").glob("oracle-paper-0-2-*.json"))


def test_the_ladder_tuned_baselines_floor_and_gain_oracle(tmp_path, capsys, monkeypatch):
    """--tune-baselines tunes on training starts and writes the file (read back on the next
    run), adds the tuned constant and adaptive gains and compares every method with the
    latter; --floor adds the floor row; --oracle searches mix and gain schedules."""
    from vbc_trl.evaluation import tuning

    for name, value in (("GAIN_GRID", 4), ("CEM_ROUNDS", 1), ("CEM_POPULATION", 4), ("CEM_ELITE", 2)):
        monkeypatch.setattr(tuning, name, value)
    tuned = tmp_path / "tuned.json"
    argv = ["--scenario", "hard", "--policy", "c-jm@adaptive:4:0.4:30", "--episodes", "3",
            "--tune-baselines", str(tuned), "--tune-episodes", "3", "--floor", "--oracle",
            "--oracle-episodes", "1", "--oracle-beam", "1", "--out", str(tmp_path / "out"), *FAST]
    code, stdout, err = run_main(argv, capsys)
    assert code == 0 and tuned.is_file() and "tuning the baselines of hard" in err
    doc = json.loads((tmp_path / "out" / "results.json").read_text())
    names = [m["method"] for m in doc["methods"]]
    best = json.loads(tuned.read_text())["best_adaptive"]["name"]
    assert names[:3] == ["c-jm@adaptive:4:0.4:30", f"tuned {json.loads(tuned.read_text())['best_constant']['name']}",
                         f"tuned {best}"]
    assert doc["methods"][-1]["kind"] == "floor" and len(doc["floor"]) == 3
    assert {c["baseline"] for c in doc["comparisons"]} == {f"tuned {best}"}
    assert doc["oracle"]["search"]["space"] == "mix_gain" and doc["oracle"]["baseline"] == f"tuned {best}"
    floor = doc["floor"]
    for m in doc["methods"]:
        if m["kind"] == "method" and m["successes"]:
            assert m["cycles_mean"] >= np.mean(floor) - 1e-9
    # a second run reads the file; one tuned for another scenario is refused
    code, _, err = run_main([*argv[:2], "--policy", "", *argv[4:8], *FAST], capsys)
    assert code == 0 and "tuning the baselines" not in err
    code, _, err = run_main(["--scenario", "paper", "--tune-baselines", str(tuned), *FAST], capsys)
    assert code == 2 and "tuned for scenario 'hard', not 'paper'" in err


#: A fast evaluation with its MCAP rollout, as a command line.
COMMAND = [sys.executable, str(SCRIPT), "--scenario", "random", "--episodes", "2", "--features", "analytic",
           "--policy", "c-jm", "--oracle-cache", "none"]
SET_FILES = ["episodes.csv", "fig4.png", "fig4.svg", "results.csv", "results.json", "results.md",
             "rollout_C-JM.mcap"]
ENV = dict(os.environ, MPLBACKEND="Agg", OMP_NUM_THREADS="1",
           PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))


def test_a_stdout_closed_before_the_report_ends_quietly_with_the_set_written(tmp_path):
    """``evaluate.py ... --out DIR | true``: the reader is gone before anything is printed."""
    proc = subprocess.Popen([*COMMAND, "--out", str(tmp_path / "out")], cwd=ROOT, env=ENV,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=600) == 0, stderr[-3000:]
    assert "Traceback" not in stderr
    assert "Error" not in stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == SET_FILES


def test_a_reader_that_stops_after_two_lines_leaves_exit_0_and_the_set(tmp_path):
    """``evaluate.py ... --out DIR | head -2`` under ``pipefail``: both ends exit 0."""
    out = tmp_path / "out"
    done = subprocess.run(["bash", "-c", f'set -o pipefail; {shlex.join([*COMMAND, "--out", str(out)])} | head -2'],
                          cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.splitlines()[0] == "scenario=random features=analytic dynamics=on episodes=2 seed=0"
    assert len(done.stdout.splitlines()) == 2
    assert "Traceback" not in done.stderr
    assert sorted(p.name for p in out.iterdir()) == SET_FILES


def test_an_ascii_stdout_gets_the_tables_with_ascii_marks_and_the_set_its_own(tmp_path):
    out = tmp_path / "out"
    done = subprocess.run([*COMMAND, "--out", str(out), "--json", str(tmp_path / "out.json")], cwd=ROOT,
                          env=dict(ENV, PYTHONIOENCODING="ascii"), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "]* " in done.stdout
    assert "\n* an interval over fewer than 10 values" in done.stdout
    assert "\u2020" in (out / "results.md").read_text(encoding="utf-8")  # the file keeps its mark
    assert sorted(p.name for p in out.iterdir()) == SET_FILES
    assert json.loads((tmp_path / "out.json").read_text())["methods"][0]["method"] == "C-JM"
