"""A checkpoint archive as files: its integrity record, the check of every member against it
and against the layout the writer writes, its optional signature, its JSON parts, and the
leftovers of writes that were killed. The standard library only, so the command lines read
and check a checkpoint before torch is imported.

A checkpoint (``vbc_trl.rl.checkpoint``) is the ZIP archive ``torchrl.checkpoint`` writes:
``manifest.json`` lists the components, each a folder of files (``value.json`` for a JSON
part; ``state.json`` and a tensor folder for a state dict). ``add_integrity_record`` adds the
member ``INTEGRITY_MEMBER``: the SHA-256 and size of every other member. ZIP's own CRC-32
catches a flipped byte; the hashes also catch an archive rebuilt around a changed, truncated
or missing file, which the CRC of the rebuilt archive would not. That is an integrity check,
not a signature: whoever edits an archive can recompute it. ``add_signature`` adds, with a
key, an HMAC of the record (``vbc_trl.store.signing``), which only a key holder can make.

``read_verified`` reads the file once and checks all of it before any component is used: the ZIP's entries and every
member's name, size and type (``vbc_trl.store.archive_layout``: nothing the writer does not write,
so no tensordict entry that would be unpickled), the hashes, the manifest and each state's
layout, and, given a key, the signature. It names the file and what is wrong, and returns the
``VerifiedArchive``: the bytes it checked, which every later use of that checkpoint reads
(its JSON parts, its states), so that one use reads the file once.
"""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import tempfile
import zipfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from . import archive_layout, signing
from .archive_layout import INTEGRITY_MEMBER, MANIFEST_MEMBER, SIGNATURE_MEMBER, LayoutError

#: The parts of every checkpoint: the policy and the four JSON parts.
REQUIRED_COMPONENTS = ("policy", "progress", "config", "env", "metrics")
#: What resuming a run needs on top of them (and ``value`` for a learner with a critic).
RESUME_COMPONENTS = ("optimizer", "scheduler", "rng")

#: Name patterns of what ``torchrl.checkpoint`` and ``vbc_trl.store.files.atomic_output`` leave
#: behind when a write is killed: ``.<name>.stage-<hex>/``, ``.<name>.archive-<hex>``,
#: ``.<name>.<hex>.tmp``.
LEFTOVER_PATTERNS = (".*.stage-*", ".*.archive-*", ".*.backup-*", ".*.tmp")


class CheckpointDamaged(ValueError):
    """A checkpoint that must not be used; the message names the file and what is wrong."""


