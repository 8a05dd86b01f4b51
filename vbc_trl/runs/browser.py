"""The run browser: ``vbc-runs [DIR]`` (or ``python -m vbc_trl.runs [DIR]``) lists the training
runs under DIR (default ``runs``, the recipes' ``checkpoint.dir``) with their learner,
scenario, seed, state (``vbc_trl.runs.run_state``: running, finished, interrupted, failed, or
``died`` for a ``running`` record whose process is gone), epochs, frames, last metrics, and
last and best checkpoint (``vbc_trl.runs.run_record``); ``--json`` prints the same as one JSON
document (``SCHEMA``, ``SCHEMA_VERSION``) for scripts.

A folder under DIR (or DIR itself) is a run when it holds ``.hydra/config.yaml``,
``state.json`` or ``checkpoints/``; a batched job's folder (its config lists ``seeds``) is listed with its seeds'
run directories ``seed<k>/`` under it; any other folder is searched for runs
(``MAX_DEPTH`` levels: a sweep's folder, a folder of studies). A folder that holds no run, or
whose files are not what a trainer writes, is listed as unreadable with the reason. Hidden
folders and plain files are passed over, symbolic links not followed. Nothing is written and
torch is not imported: listing is quick while runs train.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..store.files import describe_errno
from .cli import ArgumentParser, fail, show
from .run_record import RunRecord, Unreadable, finite_or_none, learner_of, read_config, read_record

SCHEMA = "vbc-runs"
SCHEMA_VERSION = 1
#: Where the recipes write their runs (``checkpoint.dir`` of ``recipes/config/common.yaml``).
DEFAULT_DIR = "runs"
#: How many folder levels below DIR are searched for runs.
MAX_DEPTH = 6
#: The table's metric columns: the last epoch's training return and success rate, the last
#: evaluation's success rate.
TABLE_METRICS = {"RETURN": "train/return", "SUCCESS": "train/success_rate", "EVAL": "eval/success_rate"}
COLUMNS = ("RUN", "LEARNER", "SCENARIO", "SEED", "STATE", "EPOCH", "FRAMES", *TABLE_METRICS, "LAST", "BEST")


@dataclass
class Job:
    """A batched job's folder and its seeds' entries (``RunRecord`` or ``Broken``)."""

    path: Path
    learner: str | None
    scenario: str
    seeds: list[int]
    runs: list = field(default_factory=list)


@dataclass
class Broken:
    """A folder under DIR that is no readable run, and why."""

    path: Path
    reason: str
    holds_no_run: bool = False


#: Why a folder with no run in it or below is listed.
NO_RUN = "holds no training run (no .hydra/config.yaml, state.json or checkpoints/ in it or below)"


def is_run(folder: Path) -> bool:
    return any((folder / name).exists() for name in (".hydra/config.yaml", "state.json", "checkpoints"))


def find_entries(root: Path) -> list:
    """The runs, jobs and unreadable folders under ``root``, by path (``root`` itself when it
    is a run or a job). Raises ``OSError`` when ``root`` cannot be listed."""
    if is_run(root):
        return [read_entry(root)]
    return _search(root, 1, top=True)


def _search(folder: Path, depth: int, *, top: bool = False) -> list:
    try:
        children = sorted(folder.iterdir())
    except OSError as err:
        if top:
            raise
        return [Broken(folder, f"cannot be listed ({describe_errno(err)})")]
    found = []
    for child in children:
        if child.name.startswith("."):
            continue
        if child.is_symlink():
            if child.is_dir():
                found.append(Broken(child, "a symbolic link (not followed)"))
            continue
        if not child.is_dir():
            continue
        if is_run(child):
            found.append(read_entry(child))
        elif depth >= MAX_DEPTH:
            found.append(Broken(child, f"no training run within {MAX_DEPTH} levels of the listed folder"))
        else:
            inner = _search(child, depth + 1)
            empty = all(isinstance(entry, Broken) and entry.holds_no_run for entry in inner)
            found.extend([Broken(child, NO_RUN, holds_no_run=True)] if empty else inner)
    return found


def read_entry(folder: Path):
    """The ``RunRecord`` of a run's folder, the ``Job`` of a batched job's, or ``Broken``."""
    try:
        config = read_config(folder)
        if config.get("seeds") is None or (folder / "state.json").exists():
            return read_record(folder)
        job = Job(folder, learner_of(folder), config["env"]["scenario"], list(config["seeds"]))
    except (Unreadable, OSError) as err:
        return _broken(folder, err)
    for seed in job.seeds:
        seed_dir = folder / f"seed{seed}"
        if not seed_dir.is_dir():
            job.runs.append(Broken(seed_dir, f"missing: the job lists seed {seed}, whose run has not started"))
            continue
        try:
            job.runs.append(read_record(seed_dir, folder))
        except (Unreadable, OSError) as err:
            job.runs.append(_broken(seed_dir, err))
    return job


def _broken(folder: Path, err: Exception) -> Broken:
    """``folder`` listed as unreadable: the file ``err`` names, or the system's reason."""
    if isinstance(err, OSError):
        return Broken(folder, f"{err.filename or folder} cannot be read ({describe_errno(err)})")
    return Broken(folder, str(err))


