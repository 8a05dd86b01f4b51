"""A training run read for its evaluation: the final checkpoint is the highest epoch's (by
number, not by name), the settings are the run's ``env.*`` values, a checkpoint gives the same
as its run directory, and what is not a run is refused naming the path."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
import yaml
from factories import recipe_config, with_overrides
from torchrl.data import Unbounded

from vbc_trl.evaluation.trained_run import RUN_SETTINGS, final_checkpoint, read_run
from vbc_trl.rl.actors import make_dspg_actor
from vbc_trl.rl.checkpoint import save_checkpoint

TRAINED = {"env.scenario": "hard", "env.features": "rendered", "env.gain": 0.8, "env.dynamics": "off"}


def write_run(root, config: dict, epochs=(2, 10)):
    """A run directory as the recipes leave it: the resolved config and real checkpoints."""
    (root / ".hydra").mkdir(parents=True)
    (root / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    actor = make_dspg_actor(Unbounded(shape=(4,)), Unbounded(shape=(1,)), hidden=(20, 40))
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    for epoch in epochs:
        save_checkpoint(root / "checkpoints" / f"epoch_{epoch:06d}.ckpt", actor=actor, optimizer=optimizer,
                        scheduler=scheduler, progress={"epoch": epoch}, config=config, env={}, metrics={})
    return root


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return write_run(tmp_path_factory.mktemp("run"), with_overrides(recipe_config("dspg"), **TRAINED))


def test_the_directory_gives_its_final_checkpoint_and_env_settings(run_dir):
    run = read_run(run_dir)
    assert run.checkpoint == run_dir / "checkpoints" / "epoch_000010.ckpt" == final_checkpoint(run_dir)
    assert run.settings == {key: TRAINED[f"env.{key}"] for key in RUN_SETTINGS}


def test_a_checkpoint_gives_what_its_directory_gives(run_dir):
    checkpoint = run_dir / "checkpoints" / "epoch_000002.ckpt"
    run = read_run(checkpoint)
    assert run.checkpoint == checkpoint and run.settings == read_run(run_dir).settings


def test_yaml_booleans_are_the_dynamics_switch(tmp_path):
    config = with_overrides(recipe_config("dspg"), **{"env.dynamics": True})
    assert read_run(write_run(tmp_path, config, epochs=(1,))).settings["dynamics"] == "on"


def test_reading_a_directory_loads_no_torch(run_dir):
    code = ("import sys; from vbc_trl.evaluation.trained_run import read_run; "
            f"read_run({str(run_dir)!r}); assert 'torch' not in sys.modules, 'torch loaded'")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda root: root / "nope", "no such run directory or checkpoint"),
        (lambda root: root, "no .hydra/config.yaml, not a training run's directory"),
        (lambda root: write_run(root, recipe_config("dspg"), epochs=()), "no checkpoints/epoch_*.ckpt in the run"),
        (lambda root: write_run(root, {"env": {"scenario": "hard", "features": "analytic"}}, epochs=(1,)),
         "the run's config has no env.gain, env.dynamics"),
        (lambda root: write_run(root, with_overrides(recipe_config("dspg"), **{"env.features": "pixels"}),
                                epochs=(1,)), "env.features='pixels' is not allowed"),
    ],
)
def test_what_is_not_a_run_is_refused_naming_it(tmp_path, make, message):
    path = make(tmp_path)
    with pytest.raises(ValueError, match="--run ") as err:
        read_run(path)
    assert str(err.value).startswith(f"--run {path}: ") and message in str(err.value)


@pytest.mark.parametrize(("text", "message"), [
    ("a: &a [x, x, x]\nb: &b [*a, *a, *a]\nc: [*b, *b, *b]\n", "holds a YAML alias"),
    ("env:\n  scenario: ${oc.env:HOME}\n", "holds a resolver"),
    ("env:\n  scenario: ${vbc_unique_dir:/tmp/x}\n", "holds a resolver"),
    ("x: '" + "a" * (1 << 20) + "'\n", "has more than 1048576 bytes"),
    ("a: [unclosed\n", "is unreadable"),
])
def test_a_crafted_run_config_is_refused_before_it_is_built(tmp_path, text, message):
    """A run folder from elsewhere: its config is read as data, within bounds."""
    write_run(tmp_path, recipe_config("dspg"), epochs=(1,))
    (tmp_path / ".hydra" / "config.yaml").write_text(text)
    with pytest.raises(ValueError) as err:
        read_run(tmp_path)
    assert str(err.value).startswith(f"--run {tmp_path}: .hydra/config.yaml ")
    assert message in str(err.value)


def test_interpolations_of_its_own_keys_are_resolved(tmp_path):
    """An interpolation of the config's own keys, as Hydra writes PPO's ``eval.scenario:
    ${env.scenario}``, is resolved as before."""
    config = with_overrides(recipe_config("ppo"), **{"eval.scenario": "hard", "env.scenario": "${eval.scenario}"})
    write_run(tmp_path, config, epochs=(1,))
    assert read_run(tmp_path).settings["scenario"] == "hard"
