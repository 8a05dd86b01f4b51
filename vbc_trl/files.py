"""Writing files so that nothing already written is lost or half-replaced."""

from __future__ import annotations

import contextlib
import os
import shutil
import uuid
from collections.abc import Iterator, Mapping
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


@contextlib.contextmanager
def atomic_folder(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh empty folder next to ``path`` for the caller to fill; on success it takes
    the place of ``path``, all at once.

    A folder already at ``path`` is renamed aside, the new one renamed in, and the old one
    removed only then; a failed fill leaves ``path`` as it was and no temporary behind. The
    caller decides whether an existing ``path`` may be replaced.
    """
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tag = uuid.uuid4().hex
    tmp = final.with_name(f".{final.name}.{tag}.tmp")
    tmp.mkdir()
    try:
        yield tmp
        if final.exists():
            old = final.with_name(f".{final.name}.{tag}.old")
            os.replace(final, old)
            os.replace(tmp, final)
            shutil.rmtree(old)
        else:
            os.replace(tmp, final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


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
