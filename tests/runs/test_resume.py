"""``resume=CKPT`` runs the checkpoint's config: the overrides that rebuild it from the YAML
defaults, the few allowed overrides on top, any other refused in one line (exit code 2).

The checkpoint comes from a tiny DSPG run with the settings that once made ``resume=CKPT``
alone build SGD with 8 robots and crash (``optim.name=adam loss.normalize_returns=true
env.batch_size=4``)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf
from recipe_runs import ROOT, checkpoints

from vbc_trl.recipes import CONFIG_DIR
from vbc_trl.runs.resume import (
    RESUME_OVERRIDES,
    continued_argv,
    from_user,
    hydra_value,
    leaves,
    resumable,
)

SETTINGS = ["optim.name=adam", "loss.normalize_returns=true", "env.batch_size=4", "policy.hidden=[8,16]",
            "loss.gamma=0.9"]
TINY = ["optim.epochs=3", "collector.num_workers=1", "collector.episodes_per_epoch=4", "eval.every=0",
        "logger.backend=csv", "checkpoint.every=1"]


def recipe(*args, cwd):
    return subprocess.run([sys.executable, str(ROOT / "recipes" / "dspg.py"), *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("resume")
    done = recipe(*SETTINGS, *TINY, f"checkpoint.dir={root}", f"hydra.run.dir={root}/base", cwd=root)
    assert done.returncode == 0, done.stderr[-3000:]
    return root, checkpoints(root / "base")


def composed(argv) -> dict:
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=CONFIG_DIR, version_base="1.3"):
        return OmegaConf.to_container(compose(config_name="dspg", overrides=list(argv)), resolve=True)


def stored_config(root) -> dict:
    return OmegaConf.to_container(OmegaConf.load(root / "base" / ".hydra" / "config.yaml"), resolve=True)


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_resume_alone_composes_the_checkpoints_config(run):
    """The stored config, but for the keys the user gives (``USER_KEYS``: the defaults' here),
    whose stored values are kept under ``resumed_from``."""
    root, ckpts = run
    argv = continued_argv(CONFIG_DIR, "dspg", [f"resume={ckpts[1]}"])
    config = composed(argv)
    stored, defaults = leaves(stored_config(root)), leaves(composed([]))
    expected = {key: defaults[key] if from_user(key) else value for key, value in stored.items()}
    record = {key: value for key, value in stored.items() if from_user(key) and not key.startswith("resumed_from")}
    expected = {key: value for key, value in expected.items() if not key.startswith("resumed_from")}
    expected.update({f"resumed_from.{key}": value for key, value in record.items()}, resume=str(ckpts[1]))
    assert leaves(config) == expected
    assert config["optim"]["name"] == "adam"
    assert config["env"]["batch_size"] == 4
    assert config["resumed_from"]["checkpoint"]["dir"] == str(root)
    assert config["checkpoint"]["dir"] == "runs"


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_resumed_run_finishes_with_the_checkpoints_settings(run):
    root, ckpts = run
    done = recipe(f"resume={ckpts[1]}", f"checkpoint.dir={root}", f"hydra.run.dir={root}/resumed",
                  "checkpoint.keep_last=1", cwd=root)
    assert done.returncode == 0, done.stderr[-3000:]
    config = OmegaConf.load(root / "resumed" / ".hydra" / "config.yaml")
    assert config.optim.name == "adam" and config.loss.normalize_returns is True
    assert list(config.policy.hidden) == [8, 16] and config.env.batch_size == 4
    # keep_last=1: the last checkpoint, and the best if it is another one
    kept = checkpoints(root / "resumed")
    assert max(kept) == 3 and len(kept) <= 2


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_allowed_overrides_are_taken_from_the_command_line(run):
    _, ckpts = run
    argv = continued_argv(CONFIG_DIR, "dspg", [f"resume={ckpts[1]}", "logger.backend=tensorboard",
                                               "checkpoint.every=2", "hydra.run.dir=somewhere"])
    assert "hydra.run.dir=somewhere" in argv
    config = composed([a for a in argv if not a.startswith("hydra.")])
    assert config["logger"]["backend"] == "tensorboard" and config["checkpoint"]["every"] == 2
    assert config["optim"]["name"] == "adam"


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
@pytest.mark.parametrize("override", ["optim.name=sgd", "env.batch_size=8", "optim.epochs=10", "seed=1",
                                      "+extra.key=1", "~eval"])
def test_any_other_override_is_refused_in_one_line(run, capsys, override):
    _, ckpts = run
    with pytest.raises(SystemExit) as exit_:
        continued_argv(CONFIG_DIR, "dspg", [f"resume={ckpts[1]}", override])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1
    assert err[0].startswith(f"error: {override} is not allowed with resume=")
    assert ", ".join(RESUME_OVERRIDES) in err[0]


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_sweep_cannot_resume(run, capsys):
    _, ckpts = run
    with pytest.raises(SystemExit) as exit_:
        continued_argv(CONFIG_DIR, "dspg", ["-m", f"resume={ckpts[1]}", "logger.backend=csv,tensorboard"])
    assert exit_.value.code == 2 and "-m/--multirun" in capsys.readouterr().err


def test_without_resume_the_command_line_is_left_as_it_is():
    argv = ["optim.name=adam", "-m", "seed=0,1", "hydra.run.dir=x", "resume="]
    assert continued_argv(CONFIG_DIR, "dspg", argv) == argv


@pytest.mark.parametrize("value", [None, True, False, 0, -3, 1_000, 0.5, 1e-05, -2.5e300, float("inf"), "",
                                   "random", "on", "1.5", "null", "it's a \\ path", "end\\", "\\'q\\\\'", "a,b [c]", [20, 40], [],
                                   ["x", 1.5, None], {"a": 1, "b": [2]}])
def test_hydra_reads_back_every_value_as_written(value):
    """Hydra's own parser, not ours, reads the override back."""
    [override] = OverridesParser.create().parse_overrides([f"key={hydra_value(value)}"])
    assert override.value() == value and type(override.value()) is type(value)


def test_resumable_keys():
    assert resumable("resume") and resumable("checkpoint.keep_last") and resumable("logger.backend")
    assert resumable("collector.ray_address")
    assert not resumable("checkpointx.every") and not resumable("optim.epochs") and not resumable("logger")


@pytest.mark.parametrize(("key", "user"), [("checkpoint.dir", True), ("logger.mlflow_uri", True),
                                           ("collector.ray_address", True), ("checkpoint.signing_key", True),
                                           ("checkpoint.require_signature", True), ("resumed_from.logger.backend", True),
                                           ("checkpoint.every", False), ("collector.num_workers", False),
                                           ("env.scenario", False)])
def test_keys_from_the_user(key, user):
    assert from_user(key) is user