# JSON ----------------------------------------------------------------------------------------

def _metrics(values: dict) -> dict:
    return {key: finite_or_none(value) for key, value in values.items()}


def run_json(record: RunRecord) -> dict:
    state = record.state
    best = None if record.best_checkpoint is None else {
        "checkpoint": str(record.best_checkpoint), "epoch": record.best_epoch,
        "metrics": _metrics(record.best_metrics)}
    return {"kind": "run", "path": str(record.path), "learner": record.learner, "scenario": record.scenario,
            "seed": record.seed, "state": state.state, "state_detail": state.describe(),
            "recorded": state.recorded, "epoch": record.epoch, "frames": record.frames,
            "metrics": _metrics(record.metrics),
            "last_checkpoint": None if record.last_checkpoint is None else str(record.last_checkpoint),
            "best_checkpoint": best, "best_by": [key for key, _ in record.ranked_by],
            "best_note": record.best_note or None}


def entry_json(entry) -> dict:
    if isinstance(entry, Broken):
        return {"kind": "unreadable", "path": str(entry.path), "reason": entry.reason}
    if isinstance(entry, Job):
        return {"kind": "job", "path": str(entry.path), "learner": entry.learner, "scenario": entry.scenario,
                "seeds": entry.seeds, "runs": [entry_json(run) for run in entry.runs]}
    return run_json(entry)


def as_json(root: Path, entries: list) -> dict:
    """The listing as one JSON document: ``schema``, ``schema_version``, ``root`` and
    ``entries`` (each ``kind`` ``run``, ``job`` with its ``runs``, or ``unreadable``); paths
    as DIR was given, NaN metrics as ``null``."""
    return {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "root": str(root),
            "entries": [entry_json(entry) for entry in entries]}


# The table -----------------------------------------------------------------------------------

def _number(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else "-"  # as the JSON's null
    return str(value)


def _name(path: Path | None) -> str:
    return "-" if path is None else path.name


def _row(entry, name: str) -> list[str]:
    if isinstance(entry, Broken):
        return [name, "-", "-", "-", "unreadable", *["-"] * (len(COLUMNS) - 5)]
    if isinstance(entry, Job):
        return [name, entry.learner or "-", entry.scenario, ",".join(map(str, entry.seeds)), "job",
                *["-"] * (len(COLUMNS) - 5)]
    return [name, entry.learner or "-", entry.scenario, str(entry.seed), entry.state.state or "-",
            _number(entry.epoch), _number(entry.frames),
            *(_number(entry.metrics.get(key)) for key in TABLE_METRICS.values()),
            _name(entry.last_checkpoint), _name(entry.best_checkpoint)]


def _note(entry, name: str) -> str | None:
    if isinstance(entry, Broken):
        return f"{name}: unreadable: {entry.reason}"
    if isinstance(entry, RunRecord) and entry.state.state not in (None, "finished"):
        return f"{name}: the run {entry.state.describe()}"
    return None


def table(root: Path, entries: list) -> str:
    """The listing as a table, a row per run (a job's seeds indented under it), names
    relative to ``root`` and checkpoints by file name; then a line for each run that has not
    finished and each unreadable folder."""
    rows, notes = [list(COLUMNS)], []
    for entry in entries:
        name = str(entry.path.relative_to(root))  # "." for DIR itself
        rows.append(_row(entry, name))
        notes.append(_note(entry, name))
        for run in entry.runs if isinstance(entry, Job) else []:
            rows.append(_row(run, f"  {run.path.name}"))
            notes.append(_note(run, str(run.path.relative_to(root))))
    widths = [max(len(row[k]) for row in rows) for k in range(len(COLUMNS))]
    lines = ["  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip()
             for row in rows]
    notes = [note for note in notes if note]
    return "\n".join(lines + ([""] + notes if notes else []))


# The command line ----------------------------------------------------------------------------

def parse_args(argv):
    parser = ArgumentParser(prog="vbc-runs", description="List the training runs under DIR: learner, scenario, "
                            "seed, state, epochs, frames, last metrics, last and best checkpoint.")
    parser.add_argument("dir", nargs="?", default=DEFAULT_DIR, metavar="DIR",
                        help=f"the folder of runs (default: {DEFAULT_DIR}, the recipes' checkpoint.dir)")
    parser.add_argument("--json", action="store_true", help=f"print one JSON document ({SCHEMA} schema "
                        f"version {SCHEMA_VERSION}) instead of the table")
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else list(argv))
    root = Path(args.dir)
    allowed = f"give a folder of training runs (default: {DEFAULT_DIR}, the recipes' checkpoint.dir)"
    if not root.exists():
        fail(f"DIR {args.dir!r} does not exist: {allowed}")
    if not root.is_dir():
        fail(f"DIR {args.dir!r} is not a folder: {allowed}")
    try:
        entries = find_entries(root)
    except OSError as err:
        fail(f"DIR {args.dir!r} cannot be listed ({describe_errno(err)}): {allowed}")
    if args.json:
        show(json.dumps(as_json(root, entries), indent=2))
    else:
        show(table(root, entries) if entries else f"no training runs under {root}")
    return 0
