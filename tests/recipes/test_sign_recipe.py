"""``vbc-sign`` through its main: a new key, checkpoints signed and checked with it, and bad
input (no key, a file that is no key, a crafted checkpoint) one line and exit code 2."""

from __future__ import annotations

import shutil

import pytest
from crafted import CRAFTS
from recipe_runs import load_recipe, run_recipe_main


@pytest.fixture()
def copy(small_run, tmp_path):
    path = tmp_path / "run.ckpt"
    shutil.copy(small_run / "checkpoints" / "epoch_000001.ckpt", path)
    return path


def test_new_key_sign_and_check(copy, tmp_path, capsys):
    recipe = load_recipe("sign")
    key = tmp_path / "k"
    code, out, _ = run_recipe_main(recipe, ["--new-key", key], capsys)
    assert code == 0 and f"wrote a new key to {key}" in out
    code, out, _ = run_recipe_main(recipe, ["--key", key, copy], capsys)
    assert code == 0 and out.startswith(f"signed: {copy}")
    code, out, _ = run_recipe_main(recipe, ["--key", key, "--check", copy], capsys)
    assert code == 0 and out.startswith(f"signature matches: {copy}")


@pytest.mark.parametrize(("argv", "words"), [
    (["--check"], "give --new-key FILE, or --key FILE and one or more checkpoints"),
    (["--key", "{key}"], "give --new-key FILE, or --key FILE and one or more checkpoints"),
    (["--key", "{notkey}", "{ckpt}"], "does not hold a key"),
    (["--key", "{key}", "--check", "{ckpt}"], "is not signed"),
    (["--key", "{key}", "{crafted}"], "is not a name vbc-trl writes"),
])
def test_bad_input_is_one_line_and_exit_2(copy, tmp_path, capsys, argv, words):
    recipe = load_recipe("sign")
    key, notkey = tmp_path / "k", tmp_path / "notkey"
    run_recipe_main(recipe, ["--new-key", key], capsys)
    notkey.write_text("hello")
    crafted = CRAFTS["nontensor_pickle"][0](copy, tmp_path / "crafted.ckpt", tmp_path / "canary")
    argv = [a.format(key=key, notkey=notkey, ckpt=copy, crafted=crafted) for a in argv]
    code, _, err = run_recipe_main(recipe, argv, capsys)
    assert code == 2
    assert len(err.strip().splitlines()) == 1
    assert words in err
    assert not (tmp_path / "canary").exists()
