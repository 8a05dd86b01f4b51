"""A training run stopped from outside, through its real command line: SIGTERM, a Ctrl-C (SIGINT
to the whole process group, as a terminal sends it), a local worker killed with SIGKILL, and
the trainer itself killed with SIGKILL.

Each run is a tiny REINFORCE (two local workers, 32 frames a batch) that would go on for
minutes; the fault is injected once its checkpoint of epoch 2 is on disk, or, for a signal at
start-up, at one of three instants: as ``state.json`` appears (before the collector is
built), as the first worker process appears (while the workers spawn) and as the run's log
folder appears (the collector up, the first epoch not ended). What is checked: the exit code,
the one line that says what happened, no traceback, the checkpoint of the last complete epoch
(its epoch against the rows of the run's CSV log), no process of the run left (every child
the trainer had while it ran), and the run's ``state.json``; for a killed trainer, the run
read as ``died`` and what ``evaluate --run``, ``compare_learners`` and ``resume=`` make of it."""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import psutil
import pytest
from recipe_runs import ROOT, Runs, load_recipe, read_scalar, run_recipe_main

from vbc_trl.evaluation.result_paths import PathNamer, run_root
from vbc_trl.rl.checkpoint import read_checkpoint
from vbc_trl.runs.run_state import read_run_state

TINY = ["collector.num_workers=2", "env.batch_size=2", "collector.steps_per_batch=8", "env.max_steps=12",
        "eval.every=0", "logger.backend=csv", "checkpoint.every=2"]
ENDLESS = "collector.total_frames=3200000"   # 100,000 epochs: only a fault ends it
STARTUP_S = 180   # torch imported and two workers spawned, on a loaded machine
EXIT_S = 30       # from the fault to the run's exit


@pytest.fixture
def runs(tmp_path):
    runs = Runs(tmp_path, ROOT / "recipes" / "reinforce.py")
    yield runs
    runs.kill_all()


def _wait_for_checkpoint(proc, checkpoint_dir: Path, epoch: int = 2) -> Path:
    """The run directory, once its checkpoint of ``epoch`` is written."""
    deadline = time.monotonic() + STARTUP_S
    while time.monotonic() < deadline:
        found = list(checkpoint_dir.glob(f"*/checkpoints/epoch_{epoch:06d}.ckpt"))
        if found:
            return found[0].parents[1]
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before epoch {epoch}"
        time.sleep(0.2)
    pytest.fail(f"no checkpoint of epoch {epoch} within {STARTUP_S} s")


def _workers(pid: int) -> list[psutil.Process]:
    """The collector's worker processes of the run ``pid`` (multiprocessing spawns them)."""
    return [p for p in psutil.Process(pid).children(recursive=True)
            if any("spawn_main" in part for part in p.cmdline())]


def _ended(runs: Runs, name: str, proc) -> tuple:
    proc.wait(timeout=EXIT_S)
    return runs.wait(name)


def _alive(processes: list[psutil.Process], grace_s: float = 10.0) -> list[int]:
    """Those of ``processes`` still running after ``grace_s`` (multiprocessing's resource
    tracker, for one, exits only once it sees the run's end)."""
    deadline = time.monotonic() + grace_s
    while True:
        alive = []
        for p in processes:
            try:
                if p.status() != psutil.STATUS_ZOMBIE:
                    alive.append(p.pid)
            except psutil.NoSuchProcess:
                pass
        if not alive or time.monotonic() > deadline:
            return alive
        time.sleep(0.2)


def _state(run_dir: Path) -> dict:
    return json.loads((run_dir / "state.json").read_text())


@pytest.mark.parametrize(("signum", "to_group", "backend"), [
    pytest.param(signal.SIGTERM, False, "local", id="sigterm"),
    pytest.param(signal.SIGINT, True, "local", id="ctrl_c", marks=pytest.mark.long),
    pytest.param(signal.SIGINT, True, "ray", id="ctrl_c_ray", marks=pytest.mark.long)])
