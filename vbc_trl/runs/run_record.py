"""What a training run's directory says about the run, read as data: the run browser's record
of it (``vbc_trl.runs.browser``).

A run directory (``vbc_trl.runs.seed_runs``) holds ``.hydra/config.yaml`` (the resolved config:
scenario, seed, ``eval.every``, ``resume``), ``.hydra/hydra.yaml`` (the recipe's config name,
its learner; a batched job's seed directory has it in its job's folder), ``state.json``
(``vbc_trl.runs.run_state``), the CSV log ``logs/scalars/<group>/<name>.csv`` (``step,value``
rows, the step the seed's frames, one ``train/`` and ``time/`` row per epoch, an ``eval/`` row
per evaluation) and ``checkpoints/epoch_<epoch>.ckpt``.

Read with ``yaml.safe_load``, ``json`` and ``csv`` only, each file bounded in size; no
checkpoint is opened. A file that is not what a trainer writes raises ``Unreadable`` naming
it. The best checkpoint is the one the run's own writer keeps (``vbc_trl.rl.ranking``: by
``eval/success_rate`` then fewer ``eval/cycles_mean`` when the run evaluates, else by
``train/return``; the earliest of equals), found among the checkpoints on disk from the values
its CSV log holds for their epochs; without a CSV log there is none to name.
"""

from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..rl.ranking import checkpoint_score, ranking_of
from .run_state import RunState, read_run_state

#: The largest YAML file read (a run's config is some kilobytes).
MAX_YAML_BYTES = 1 << 20
#: The largest CSV file read (a row is some 30 bytes: a million epochs).
MAX_CSV_BYTES = 64 << 20
CHECKPOINT_NAME = re.compile(r"epoch_(\d{6,})\.ckpt")
#: The scalar logged once per epoch, whose rows number the epochs a run directory logged.
EPOCH_SCALAR = "train/return"


class Unreadable(ValueError):
    """A file of a run directory that is not what a trainer writes; the message names it."""


@dataclass
class RunRecord:
    """A run directory as the browser lists it: ``None`` where its files do not say."""

    path: Path
    learner: str | None
    scenario: str
    seed: int
    state: RunState
    epoch: int | None = None
    frames: int | None = None
    metrics: dict = field(default_factory=dict)
    last_checkpoint: Path | None = None
    best_checkpoint: Path | None = None
    best_epoch: int | None = None
    best_metrics: dict = field(default_factory=dict)
    ranked_by: tuple = ()
    best_note: str = ""


def read_bounded(path: Path, limit: int) -> bytes:
    with path.open("rb") as file:
        data = file.read(limit + 1)
    if len(data) > limit:
        raise Unreadable(f"{path} has more than {limit} bytes, more than a trainer writes")
    return data


def read_yaml(path: Path) -> dict:
    """The mapping of the YAML file ``path`` (``yaml.safe_load``)."""
    import yaml

    try:
        data = yaml.safe_load(read_bounded(path, MAX_YAML_BYTES))
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        raise Unreadable(f"{path} is not YAML ({' '.join(str(err).split())[:120]})") from None
    except RecursionError:
        raise Unreadable(f"{path} is nested deeper than a trainer writes") from None
    if not isinstance(data, dict):
        raise Unreadable(f"{path} holds no mapping")
    return data


def read_config(run_dir: Path) -> dict:
    """The run's ``.hydra/config.yaml``, with the entries the browser reads checked."""
    path = run_dir / ".hydra" / "config.yaml"
    if not path.is_file():
        raise Unreadable(f"{run_dir} has no .hydra/config.yaml: not a training run's directory")
    config = read_yaml(path)
    env, evaluation = config.get("env"), config.get("eval")
    seeds = config.get("seeds")
    if not (isinstance(env, dict) and isinstance(env.get("scenario"), str) and _whole(config.get("seed"))
            and isinstance(evaluation, dict) and _whole(evaluation.get("every"))
            and (seeds is None or (isinstance(seeds, list) and seeds and all(_whole(s) for s in seeds)))):
        raise Unreadable(f"{path} is no training run's config: it needs env.scenario, seed, eval.every and "
                         "seeds (null or a list of whole numbers)")
    return config


