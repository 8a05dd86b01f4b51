"""How a results file names a path, so that anyone can rerun it: never a machine's absolute path.

A results file (``results.json``, ``results.md`` of ``recipes/evaluate.py`` and
``recipes/compare_learners.py``, and ``evaluate --json``) names the command that made it, the
checkpoints it read (in its settings, and in the method names of several checkpoints), its
starts file and the oracle's cache (``docs/result_schema.md``). Each path is named by the first rule that applies:

1. below the current directory (a clone, where the command ran): relative to it,
   ``runs/ppo/checkpoints/epoch_000010.ckpt``;
2. below the run root ``RUNS``, the deepest folder holding every run the command was given
   (``run_root``): ``RUNS/`` and the path below it, ``RUNS/ppo_sweep/0/checkpoints/...``;
   put the folder in its place (``RUNS=/scratch/runs``) to rerun the command;
3. below the home folder: ``~/`` and the path below it (a shell expands it), as the oracle's
   cache is by default;
4. else relative to the current directory (``../data/starts.csv``).

A command's arguments are named so too, each one that names a path: an absolute one, or
one that leads out of the current directory (``..``); ``--flag=PATH`` as well. Names, numbers
and paths inside the current directory stay as they were given.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

#: The placeholder of the run root in a results file.
RUNS = "RUNS"


def run_dir_of(path: str | Path) -> Path:
    """The run folder a command was given as ``path``: a checkpoint's run
    (``<run>/checkpoints/<file>``), a checkpoint file's own folder otherwise, or the folder
    itself."""
    path = Path(os.path.abspath(path))
    if path.is_dir():
        return path
    return path.parent.parent if path.parent.name == "checkpoints" else path.parent


def run_root(runs: Iterable[str | Path]) -> Path | None:
    """The folder ``RUNS`` stands for: the deepest folder holding every run of ``runs`` (run
    folders, sweep folders or checkpoints; ``run_dir_of``), ``None`` without runs or when it
    would be the file system's root."""
    parents = [str(run_dir_of(path).parent) for path in runs]
    if not parents:
        return None
    root = Path(os.path.commonpath(parents))
    return None if root == Path(root.anchor) else root


def _below(path: str, folder: Path | None) -> str | None:
    """``path`` relative to ``folder`` when it lies below it (or is it), else ``None``."""
    if folder is None:
        return None
    relative = os.path.relpath(path, folder)
    return None if relative == ".." or relative.startswith(".." + os.sep) else relative


@dataclass(frozen=True)
class PathNamer:
    """Names paths as the module doc says, for a command run in ``cwd`` on the runs below
    ``runs`` (``run_root``; ``None``: no run root)."""

    cwd: Path = field(default_factory=Path.cwd)
    runs: Path | None = None

    def name(self, path: str | Path) -> str:
        """The portable name of ``path`` (relative to ``cwd`` if not absolute)."""
        full = os.path.normpath(os.path.join(self.cwd, os.fspath(path)))
        for folder, head in ((self.cwd, None), (self.runs, RUNS), (Path.home(), "~")):
            relative = _below(full, folder)
            if relative is not None:
                return relative if head is None else head if relative == "." else f"{head}/{Path(relative).as_posix()}"
        try:
            return os.path.relpath(full, self.cwd)
        except ValueError:  # another drive: no relative path exists
            return os.fspath(path)

    def resolve(self, name: str, runs: str | Path) -> Path:
        """The path a ``name`` of a results file stands for, with the run root ``runs`` put
        in place of ``RUNS`` (and the home folder of ``~``), from ``cwd``."""
        if name == RUNS or name.startswith(RUNS + "/"):
            return Path(os.path.normpath(Path(runs) / name[len(RUNS) + 1:]))
        return Path(os.path.normpath(self.cwd / Path(name).expanduser()))

    def argument(self, token: str) -> str:
        """A command-line argument as a results file shows it: one naming a path outside
        ``cwd`` (absolute, or with ``..``) by its portable name, ``--flag=PATH`` too; any
        other as it is."""
        flag, equals, value = token.partition("=") if token.startswith("--") else ("", "", token)
        if not (os.path.isabs(value) or ".." in Path(value).parts):
            return token
        return f"{flag}{equals}{self.name(value)}"

    def arguments(self, argv: Sequence[str]) -> list[str]:
        """Every argument of ``argv`` as ``argument`` names it."""
        return [self.argument(token) for token in argv]