def test_a_signal_saves_the_last_complete_epoch_and_exits_with_its_code(runs, tmp_path, signum, to_group,
                                                                        backend):
    """With ``collector.backend=ray`` the run's private Ray cluster (its GCS, raylet and
    worker actors) is stopped too."""
    proc = runs.start("run", [*TINY, ENDLESS, f"collector.backend={backend}"], own_group=to_group)
    run_dir = _wait_for_checkpoint(proc, tmp_path / "run")
    assert _state(run_dir)["state"] == "running" and _state(run_dir)["pid"] == proc.pid
    spawned = psutil.Process(proc.pid).children(recursive=True)
    if backend == "local":
        assert len(_workers(proc.pid)) == 2
    else:
        assert any(p.name() == "raylet" for p in spawned)
    if to_group:
        os.killpg(proc.pid, signum)
    else:
        os.kill(proc.pid, signum)
    result = _ended(runs, "run", proc)

    name = signal.Signals(signum).name
    assert result.returncode == 128 + signum, result.stderr[-2000:]
    lines = re.findall(rf"interrupted by {name}: checkpoint (\S+) \(epoch (\d+)\)", result.stderr)
    assert len(lines) == 1, result.stderr[-2000:]
    path, epoch = Path(lines[0][0]), int(lines[0][1])
    for text in (result.stdout, result.stderr):
        assert "Traceback" not in text and "KeyboardInterrupt" not in text
    saved = read_checkpoint(path)
    assert saved["progress"]["epoch"] == epoch == saved["metrics"]["epoch"]
    assert len(read_scalar(run_dir, "train/return")) == epoch  # one log row per complete epoch
    assert _alive(spawned) == []
    state = _state(run_dir)
    assert (state["state"], state["signal"], state["checkpoint"], state["epoch"]) == ("interrupted", name,
                                                                                     str(path), epoch)


def test_a_killed_worker_is_one_line_naming_it_and_the_last_checkpoint(runs, tmp_path):
    proc = runs.start("run", [*TINY, ENDLESS])
    run_dir = _wait_for_checkpoint(proc, tmp_path / "run")
    spawned = psutil.Process(proc.pid).children(recursive=True)
    victim = _workers(proc.pid)[1]
    victim.kill()
    result = _ended(runs, "run", proc)

    assert result.returncode == 1, result.stderr[-2000:]
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert len(errors) == 1, result.stderr[-2000:]
    line = errors[0][errors[0].index("error:"):]
    found = re.fullmatch(r"error: collector worker (\d) \(pid (\d+)\) died: killed by SIGKILL; "
                         r"last checkpoint: (\S+)", line)
    assert found and int(found[2]) == victim.pid, line
    last = Path(found[3])
    assert last == max((run_dir / "checkpoints").glob("epoch_*.ckpt"))
    assert read_checkpoint(last)["progress"]["epoch"] >= 2
    assert "Traceback" not in result.stderr + result.stdout
    assert _alive(spawned) == []
    state = _state(run_dir)
    assert state["state"] == "failed" and state["error"] == line.removeprefix("error: ")


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_killed_worker_is_replaced_while_max_restarts_allows_and_the_run_finishes(runs, tmp_path):
    epochs = 400
    proc = runs.start("run", [*TINY, f"collector.total_frames={epochs * 32}", "collector.max_restarts=1"])
    run_dir = _wait_for_checkpoint(proc, tmp_path / "run")
    victim = _workers(proc.pid)[0]
    victim.kill()
    result = runs.wait("run").check()

    warnings = re.findall(r"warning: collector worker 0 \(pid (\d+)\) died: killed by SIGKILL; "
                          r"restarting the collector \(1/1\)", result.stderr)
    assert warnings == [str(victim.pid)], result.stderr[-2000:]
    final = run_dir / "checkpoints" / f"epoch_{epochs:06d}.ckpt"
    assert read_checkpoint(final)["progress"]["epoch"] == epochs
    assert len(read_scalar(run_dir, "train/return")) == epochs
    state = _state(run_dir)
    assert (state["state"], state["checkpoint"]) == ("finished", str(final))


#: When a start-up signal is sent: what the test waits for in the run's folder or among the
#: trainer's children.
INSTANTS = {
    "state_file": lambda proc, folder: any(folder.rglob("state.json")),
    "workers_spawning": lambda proc, folder: bool(_workers(proc.pid)),
    "first_epoch": lambda proc, folder: any(folder.rglob("logs/scalars")),
}
DSPG_TINY = ["collector.num_workers=2", "env.batch_size=2", "collector.episodes_per_epoch=2", "env.max_steps=12",
             "env.features=analytic", "eval.every=0", "logger.backend=csv", "optim.epochs=100000"]


