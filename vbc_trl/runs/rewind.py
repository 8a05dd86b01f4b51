"""A resumed run that continues in its own run directory ("in place"): the directory it
writes (``hydra.run.dir``) is the one its checkpoint came from (``<run>/checkpoints/``; for a
batched job, the job's folder, whose ``seed<k>/`` are its seeds' run directories).

Before the run continues, each of its run directories is rewound to the checkpoint: the
checkpoints of later epochs are removed (each renamed aside, then unlinked, as
``CheckpointWriter.prune`` removes one) and the rows of every CSV log
(``logs/scalars/**/*.csv``, TorchRL's ``CSVLogger``: ``step,value`` with the frame count as
the step) logged after the checkpoint's frame count are dropped, each file rewritten whole
(``vbc_trl.store.files.atomic_output``). The CSV logger appends to its files, so the run then
ends with the logs, checkpoint names and state of the run never stopped. The other loggers'
files (TensorBoard's event files, W&B's and MLflow's stores) cannot be rewound: in place,
only ``REWINDABLE_BACKENDS`` are allowed, and never while the run's trainer still runs. The
checkpoints kept are verified first, so a damaged one stops the rewind before any change.
The standard library only.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

from ..store.checkpoint_archive import read_verified
from ..store.files import atomic_output, remove_whole
from .cli import fail
from .given_folders import flag_value, resumed_dir
from .run_state import read_run_state

#: The ``logger.backend`` values a run resumed in place may use: the CSV logger (its rows
#: can be rewound) or none.
REWINDABLE_BACKENDS = ("csv", "")
#: Where a run directory's CSV logs are (TorchRL's ``CSVLogger`` under ``logs/``).
SCALARS = Path("logs") / "scalars"
_CHECKPOINT_NAME = re.compile(r"epoch_(\d{6})\.ckpt")


def in_place(run_dir: str | Path, checkpoint: str | Path) -> bool:
    """Whether the run writing ``run_dir`` resumes ``checkpoint`` from its own
    ``checkpoints/`` folder."""
    return Path(checkpoint).resolve().parent == (Path(run_dir) / "checkpoints").resolve()


def check_in_place(resume: str, argv_flags: Sequence[str], backend: str | None, run_dirs: Sequence[Path]) -> None:
    """Refuse, before anything is written, a resume in place (``hydra.run.dir`` among
    ``argv_flags`` naming the directory ``resume`` continues) with a logger whose files
    cannot be rewound, or of a run whose trainer still runs (``run_dirs``: its run
    directories): one line, exit 2."""
    own = resumed_dir(resume)
    target = flag_value(argv_flags, "hydra.run.dir")
    if own is None or target is None or Path(target).resolve() != own:
        return
    check_backend(backend)
    for run_dir in run_dirs:
        try:
            state = read_run_state(run_dir)
        except ValueError as err:
            fail(f"resume={resume!r}: {err}")
        if state.state == "running":
            fail(f"hydra.run.dir={target!r} is not allowed with resume={resume!r}: the run {run_dir} "
                 f"{state.describe()}, and two trainers cannot write one run directory")


def check_backend(backend: str | None) -> None:
    """Refuse ``logger.backend`` of a run resumed in place unless its files can be rewound
    (``REWINDABLE_BACKENDS``): one line, exit 2."""
    if (backend or "") not in REWINDABLE_BACKENDS:
        fail(f"logger.backend={backend!r} is not allowed when a resumed run continues in its own run directory "
             "(hydra.run.dir names it): its files cannot be rewound to the checkpoint; use logger.backend=csv "
             "or an empty logger.backend, or let the run write a new directory")


def continue_in_place(backend: str | None, run_dirs: Sequence[Path], checkpoints: Sequence[str | Path],
                      progresses: Sequence) -> bool:
    """Rewind each of ``run_dirs`` that resumes its checkpoint of ``checkpoints`` in place to
    that checkpoint's progress (of ``progresses``: ``epoch`` and ``frames``; ``rewind_run``);
    whether any did. ``backend`` (``logger.backend``) must be rewindable then
    (``check_backend``)."""
    rewound = False
    for run_dir, checkpoint, progress in zip(run_dirs, checkpoints, progresses, strict=False):
        if in_place(run_dir, checkpoint):
            check_backend(backend)
            rewind_run(run_dir, progress.epoch, progress.frames)
            rewound = True
    return rewound


def rewind_run(run_dir: str | Path, epoch: int, frames: int) -> None:
    """Rewind the run directory ``run_dir`` to its checkpoint of ``epoch`` (``frames``
    collected): later checkpoints removed, later CSV rows dropped. The checkpoints kept (which
    the run's checkpoint writer ranks) are checked first: a damaged one raises
    ``CheckpointDamaged`` naming it before anything changes."""
    folder = Path(run_dir) / "checkpoints"
    for path in sorted(folder.glob("epoch_*.ckpt")):
        if (match := _CHECKPOINT_NAME.fullmatch(path.name)) and int(match.group(1)) <= epoch:
            read_verified(path, ("metrics",))
    remove_later_checkpoints(folder, epoch)
    for path in sorted((Path(run_dir) / SCALARS).rglob("*.csv")):
        rewind_csv(path, frames)


def remove_later_checkpoints(directory: Path, epoch: int) -> list[Path]:
    """Remove the checkpoints of ``directory`` of epochs after ``epoch``, each renamed aside
    first (``vbc_trl.store.files.remove_whole``); the paths removed."""
    removed = []
    for path in sorted(directory.glob("epoch_*.ckpt")):
        match = _CHECKPOINT_NAME.fullmatch(path.name)
        if match and int(match.group(1)) > epoch:
            remove_whole(path)
            removed.append(path)
    return removed


def rewind_csv(path: Path, frames: int) -> bool:
    """Drop the rows of the ``step,value`` CSV at ``path`` whose step is beyond ``frames``
    (and a last line without its newline, a write cut short), rewriting the file whole; a
    file left without rows is removed (the run never stopped had not written it yet). A file
    with nothing to drop is left as it is. Whether the file changed."""
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    kept = [line for line in lines if line.endswith("\n") and not _beyond(line, frames)]
    if len(kept) == len(lines):
        return False
    if not any(_step(line) is not None for line in kept):
        path.unlink()
        return True
    with atomic_output(path) as tmp:
        tmp.write_text("".join(kept))
    return True


def _step(line: str) -> float | None:
    try:
        return float(line.partition(",")[0])
    except ValueError:
        return None


def _beyond(line: str, frames: int) -> bool:
    step = _step(line)
    return step is not None and step > frames
