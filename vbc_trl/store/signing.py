"""The optional signature of a checkpoint: an HMAC-SHA256, under a secret key kept in a local
file, of the checkpoint's integrity record (which holds the SHA-256 and size of every other
member), so that it covers the whole archive.

Without a key a checkpoint carries only its integrity record: it detects damage, not a
deliberate edit, since whoever edits an archive can recompute it. With a key, only someone
holding the key can make a checkpoint that ``check`` accepts. HMAC rather than a public-key
signature: the standard library has it (the archive is checked before torch is imported, with
nothing to install), and the people who train, evaluate and resume a lab's checkpoints share
the key; whoever can check a signature can also make one (docs/security.md). The standard
library only.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
from pathlib import Path

ALGORITHM = "hmac-sha256"
#: The bytes of a key (written as hex, one line).
KEY_BYTES = 32
#: The largest signature member read (one is some 150 bytes).
MAX_SIGNATURE_BYTES = 4096


class SignatureError(ValueError):
    """A key file or a signature that is refused; the message names it and what is wrong."""


def new_key(path: str | Path) -> Path:
    """Write a fresh random key into ``path``, which must not exist (mode 0600: readable by
    its owner only); returns the path."""
    path = Path(path).expanduser()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise SignatureError(f"key file {str(path)!r} exists: a new key never replaces one") from None
    with os.fdopen(fd, "w") as file:
        file.write(secrets.token_hex(KEY_BYTES) + "\n")
    return path


def read_key(path: str | Path) -> bytes:
    """The key in the file ``path`` (``KEY_BYTES`` bytes as hex, as ``new_key`` writes it;
    a leading ``~`` is the home folder)."""
    path = Path(path).expanduser()
    try:
        with path.open("rb") as file:
            text = file.read(4 * KEY_BYTES + 2)
    except OSError as err:
        raise SignatureError(f"key file {str(path)!r} is not readable ({err.strerror})") from None
    try:
        key = bytes.fromhex(text.decode("ascii").strip())
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise SignatureError(f"key file {str(path)!r} does not hold a key: {2 * KEY_BYTES} hex digits "
                             "are allowed (make one with vbc-sign --new-key FILE)")
    return key


def key_id(key: bytes) -> str:
    """A short name of ``key`` that does not reveal it, to tell keys apart in messages."""
    return hashlib.sha256(b"vbc-trl key id\0" + key).hexdigest()[:16]


def signature(record: bytes, key: bytes) -> bytes:
    """The signature member of an archive whose integrity record's bytes are ``record``."""
    mac = hmac.new(key, record, hashlib.sha256).hexdigest()
    return json.dumps({"algorithm": ALGORITHM, "key_id": key_id(key), "hmac": mac}, indent=1).encode()


def check(record: bytes, signed: bytes | None, key: bytes) -> None:
    """Check the signature member ``signed`` (``None``: the archive has none) of an archive
    whose integrity record's bytes are ``record`` against ``key``; raises ``SignatureError``
    saying what is wrong."""
    if signed is None:
        raise SignatureError("is not signed (it holds no signature): sign it with vbc-sign --key FILE, "
                             "or leave out the signature requirement")
    try:
        if len(signed) > MAX_SIGNATURE_BYTES:
            raise ValueError(f"{len(signed)} bytes")
        value = json.loads(signed)
        fields = (value["algorithm"], value["key_id"], value["hmac"])
    except (ValueError, TypeError, KeyError):
        raise SignatureError("has a malformed signature") from None
    if fields[0] != ALGORITHM:
        raise SignatureError(f"is signed with {fields[0]!r}: {ALGORITHM} is allowed")
    if fields[1] != key_id(key):
        raise SignatureError(f"is signed with another key (key id {str(fields[1])[:16]!r}, this key's is "
                             f"{key_id(key)!r})")
    expected = hmac.new(key, record, hashlib.sha256).hexdigest()
    if not (isinstance(fields[2], str) and hmac.compare_digest(fields[2], expected)):
        raise SignatureError("does not match its signature: it was altered since it was signed")
