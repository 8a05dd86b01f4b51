"""Writing files and folders so that nothing already written is lost or half-replaced, and
making folders that no other process shares.

A result set is a folder of files swapped in whole (``atomic_folder``). A folder that can be
renamed is replaced by two renames of folders beside it. A folder that is a mount point (a
container volume, a tmpfs) cannot be renamed (``EBUSY``), so its contents are swapped inside
it, under the same guarantees for a kill: the new set is staged in ``DIR/.set.tmp-<tag>``,
which is renamed ``DIR/.set.new-<tag>`` once whole (the commit: from then on the set is
published even after a kill); the old set's entries go into ``DIR/.set.aside-<tag>``, renamed
``DIR/.set.old-<tag>`` once all are there; the new entries are renamed into ``DIR``; the old
and the emptied new folders are removed last. ``recover_folder`` finishes or undoes whatever
step a killed writer was at, from those names alone. A reader that lists such a folder during
the renames of the swap (one per entry) may see entries of both sets, or neither: at a mount
point no single rename replaces the whole set.

A write the machine refuses (a full disk, a read-only filesystem, a permission, a quota:
``WRITE_ERRNOS``) is raised as a ``WriteError`` naming the path being written, and
``write_problem`` says before any work whether a set can be written at a path at all.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path

#: The errors of a write that the machine refused: a full disk, a quota, a read-only
#: filesystem, a permission denied, a file too large.
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG})


class WriteError(OSError):
    """A write the machine refused (``WRITE_ERRNOS``), naming the path being written:
    ``cannot write <path>: No space left on device (ENOSPC)``."""

    def __str__(self) -> str:
        return refusal_line(self)


def refusal_line(err: OSError) -> str:
    """``cannot write <path>: <reason> (<ERRNO>)`` of a write the machine refused; ``<path>``
    is the file the error names."""
    named = err.filename if err.filename is not None else "a file the system did not name"
    return f"cannot write {named}: {describe_errno(err)}"


def describe_errno(err: OSError) -> str:
    """The system's reason with its symbol: ``No space left on device (ENOSPC)``."""
    reason = err.strerror or (os.strerror(err.errno) if err.errno else type(err).__name__)
    return f"{reason} ({errno.errorcode.get(err.errno, err.errno)})"


def refused_write(err: BaseException) -> OSError | None:
    """The write error (``WRITE_ERRNOS``) that ``err`` is or was caused by (a library may wrap
    it), else ``None``."""
    seen = set()
    while err is not None and id(err) not in seen:
        seen.add(id(err))
        if isinstance(err, OSError) and err.errno in WRITE_ERRNOS:
            return err
        err = err.__cause__ or err.__context__
    return None