def _whole(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def learner_of(*run_dirs: Path) -> str | None:
    """The learner (the recipe's config name in ``.hydra/hydra.yaml``) of the first of
    ``run_dirs`` that has one."""
    for run_dir in run_dirs:
        path = run_dir / ".hydra" / "hydra.yaml"
        if path.is_file():
            name = read_yaml(path)
            for key in ("hydra", "job", "config_name"):
                name = name.get(key) if isinstance(name, dict) else None
            if not isinstance(name, str):
                raise Unreadable(f"{path} names no hydra.job.config_name")
            return name
    return None


def read_scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Each scalar of the run's CSV log, ``name -> [(step, value), ...]`` in the order
    logged; a last line without its newline (a write cut short) is left out."""
    folder = run_dir / "logs" / "scalars"
    scalars = {}
    for path in sorted(folder.rglob("*.csv")) if folder.is_dir() else []:
        text = read_bounded(path, MAX_CSV_BYTES).decode("utf-8", errors="replace")
        lines = text.split("\n")[:-1]  # the part after the last newline is not a whole row
        rows = []
        for number, row in enumerate(csv.reader(io.StringIO("\n".join(lines))), start=1):
            try:
                step, value = row
                rows.append((int(step), float(value)))
            except ValueError:
                raise Unreadable(f"{path} line {number} is not a step,value row of a CSV log") from None
        scalars[str(path.relative_to(folder).with_suffix(""))] = rows
    return scalars


def checkpoint_epochs(run_dir: Path) -> dict[int, Path]:
    """The run's checkpoints on disk by epoch (the names a writer gives; leftovers of killed
    writes are hidden files and left out)."""
    folder = run_dir / "checkpoints"
    found = {}
    for path in sorted(folder.iterdir()) if folder.is_dir() else []:
        matched = CHECKPOINT_NAME.fullmatch(path.name)
        if matched and path.is_file():
            found[int(matched.group(1))] = path
    return found


def _start_epoch(config: dict, state: RunState, logged: int) -> int | None:
    """The epoch the run directory's log starts after: the recorded epoch less the epochs
    logged, else the epoch of the checkpoint it resumed (0 for a fresh run); ``None`` when
    neither says (a job resumed from its folder, still running)."""
    recorded = state.recorded.get("epoch")
    if _whole(recorded):
        return recorded - logged if recorded >= logged else None
    resume = config.get("resume") or ""
    if not resume:
        return 0
    matched = CHECKPOINT_NAME.fullmatch(Path(str(resume)).name)
    return int(matched.group(1)) if matched else None


def _by_epoch(scalars: dict, key: str, start: int, every: int) -> dict[int, float]:
    """The values of scalar ``key`` by epoch: a ``train/`` or ``time/`` row per epoch after
    ``start``, an ``eval/`` row per epoch that is a multiple of ``every``."""
    rows = scalars.get(key, [])
    if key.startswith("eval/"):
        first = (start // every + 1) * every if every else 0
        epochs = [first + k * every for k in range(len(rows))]
    else:
        epochs = [start + 1 + k for k in range(len(rows))]
    return {epoch: value for epoch, (_, value) in zip(epochs, rows, strict=True)}


def read_record(run_dir: Path, job_dir: Path | None = None) -> RunRecord:
    """The record of the run in ``run_dir`` (a seed of the batched job in ``job_dir``; by
    default the learner of a run without its own Hydra record is its parent folder's).
    Raises ``Unreadable`` naming the file that is not what a trainer writes."""
    config = read_config(run_dir)
    try:
        state = read_run_state(run_dir)
    except ValueError as err:
        raise Unreadable(str(err)) from None
    learner = learner_of(run_dir, job_dir or run_dir.parent)  # a seed's: its job's
    record = RunRecord(run_dir, learner, config["env"]["scenario"], config["seed"], state)
    checkpoints = checkpoint_epochs(run_dir)
    record.last_checkpoint = checkpoints[max(checkpoints)] if checkpoints else None
    scalars = read_scalars(run_dir)
    record.metrics = {name: rows[-1][1] for name, rows in scalars.items() if rows}
    logged = scalars.get(EPOCH_SCALAR, [])
    start = _start_epoch(config, state, len(logged))
    recorded = state.recorded.get("epoch")
    record.epoch = recorded if _whole(recorded) else (start + len(logged) if start is not None else None)
    record.frames = logged[-1][0] if logged else None
    record.ranked_by = ranking_of(config)
    if not scalars:
        logger = config.get("logger")
        backend = logger.get("backend") if isinstance(logger, dict) else None
        record.best_note = f"no CSV log to rank by (logger.backend={backend or 'empty'})"
    elif start is None:
        record.best_note = "its log's epochs are unknown (a job resumed from its folder, not ended)"
    else:
        _rank(record, scalars, checkpoints, start, config["eval"]["every"])
    return record


def _rank(record: RunRecord, scalars: dict, checkpoints: dict[int, Path], start: int, every: int) -> None:
    """The best of ``checkpoints`` by the run's ranking, as its writer keeps it."""
    values = {key: _by_epoch(scalars, key, start, every) for key, _ in record.ranked_by}
    best = None
    for epoch, path in sorted(checkpoints.items()):
        metrics = {key: by_epoch[epoch] for key, by_epoch in values.items() if epoch in by_epoch}
        score = checkpoint_score(metrics, record.ranked_by)
        if score is not None and (best is None or score > best[0]):
            best = (score, epoch, path, metrics)
    if best is None:
        record.best_note = f"no checkpoint has {record.ranked_by[0][0]}"
        return
    _, record.best_epoch, record.best_checkpoint, record.best_metrics = best


def finite_or_none(value: float | None) -> float | None:
    """``value``, with NaN and infinities as ``None`` (JSON has no NaN)."""
    return value if value is None or math.isfinite(value) else None
