"""The shared command-line argument types: what they accept, and the one-line message that
names the bad value and what is allowed; ``show``, which prints a command's results on a
narrow encoding and on a closed pipe without an error."""

import argparse
import io
import os
import sys

import pytest

from vbc_trl.runs.cli import (
    command_line,
    int_at_least,
    names_arg,
    positive_float,
    show,
    write_result_set,
)


def test_names_arg_splits_on_commas_and_spaces_and_expands_all():
    parse = names_arg(("raw", "gym"), "row", all_word=True)
    assert parse("raw, gym") == ["raw", "gym"] and parse("gym raw") == ["gym", "raw"]
    assert parse("all") == ["raw", "gym"]
    with pytest.raises(argparse.ArgumentTypeError, match="unknown row nope: choose from raw, gym or all"):
        parse("raw,nope")
    with pytest.raises(argparse.ArgumentTypeError, match="unknown row ',': choose from raw, gym$"):
        names_arg(("raw", "gym"), "row")(",")


@pytest.mark.parametrize(("text", "ok"), [("2", True), ("1", False), ("x", False), ("2.5", False)])
def test_int_at_least(text, ok):
    parse = int_at_least(2)
    if ok:
        assert parse(text) == int(text)
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=f"'{text}' is not allowed: must be an integer >= 2"):
            parse(text)


@pytest.mark.parametrize("text", ["0", "-1", "nan", "inf", "x"])
def test_positive_float_rejects(text):
    with pytest.raises(argparse.ArgumentTypeError, match=f"'{text}' is not allowed: must be a number > 0"):
        positive_float(text)
    assert positive_float("0.25") == 0.25


@pytest.mark.parametrize(
    ("argv0", "head"),
    [
        ("/venv/bin/vbc-compare-learners", "vbc-compare-learners"),
        ("/site-packages/vbc_trl/recipes/compare_learners.py", "python -m vbc_trl.recipes.compare_learners"),
        ("recipes/compare_learners.py", "python recipes/compare_learners.py"),
        ("/venv/bin/vbc-evaluate", "python recipes/compare_learners.py"),  # another program
    ],
)
def test_command_line_names_how_the_recipe_was_started(monkeypatch, argv0, head):
    monkeypatch.setattr("sys.argv", [argv0])
    assert command_line("compare_learners", ["runs/a b", "--out", "x"]) == f"{head} 'runs/a b' --out x"



def _stdout_on(monkeypatch, encoding: str) -> tuple[io.TextIOWrapper, int]:
    """``sys.stdout`` on the write end of a real pipe, in ``encoding``; and the read end."""
    read, write = os.pipe()
    stream = io.TextIOWrapper(os.fdopen(write, "wb"), encoding=encoding)
    monkeypatch.setattr(sys, "stdout", stream)
    return stream, read


def test_show_falls_back_to_ascii_marks_where_the_encoding_cannot_hold_them(monkeypatch):
    stream, read = _stdout_on(monkeypatch, "ascii")
    show("| C-JM | [106.0, 114.0]\u2020 | \u00b11 sd | caf\u00e9 |")
    stream.close()
    with os.fdopen(read, "rb") as pipe:
        assert pipe.read() == b"| C-JM | [106.0, 114.0]* | +/-1 sd | caf\\xe9 |\n"


def test_show_keeps_the_marks_where_the_encoding_holds_them(monkeypatch):
    stream, read = _stdout_on(monkeypatch, "utf-8")
    show("[106.0, 114.0]\u2020")
    stream.close()
    with os.fdopen(read, "rb") as pipe:
        assert pipe.read() == "[106.0, 114.0]\u2020\n".encode()


def test_show_on_a_closed_pipe_ends_the_printing_quietly(monkeypatch):
    """The reader gone (``| true``): no error, later prints go nowhere, and the stream's
    descriptor now writes to the null device (so the flush at exit cannot fail either)."""
    stream, read = _stdout_on(monkeypatch, "utf-8")
    os.close(read)
    show("the table")
    show("wrote ...")
    assert os.path.samestat(os.fstat(stream.fileno()), os.stat(os.devnull))
    stream.close()


def test_a_set_the_disk_refuses_midway_is_one_line_exit_1_and_the_old_set_kept(tmp_path, tmpfs, capsys):
    """A 1 MB tmpfs filled while the set is written (past the check before the work)."""
    disk = tmpfs.mount(tmp_path / "disk", size="1m")
    (disk / "out").mkdir()
    (disk / "out" / "results.md").write_text("the old set")

    def write(folder):
        (folder / "results.md").write_text("new")
        (folder / "rollout.mcap").write_bytes(b"x" * 2_000_000)
        return [folder / "results.md", folder / "rollout.mcap"]

    with pytest.raises(SystemExit) as exited:
        write_result_set(disk / "out", write)
    assert exited.value.code == 1
    out = disk / "out"  # the failed write() names no file: the set's folder is named
    assert capsys.readouterr().err == f"error: cannot write {out}: No space left on device (ENOSPC); {out} is as it was\n"
    assert [(p.name, p.read_text()) for p in disk.iterdir() for p in p.iterdir()] == [("results.md", "the old set")]
