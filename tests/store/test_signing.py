"""A checkpoint's optional signature (``vbc_trl.store.signing``, ``checkpoint_archive.add_signature``):
a key file made and read back, an HMAC-SHA256 of the integrity record computed independently,
and each way a signature check fails, named in one line: no signature, another key, and an
archive edited and rehashed after it was signed, which the integrity record alone lets
through."""

from __future__ import annotations

import hashlib
import hmac
import json
import shutil
import stat

import pytest
from crafted import edited, folder, json_edit, members

from vbc_trl.store import signing
from vbc_trl.store.checkpoint_archive import CheckpointDamaged, add_signature, sign_existing, verify


@pytest.fixture(scope="module")
def key_file(tmp_path_factory):
    return signing.new_key(tmp_path_factory.mktemp("key") / "signing.key")


@pytest.fixture(scope="module")
def signed(small_run, key_file, tmp_path_factory):
    path = tmp_path_factory.mktemp("signed") / "signed.ckpt"
    shutil.copy(small_run / "checkpoints" / "epoch_000001.ckpt", path)
    sign_existing(path, signing.read_key(key_file))
    return path


def test_a_new_key_is_random_owner_only_and_never_replaced(key_file, tmp_path):
    text = key_file.read_text().strip()
    assert len(bytes.fromhex(text)) == signing.KEY_BYTES
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    other = signing.new_key(tmp_path / "other.key")
    assert other.read_text() != key_file.read_text()
    with pytest.raises(signing.SignatureError, match="exists: a new key never replaces one"):
        signing.new_key(other)


@pytest.mark.parametrize("text", [None, "", "abc", "zz" * 32, "ab" * 31, "ab" * 33])
def test_a_file_without_a_key_is_refused_naming_it(tmp_path, text):
    path = tmp_path / "bad.key"
    if text is not None:
        path.write_text(text)
    with pytest.raises(signing.SignatureError) as err:
        signing.read_key(path)
    assert str(path) in str(err.value)


def test_the_signature_is_the_hmac_of_the_integrity_record(signed, key_file):
    key = signing.read_key(key_file)
    record = members(signed)["vbc_integrity.json"]
    stored = json.loads(members(signed)["vbc_signature.json"])
    assert stored["algorithm"] == "hmac-sha256"
    assert stored["hmac"] == hmac.new(key, record, hashlib.sha256).hexdigest()
    assert verify(signed, ("policy", "collection"), key=key)["components"]["policy"]


def test_training_signs_with_the_key_it_is_given(tmp_path, key_file):
    import torch

    from vbc_trl.rl.checkpoint import save_checkpoint

    key = signing.read_key(key_file)
    path = save_checkpoint(tmp_path / "x.ckpt", actor=torch.nn.Linear(2, 1), optimizer=None, scheduler=None,
                           progress={"epoch": 0, "frames": 0}, config={}, env={}, metrics={}, signing_key=key)
    verify(path, ("policy",), key=key)
    with pytest.raises(CheckpointDamaged, match="is signed already"):
        add_signature(path, key)


def _tampered(signed, out):
    """The progress part edited and the integrity record rebuilt: the signature kept."""
    name = f"{folder(signed, 'progress')}/value.json"
    return edited(signed, out, {name: json_edit(signed, name, lambda v: v.update(epoch=0))})


@pytest.mark.parametrize(("case", "words"), [
    ("unsigned", "is not signed (it holds no signature)"),
    ("other_key", "is signed with another key"),
    ("tampered_rehashed", "does not match its signature: it was altered since it was signed"),
])
def test_each_failed_check_is_one_line_naming_the_file(signed, key_file, small_run, tmp_path, case, words):
    key = signing.read_key(key_file)
    path = {"unsigned": lambda: small_run / "checkpoints" / "epoch_000001.ckpt",
            "other_key": lambda: signed,
            "tampered_rehashed": lambda: _tampered(signed, tmp_path / "tampered.ckpt")}[case]()
    if case == "tampered_rehashed":
        verify(path, ("policy",))  # the integrity record alone lets it through
    check_key = signing.read_key(signing.new_key(tmp_path / "k2")) if case == "other_key" else key
    with pytest.raises(CheckpointDamaged) as err:
        verify(path, ("policy",), key=check_key)
    assert str(err.value).startswith(f"checkpoint {str(path)!r} ")
    assert words in str(err.value)
    assert "\n" not in str(err.value)


def test_signing_again_replaces_the_signature(signed, tmp_path):
    path = tmp_path / "again.ckpt"
    shutil.copy(signed, path)
    other = signing.read_key(signing.new_key(tmp_path / "k3"))
    sign_existing(path, other)
    verify(path, ("policy",), key=other)
    assert list(members(path)).count("vbc_signature.json") == 1
