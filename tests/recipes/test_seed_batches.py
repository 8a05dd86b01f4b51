"""Seeds as a batch, through the real command line (``python recipes/ppo.py seeds=[...]``):
a one-seed job is the one-seed run bit for bit, and so is each seed of a job of two seeds on
two workers; a job of two seeds writes one run directory
per seed with what a one-seed run writes, which ``compare_learners``'s run finder, ``resume=``
and the evaluation take as they take one-seed runs; a signal writes every seed's checkpoint;
a multirun of batched jobs gives one job per point (bad ``seeds``: ``tests/runs/test_bad_config.py``).

Every run is tiny (4 robots a seed, 8 steps a batch); the runs start together when the
fixture is first used."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import time

import pytest
import torch
from omegaconf import OmegaConf
from recipe_runs import ROOT, Runs, checkpoint_tensors, checkpoints, read_scalar

from vbc_trl.evaluation.sweeps import find_runs
from vbc_trl.rl.checkpoint import read_checkpoint

EPOCHS, FRAMES = 3, 32   # frames per epoch, seed and worker: 4 robots x 8 steps
TINY = ["env.batch_size=4", "collector.steps_per_batch=8",
        "loss.mini_batch_size=16", "loss.ppo_epochs=2", "eval.every=0", "env.max_steps=12",
        "logger.backend=csv", "checkpoint.every=1"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("seed_batches")
    r = Runs(root, ROOT / "recipes" / "ppo.py")
    one, two = [*TINY, "collector.num_workers=1"], [*TINY, "collector.num_workers=2"]
    r.start("alone", [*one, f"collector.total_frames={EPOCHS * FRAMES}", "seed=3"])
    r.start("one_seed_job", [*one, f"collector.total_frames={EPOCHS * FRAMES}", "seeds=[3]"])
    r.start("two_seeds", [*two, f"collector.total_frames={EPOCHS * 2 * FRAMES}", "seeds=[5,2]"])
    r.start("alone_two_workers", [*two, f"collector.total_frames={EPOCHS * 2 * FRAMES}", "seed=2"])
    r.start("two_seeds_one_worker", [*one, f"collector.total_frames={EPOCHS * FRAMES}", "seeds=[5,2]",
                                     "checkpoint.keep_last=0"])
    r.start("sweep", ["-m", *one, f"collector.total_frames={FRAMES}", "loss.w_fluctuation=0,1", "seeds=[0,1]"])
    yield r
    r.kill_all()


#: What a checkpoint's ``rng`` component holds of torch's generator (``torchrl.checkpoint.GlobalRNGState``).
TORCH_STATE = ".torch_cpu"


def assert_same_run(ours, theirs, epochs):
    """The checkpoints of ``epochs`` in the run directories ``ours`` and ``theirs`` hold the
    same networks, optimiser, scheduler and torch generator states bit for bit, the same
    progress and the same training metrics (numpy's and Python's global generators, which
    training does not draw from, start from the system's entropy in every process)."""
    ours, theirs = checkpoints(ours), checkpoints(theirs)
    assert sorted(ours) == sorted(theirs) == list(range(1, EPOCHS + 1))
    for epoch in epochs:
        for component in ("policy", "value", "optimizer", "scheduler", "rng"):
            a, b = (checkpoint_tensors(c[epoch], component, TORCH_STATE) for c in (ours, theirs))
            assert a.keys() == b.keys(), component
            for key in a:
                assert torch.equal(a[key], b[key]), (epoch, component, key)
        a, b = read_checkpoint(ours[epoch]), read_checkpoint(theirs[epoch])
        assert a["progress"] == b["progress"]
        assert {k: v for k, v in a["metrics"].items() if not k.startswith("time/")} == \
            {k: v for k, v in b["metrics"].items() if not k.startswith("time/")}


def test_a_one_seed_job_is_the_one_seed_run(runs):
    """``seeds=[3]`` writes ``<job>/seed3/``, whose checkpoints are those of ``seed=3``."""
    alone = runs.wait("alone").check().run_dir
    job = runs.wait("one_seed_job").check().run_dir
    assert job.name.startswith("ppo_hard_seeds3_")
    assert_same_run(job / "seed3", alone, (1, EPOCHS))
    final = read_checkpoint(checkpoints(job / "seed3")[EPOCHS])
    assert final["config"]["seed"] == 3 and final["config"]["seeds"] is None


def test_each_seed_of_a_job_on_two_workers_ends_as_its_one_seed_run(runs):
    """``seeds=[5,2]`` on two workers: seed 2, second in the batch (its slices of every batched
    tensor start at an offset), trains as ``seed=2`` on two workers, epoch after epoch."""
    alone = runs.wait("alone_two_workers").check().run_dir
    job = runs.wait("two_seeds").check().run_dir
    assert_same_run(job / "seed2", alone, range(1, EPOCHS + 1))


def test_each_seed_writes_a_one_seed_runs_directory(runs):
    """Two seeds, two workers: ``<job>/seed5/`` and ``<job>/seed2/`` each hold their config
    (its own seed, no seeds), log, checkpoints, ``state.json`` and curve, and the run finder
    of ``compare_learners`` takes them as two runs of one arm."""
    job = runs.wait("two_seeds").check().run_dir
    assert job.name.startswith("ppo_hard_seeds5-2_")
    for seed in (5, 2):
        seed_dir = job / f"seed{seed}"
        config = OmegaConf.load(seed_dir / ".hydra" / "config.yaml")
        assert (config.seed, config.seeds) == (seed, None)
        assert sorted(checkpoints(seed_dir)) == [1, 2, 3]
        final = read_checkpoint(checkpoints(seed_dir)[3])
        assert final["config"]["seed"] == seed and final["progress"]["frames"] == EPOCHS * 2 * FRAMES
        assert [step for step, _ in read_scalar(seed_dir, "train/return")] == \
            [2 * FRAMES * (k + 1) for k in range(EPOCHS)]
        state = json.loads((seed_dir / "state.json").read_text())
        assert (state["state"], state["checkpoint"]) == ("finished", str(checkpoints(seed_dir)[3]))
        assert (seed_dir / "learning_curve.png").stat().st_size > 1000
    found = find_runs([job])
    assert sorted(run.seed for run in found) == [2, 5]
    assert len({run.arm for run in found}) == 1
    losses = [read_scalar(job / f"seed{seed}", "train/loss_critic") for seed in (5, 2)]
    assert losses[0] != losses[1]  # each seed learns on its own


def test_a_seeds_checkpoint_resumes_as_a_one_seed_run(runs, tmp_path):
    job = runs.wait("two_seeds").check().run_dir
    resumed = Runs(tmp_path, ROOT / "recipes" / "ppo.py")
    resumed.start("resumed", [f"resume={checkpoints(job / 'seed2')[1]}"])
    result = resumed.wait("resumed").check()
    final = read_checkpoint(checkpoints(result.run_dir)[3])
    assert final["config"]["seed"] == 2 and [h["epoch"] for h in final["progress"]["history"]] == [1, 2, 3]


def test_a_job_resumed_from_its_seeds_checkpoints_ends_as_the_job_never_stopped(runs, tmp_path):
    """One worker, two seeds: the job's folder as it stood after epoch 1 (a copy without the
    later checkpoints), resumed with ``resume=<job>``, ends with every seed's networks,
    optimiser, scheduler and generator states bit for bit those of the job never stopped."""
    job = runs.wait("two_seeds_one_worker").check().run_dir
    stopped = tmp_path / job.name
    shutil.copytree(job, stopped)
    for late in stopped.glob("seed*/checkpoints/epoch_00000[23].ckpt"):
        late.unlink()
    resumed = Runs(tmp_path, ROOT / "recipes" / "ppo.py")
    result = resumed.start("resumed", [f"resume={stopped}"], tmp_path / "resumed")
    result = resumed.wait("resumed").check()
    new_job = result.run_dir
    assert new_job.name.startswith("ppo_hard_seeds5-2_")
    for seed in (5, 2):
        ours, theirs = checkpoints(new_job / f"seed{seed}"), checkpoints(job / f"seed{seed}")
        assert sorted(ours) == [2, 3]
        for component in ("policy", "value", "optimizer", "scheduler", "rng"):
            a, b = (checkpoint_tensors(c[3], component, TORCH_STATE) for c in (ours, theirs))
            assert a.keys() == b.keys(), component
            for key in a:
                assert torch.equal(a[key], b[key]), (seed, component, key)
        final = read_checkpoint(ours[3])
        assert final["config"]["seed"] == seed
        assert [h["epoch"] for h in final["progress"]["history"]] == [1, 2, 3]


def test_a_sweep_of_batched_jobs_is_one_job_per_point(runs):
    """``-m loss.w_fluctuation=0,1 seeds=[0,1]``: two jobs, each of both seeds."""
    sweep = runs.wait("sweep").check()
    (folder,) = [p for p in sweep.checkpoint_dir.iterdir() if p.is_dir()]
    jobs = sorted(p.name for p in folder.iterdir() if p.is_dir() and not p.name.startswith("."))
    assert jobs == ["seeds0-1_0", "seeds0-1_1"]
    found = find_runs([folder])
    assert sorted((run.w_fluctuation, run.seed) for run in found) == [(0.0, 0), (0.0, 1), (1.0, 0), (1.0, 1)]


def test_a_signal_writes_every_seeds_checkpoint(tmp_path):
    """SIGTERM to a job of two seeds on two workers: one line naming both checkpoints of the
    last complete epoch, exit 143, each seed's ``state.json`` interrupted at that epoch."""
    runs = Runs(tmp_path, ROOT / "recipes" / "ppo.py")
    try:
        proc = runs.start("run", [*TINY, "collector.num_workers=2", "seeds=[0,1]", "collector.total_frames=3200000",
                                  "checkpoint.every=2"])
        deadline = time.monotonic() + 180
        while not list((tmp_path / "run").glob("*/seed1/checkpoints/epoch_000002.ckpt")):
            assert proc.poll() is None and time.monotonic() < deadline, runs.wait("run").stderr[-2000:]
            time.sleep(0.2)
        os.kill(proc.pid, signal.SIGTERM)
        result = runs.wait("run")
    finally:
        runs.kill_all()
    assert result.returncode == 128 + signal.SIGTERM, result.stderr[-2000:]
    (line,) = re.findall(r"interrupted by SIGTERM: checkpoints (\S+), (\S+) \(epoch (\d+)\)", result.stderr)
    assert "Traceback" not in result.stderr
    epoch = int(line[2])
    for seed, path in enumerate(line[:2]):
        assert f"/seed{seed}/checkpoints/epoch_{epoch:06d}.ckpt" in path
        assert read_checkpoint(path)["progress"]["epoch"] == epoch
        state = json.loads((result.run_dir / f"seed{seed}" / "state.json").read_text())
        assert (state["state"], state["checkpoint"], state["epoch"]) == ("interrupted", path, epoch)