def _digest(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def add_integrity_record(path: str | Path) -> None:
    """Add the integrity record of every member to the archive at ``path`` (a file no reader
    sees yet: the writer renames it into place afterwards)."""
    with zipfile.ZipFile(path, "a") as archive:
        members = [name for name in archive.namelist() if name not in (INTEGRITY_MEMBER, SIGNATURE_MEMBER)]
        record = {"sha256": {}, "size": {}}
        for name in members:
            data = archive.read(name)
            record["sha256"][name] = _digest(data)
            record["size"][name] = len(data)
        archive.writestr(INTEGRITY_MEMBER, json.dumps(record, indent=1, sort_keys=True))


def add_signature(path: str | Path, key: bytes) -> None:
    """Add the signature under ``key`` to the archive at ``path``, which has its integrity
    record and no signature yet (a file no reader sees yet)."""
    with zipfile.ZipFile(path, "a") as archive:
        if SIGNATURE_MEMBER in archive.namelist():
            raise CheckpointDamaged(f"checkpoint {str(path)!r} is signed already")
        archive.writestr(SIGNATURE_MEMBER, signing.signature(archive.read(INTEGRITY_MEMBER), key))


def sign_existing(path: str | Path, key: bytes) -> None:
    """Sign the checkpoint at ``path`` with ``key`` in place, replacing a signature it has:
    it is verified first, and the signed copy takes its place atomically."""
    from .files import atomic_output

    verify(path, ())
    with zipfile.ZipFile(path) as source, atomic_output(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as copy:
            for info in source.infolist():
                if info.filename != SIGNATURE_MEMBER:
                    copy.writestr(info, source.read(info))
        add_signature(tmp, key)


@dataclass(frozen=True)
class VerifiedArchive:
    """A checkpoint archive read from its file once and verified (``read_verified``): its
    bytes as they were checked, and its manifest. Every later use reads these bytes, never the
    file again, so what is used is what was verified even if the file changes meanwhile; it is
    plain data (bytes, JSON, a path), so it crosses a process boundary as it is."""

    path: Path
    data: bytes = field(repr=False)
    manifest: dict = field(repr=False)

    def holds(self, components: Iterable[str]) -> None:
        """Raise ``CheckpointDamaged`` for the first of ``components`` the archive lacks."""
        held = self.manifest["components"]
        for name in components:
            if name not in held:
                raise CheckpointDamaged(f"checkpoint {str(self.path)!r} has no {name} component "
                                        f"(it holds {', '.join(sorted(held))})")

    def json_part(self, name: str) -> object:
        """The JSON part ``name`` (``config``, ``progress``, ...), from the verified bytes."""
        self.holds((name,))
        record = self.manifest["components"][name]
        with zipfile.ZipFile(io.BytesIO(self.data)) as archive:
            return archive_layout.load_json(archive.read(f"{record['path']}/value.json"), f"the {name} part")

    @contextmanager
    def local_copy(self) -> Iterator[Path]:
        """A private file holding the verified bytes, for a reader that takes a path
        (``torchrl.checkpoint.Checkpoint.load``); removed on exit."""
        folder = Path(tempfile.mkdtemp(prefix="vbc-trl-checkpoint-"))
        try:
            copy = folder / self.path.name
            copy.write_bytes(self.data)
            yield copy
        finally:
            shutil.rmtree(folder, ignore_errors=True)


def read_verified(path: str | Path, components: Iterable[str] = REQUIRED_COMPONENTS, *,
                  key: bytes | None = None) -> VerifiedArchive:
    """Read the archive at ``path`` once and check it: its layout (``archive_layout``), every
    member against its integrity record, that its manifest lists ``components``, and with
    ``key`` its signature. Raises ``CheckpointDamaged`` naming the file."""
    path = Path(path)
    where = f"checkpoint {str(path)!r}"
    if not path.exists():
        raise CheckpointDamaged(f"{where} does not exist")
    try:
        data = path.read_bytes() if path.is_file() else b""
    except OSError as err:
        raise CheckpointDamaged(f"{where} is unreadable ({err.strerror})") from None
    if not zipfile.is_zipfile(io.BytesIO(data)):
        raise CheckpointDamaged(f"{where} is not a readable vbc-trl checkpoint (not a ZIP archive)")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            names = set(archive_layout.check_entries(archive, len(data)))
            if INTEGRITY_MEMBER not in names:
                raise CheckpointDamaged(f"{where} has no integrity record ({INTEGRITY_MEMBER}): it was not "
                                        "written by vbc-trl, or was rebuilt since")
            record_bytes = _read(archive, INTEGRITY_MEMBER, where)
            record = archive_layout.load_json(record_bytes, "its integrity record")
            members = _check_record(archive, names, record, where)
            manifest = archive_layout.load_json(members[MANIFEST_MEMBER], "its manifest")
            held = archive_layout.check_manifest(manifest, names)
            _check_states(held, members, record["size"])
            if key is not None:
                signed = _read(archive, SIGNATURE_MEMBER, where) if SIGNATURE_MEMBER in names else None
                signing.check(record_bytes, signed, key)
    except zipfile.BadZipFile as err:
        raise CheckpointDamaged(f"{where} is a damaged archive: {err}") from None
    except (LayoutError, signing.SignatureError) as err:
        raise CheckpointDamaged(f"{where}: {err}" if isinstance(err, LayoutError) else f"{where} {err}") from None
    except (KeyError, TypeError, ValueError) as err:
        if isinstance(err, CheckpointDamaged):
            raise
        raise CheckpointDamaged(f"{where}: its integrity record or manifest is malformed ({err})") from None
    verified = VerifiedArchive(path, data, manifest)
    verified.holds(components)
    return verified


def verify(path: str | Path, components: Iterable[str] = REQUIRED_COMPONENTS, *, key: bytes | None = None) -> dict:
    """Check the archive at ``path`` as ``read_verified`` does; returns the manifest."""
    return read_verified(path, components, key=key).manifest


def _check_record(archive: zipfile.ZipFile, names: set[str], record: object, where: str) -> dict[str, bytes]:
    """Every member but the record and the signature, read and checked against the integrity
    ``record``; returns the JSON ones by name (the tensors' sizes are in ``record``)."""
    if not (isinstance(record, dict) and set(record) == {"sha256", "size"}
            and all(isinstance(record[k], dict) for k in record)):
        raise CheckpointDamaged(f"{where}: its integrity record is malformed")
    listed = set(record["sha256"])
    for name in sorted(names - listed - {INTEGRITY_MEMBER, SIGNATURE_MEMBER}):
        raise CheckpointDamaged(f"{where}: member {name} is not in the integrity record (added since)")
    members = {}
    for name in sorted(listed):
        if name not in names:
            raise CheckpointDamaged(f"{where}: member {name} is missing (removed since it was written)")
        data = _read(archive, name, where)
        if len(data) != record["size"].get(name):
            raise CheckpointDamaged(f"{where}: member {name} has {len(data)} bytes, "
                                    f"{record['size'].get(name)} were written (truncated or altered)")
        if _digest(data) != record["sha256"][name]:
            raise CheckpointDamaged(f"{where}: member {name} does not match its SHA-256 (altered since)")
        if name.endswith(".json"):
            members[name] = data
    if MANIFEST_MEMBER not in members:
        raise CheckpointDamaged(f"{where}: member {MANIFEST_MEMBER} is missing")
    return members


def _check_states(held: dict, members: dict[str, bytes], sizes: dict[str, int]) -> None:
    """Each state component's layout (``archive_layout.check_state``; ``sizes``: every
    member's bytes), and every JSON member (``members``) within the bounds of
    ``archive_layout.load_json``."""
    for name, record in held.items():
        folder = record["path"]
        if record["adapter"] == "torchrl.json":
            archive_layout.load_json(members[f"{folder}/value.json"], f"the {name} part")
            continue
        tensors = {f[len("state/"):-len(".memmap")]: sizes[f"{folder}/{f}"]
                   for f in record["files"] if f.endswith(".memmap")}
        meta = archive_layout.load_json(members[f"{folder}/state/meta.json"], f"the {name} component's meta.json")
        schema = archive_layout.load_json(members[f"{folder}/state.json"], f"the {name} component's state.json")
        archive_layout.check_state(name, meta, schema, tensors)


def _read(archive: zipfile.ZipFile, name: str, where: str) -> bytes:
    try:
        return archive.read(name)
    except zipfile.BadZipFile as err:  # a CRC-32 mismatch names the member
        raise CheckpointDamaged(f"{where}: member {name} is damaged ({err})") from None
    except KeyError:
        raise CheckpointDamaged(f"{where}: member {name} is missing") from None


#: What a reader needs of the JSON parts: per check, the part and its entries, each with the
#: kind of value it must hold (``env``: a reader that rebuilds the policy; ``resume``: one
#: that continues the run).
_PART_ENTRIES = {
    "progress": ("progress", {"epoch": "a whole number >= 0"}),
    "resume": ("progress", {"frames": "a whole number >= 0"}),
    "env": ("env", {"observation_dim": "a whole number >= 1", "action_dim": "a whole number >= 1",
                    "hidden": "a list of whole numbers >= 1", "make_env": "a mapping"}),
}


def _fits(value: object, kind: str) -> bool:
    def whole(v, low):
        return isinstance(v, int) and not isinstance(v, bool) and v >= low

    if kind == "a mapping":
        return isinstance(value, dict)
    if kind.startswith("a list"):
        return isinstance(value, list) and bool(value) and all(whole(v, 1) for v in value)
    return whole(value, int(kind.rsplit(" ", 1)[1]))


def check_parts(path: str | Path, parts: dict, names: Iterable[str] = ("progress",)) -> None:
    """Check that the JSON parts ``names`` of the checkpoint at ``path`` hold what a reader
    needs (``_PART_ENTRIES``), and that ``env.hidden`` is the network the run's config trained;
    raises ``CheckpointDamaged`` naming the entry."""
    for check in names:
        part, entries = _PART_ENTRIES[check]
        value = parts.get(part)
        if not isinstance(value, dict):
            raise CheckpointDamaged(f"checkpoint {str(path)!r}: its {part} part is not a mapping")
        for key, kind in entries.items():
            if key not in value:
                raise CheckpointDamaged(f"checkpoint {str(path)!r}: {part}.{key} is missing")
            if not _fits(value[key], kind):
                raise CheckpointDamaged(f"checkpoint {str(path)!r}: {part}.{key}={value[key]!r} is not allowed: "
                                        f"must be {kind}")
    trained = parts.get("config", {}).get("policy", {}).get("hidden")
    if "env" in names and trained is not None and parts["env"]["hidden"] != trained:
        raise CheckpointDamaged(f"checkpoint {str(path)!r}: env.hidden={parts['env']['hidden']!r} is not the "
                                f"network its run trained (config policy.hidden={trained!r})")


def read_json_part(path: str | Path, name: str) -> object:
    """The JSON part ``name`` (``config``, ``progress``, ...) of the verified checkpoint at
    ``path``, read from the archive without torch."""
    return read_verified(path, (name,)).json_part(name)


def remove_leftovers(directory: str | Path) -> list[Path]:
    """Remove from a run's checkpoint folder what killed writes left there (the names of
    ``LEFTOVER_PATTERNS``); the paths removed. The folder belongs to one run, so nothing
    another run writes is touched."""
    directory = Path(directory)
    removed = []
    for pattern in LEFTOVER_PATTERNS:
        for path in sorted(directory.glob(pattern)):
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            removed.append(path)
    return removed
