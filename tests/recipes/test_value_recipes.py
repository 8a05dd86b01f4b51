"""The REINFORCE and PPO recipes through their real command lines (``python recipes/ppo.py
...``): the run directory and checkpoint, the linear LR decay, determinism, resume, a seed
sweep with ``-m``, bad input, and the checkpoint evaluated by ``recipes/evaluate.py`` under
its learner's name.

Every run is tiny (one worker, 4 robots, 8 steps per batch: 32 frames an epoch, 4 epochs);
the runs of a recipe start together when its fixture is first used."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf
from recipe_runs import (
    ROOT,
    TIMEOUT_S,
    Runs,
    assert_epoch_times,
    checkpoints,
    load_recipe,
    read_scalar,
    run_recipe_main,
    sentinel_dir,
    snapshot,
)
from torchrl.checkpoint import Checkpoint

from vbc_trl.evaluation.result_paths import PathNamer, run_root
from vbc_trl.rl.checkpoint import read_checkpoint

EPOCHS, FRAMES = 4, 32
LR = {"ppo": 3.0e-4, "reinforce": 1.0e-3}
TINY = {
    "common": [f"collector.total_frames={EPOCHS * FRAMES}", "collector.num_workers=1", "env.batch_size=4",
               "collector.steps_per_batch=8", "eval.every=2", "eval.episodes=2", "logger.backend=csv",
               "env.max_steps=12"],
    "ppo": ["loss.mini_batch_size=16", "loss.ppo_epochs=2"],
    "reinforce": [],
}
BAD_INPUT = {
    "ppo": {"clip": (["loss.clip_epsilon=1.5"], ["loss.clip_epsilon"]),
            "passes": (["loss.ppo_epochs=0"], ["loss.ppo_epochs"]),
            "sweep": (["-m", "loss.gamma=0.9,1.5"], ["loss.gamma"])},
    "reinforce": {"lambda": (["loss.gae_lambda=2"], ["loss.gae_lambda"]),
                  "anneal": (["optim.anneal_lr=maybe"], ["optim.anneal_lr"])},
}
COMMON_BAD = {
    "frames": (["collector.total_frames=8"], ["collector.total_frames"]),
    "layers": (["policy.hidden=[]"], ["policy.hidden"]),
    "other_learner": (["resume={dspg_checkpoint}"], ["resume", "dspg checkpoint"]),
}


def _dspg_checkpoint(root) -> str:
    """A DSPG checkpoint, which REINFORCE and PPO must refuse to resume."""
    import torch
    from torchrl.data import Unbounded

    from vbc_trl.rl.actors import make_dspg_actor
    from vbc_trl.rl.checkpoint import save_checkpoint

    actor = make_dspg_actor(Unbounded(shape=(4,)), Unbounded(shape=(1,)))
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    path = save_checkpoint(root / "dspg.ckpt", actor=actor, optimizer=optimizer, scheduler=scheduler,
                           progress={"epoch": 1, "frames": 10}, config={"optim": {"epochs": 10}},
                           env={"learner": "dspg"}, metrics={})
    return str(path)


@pytest.fixture(scope="module", params=["ppo", "reinforce"])
def runs(request, tmp_path_factory):
    learner = request.param
    root = tmp_path_factory.mktemp(f"{learner}_recipe")
    tiny = [*TINY["common"], *TINY[learner]]
    r = Runs(root, ROOT / "recipes" / f"{learner}.py")
    r.learner, r.tiny = learner, tiny
    r.start("base", [*tiny, "seed=0", "checkpoint.every=2"])
    r.resume_when_done("base", "resumed", ["checkpoint.every=1"])
    r.start("same_seed", [*tiny, "seed=0", "checkpoint.every=2"])
    r.start("sweep", ["-m", *tiny, "seed=0,1", "checkpoint.every=4"])
    dspg_checkpoint = _dspg_checkpoint(root)
    r.bad_snapshots = {}
    for name, (overrides, _) in {**BAD_INPUT[learner], **COMMON_BAD}.items():
        ckpt_dir = sentinel_dir(root / f"bad_{name}")
        r.bad_snapshots[name] = snapshot(ckpt_dir)
        r.start(f"bad_{name}", [*tiny, *(o.format(dspg_checkpoint=dspg_checkpoint) for o in overrides)],
                ckpt_dir)
    yield r
    r.kill_all()


def _linear(lr: float, epoch: int) -> float:
    return lr * (1.0 - epoch / EPOCHS)


def test_run_directory_checkpoints_and_logs(runs):
    base = runs.wait("base").check()
    run_dir = base.run_dir
    assert run_dir.name.startswith(f"{runs.learner}_hard_seed0_")
    config = OmegaConf.to_container(OmegaConf.load(run_dir / ".hydra" / "config.yaml"), resolve=True)
    assert config["collector"]["total_frames"] == EPOCHS * FRAMES and config["eval"]["scenario"] == "hard"
    ckpts = checkpoints(run_dir)
    assert sorted(ckpts) == [2, 4]
    final = read_checkpoint(ckpts[4])
    assert final["env"]["learner"] == runs.learner and final["env"]["actor"] == "gaussian"
    assert final["progress"]["frames"] == EPOCHS * FRAMES and final["config"] == config
    assert Checkpoint.read_component(ckpts[4], "value")  # the critic is saved beside the policy
    assert f"final checkpoint: {ckpts[4]}" in base.stdout
    steps = [step for step, _ in read_scalar(run_dir, "train/return")]
    assert steps == [FRAMES * (k + 1) for k in range(EPOCHS)]
    lrs = [lr for _, lr in read_scalar(run_dir, "train/lr")]
    assert lrs == pytest.approx([_linear(LR[runs.learner], t) for t in range(EPOCHS)], rel=1e-9)
    assert len(read_scalar(run_dir, "eval/cycles_mean")) == EPOCHS // 2
    assert_epoch_times(run_dir, EPOCHS)
    assert (run_dir / "learning_curve.png").stat().st_size > 1000


def test_same_seed_same_run(runs):
    base = read_scalar(runs.wait("base").check().run_dir, "train/loss_value" if runs.learner == "reinforce"
                       else "train/loss_critic")
    same = read_scalar(runs.wait("same_seed").check().run_dir, "train/loss_value" if runs.learner == "reinforce"
                       else "train/loss_critic")
    assert len(base) == EPOCHS and same == base


def test_resume_continues_frames_and_lr(runs):
    base = runs.wait("base").check()
    resumed = runs.resumed("resumed").check()
    ckpts = checkpoints(resumed.run_dir)
    assert sorted(ckpts) == [3, 4]
    final = read_checkpoint(ckpts[4])
    assert final["progress"]["frames"] == EPOCHS * FRAMES
    assert [h["epoch"] for h in final["progress"]["history"]] == list(range(1, EPOCHS + 1))
    lrs = [lr for _, lr in read_scalar(resumed.run_dir, "train/lr")]
    assert lrs == pytest.approx([_linear(LR[runs.learner], t) for t in (2, 3)], rel=1e-9)
    assert sorted(checkpoints(base.run_dir)) == [2, 4]


def test_seed_sweep_gives_one_run_directory_per_seed(runs):
    sweep = runs.wait("sweep").check()
    sweeps = [p for p in sweep.checkpoint_dir.iterdir() if p.is_dir()]
    assert len(sweeps) == 1 and sweeps[0].name.startswith(f"{runs.learner}_hard_sweep_")
    jobs = sorted(p.name for p in sweeps[0].iterdir() if p.is_dir() and not p.name.startswith("."))
    assert jobs == ["seed0_0", "seed1_1"]
    finals = [read_checkpoint(sweeps[0] / job / "checkpoints" / "epoch_000004.ckpt") for job in jobs]
    assert [f["config"]["seed"] for f in finals] == [0, 1]
    assert finals[0]["metrics"] != finals[1]["metrics"]


def test_bad_input_exits_2_with_one_line_and_writes_nothing(runs):
    for name, (_, keys) in {**BAD_INPUT[runs.learner], **COMMON_BAD}.items():
        result = runs.wait(f"bad_{name}")
        assert result.returncode == 2, (name, result.stderr[-2000:])
        lines = result.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (name, result.stderr)
        for key in keys:
            assert key in lines[0], (name, lines[0])
        assert result.stdout == ""
        assert snapshot(result.checkpoint_dir) == runs.bad_snapshots[name]


def test_evaluate_takes_the_checkpoint_under_its_learners_name(runs, tmp_path):
    final = checkpoints(runs.wait("base").check().run_dir)[EPOCHS]
    out = tmp_path / "eval.json"
    done = subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "evaluate.py"), "--checkpoint", str(final), "--scenario", "hard",
         "--features", "analytic", "--episodes", "3", "--policy", "c-jm@1.3", "--json", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    names = [m["method"] for m in json.loads(out.read_text())["methods"]]
    assert names == [{"ppo": "PPO", "reinforce": "REINFORCE"}[runs.learner], "c-jm@1.3"]


def test_evaluate_run_takes_the_runs_settings_unless_given(runs, tmp_path, capsys):
    """``--run RUN_DIR`` evaluates the run's final checkpoint on its ``env.*`` scenario,
    features, gain and dynamics; a flag given overrides the run."""
    run_dir = runs.wait("base").check().run_dir
    trained = OmegaConf.load(run_dir / ".hydra" / "config.yaml").env
    evaluate = load_recipe("evaluate")
    cases = {"run": ([], (trained.scenario, trained.features, trained.gain, "on")),
             "given": (["--scenario", "random", "--gain", "0.7", "--dynamics", "off"],
                       ("random", trained.features, 0.7, "off"))}
    for name, (flags, expected) in cases.items():
        out = tmp_path / f"{name}.json"
        code, _, err = run_recipe_main(evaluate, ["--run", run_dir, *flags, "--episodes", "2", "--policy", "",
                                                  "--json", out], capsys)
        assert code == 0, err[-2000:]
        doc = json.loads(out.read_text())
        config = doc["config"]
        assert (config["scenario"], config["features"], config["gain"], config["dynamics"]) == expected
        final = checkpoints(run_dir)[EPOCHS]
        assert [PathNamer().resolve(name, run_root([final])) for name in config["checkpoints"]] == [Path(final)]
        assert [m["method"] for m in doc["methods"]] == [{"ppo": "PPO", "reinforce": "REINFORCE"}[runs.learner]]

