"""Self-describing training checkpoints on top of ``torchrl.checkpoint``.

A checkpoint is one archive file holding the policy, optimiser and scheduler states (and the
value network's, for learners that have one), the trainer's global RNG state, and four JSON
parts: ``progress`` (epoch, frames, and the
learning curve so far as ``history``, one ``{epoch, return, success_rate}`` per epoch), ``config``
(the resolved recipe config), ``env`` (what ``make_env`` and ``make_actor_of_kind`` need to
rebuild policy and env, and the ``learner`` that trained it) and ``metrics`` (the last epoch's). A resumable
checkpoint also holds ``collection``: what the collector and the episode bookkeeping carry
into the next epoch (``vbc_trl.rl.continuation``).

TorchRL writes the archive under a temporary name; ``checkpoint_archive.add_integrity_record``
adds the SHA-256 of every member (and, given a signing key, ``add_signature`` its HMAC), and
only then is it renamed into place, so a crash never leaves a half-written checkpoint behind.
Every use reads the file once and verifies what it read (``open_checkpoint``, through
``checkpoint_archive.read_verified``: its layout, so that tensordict only ever reads plain
tensors and nothing is unpickled, and its hashes): a damaged or crafted checkpoint is a
``ValueError`` naming the file and what is wrong, before any component is used. The
``VerifiedArchive`` it returns is what the JSON parts and the states are read from, and
what a caller hands on (every reader here takes it in place of a path), so that one use
reads the file once.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torchrl.checkpoint import Checkpoint, CheckpointError, GlobalRNGState
from torchrl.data import Unbounded

from ..store import checkpoint_archive
from ..store.files import atomic_output
from .actors import make_actor_of_kind

_JSON_PARTS = ("progress", "config", "env", "metrics")


def _checkpoint(actor=None, optimizer=None, scheduler=None, rng=True, critic=None, **parts) -> Checkpoint:
    components = {"policy": actor, "value": critic, "optimizer": optimizer, "scheduler": scheduler}
    components = {k: v for k, v in components.items() if v is not None}
    if rng:
        components["rng"] = GlobalRNGState()
    components.update(parts)
    return Checkpoint(format="archive", **components)


def save_checkpoint(
    path: str | Path,
    *,
    actor,
    optimizer,
    scheduler,
    progress: dict,
    config: dict,
    env: dict,
    metrics: dict,
    critic=None,
    signing_key: bytes | None = None,
    **parts,
) -> Path:
    """Write a checkpoint with its integrity record atomically, signed with ``signing_key``
    if given (``vbc_trl.store.signing``); returns its path. ``parts`` adds live objects with
    ``state_dict``/``load_state_dict`` (the collection state of a resumable run)."""
    ckpt = _checkpoint(
        actor, optimizer, scheduler, critic=critic, progress=progress, config=config, env=env,
        metrics=metrics, **parts,
    )
    path = Path(path)
    with atomic_output(path) as tmp:
        ckpt.save(tmp)
        checkpoint_archive.add_integrity_record(tmp)
        if signing_key is not None:
            checkpoint_archive.add_signature(tmp, signing_key)
    return path.absolute()


#: A checkpoint as a reader takes it: its path (read and verified there, once), or the
#: ``VerifiedArchive`` of a read done before, handed on so the file is not read again.
CheckpointSource = str | Path | checkpoint_archive.VerifiedArchive


def open_checkpoint(source: CheckpointSource, components=checkpoint_archive.REQUIRED_COMPONENTS, *,
                    key: bytes | None = None) -> checkpoint_archive.VerifiedArchive:
    """The checkpoint ``source`` read once and verified (``checkpoint_archive.read_verified``,
    with ``key`` its signature too), holding ``components``: a path is read now, an archive
    read before is checked for ``components`` and handed back as it is."""
    if isinstance(source, checkpoint_archive.VerifiedArchive):
        source.holds(components)
        return source
    return checkpoint_archive.read_verified(source, components, key=key)


def read_checkpoint(source: CheckpointSource, components=checkpoint_archive.REQUIRED_COMPONENTS) -> dict:
    """The JSON parts of a verified checkpoint (``progress``, ``config``, ``env``,
    ``metrics``), without touching any live object. Raises ``ValueError`` naming the path and
    what is wrong if it is not a sound checkpoint holding ``components``, or if its progress
    lacks what a reader needs (``checkpoint_archive.check_parts``)."""
    archive = open_checkpoint(source, components)
    info = {name: archive.json_part(name) for name in _JSON_PARTS}
    checkpoint_archive.check_parts(archive.path, info)
    return info


def _load(archive: checkpoint_archive.VerifiedArchive, ckpt: Checkpoint, components=None) -> None:
    """``ckpt.load`` of the verified bytes of ``archive`` (nothing reaches tensordict
    unchecked, and nothing but what was checked), with a state that does not fit its live
    object (a network of another shape, a missing entry) as ``CheckpointDamaged`` (a
    ``ValueError``) naming the file."""
    archive.holds(components or ())
    try:
        with archive.local_copy() as copy:
            ckpt.load(copy, components=components)
    except CheckpointError as err:
        cause = err.__cause__ if err.__cause__ is not None else err
        detail = " ".join(str(cause).split())[:300]
        raise checkpoint_archive.CheckpointDamaged(
            f"checkpoint {str(archive.path)!r}: its states do not load into the network, optimiser and collector "
            f"its parts describe: {detail}"
        ) from None


def restore_checkpoint(source: CheckpointSource, *, actor, optimizer=None, scheduler=None, rng=True,
                       critic=None, **parts) -> dict:
    """Load states into the given live objects (and the global RNG when ``rng``; ``parts``:
    more live objects, as ``save_checkpoint`` takes them), each one checked to be in the
    verified checkpoint first; returns the JSON parts as ``read_checkpoint`` does. The
    checkpoint is read once (``open_checkpoint``)."""
    live = {"policy": actor, "value": critic, "optimizer": optimizer, "scheduler": scheduler,
            "rng": True if rng else None, **parts}
    archive = open_checkpoint(source, [name for name, value in live.items() if value is not None])
    info = read_checkpoint(archive)
    checkpoint_archive.check_parts(archive.path, info, ("progress", "resume"))
    json_parts = {name: {} for name in _JSON_PARTS}
    _load(archive, _checkpoint(actor, optimizer, scheduler, rng=rng, critic=critic, **json_parts, **parts))
    return info


def restore_collection(source: CheckpointSource, collection) -> None:
    """Load the ``collection`` component of a verified checkpoint into ``collection``
    (``vbc_trl.rl.continuation.Collection``), and the global RNG as it was saved with it."""
    archive = open_checkpoint(source, [*checkpoint_archive.REQUIRED_COMPONENTS, "collection", "rng"])
    read_checkpoint(archive)
    _load(archive, _checkpoint(collection=collection), components=["collection", "rng"])


def actor_from_checkpoint(source: CheckpointSource) -> tuple[torch.nn.Module, dict]:
    """Rebuild the trained policy from a checkpoint alone, read once (``open_checkpoint``);
    returns it with the ``env`` part, whose ``make_env`` entry holds the arguments of the env
    it was trained on."""
    archive = open_checkpoint(source)
    info = read_checkpoint(archive)
    checkpoint_archive.check_parts(archive.path, info, ("progress", "env"))
    env = info["env"]
    actor = make_actor_of_kind(
        Unbounded(shape=(env["observation_dim"],)), Unbounded(shape=(env["action_dim"],)), env
    )
    _load(archive, _checkpoint(actor, rng=False), components=["policy"])
    return actor, env
