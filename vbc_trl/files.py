"""Writing files and folders so that nothing already written is lost or half-replaced, and
making folders that no other process shares."""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh temporary path next to ``path`` for the caller to create; on success move
    it onto ``path``.

    Readers (Foxglove, a watching notebook) never see a half-written file, and a failed write
    leaves neither a partial final file nor the temporary behind. The temporary lives in the
    same directory so that ``os.replace`` is an atomic rename on one filesystem, and it is
    only named here, not created (unlike ``mkstemp``), so the final file gets the usual
    umask permissions rather than 0600.
    """
    final = Path(path)
    tmp = final.with_name(f".{final.name}.{uuid.uuid4().hex}.tmp")
    try:
        yield tmp
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)


def _sibling(final: Path, kind: str, tag: str) -> Path:
    """The sibling ``.<name>.<kind>-<pid>-<random>`` of ``final`` (kind ``tmp`` or ``old``)."""
    return final.with_name(f".{final.name}.{kind}-{tag}")


def _writer_alive(sibling: Path) -> bool:
    """Whether the process whose PID the sibling's name carries still runs (a name this module
    did not make counts as alive: it is left alone)."""
    try:
        pid = int(sibling.name.rsplit("-", 2)[1])
    except (ValueError, IndexError):
        return True
    if pid <= 0:
        return True
    try:
        os.kill(pid, 0)  # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        pass
    return True


def recover_folder(path: str | os.PathLike) -> None:
    """Finish what a killed ``atomic_folder`` left next to ``path``.

    A process killed between its two renames leaves ``path`` missing and the previous set
    whole in ``.<name>.old-<pid>-<random>``: it is renamed back to ``path``. A
    ``.<name>.old-*`` beside an existing ``path`` is a set already replaced, and a
    ``.<name>.tmp-*`` a set never swapped in: both are removed. Siblings of a process that
    still runs are left to it.
    """
    final = Path(path)
    if not final.parent.is_dir():
        return
    for old in sorted(final.parent.glob(f".{final.name}.old-*")):
        if _writer_alive(old):
            continue
        if final.exists():
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(old, final)
    for tmp in final.parent.glob(f".{final.name}.tmp-*"):
        if not _writer_alive(tmp):
            shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh empty folder next to ``path`` for the caller to fill with a whole set of
    files; on success it takes the place of ``path``.

    The set is written into ``.<name>.tmp-<pid>-<random>`` beside ``path`` (the same
    filesystem), then swapped in with two renames: ``path`` to ``.<name>.old-<pid>-<random>``,
    the new folder to ``path``; the old folder is removed last. Folders inside the old
    ``path`` that the new set does not hold are result sets of their own and are copied into
    the new one before the swap. A failed fill leaves ``path`` as it was and no temporary
    behind. A kill leaves ``path`` either the old set, whole, or the new one, whole, except
    between the two renames, when ``path`` is missing and the old set lies whole in
    ``.<name>.old-*``; ``recover_folder``, which runs first here, puts it back and removes what
    a killed write left. The caller decides whether an existing ``path`` may be replaced; one
    writer at a time per ``path``.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    recover_folder(final)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp = _sibling(final, "tmp", tag)
    tmp.mkdir()
    try:
        yield tmp
        if final.exists():
            for inner in final.iterdir():
                if inner.is_dir() and not (tmp / inner.name).exists():
                    shutil.copytree(inner, tmp / inner.name, symlinks=True)
            old = _sibling(final, "old", tag)
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old)
        else:
            os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def write_folder(path: str | os.PathLike, write: Callable[[Path], Sequence[Path]]) -> list[Path]:
    """Write a whole set with ``write(folder)`` through ``atomic_folder(path)``; the files it
    returns, as paths under ``path``."""
    with atomic_folder(path) as folder:
        written = write(folder)
    return [Path(path) / Path(p).relative_to(folder) for p in written]


def make_unique_dir(path: str | os.PathLike) -> Path:
    """Create the folder ``path`` (its parents too), or ``path-2``, ``path-3``, ... if it
    exists, and return the one made: each creation is exclusive (``os.mkdir``), so two
    processes asking for the same name at once get two folders."""
    base = Path(path)
    base.parent.mkdir(parents=True, exist_ok=True)
    candidate, number = base, 1
    while True:
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            number += 1
            candidate = base.with_name(f"{base.name}-{number}")


def write_texts(folder: str | os.PathLike, texts: Mapping[str, str]) -> list[Path]:
    """Write each ``name: text`` of ``texts`` into ``folder`` (made if missing), each file
    through ``atomic_output``; the paths written, in order."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in texts.items():
        with atomic_output(folder / name) as tmp:
            tmp.write_text(text)
        written.append(folder / name)
    return written
