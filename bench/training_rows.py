"""The training rows of ``bench/throughput.py``: the real training recipes on their defaults,
``recipes/dspg.py`` with 1 and 2 collector workers, ``recipes/reinforce.py`` and
``recipes/ppo.py`` with 2, alone and as a job of five seeds (``seeds=[0,1,2,3,4]``, the
frames summed over the seeds), timed from their own CSV logs over epochs 2..E (epoch 1 holds
the start-up), collection and updates together, with the peak RSS of the process tree sampled
while it runs."""

from __future__ import annotations

import glob
import os
import signal
import subprocess
import sys
import tempfile
import time

from machine import children_maxrss_mb, rss_method, tree_rss_mb
from rows import RowSettings, Timing

REPO_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RSS_POLL_S = 0.5
#: The parts of an epoch the recipes time (``vbc_trl.rl.training.EpochClock``): a training
#: row also reports each part's rate, the frames of epochs 2..E over that part's seconds.
PARTS = ("collect", "update")


def train_timeout(epochs: int) -> float:
    """Seconds a training row's recipe run may take before it is killed."""
    return 240.0 + 20.0 * epochs


def read_scalar_csv(path: str) -> list[tuple[int, float]]:
    """Rows ``step,value`` (no header) of a torchrl ``CSVLogger`` scalar file."""
    rows = []
    with open(path) as f:
        for line in f:
            if line.strip():
                step, value = line.strip().split(",")
                rows.append((int(float(step)), float(value)))
    return rows


def frames_per_worker_epoch(learner: str, overrides: tuple[str, ...] = ()) -> int:
    """Frames one worker collects per epoch of REINFORCE or PPO on the recipe's config with
    ``overrides`` (``env.batch_size`` x ``collector.steps_per_batch``), to give their runs a
    length in epochs; a row whose log does not hold exactly the epochs asked for fails."""
    from vbc_trl.recipes import CONFIG_DIR
    from vbc_trl.runs.cli import load_recipe_config

    cfg = load_recipe_config(CONFIG_DIR, learner, list(overrides))
    return int(cfg.env.batch_size) * int(cfg.collector.steps_per_batch)


def run_length(learner: str, epochs: int, workers: int, overrides: tuple[str, ...] = ()) -> list[str]:
    """The overrides that make ``learner``'s recipe (with ``overrides``) run ``epochs`` epochs."""
    if learner == "dspg":
        return [f"optim.epochs={epochs}"]
    return [f"collector.total_frames={epochs * workers * frames_per_worker_epoch(learner, overrides)}"]


def train_row(settings: RowSettings, learner: str, workers: int, seeds: int = 1) -> tuple[int, float, float, dict]:
    """Run ``recipes/<learner>.py`` (with ``settings.train_overrides``) for
    ``settings.train_epochs`` epochs with ``workers`` collector workers, as a job of ``seeds``
    seeds when more than one; return the frames (of all seeds) and seconds of epochs 2..E,
    the peak RSS of its process tree and the rates of its collection and of its update alone
    (``PARTS``)."""
    epochs = settings.train_epochs
    if settings.mode != "analytic":
        raise ValueError(f"training rows run in mode analytic only, not {settings.mode}")
    if epochs < 2:
        raise ValueError("training rows need at least 2 epochs (epoch 1 is excluded)")
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        overrides = settings.train_overrides
        batch = [f"seeds=[{','.join(str(k) for k in range(seeds))}]"] if seeds > 1 else []
        cmd = [sys.executable, os.path.join("recipes", f"{learner}.py"), *overrides, *batch,
               *run_length(learner, epochs, workers, overrides), f"collector.num_workers={workers}",
               f"checkpoint.dir={tmp}", "checkpoint.every=100000", "logger.backend=csv", "env.features=analytic"]
        log_path = os.path.join(tmp, "recipe.log")
        rss = 0.0
        with open(log_path, "w") as log:
            # own session: a timeout or Ctrl-C kills the recipe and its workers as a group
            proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT,
                                    start_new_session=True)
            deadline = time.monotonic() + train_timeout(epochs)
            try:
                while proc.poll() is None:
                    if time.monotonic() > deadline:
                        raise RuntimeError(f"recipe timed out after {train_timeout(epochs):.0f} s")
                    if rss_method() == "proc_vmhwm_tree":
                        rss = max(rss, tree_rss_mb())
                    time.sleep(RSS_POLL_S)
            finally:
                if proc.poll() is None:
                    os.killpg(proc.pid, signal.SIGKILL)
                    proc.wait()
        rss = max(rss, children_maxrss_mb())
        if proc.returncode != 0:
            with open(log_path) as f:
                lines = [ln for ln in f.read().replace("\r", "\n").splitlines() if ln.strip()]
            raise RuntimeError(f"recipe exit {proc.returncode}: {lines[-1] if lines else 'no output'}")
        run_glob = ("*", "seed*") if seeds > 1 else ("*",)
        found = glob.glob(os.path.join(tmp, *run_glob, "logs", "scalars", "time", "elapsed_s.csv"))
        if len(found) != seeds:
            raise RuntimeError(f"expected {seeds} runs with a CSV log under {tmp}, found {len(found)}")
        scalars = os.path.dirname(os.path.dirname(found[0]))  # the seeds share the job's clock
        elapsed = read_scalar_csv(found[0])
        returns = read_scalar_csv(os.path.join(scalars, "train", "return.csv"))
        parts = {part: read_scalar_csv(os.path.join(scalars, "time", f"{part}_s.csv")) for part in PARTS}
    if len(elapsed) != epochs or any([s for s, _ in rows] != [s for s, _ in elapsed]
                                     for rows in (returns, *parts.values())):
        raise RuntimeError(
            f"CSV log has {len(elapsed)} elapsed rows, not {epochs}, or its return and time rows "
            f"are at other steps"
        )
    (frames_1, t_1), (frames_e, t_e) = elapsed[0], elapsed[-1]
    frames = (frames_e - frames_1) * seeds
    rates = {f"{part}_steps_per_s": round(frames / sum(s for _, s in rows[1:]), 2) for part, rows in parts.items()}
    return frames, t_e - t_1, rss, rates


#: row name -> (recipe, collector workers, seeds of the job)
TRAINING = {"train_dspg_w1": ("dspg", 1, 1), "train_dspg_w2": ("dspg", 2, 1),
            "train_reinforce_w2": ("reinforce", 2, 1), "train_ppo_w2": ("ppo", 2, 1),
            "train_reinforce_seeds5_w2": ("reinforce", 2, 5), "train_ppo_seeds5_w2": ("ppo", 2, 5)}


def training_row(learner: str, workers: int, seeds: int):
    """The row function of ``learner``'s recipe with ``workers`` collector workers and
    ``seeds`` seeds."""

    def row(settings: RowSettings, timing: Timing) -> tuple[int, float, float, dict]:
        return train_row(settings, learner, workers, seeds)

    return row


ROWS = {name: training_row(*spec) for name, spec in TRAINING.items()}
