"""The ``vbc-export`` command (vbc_trl.recipes.export): through ``python -m`` it writes the program,
the ONNX policy and controller.json, and the controller they make runs (``tests/test_packaging.py``
checks the console script); a bad checkpoint, a file or a non-empty folder as OUT_DIR is one line and
exit code 2, and nothing is written or changed; ``--overwrite`` replaces a folder."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from factories import policy_checkpoint

from vbc_trl.deploy.controller import ServoController
from vbc_trl.recipes.export import main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return policy_checkpoint(tmp_path_factory.mktemp("ckpt") / "policy.ckpt", "ppo", scenario="paper",
                             features="analytic", action="mix_gain", observation="full")


def _run(argv, capsys):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exit_:
        code = exit_.code
    return code, *capsys.readouterr()


def test_python_m_writes_a_controller_that_runs(checkpoint, tmp_path):
    out = tmp_path / "exported"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    done = subprocess.run([sys.executable, "-m", "vbc_trl.recipes.export", str(checkpoint), str(out)],
                          capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["controller.json", "policy.onnx", "policy.pt2"]
    assert [p.name for p in tmp_path.iterdir()] == ["exported"]
    controller = ServoController.load(out)
    command = controller.step(np.asarray(controller.spec.s_star) + 5.0, 2.0)
    assert command.twist.shape == (3,) and np.all(np.isfinite(command.twist))


def test_overwrite_replaces_a_folder_with_files(checkpoint, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "old.txt").write_text("earlier")
    code, _, err = _run([checkpoint, out, "--overwrite"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["controller.json", "policy.onnx", "policy.pt2"]


@pytest.mark.parametrize(("case", "message"), [
    ("missing_checkpoint", r"error: checkpoint '.*nope.ckpt' does not exist"),
    ("not_a_checkpoint", r"error: checkpoint '.*bad.ckpt' is not a readable vbc-trl checkpoint"),
    ("folder_with_files", r"error: OUT_DIR '.*out' exists and is not empty: pass --overwrite to replace it"),
    ("file", r"error: OUT_DIR '.*out' is a file: give a folder"),
])
def test_bad_input_is_one_line_and_exit_2(checkpoint, tmp_path, capsys, case, message):
    out, ckpt = tmp_path / "out", checkpoint
    if case == "missing_checkpoint":
        ckpt = tmp_path / "nope.ckpt"
    elif case == "not_a_checkpoint":
        ckpt = tmp_path / "bad.ckpt"
        ckpt.write_bytes(b"not an archive")
    elif case == "folder_with_files":
        out.mkdir()
        (out / "old.txt").write_text("earlier")
    else:
        out.write_text("a file")
    before = {p.name: p.read_bytes() if p.is_file() else sorted(c.name for c in p.iterdir())
              for p in tmp_path.iterdir()}
    code, _, err = _run([ckpt, out], capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and re.match(message, err.strip()), err
    after = {p.name: p.read_bytes() if p.is_file() else sorted(c.name for c in p.iterdir())
             for p in tmp_path.iterdir()}
    assert after == before
