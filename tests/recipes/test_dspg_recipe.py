"""The DSPG recipe through its real command line (``python recipes/dspg.py ...``).

All runs are tiny (one worker, 4 robots, 4 episodes per epoch, 4 epochs) and are started
together when the module's fixture is first used, so they share the machine's cores; the
resumed run starts as soon as the run it resumes from has finished.
"""

from __future__ import annotations

import math
import subprocess
import sys

import pytest
from omegaconf import OmegaConf
from recipe_runs import (
    ROOT,
    Runs,
    assert_epoch_times,
    checkpoints,
    read_scalar,
    sentinel_dir,
    snapshot,
)
from torchrl.checkpoint import Checkpoint

from vbc_trl.rl.checkpoint import read_checkpoint

RECIPE = ROOT / "recipes" / "dspg.py"

EPOCHS = 4
LR_MAX, LR_MIN = 0.5, 0.001
TINY = [
    f"optim.epochs={EPOCHS}", f"optim.lr_max={LR_MAX}", f"optim.lr_min={LR_MIN}",
    "collector.num_workers=1", "env.batch_size=4", "collector.episodes_per_epoch=4",
    "env.features=analytic", "eval.every=0", "logger.backend=csv",
]

BAD_INPUT = {
    "gamma": (["loss.gamma=1.5"], ["loss.gamma"]),
    "lr_max_zero": (["optim.lr_max=0"], ["optim.lr_max"]),
    "lr_min_above_max": (["optim.lr_min=1", "optim.lr_max=0.5"], ["optim.lr_min"]),
    "num_workers_zero": (["collector.num_workers=0"], ["collector.num_workers"]),
    "gain_range": (["env.action=gain", "env.gain_min=2", "env.gain_max=1"], ["env.gain_max"]),
    "unknown_key": (["nosuch.key=1"], ["nosuch.key"]),
    "missing_resume": (["resume=/no/such/file"], ["resume"]),
    "resume_not_a_checkpoint": (["resume={root}/not_a_checkpoint.ckpt"], ["resume"]),
}


def eq13(t: int, t_max: int = EPOCHS) -> float:
    """Eq. 13, written out independently of the package."""
    return LR_MIN + 0.5 * (1.0 + math.cos(math.pi * t / t_max)) * (LR_MAX - LR_MIN)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("dspg_recipe")
    (root / "not_a_checkpoint.ckpt").write_text("not a checkpoint\n")
    r = Runs(root, RECIPE)
    # critical path first: "base" is resumed from once it is done
    r.start("base", [*TINY, "seed=0", "checkpoint.every=2"])
    r.resume_when_done("base", "resumed", ["checkpoint.every=1"])
    r.bad_snapshots = {}
    for name, (overrides, _) in BAD_INPUT.items():
        ckpt_dir = sentinel_dir(root / f"bad_{name}")
        r.bad_snapshots[name] = snapshot(ckpt_dir)
        r.start(f"bad_{name}", [*TINY, *(o.format(root=root) for o in overrides)], ckpt_dir)
    r.start("same_seed", [*TINY, "seed=0", "checkpoint.every=2"])
    r.start("other_seed", [*TINY, "seed=1", "checkpoint.every=2"])
    yield r
    r.kill_all()


# ------------------------------------------------------------------------------------------
# Run directory


def test_run_directory_layout(runs):
    base = runs.wait("base").check()
    run_dir = base.run_dir
    assert run_dir.parent == base.checkpoint_dir
    assert run_dir.name.startswith("random_seed0_")

    # the resolved config, and the overrides it came from
    config_yaml = run_dir / ".hydra" / "config.yaml"
    assert config_yaml.is_file()
    config = OmegaConf.to_container(OmegaConf.load(config_yaml), resolve=True)
    assert config["optim"]["epochs"] == EPOCHS and config["seed"] == 0
    assert config["collector"]["num_workers"] == 1 and config["env"]["batch_size"] == 4
    assert config["checkpoint"]["dir"] == str(base.checkpoint_dir)
    assert "hydra" not in config
    assert "${" not in config_yaml.read_text()
    overrides = OmegaConf.load(run_dir / ".hydra" / "overrides.yaml")
    assert "optim.epochs=4" in overrides

    # checkpoints every 2 epochs and at the end; each carries the same resolved config
    ckpts = checkpoints(run_dir)
    assert sorted(ckpts) == [2, 4]
    for epoch, path in ckpts.items():
        info = read_checkpoint(path)
        assert info["progress"]["epoch"] == epoch
        assert info["metrics"]["epoch"] == epoch
        assert info["config"] == config
        assert info["env"]["make_env"]["features"] == "analytic"
    assert f"final checkpoint: {ckpts[4]}" in base.stdout
    assert not [p for p in (run_dir / "checkpoints").iterdir() if p.name.startswith(".")]

    # the CSV logs: one row per epoch, at increasing frame counts
    returns = read_scalar(run_dir, "train/return")
    assert len(returns) == EPOCHS
    steps = [step for step, _ in returns]
    assert steps == sorted(steps) and len(set(steps)) == EPOCHS
    assert steps[-1] == read_checkpoint(ckpts[4])["progress"]["frames"]
    for name in ("train/lr", "train/loss", "train/success_rate", "train/grad_norm"):
        assert len(read_scalar(run_dir, name)) == EPOCHS, name
    assert_epoch_times(run_dir, EPOCHS)

    # the learning curve
    png = run_dir / "learning_curve.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 1000


