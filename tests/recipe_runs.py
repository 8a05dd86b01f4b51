"""Recipe runs through their real command lines, for the recipe tests: subprocesses started
together and waited for by name, and readers of what a run leaves behind."""

from __future__ import annotations

import csv
import importlib
import json
import os
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 600


@dataclass
class Result:
    returncode: int
    stdout: str
    stderr: str
    checkpoint_dir: Path

    @property
    def run_dir(self) -> Path:
        runs = [p for p in self.checkpoint_dir.iterdir() if p.is_dir() and p.name != "existing_run"]
        assert len(runs) == 1, runs
        return runs[0]

    def check(self) -> Result:
        assert self.returncode == 0, f"exit {self.returncode}\n{self.stderr[-4000:]}"
        return self


class Runs:
    """Subprocesses of the recipe ``recipe`` started at once and waited for by name."""

    def __init__(self, root: Path, recipe: Path) -> None:
        self.root = root
        self.recipe = recipe
        self._procs: dict[str, tuple[subprocess.Popen, Path, Path, Path]] = {}
        self._results: dict[str, Result] = {}
        self._lock = threading.Lock()
        self._env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1",
                         PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
                         HYDRA_FULL_ERROR="0")
        self._env.pop("PYTHONWARNINGS", None)

    def start(self, name: str, overrides: list[str], checkpoint_dir: Path | None = None, *,
              own_group: bool = False) -> subprocess.Popen:
        """Start run ``name``; with ``own_group`` it leads a process group of its own (as a
        terminal's foreground job, which a Ctrl-C reaches whole)."""
        checkpoint_dir = checkpoint_dir or self.root / name
        out, err = self.root / f"{name}.stdout", self.root / f"{name}.stderr"
        cmd = [sys.executable, str(self.recipe), *overrides, f"checkpoint.dir={checkpoint_dir}"]
        with out.open("w") as fo, err.open("w") as fe:
            proc = subprocess.Popen(cmd, cwd=ROOT, env=self._env, stdout=fo, stderr=fe,
                                    stdin=subprocess.DEVNULL, process_group=0 if own_group else None)
        with self._lock:
            self._procs[name] = (proc, out, err, checkpoint_dir)
        return proc

    def wait(self, name: str) -> Result:
        with self._lock:
            if name in self._results:
                return self._results[name]
            proc, out, err, checkpoint_dir = self._procs[name]
        try:
            proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            pytest.fail(f"recipe run {name!r} did not finish within {TIMEOUT_S} s")
        result = Result(proc.returncode, out.read_text(), err.read_text(), checkpoint_dir)
        with self._lock:
            self._results[name] = result
        return result

    def resume_when_done(self, base: str, name: str, overrides: list[str], epoch: int = 2) -> None:
        """Start run ``name`` with ``overrides`` resumed from run ``base``'s checkpoint of
        ``epoch`` as soon as ``base`` ends (from a thread; ``resumed`` waits for it)."""
        def start_when_done():
            try:
                done = self.wait(base)
                ckpt = done.run_dir / "checkpoints" / f"epoch_{epoch:06d}.ckpt"
                if done.returncode == 0 and ckpt.exists():
                    self.start(name, [*overrides, f"resume={ckpt}"])
            except BaseException as err:  # raised again by ``resumed``
                self._resume_errors.append(err)

        self._resume_errors: list[BaseException] = []
        self._resume_thread = threading.Thread(target=start_when_done, daemon=True)
        self._resume_thread.start()

    def resumed(self, name: str) -> Result:
        """The result of the run ``resume_when_done`` started."""
        self._resume_thread.join(timeout=TIMEOUT_S)
        if self._resume_errors:
            raise self._resume_errors[0]
        return self.wait(name)

    def kill_all(self) -> None:
        if hasattr(self, "_resume_thread"):
            self._resume_thread.join(timeout=TIMEOUT_S)
        for proc, *_ in list(self._procs.values()):
            if proc.poll() is None:
                proc.kill()
                proc.wait()


#: Runs each case as ``python recipes/<learner>.py`` would, in its own working directory.
_HARNESS = """
import contextlib, io, json, os, runpy, sys
results = {}
for name, (learner, argv, workdir) in json.loads(sys.argv[1]).items():
    os.chdir(workdir)
    sys.argv = [f"{learner}.py", *argv]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()) as out:
        try:
            runpy.run_path(os.path.join(ROOT, "recipes", f"{learner}.py"),
                           run_name="__main__")
            code = 0
        except SystemExit as done:
            code = done.code
    results[name] = {"code": code, "stderr": err.getvalue(), "stdout": out.getvalue(),
                     "torch": "torch" in sys.modules}
print(json.dumps(results))
"""



def run_in_turn(root: Path, cases: dict) -> dict:
    """Each case ``name: (learner, overrides)`` run in turn in one subprocess, as ``python
    recipes/<learner>.py`` runs it (``runpy`` with ``sys.argv`` set), each in its own working
    directory ``root/<name>`` with ``checkpoint.dir`` under it: ``{name: {code, stderr, stdout,
    torch (imported), written (what the working directory holds after)}}``. The cases share
    the interpreter's start-up, so a list of refusals takes seconds."""
    jobs = {}
    for name, (learner, overrides) in cases.items():
        workdir = root / name
        workdir.mkdir()
        jobs[name] = (learner, [*overrides, f"checkpoint.dir={workdir / 'runs'}"], str(workdir))
    code = f"ROOT = {str(ROOT)!r}\n" + _HARNESS
    proc = subprocess.run([sys.executable, "-c", code, json.dumps(jobs)], capture_output=True, text=True,
                          cwd=root, timeout=300)
    assert proc.returncode == 0, proc.stderr[-4000:]
    results = json.loads(proc.stdout)
    for name, (_, _, workdir) in jobs.items():
        results[name]["written"] = sorted(p.name for p in Path(workdir).iterdir())
    return results


