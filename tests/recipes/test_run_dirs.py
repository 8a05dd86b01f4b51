"""Run directories are unique: two training runs started at once with the same seed, asking
for the same directory, get two (the second ``...-2``), each with its own complete log; a
multirun's jobs still share one sweep directory; every recipe's config names its run and sweep
directories through the exclusive ``vbc_unique_dir`` resolver."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from recipe_runs import ROOT, Runs, read_scalar

from vbc_trl.recipes import CONFIG_DIR

EPOCHS = 2
TINY = [f"optim.epochs={EPOCHS}", "collector.num_workers=1", "env.batch_size=2", "collector.episodes_per_epoch=2",
        "env.features=analytic", "eval.every=0", "logger.backend=csv", f"checkpoint.every={EPOCHS}"]


def complete_run(run_dir: Path) -> list[tuple[int, float]]:
    """The train/return log of a run that ended whole: its resolved config, its final
    checkpoint, one logged row per epoch."""
    assert (run_dir / ".hydra" / "config.yaml").is_file()
    assert (run_dir / "checkpoints" / f"epoch_{EPOCHS:06d}.ckpt").is_file()
    rows = read_scalar(run_dir, "train/return")
    assert [step for step, _ in rows] == sorted({step for step, _ in rows}) and len(rows) == EPOCHS, rows
    return rows


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("run_dirs")
    r = Runs(root, ROOT / "recipes" / "dspg.py")
    same = root / "same"
    for name in ("first", "second"):  # the very same directory asked for, not just the same second
        r.start(name, [*TINY, "seed=0", "hydra.run.dir='${vbc_unique_dir:${checkpoint.dir}/seed0}'"], same)
    r.start("sweep", ["-m", "seed=0,1", *TINY], root / "sweep")
    yield r
    r.kill_all()


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_two_runs_asking_for_one_directory_get_two_each_with_its_whole_log(runs):
    first, second = runs.wait("first").check(), runs.wait("second").check()
    assert first.checkpoint_dir == second.checkpoint_dir
    made = sorted(p.name for p in first.checkpoint_dir.iterdir())
    assert made == ["seed0", "seed0-2"]
    logs = [complete_run(first.checkpoint_dir / name) for name in made]
    assert logs[0] == logs[1]  # the same seed: the same curve, each written once


def test_a_multiruns_jobs_share_one_sweep_directory(runs):
    sweep = runs.wait("sweep").check()
    (folder,) = sweep.checkpoint_dir.iterdir()
    assert folder.name.startswith("dspg_random_sweep_")
    assert sorted(p.name for p in folder.iterdir() if p.is_dir()) == ["seed0_0", "seed1_1"]
    for job in ("seed0_0", "seed1_1"):
        complete_run(folder / job)


@pytest.mark.parametrize("learner", ["dspg", "reinforce", "ppo"])
def test_the_run_and_sweep_directories_are_made_exclusively(learner):
    hydra = yaml.safe_load((Path(CONFIG_DIR) / f"{learner}.yaml").read_text())["hydra"]
    for key in ("run", "sweep"):
        assert hydra[key]["dir"].startswith("${vbc_unique_dir:${checkpoint.dir}/"), hydra[key]
        assert "${now:%Y%m%d-%H%M%S}" in hydra[key]["dir"] and "${env.scenario}" in hydra[key]["dir"]