def test_logged_lr_follows_eq13(runs):
    run_dir = runs.wait("base").check().run_dir
    lrs = [lr for _, lr in read_scalar(run_dir, "train/lr")]  # the LR each epoch's update used
    assert lrs == pytest.approx([eq13(t) for t in range(EPOCHS)], rel=1e-9)
    final = checkpoints(run_dir)[EPOCHS]
    scheduler = Checkpoint.read_component(final, "scheduler")
    assert scheduler["last_epoch"] == EPOCHS
    assert scheduler["_last_lr"][0] == pytest.approx(eq13(EPOCHS), rel=1e-9)


# ------------------------------------------------------------------------------------------
# Determinism


def test_same_seed_same_curve_other_seed_other_curve(runs):
    base = read_scalar(runs.wait("base").check().run_dir, "train/return")
    same = read_scalar(runs.wait("same_seed").check().run_dir, "train/return")
    other = read_scalar(runs.wait("other_seed").check().run_dir, "train/return")
    assert len(base) == len(same) == len(other) == EPOCHS
    assert same == base  # exact: steps (frames) and returns per epoch
    assert [v for _, v in other] != [v for _, v in base]
    # the checkpoints' metrics agree with the logs
    for name, curve in (("base", base), ("same_seed", same)):
        ckpts = checkpoints(runs.wait(name).run_dir)
        for epoch, path in ckpts.items():
            assert read_checkpoint(path)["metrics"]["train/return"] == curve[epoch - 1][1]


# ------------------------------------------------------------------------------------------
# Resume


def test_resume_continues_epoch_lr_and_optimizer_state(runs):
    base = runs.wait("base").check()
    resumed = runs.resumed("resumed").check()
    assert resumed.run_dir != base.run_dir
    base_ckpts = checkpoints(base.run_dir)
    start = read_checkpoint(base_ckpts[2])

    # the resumed run starts at epoch 3: its first checkpoint (checkpoint.every=1) is epoch 3
    ckpts = checkpoints(resumed.run_dir)
    assert sorted(ckpts) == [3, 4]
    first, final = read_checkpoint(ckpts[3]), read_checkpoint(ckpts[4])
    assert first["metrics"]["epoch"] == 3 and first["progress"]["epoch"] == 3
    assert final["progress"]["epoch"] == EPOCHS and final["metrics"]["epoch"] == EPOCHS
    assert first["config"]["resume"] == str(base_ckpts[2])

    # its log holds epochs 3 and 4 only, with the frame count carried on from the checkpoint
    returns = read_scalar(resumed.run_dir, "train/return")
    assert len(returns) == EPOCHS - 2
    assert returns[0][0] == first["progress"]["frames"] > start["progress"]["frames"]
    assert returns[-1][0] == final["progress"]["frames"]

    # the learning curve continued: the base run's epochs 1-2, then the resumed epochs 3-4
    history = final["progress"]["history"]
    assert [h["epoch"] for h in history] == list(range(1, EPOCHS + 1))
    assert history[:2] == start["progress"]["history"]
    assert [h["return"] for h in history[2:]] == pytest.approx([r for _, r in returns])
    assert (resumed.run_dir / "learning_curve.png").stat().st_size > 0

    # the LR schedule continued: epoch 3 used eq. 13 at t=2, not lr_max
    lrs = [lr for _, lr in read_scalar(resumed.run_dir, "train/lr")]
    assert lrs == pytest.approx([eq13(2), eq13(3)], rel=1e-9)

    # scheduler and optimizer states carried on to T_max
    for epoch, path in ckpts.items():
        scheduler = Checkpoint.read_component(path, "scheduler")
        optimizer = Checkpoint.read_component(path, "optimizer")
        assert scheduler["last_epoch"] == epoch
        assert scheduler["T_max"] == EPOCHS
        assert scheduler["_last_lr"][0] == pytest.approx(eq13(epoch), rel=1e-9)
        group = optimizer["param_groups"][0]
        assert group["lr"] == pytest.approx(eq13(epoch), rel=1e-9)
        assert group["initial_lr"] == LR_MAX

    # the run resumed from is left untouched
    assert sorted(checkpoints(base.run_dir)) == [2, 4]
    assert read_checkpoint(base_ckpts[2]) == start


# ------------------------------------------------------------------------------------------
# Bad input: one line on stderr naming the key, exit code 2, nothing written


@pytest.mark.parametrize(
    "case",
    list(BAD_INPUT),
)
def test_bad_input_exits_2_with_one_line(runs, case):
    _, keys = BAD_INPUT[case]
    result = runs.wait(f"bad_{case}")
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    line = lines[0]
    assert line.startswith("error: ")
    for key in keys:
        assert key in line, line
    assert result.stdout == ""
    assert snapshot(result.checkpoint_dir) == runs.bad_snapshots[case]


@pytest.mark.parametrize("learner", ["dspg", "reinforce", "ppo"])
def test_the_console_scripts_check_the_config_before_torch_loads(learner):
    """``vbc-<learner>`` (``vbc_trl.recipes.<learner>:run``) refuses a bad override with one
    line and exit 2, torch never imported."""
    code = (f"import sys; sys.argv = ['vbc-{learner}', 'seed=-1']\n"
            f"from vbc_trl.recipes.{learner} import run\n"
            "try:\n    run()\nexcept SystemExit as done:\n"
            "    assert 'torch' not in sys.modules, 'torch loaded'\n    sys.exit(done.code)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == "error: seed=-1 is not allowed: must be an integer >= 0\n"