def sentinel_dir(path: Path) -> Path:
    """A checkpoint.dir that already holds a run, to check bad input neither adds nor overwrites."""
    existing = path / "existing_run" / "checkpoints"
    existing.mkdir(parents=True)
    (existing / "epoch_000001.ckpt").write_bytes(b"previous run")
    return path


def snapshot(path: Path) -> dict:
    return {str(p.relative_to(path)): (p.read_bytes() if p.is_file() else None) for p in sorted(path.rglob("*"))}


def read_scalar(run_dir: Path, name: str) -> list[tuple[int, float]]:
    """Rows of a torchrl CSVLogger scalar: ``logs/scalars/<name>.csv`` holds ``step,value``."""
    path = run_dir / "logs" / "scalars" / f"{name}.csv"
    assert path.is_file(), sorted(str(p.relative_to(run_dir)) for p in (run_dir / "logs").rglob("*"))
    rows = []
    with path.open(newline="") as file:
        for row in csv.reader(file):
            try:
                rows.append((int(float(row[0])), float(row[1])))
            except (ValueError, IndexError):
                continue  # a header line, if the logger writes one
    return rows


def assert_epoch_times(run_dir: Path, epochs: int) -> None:
    """The run's ``time/`` scalars: per epoch, the seconds of the collection, the update and
    the weight sync, each at least 0 (the update more), add up to no more than the epoch's
    share of ``time/elapsed_s``, which grows from epoch to epoch: the parts are this epoch's,
    not the run's so far."""
    elapsed = read_scalar(run_dir, "time/elapsed_s")
    parts = [read_scalar(run_dir, f"time/{part}_s") for part in ("collect", "update", "sync")]
    assert len(elapsed) == epochs and all(len(p) == epochs for p in parts)
    assert all([step for step, _ in p] == [step for step, _ in elapsed] for p in parts)
    previous = 0.0
    for k, (_, total) in enumerate(elapsed):
        seconds = [p[k][1] for p in parts]
        assert min(seconds) >= 0.0 and seconds[1] > 0.0, seconds
        assert sum(seconds) <= total - previous + 1e-6, (k, seconds, total, previous)
        previous = total


def tensorboard_scalars(logs: Path, name: str) -> list[tuple[int, float]]:
    """``(step, value)`` of the TensorBoard scalar ``name`` in ``logs``, read by TensorBoard's
    ``EventAccumulator`` (values as stored: float32)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(logs))
    events.Reload()
    return [(event.step, event.value) for event in events.Scalars(name)]


def tensorboard_hparams(logs: Path) -> dict:
    """The hyperparameters TorchRL's ``TensorboardLogger.log_hparams`` wrote under ``logs``
    (in the sub-run ``add_hparams`` makes), as TensorBoard's hparams plugin stores them:
    numbers as doubles (bools among them, as 1.0 and 0.0), the rest strings."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from tensorboard.plugins.hparams.plugin_data_pb2 import HParamsPluginData

    (sub_run,) = [p for p in logs.iterdir() if p.is_dir()]
    events = EventAccumulator(str(sub_run))
    events.Reload()
    content = events.PluginTagToContent("hparams")["_hparams_/session_start_info"]
    stored = HParamsPluginData.FromString(content).session_start_info.hparams
    return {key: getattr(value, value.WhichOneof("kind")) for key, value in stored.items()}


def checkpoint_tensors(path, component: str, rng_part: str) -> dict:
    """The tensors of a checkpoint's component, by their dotted names (of its ``rng``, only
    those under ``rng_part``)."""
    import torch
    from torchrl.checkpoint import Checkpoint

    def flat(value, prefix=""):
        if isinstance(value, torch.Tensor):
            return {prefix: value}
        if isinstance(value, dict):
            return {k: v for key, item in value.items() for k, v in flat(item, f"{prefix}.{key}").items()}
        if isinstance(value, (list, tuple)):
            return {k: v for i, item in enumerate(value) for k, v in flat(item, f"{prefix}.{i}").items()}
        return {}

    tensors = flat(Checkpoint.read_component(path, component))
    return {k: v for k, v in tensors.items() if component != "rng" or k.startswith(rng_part)}


def checkpoints(run_dir: Path) -> dict[int, Path]:
    return {int(p.stem.split("_")[1]): p for p in sorted((run_dir / "checkpoints").glob("epoch_*.ckpt"))}




def load_recipe(name: str):
    """The module ``vbc_trl.recipes.<name>``, to call its ``main`` in this process."""
    return importlib.import_module(f"vbc_trl.recipes.{name}")


def run_recipe_main(recipe, argv, capsys) -> tuple[int, str, str]:
    """``(exit code, stdout, stderr)`` of ``recipe.main(argv)``."""
    try:
        code = recipe.main([str(a) for a in argv])
    except SystemExit as exit_:
        code = exit_.code
    out, err = capsys.readouterr()
    return code, out, err