@contextlib.contextmanager
def naming_writes(path: str | os.PathLike, *aliases: str | os.PathLike) -> Iterator[None]:
    """Inside, a write error (``refused_write``) that names no file, or names one of
    ``aliases`` (the temporary the write goes through), is raised as a ``WriteError`` naming
    ``path``; one that names another file, as a ``WriteError`` naming that file."""
    try:
        yield
    except WriteError:
        raise
    except Exception as err:
        refused = refused_write(err)
        if refused is None:
            raise
        named = refused.filename
        if named is None or os.fspath(named) in {os.fspath(a) for a in aliases}:
            named = path
        raise WriteError(refused.errno, refused.strerror, os.fspath(named)) from err


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh temporary path next to ``path`` for the caller to create; on success move
    it onto ``path``.

    Readers (Foxglove, a watching notebook) never see a half-written file, and a failed write
    leaves neither a partial final file nor the temporary behind. The temporary lives in the
    same directory so that ``os.replace`` is an atomic rename on one filesystem, and it is
    only named here, not created (unlike ``mkstemp``), so the final file gets the usual
    umask permissions rather than 0600. A write error is a ``WriteError`` naming ``path``.
    """
    final = Path(path)
    tmp = final.with_name(f".{final.name}.{uuid.uuid4().hex}.tmp")
    try:
        with naming_writes(final, tmp):
            yield tmp
            os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)


def remove_whole(path: str | os.PathLike) -> None:
    """Remove the file ``path``, renamed aside first (``.<name>.<random>.tmp``, a leftover
    name the run's cleanup knows), so that no reader ever sees it half-removed."""
    path = Path(path)
    aside = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    os.replace(path, aside)
    aside.unlink()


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


def _inside(final: Path, kind: str, tag: str) -> Path:
    """The entry ``.set.<kind>-<pid>-<random>`` inside the mount point ``final`` (kind ``tmp``,
    ``new``, ``aside``, ``old`` or ``probe``)."""
    return final / f".set.{kind}-{tag}"


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def recover_folder(path: str | os.PathLike) -> None:
    """Finish what a killed ``atomic_folder`` left next to ``path``, or inside it.

    A process killed between its two renames leaves ``path`` missing and the previous set
    whole in ``.<name>.old-<pid>-<random>``: it is renamed back to ``path``. A
    ``.<name>.old-*`` beside an existing ``path`` is a set already replaced, and a
    ``.<name>.tmp-*`` a set never swapped in: both are removed. Inside a mount point, a
    ``.set.tmp-*`` is a set never committed (removed) and a ``.set.new-*`` or ``.set.old-*``
    a swap committed and not finished: it is finished (``_publish_inside``). Entries of a
    process that still runs are left to it; the probes of ``write_problem`` a killed check
    left are removed.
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
    uncommitted = [(final.parent, f".{final.name}.{kind}-*") for kind in ("tmp", "probe")]
    uncommitted += [(final, f".set.{kind}-*") for kind in ("tmp", "probe")] if final.is_dir() else []
    for folder, pattern in uncommitted:
        for leftover in folder.glob(pattern):
            if not _writer_alive(leftover):
                _remove(leftover)
    if final.is_dir():
        for committed in sorted(final.glob(".set.new-*")) + sorted(final.glob(".set.old-*")):
            if committed.exists() and not _writer_alive(committed):
                _publish_inside(final, committed.name.split("-", 1)[1])


def _old_entries(final: Path, new: Path) -> list[Path]:
    """The entries of the set in ``final`` that the set in ``new`` replaces: every file, and
    the folders ``new`` also holds (the other folders are sets of their own, kept)."""
    return [entry for entry in sorted(final.iterdir()) if not entry.name.startswith(".set.")
            and (entry.is_symlink() or not entry.is_dir() or (new / entry.name).exists())]


def _publish_inside(final: Path, tag: str) -> None:
    """Swap the whole set ``.set.new-<tag>`` into the mount point ``final``, from the step a
    killed writer reached, which the names tell: while there is no ``.set.old-<tag>``, the old
    entries are being moved into ``.set.aside-<tag>`` (then renamed ``.set.old-<tag>``); while
    ``.set.new-<tag>`` exists, its entries are being moved into ``final``; then the old set is
    removed."""
    new, aside, old = (_inside(final, kind, tag) for kind in ("new", "aside", "old"))
    if new.is_dir() and not old.exists():
        aside.mkdir(exist_ok=True)
        for entry in _old_entries(final, new):
            os.replace(entry, aside / entry.name)
        os.replace(aside, old)
    if new.is_dir():
        for entry in sorted(new.iterdir()):
            os.replace(entry, final / entry.name)
        new.rmdir()
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh empty folder for the caller to fill with a whole set of files; on success
    the set takes the place of ``path``'s.

    The set is written into ``.<name>.tmp-<pid>-<random>`` beside ``path`` (the same
    filesystem), then swapped in with two renames: ``path`` to ``.<name>.old-<pid>-<random>``,
    the new folder to ``path``; the old folder is removed last. Folders inside the old
    ``path`` that the new set does not hold are result sets of their own and are copied into
    the new one before the swap. A failed fill leaves ``path`` as it was and no temporary
    behind. A kill leaves ``path`` either the old set, whole, or the new one, whole, except
    between the two renames, when ``path`` is missing and the old set lies whole in
    ``.<name>.old-*``; ``recover_folder``, which runs first here, puts it back and removes what
    a killed write left. A ``path`` that is a mount point has its contents swapped instead
    (the module's docstring): the set is staged in ``path/.set.tmp-*``, and the folders inside
    that the new set does not hold stay where they are. The caller decides whether an
    existing ``path`` may be replaced; one writer at a time per ``path``.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    recover_folder(final)
    tag = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    inside = is_mount_point(final)
    tmp = _inside(final, "tmp", tag) if inside else _sibling(final, "tmp", tag)
    tmp.mkdir()
    try:
        yield tmp
        if inside:
            os.replace(tmp, _inside(final, "new", tag))  # the commit: the set is whole
            _publish_inside(final, tag)
        elif final.exists():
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


def is_mount_point(path: str | os.PathLike) -> bool:
    """Whether the folder ``path`` is a mount point, which no rename can move: a filesystem of
    its own (``os.path.ismount``) or a bind mount of a folder of the same one (listed in
    ``/proc/self/mountinfo``, where Linux has it)."""
    folder = Path(path)
    if not folder.is_dir():
        return False
    if os.path.ismount(folder):
        return True
    try:
        table = Path("/proc/self/mountinfo").read_text()
    except OSError:
        return False
    real = os.path.realpath(folder)
    unescape = re.compile(r"\\([0-7]{3})")
    return any(unescape.sub(lambda m: chr(int(m[1], 8)), fields[4]) == real
               for fields in (line.split() for line in table.splitlines()) if len(fields) > 4)


def landing_folder(path: str | os.PathLike) -> Path:
    """The folder a write of ``path`` lands in: ``path`` itself when it is a mount point (its
    set is swapped inside it), else the nearest existing folder above it (where the set is
    staged beside it, or its missing parents are made)."""
    target = Path(path).absolute()
    if is_mount_point(target):
        return target
    return next(parent for parent in target.parents if parent.is_dir())


def _tree_bytes(folder: Path) -> int:
    return sum(f.stat().st_size for f in folder.rglob("*") if f.is_file() and not f.is_symlink())


def write_problem(path: str | os.PathLike, size: int) -> str | None:
    """Why a set of about ``size`` bytes cannot be written as ``path`` (a result folder, through
    ``atomic_folder``, or a file, through ``atomic_output``), or ``None`` when it can. Checked
    in ``landing_folder(path)``: a probe file, created exclusively there and removed at once,
    shows that the folder takes new files (not on a read-only filesystem, ``EROFS``, and
    writable for this user, ``EACCES``: the kernel's own answer, which holds for root too);
    ``statvfs`` shows room for ``size`` bytes, plus, for a folder replaced by renames, the
    folders inside it that are copied into the new set (``f_bavail``: the room an
    unprivileged writer may use), and that nothing between that folder and ``path`` is a file
    (its missing parents could not be made). A quota (``EDQUOT``) is not visible before the
    write: it surfaces as a ``WriteError`` while writing."""
    target = Path(path)
    where = landing_folder(target)
    inside = where == target.absolute()
    on_the_way = [] if inside else target.absolute().relative_to(where).parents[:-1]
    for parent in on_the_way:
        if (where / parent).exists() or (where / parent).is_symlink():
            return f"cannot be written: {where / parent} is a file, not a folder"
    probe = _inside(where, "probe", f"{os.getpid()}-{uuid.uuid4().hex[:8]}") if inside else \
        where / f".{target.name}.probe-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        probe.unlink()
    except OSError as err:
        return f"cannot be written: {where} refuses new files: {describe_errno(err)}"
    if target.is_dir() and not inside:
        size += sum(_tree_bytes(inner) for inner in target.iterdir() if inner.is_dir() and not inner.is_symlink())
    stats = os.statvfs(where)
    free = stats.f_bavail * stats.f_frsize
    if free < size:
        return f"needs about {size / 1e6:.1f} MB and {where} has {free / 1e6:.1f} MB free"
    return None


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
