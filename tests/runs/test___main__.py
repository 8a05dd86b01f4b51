"""``python -m vbc_trl.runs``: the run browser as a command, in a process of its own: it
prints what ``vbc_trl.runs.browser.main`` prints, without importing torch, and bad input is one
line and exit 2."""

from __future__ import annotations

import os
import subprocess
import sys

from recipe_runs import ROOT

from vbc_trl.runs import browser

#: Runs ``python -m vbc_trl.runs`` with ``sys.argv[1:]`` in this interpreter, then says
#: whether torch was imported.
PROBE = """
import runpy, sys
try:
    runpy.run_module("vbc_trl.runs", run_name="__main__", alter_sys=True)
except SystemExit as end:
    print(f"exit {end.code}; torch imported: {'torch' in sys.modules}", file=sys.stderr)
"""


def _run(*args: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    return subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, env=env,
                          timeout=120)


def test_the_module_lists_the_runs_as_main_does_without_torch(small_run, capsys):
    folder = small_run.parent
    done = _run(str(folder), "--json")
    assert done.stderr == "exit 0; torch imported: False\n"
    assert browser.main([str(folder), "--json"]) == 0
    assert done.stdout == capsys.readouterr().out


def test_a_bad_dir_is_one_line_and_exit_2(tmp_path):
    done = _run(str(tmp_path / "nothing"))
    assert done.stdout == ""
    assert done.stderr.splitlines() == [
        f"error: DIR {str(tmp_path / 'nothing')!r} does not exist: give a folder of training runs (default: runs, "
        "the recipes' checkpoint.dir)", "exit 2; torch imported: False"]