def _signal_at(proc, folder: Path, instant: str, signum: int, to_group: bool) -> tuple[list, set]:
    """Send ``signum`` (to the process group with ``to_group``) once ``INSTANTS[instant]``
    holds; every child process the trainer had until it ended, and the PIDs of those that
    were collector workers."""
    seen: dict[int, psutil.Process] = {}
    workers: set[int] = set()

    def children():
        try:
            found = psutil.Process(proc.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return
        for p in found:
            if p.pid not in seen:
                seen[p.pid] = p
                workers.update({p.pid} & {w.pid for w in _workers(proc.pid)})

    deadline = time.monotonic() + STARTUP_S
    while not INSTANTS[instant](proc, folder):
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before {instant}"
        assert time.monotonic() < deadline, f"no {instant} within {STARTUP_S} s"
        children()
        time.sleep(0.02)
    children()
    if to_group:
        os.killpg(proc.pid, signum)
    else:
        os.kill(proc.pid, signum)
    while proc.poll() is None:
        children()
        time.sleep(0.05)
    return list(seen.values()), workers


#: In CI: SIGTERM as ``state.json`` appears and Ctrl-C while the workers spawn; the other
#: instants, the two-seed job and DSPG are ``long`` (run by hand).
IN_CI = {("state_file", signal.SIGTERM), ("workers_spawning", signal.SIGINT)}
START_UP = [pytest.param(recipe, instant, signum, seeds,
                         id=f"{recipe}-{instant}-{signal.Signals(signum).name}{'-seeds' if seeds else ''}",
                         marks=() if recipe == "reinforce" and not seeds and (instant, signum) in IN_CI
                         else pytest.mark.long)
            for recipe, instant, signum, seeds in [
    *[("reinforce", instant, signum, None) for instant in INSTANTS for signum in (signal.SIGTERM, signal.SIGINT)],
    ("reinforce", "state_file", signal.SIGTERM, "[0,1]"),
    ("dspg", "workers_spawning", signal.SIGINT, None),
]]


@pytest.mark.parametrize(("recipe", "instant", "signum", "seeds"), START_UP)
def test_a_signal_at_start_up_stops_the_run_once_its_workers_are_up(tmp_path, recipe, instant, signum, seeds):
    """Before the first epoch ends: no checkpoint yet, and the line says so; a signal while
    the first epoch runs may instead complete it and save it (the checkpoint of epoch 1).
    SIGINT goes to the process group, as a Ctrl-C: the workers hold it and print nothing."""
    runs = Runs(tmp_path, ROOT / "recipes" / f"{recipe}.py")
    overrides = DSPG_TINY if recipe == "dspg" else [*TINY, ENDLESS, "collector.steps_per_batch=200"]
    try:
        proc = runs.start("run", [*overrides, *([f"seeds={seeds}"] if seeds else [])], own_group=True)
        spawned, workers = _signal_at(proc, tmp_path / "run", instant, signum, to_group=signum == signal.SIGINT)
        result = runs.wait("run")
    finally:
        runs.kill_all()

    name = signal.Signals(signum).name
    assert result.returncode == 128 + signum, result.stderr[-2000:]
    lines = re.findall(rf"^interrupted by {name}: (no checkpoint yet|checkpoint (\S+) \(epoch 1\))$", result.stderr,
                       re.MULTILINE)
    assert len(lines) == 1, result.stderr[-2000:]
    for text in (result.stdout, result.stderr):
        assert "Traceback" not in text and "KeyboardInterrupt" not in text
    if instant != "first_epoch":
        assert lines[0][0] == "no checkpoint yet"
    saved = lines[0][1] or None
    run_dirs = [result.run_dir / f"seed{k}" for k in (0, 1)] if seeds else [result.run_dir]
    for run_dir in run_dirs:
        state = json.loads((run_dir / "state.json").read_text())
        assert (state["state"], state["signal"], state["checkpoint"]) == ("interrupted", name, saved)
        assert sorted(p.name for p in (run_dir / "checkpoints").glob("*.ckpt")) == ([Path(saved).name] if saved
                                                                                    else [])
    assert len(workers) == 2  # the workers came up, and none is left
    assert _alive(spawned) == []


def _leftover(run_dir: Path, epoch: int) -> Path:
    """A staging folder as a checkpoint write killed midway leaves it
    (``torchrl.checkpoint.Checkpoint.save``: ``.<name>.stage-<hex>/``)."""
    stage = run_dir / "checkpoints" / f".epoch_{epoch:06d}.ckpt.stage-{os.urandom(16).hex()}"
    (stage / "components").mkdir(parents=True)
    (stage / "components" / "part.json").write_text("{}")
    return stage


def test_a_killed_trainer_reads_died_and_is_refused_unless_allowed(runs, tmp_path, capsys):
    """SIGKILL to the trainer's process group mid-training: ``state.json`` keeps ``running``,
    which reads as ``died``, as does the same record naming a live program's PID or another
    boot. ``evaluate --run`` and ``compare_learners`` refuse the run in one line (exit 2), and
    evaluate takes its last checkpoint with ``--allow-incomplete``; ``resume=`` names it as
    died; each of them removes the staging folder a killed write left."""
    from vbc_trl.recipes import CONFIG_DIR
    from vbc_trl.runs.resume import continued_argv

    proc = runs.start("run", [*TINY, ENDLESS], own_group=True)
    run_dir = _wait_for_checkpoint(proc, tmp_path / "run")
    spawned = psutil.Process(proc.pid).children(recursive=True)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=EXIT_S)
    assert _alive(spawned) == []
    recorded = _state(run_dir)
    assert recorded["state"] == "running"
    state = read_run_state(run_dir)
    assert (state.state, state.reason) == ("died", f"its process {proc.pid} is gone")
    other = tmp_path / "other"
    other.mkdir()
    for change, reason in [({"pid": os.getpid()}, f"its PID {os.getpid()} is another program's now"),
                           ({"boot_id": "0" * 8 + "-0000-0000-0000-" + "0" * 12},
                            "it ran in an earlier boot of this machine")]:
        (other / "state.json").write_text(json.dumps({**recorded, **change}))
        assert (read_run_state(other).state, read_run_state(other).reason) == ("died", reason)

    last = max((run_dir / "checkpoints").glob("epoch_*.ckpt"))
    died = f"the run died (its process {proc.pid} is gone)"
    evaluate, out = load_recipe("evaluate"), tmp_path / "eval.json"
    flags = ["--run", run_dir, "--episodes", "2", "--policy", "", "--json", out]
    stage = _leftover(run_dir, 9)
    code, _, err = run_recipe_main(evaluate, flags, capsys)
    assert (code, err) == (2, f"error: --run {run_dir}: {died} and has not finished; pass --allow-incomplete to "
                              f"use its last checkpoint, {last}\n")
    assert not stage.exists()
    assert not out.exists()
    code, _, err = run_recipe_main(evaluate, [*flags, "--allow-incomplete"], capsys)
    assert code == 0, err[-2000:]
    assert err.count(f"note: --run {run_dir}: {died}; using its last checkpoint, {last}\n") == 1
    named = json.loads(out.read_text())["config"]["checkpoints"]
    assert [PathNamer().resolve(name, run_root([last])) for name in named] == [Path(last)]

    stage = _leftover(run_dir, 10)
    tuned = tmp_path / "tuned.json"
    code, _, err = run_recipe_main(load_recipe("compare_learners"), [run_dir, "--tune-baselines", tuned], capsys)
    assert (code, err) == (2, f"error: {run_dir.resolve()}: {died} and has not finished; pass --allow-incomplete "
                              f"to use its last checkpoint, {last.resolve()}\n")
    assert not stage.exists()
    assert not tuned.exists()

    stage = _leftover(run_dir, 11)
    argv = continued_argv(CONFIG_DIR, "reinforce", [f"resume={last}"])
    assert f"resume={last}" in argv
    assert capsys.readouterr().err == (f"note: resume={str(last)!r}: the run {run_dir} died (its process {proc.pid} "
                                         f"is gone); continuing it from {last.name}\n")
    assert not stage.exists()
    assert sorted((run_dir / "checkpoints").glob("epoch_*.ckpt"))[-1] == last  # the checkpoints kept
