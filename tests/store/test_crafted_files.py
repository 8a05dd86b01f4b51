"""Crafted files through the command lines that read them: ``evaluate --checkpoint``,
``evaluate --run``, ``vbc-export`` and ``resume=``. Each is refused in one line naming the
file and what is wrong, exit code 2, its payload never run (the canary file never created)
and nothing written; a resumed run writes only into its own folder under the user's
``checkpoint.dir``, whatever its checkpoint stored. A representative subset of
``crafted.CRAFTS`` (every vector goes through every library reader in
``tests/store/test_archive_layout.py``), since each command costs seconds."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from crafted import crafted, edited, folder, json_edit, nontensor
from omegaconf import OmegaConf
from recipe_runs import ROOT, load_recipe, run_recipe_main, snapshot

from vbc_trl.store import signing
from vbc_trl.store.checkpoint_archive import sign_existing


@pytest.fixture(scope="module")
def checkpoint(small_run) -> Path:
    return small_run / "checkpoints" / "epoch_000001.ckpt"


def assert_refused(code: int, err: str, path: Path, words: str, canary: Path) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert str(path) in lines[0]
    assert words in lines[0]
    assert not canary.exists()


def run_main(name: str, argv, capsys, tmp_path: Path) -> tuple[int, str]:
    """``(exit code, stderr)`` of the command ``name``, checking it wrote nothing."""
    before = snapshot(tmp_path)
    code, _, err = run_recipe_main(load_recipe(name), argv, capsys)
    assert snapshot(tmp_path) == before
    return code, err


@pytest.mark.parametrize("case", ["nontensor_pickle", "zip_bomb", "unicode_name", "symlink_member"])
def test_evaluate_checkpoint_refuses_a_crafted_file(checkpoint, tmp_path, capsys, case):
    canary = tmp_path / "canary"
    path, words = crafted(case, checkpoint, tmp_path, canary)
    code, err = run_main("evaluate", ["--checkpoint", path, "--episodes", "1", "--policy", ""], capsys, tmp_path)
    assert_refused(code, err, path, words, canary)


def test_evaluate_run_refuses_a_run_holding_a_crafted_checkpoint(small_run, checkpoint, tmp_path, capsys):
    canary = tmp_path / "canary"
    run = tmp_path / "run"
    shutil.copytree(small_run / ".hydra", run / ".hydra")
    (run / "checkpoints").mkdir()
    path = nontensor(checkpoint, run / "checkpoints" / "epoch_000001.ckpt", canary)
    code, err = run_main("evaluate", ["--run", run, "--episodes", "1", "--policy", ""], capsys, tmp_path)
    assert_refused(code, err, path, "is not a name vbc-trl writes", canary)


@pytest.mark.parametrize("case", ["nontensor_pickle", "huge_shape", "duplicate_member", "deep_json"])
def test_export_refuses_a_crafted_file(checkpoint, tmp_path, capsys, case):
    canary = tmp_path / "canary"
    path, words = crafted(case, checkpoint, tmp_path, canary)
    code, err = run_main("export", [path, tmp_path / "out"], capsys, tmp_path)
    assert_refused(code, err, path, words, canary)
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def signed(checkpoint, tmp_path_factory):
    """A key, a checkpoint signed with it, and a copy edited after signing and rehashed."""
    root = tmp_path_factory.mktemp("signed")
    key_file = signing.new_key(root / "signing.key")
    good = root / "signed.ckpt"
    shutil.copy(checkpoint, good)
    sign_existing(good, signing.read_key(key_file))
    name = f"{folder(good, 'env')}/value.json"
    tampered = edited(good, root / "tampered.ckpt",
                      {name: json_edit(good, name, lambda v: v["make_env"].update(gain=9.0))})
    return key_file, good, tampered


@pytest.mark.parametrize("command", ["evaluate", "export"])
def test_require_signature_refuses_a_tampered_then_rehashed_file(signed, tmp_path, capsys, command):
    key_file, _, tampered = signed
    flags = ["--require-signature", "--signing-key", key_file]
    argv = (["--checkpoint", tampered, "--episodes", "1", "--policy", "", *flags] if command == "evaluate"
            else [tampered, tmp_path / "out", *flags])
    code, err = run_main(command, argv, capsys, tmp_path)
    assert_refused(code, err, tampered, "does not match its signature", tmp_path / "canary")


def test_require_signature_needs_a_key(signed, tmp_path, capsys):
    code, err = run_main("export", [signed[1], tmp_path / "out", "--require-signature"], capsys, tmp_path)
    assert code == 2
    assert err.strip() == "error: --require-signature needs --signing-key: the key file the signature is checked with"


def test_export_of_a_signed_checkpoint_with_its_key(signed, tmp_path, capsys):
    key_file, good, _ = signed
    code, out, err = run_recipe_main(load_recipe("export"), [good, tmp_path / "out", "--require-signature",
                                                             "--signing-key", key_file], capsys)
    assert code == 0, err
    assert (tmp_path / "out" / "controller.json").is_file()


# ------------------------------------------------------------------------------------------
# resume=: the training recipe's command line


def resume(tmp_path: Path, path: Path, *overrides: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "recipes" / "dspg.py"), f"resume={path}",
                           f"checkpoint.dir={tmp_path}/runs", *overrides], capture_output=True, text=True, cwd=tmp_path)


def test_resume_refuses_a_collection_state_of_another_type(checkpoint, tmp_path):
    canary = tmp_path / "canary"
    path = nontensor(checkpoint, tmp_path / "collection.ckpt", canary, component="collection")
    done = resume(tmp_path, path)
    assert_refused(done.returncode, done.stderr, path, "is not a name vbc-trl writes", canary)
    assert not (tmp_path / "runs").exists()


def test_resume_requiring_a_signature_refuses_a_tampered_then_rehashed_file(signed, tmp_path):
    key_file, _, tampered = signed
    done = resume(tmp_path, tampered, "checkpoint.require_signature=true", f"checkpoint.signing_key={key_file}")
    assert_refused(done.returncode, done.stderr, tampered, "does not match its signature", tmp_path / "canary")
    assert not (tmp_path / "runs").exists()


def test_resume_refuses_a_stored_interpolation(checkpoint, tmp_path):
    """A stored string that Hydra would resolve: ``vbc_unique_dir`` would make a folder."""
    canary = tmp_path / "canary_dir"
    name = f"{folder(checkpoint, 'config')}/value.json"
    path = edited(checkpoint, tmp_path / "interpolation.ckpt", {name: json_edit(
        checkpoint, name, lambda v: v["eval"].update(scenario="${vbc_unique_dir:" + str(canary) + "}"))})
    done = resume(tmp_path, path)
    assert_refused(done.returncode, done.stderr, path, "holds an interpolation", canary)
    assert not (tmp_path / "runs").exists()


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_a_resumed_run_writes_and_connects_where_the_user_says(checkpoint, tmp_path):
    """The stored ``checkpoint.dir``, logger and Ray address point elsewhere; the resumed run
    writes only into its own folder under the command line's ``checkpoint.dir``, with the
    local defaults' logger, and keeps the stored values under ``resumed_from``."""
    elsewhere = tmp_path / "elsewhere"
    stored = {"checkpoint": {"dir": str(elsewhere)},
              "logger": {"backend": "mlflow", "mlflow_uri": "http://203.0.113.9:5000", "project": "leak"},
              "collector": {"ray_address": "203.0.113.9:6379"}}
    name = f"{folder(checkpoint, 'config')}/value.json"

    def edit(config):
        for group, values in stored.items():
            config[group].update(values)

    path = edited(checkpoint, tmp_path / "elsewhere.ckpt", {name: json_edit(checkpoint, name, edit)})
    done = resume(tmp_path, path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere.ckpt", "runs"]
    (run,) = list((tmp_path / "runs").iterdir())
    config = OmegaConf.to_container(OmegaConf.load(run / ".hydra" / "config.yaml"))
    assert config["checkpoint"]["dir"] == f"{tmp_path}/runs"
    assert config["logger"]["backend"] == "csv"
    assert config["logger"]["mlflow_uri"] == ""
    assert config["collector"]["ray_address"] == ""
    assert config["resumed_from"]["logger"]["mlflow_uri"] == "http://203.0.113.9:5000"
    assert config["resumed_from"]["checkpoint"]["dir"] == str(elsewhere)
    assert config["resumed_from"]["collector"] == {"ray_address": "203.0.113.9:6379"}
    assert json.loads((run / "state.json").read_text())["state"] == "finished"
