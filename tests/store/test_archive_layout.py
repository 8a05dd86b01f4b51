"""A checkpoint holds only what the writer writes (``vbc_trl.store.archive_layout``, through
``checkpoint_archive.verify``): every crafted archive of ``crafted.CRAFTS``, made from a real
checkpoint and rehashed so that its integrity record passes, is refused by every reader of
the library in one line naming the file and what is wrong, its payload never run and no live
object touched; a hypothesis fuzz of the archive's bytes and of its JSON parts finds no
other outcome. The pickle payloads are live: handed to tensordict directly, they run."""

from __future__ import annotations

import contextlib
import io
import json
import warnings
import zipfile
from pathlib import Path

import pytest
from crafted import CRAFTS, crafted, edited, extract_state, folder, members, nontensor
from hypothesis import given
from hypothesis import strategies as st

from vbc_trl.store import archive_layout
from vbc_trl.store.checkpoint_archive import CheckpointDamaged, verify


@pytest.fixture(scope="module")
def checkpoint(small_run) -> Path:
    return small_run / "checkpoints" / "epoch_000001.ckpt"


class Recorder:
    """A live object that only records whether anything was loaded into it."""

    def __init__(self) -> None:
        self.loaded = []

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state) -> None:
        self.loaded.append(state)


def _verify(path):
    verify(path, ())


def _read(path):
    from vbc_trl.rl.checkpoint import read_checkpoint

    read_checkpoint(path)


def _actor(path):
    from vbc_trl.rl.checkpoint import actor_from_checkpoint

    actor_from_checkpoint(path)


def _restore(path):
    from vbc_trl.rl.checkpoint import restore_checkpoint

    live = Recorder()
    try:
        restore_checkpoint(path, actor=live, optimizer=Recorder(), scheduler=Recorder(), rng=False)
    finally:
        assert not live.loaded


def _collection(path):
    from vbc_trl.rl.checkpoint import restore_collection

    live = Recorder()
    try:
        restore_collection(path, live)
    finally:
        assert not live.loaded


READERS = {"verify": _verify, "read_checkpoint": _read, "actor_from_checkpoint": _actor,
           "restore_checkpoint": _restore, "restore_collection": _collection}


def assert_refused(reader, path: Path, words: str, canary: Path) -> None:
    with pytest.raises(CheckpointDamaged) as info:
        reader(path)
    message = str(info.value)
    assert message.startswith(f"checkpoint {str(path)!r}"), message
    assert words in message, message
    assert "\n" not in message
    assert not canary.exists()


def test_the_clean_checkpoint_passes_every_check(checkpoint):
    manifest = verify(checkpoint, ("policy", "optimizer", "scheduler", "rng", "collection"))
    assert set(manifest["components"]) == {"policy", "optimizer", "scheduler", "rng", "collection", "progress",
                                           "config", "env", "metrics"}


def test_the_committed_checkpoint_passes_every_check():
    path = Path(__file__).parents[2] / "docs" / "results" / "dspg_seed0_epoch_001000.ckpt"
    assert set(verify(path, ("policy", "optimizer", "scheduler", "rng"))["components"]) >= {"policy", "rng"}


@pytest.mark.parametrize("case", sorted(CRAFTS))
def test_every_crafted_archive_is_refused_by_verify(checkpoint, tmp_path, case):
    canary = tmp_path / "canary"
    path, words = crafted(case, checkpoint, tmp_path, canary)
    assert_refused(_verify, path, words, canary)


@pytest.mark.parametrize("reader", sorted(READERS))
@pytest.mark.parametrize("case", ["nontensor_pickle", "torch_pickle", "custom_class_meta", "huge_shape",
                                  "symlink_member", "duplicate_member", "deep_json", "dotdot_name"])
def test_every_reader_refuses_before_loading(checkpoint, tmp_path, case, reader):
    canary = tmp_path / "canary"
    path, words = crafted(case, checkpoint, tmp_path, canary)
    assert_refused(READERS[reader], path, words, canary)


@pytest.mark.parametrize("reader", ["restore_collection", "verify"])
def test_a_collection_entry_of_another_type_is_refused(checkpoint, tmp_path, reader):
    """The collection component with a ``NonTensorData`` member: refused by the archive's
    checks, before anything reads the collection state."""
    canary = tmp_path / "canary"
    path = nontensor(checkpoint, tmp_path / "collection.ckpt", canary, component="collection")
    assert_refused(READERS[reader], path, "is not a name vbc-trl writes", canary)


def test_the_pickle_payloads_are_live(checkpoint, tmp_path):
    """What the checks stand in front of: tensordict itself unpickles the crafted entry."""
    import tensordict

    canary = tmp_path / "canary"
    path = nontensor(checkpoint, tmp_path / "live.ckpt", canary)
    state = extract_state(path, "policy", tmp_path / "state")
    with warnings.catch_warnings(), contextlib.suppress(io.UnsupportedOperation):
        warnings.simplefilter("ignore")
        tensordict.load(state)  # the payload returns a file where tensordict wants a mapping
    assert canary.exists()


def test_a_clean_checkpoint_still_loads_bit_identically(checkpoint):
    """The checks change nothing of what a sound checkpoint loads: the policy's weights are
    the bytes of its tensor files."""
    import numpy as np
    import torch

    from vbc_trl.rl.checkpoint import actor_from_checkpoint

    actor, _ = actor_from_checkpoint(checkpoint)
    base = folder(checkpoint, "policy")
    meta = json.loads(members(checkpoint)[f"{base}/state/meta.json"])
    files = members(checkpoint)
    stored = [np.frombuffer(files[f"{base}/state/{key}.memmap"], dtype=np.float32)
              for key in sorted(k for k in meta if k.startswith("tensor_"))]
    loaded = [p.detach().reshape(-1).numpy() for p in actor.state_dict().values() if isinstance(p, torch.Tensor)]
    assert len(loaded) == len(stored)
    for ours, theirs in zip(loaded, stored, strict=True):
        np.testing.assert_array_equal(ours, theirs)


def test_json_depth_and_size_bounds():
    assert archive_layout.json_depth({"a": [1, [2, {"b": []}]], "c": "[[[{"}) == 5
    assert archive_layout.json_depth(3) == 0
    assert archive_layout.json_depth(archive_layout.load_json(b"[" * 64 + b"]" * 64, "x")) == 64
    with pytest.raises(archive_layout.LayoutError, match="nested deeper than 64"):
        archive_layout.load_json(b"[" * 65 + b"]" * 65, "x")
    with pytest.raises(archive_layout.LayoutError, match="is not JSON"):
        archive_layout.load_json(b"\xff", "x")


@pytest.mark.parametrize(("name", "allowed"), [
    ("manifest.json", True), ("components/0004-policy/state.json", True),
    ("components/0004-policy/state/tensor_00000001.memmap", True), ("components/0004-policy/value.json", True),
    ("components/0004-policy/state/zz/meta.json", False), ("components/0004-policy/state.pt", False),
    ("components/0004-policy/state/tensor_1.memmap", False), ("components/04-policy/state.json", False),
    ("components/0004-Policy/state.json", False), ("components/0004-policy/state.json/", False),
    ("/manifest.json", False), ("./manifest.json", False), ("components/0004-policy/../x.json", False),
    ("components/0004-policy/state/tensor_0000000\u0661.memmap", False), ("manifest.json\0", False),
])
def test_allowed_names(name, allowed):
    assert archive_layout.allowed_name(name) is allowed


# ------------------------------------------------------------------------------------------
# Fuzz: any change to the archive is refused in one line, or loads as a sound checkpoint


def _load_or_refuse(path: Path, canary: Path) -> None:
    from vbc_trl.rl.checkpoint import actor_from_checkpoint

    try:
        actor_from_checkpoint(path)
    except CheckpointDamaged as err:
        assert str(err).startswith(f"checkpoint {str(path)!r}") and "\n" not in str(err), str(err)
    assert not canary.exists()


@given(edits=st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=8),
       cut=st.none() | st.floats(0, 1))
def test_fuzzed_archive_bytes_are_refused_or_sound(checkpoint, tmp_path_factory, edits, cut):
    data = bytearray(checkpoint.read_bytes())
    for where, value in edits:
        data[int(where * len(data))] = value
    if cut is not None:
        data = data[: int(cut * len(data))]
    folder_ = tmp_path_factory.mktemp("fuzz")
    path = folder_ / "fuzzed.ckpt"
    path.write_bytes(bytes(data))
    _load_or_refuse(path, folder_ / "canary")


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                    max_leaves=20)


@given(member=st.sampled_from(["state/meta.json", "state.json"]), path=st.lists(st.integers(0, 40), max_size=4),
       value=JSON)
def test_fuzzed_state_json_rehashed_is_refused_or_sound(checkpoint, tmp_path_factory, member, path, value):
    """A value put somewhere in the policy's ``meta.json`` or ``state.json``, the archive
    rehashed: refused in one line, or it loads (the value landed where it changes nothing
    the checks guard)."""
    name = f"{folder(checkpoint, 'policy')}/{member}"
    document = json.loads(members(checkpoint)[name])
    node = document
    for step in path:
        children = list(node.values()) if isinstance(node, dict) else node if isinstance(node, list) else []
        if not children or not isinstance(children[step % len(children)], (dict, list)):
            break
        node = children[step % len(children)]
    if isinstance(node, dict) and node:
        node[sorted(node)[path[0] % len(node) if path else 0]] = value
    elif isinstance(node, list) and node:
        node[0] = value
    folder_ = tmp_path_factory.mktemp("fuzz")
    out = edited(checkpoint, folder_ / "fuzzed.ckpt", {name: json.dumps(document).encode()})
    _load_or_refuse(out, folder_ / "canary")


def test_entries_are_checked_from_the_directory_alone(checkpoint, tmp_path):
    """A member whose directory entry declares more bytes than the archive holds is refused
    before it is read."""
    with zipfile.ZipFile(checkpoint) as archive:
        names = archive_layout.check_entries(archive, checkpoint.stat().st_size)
        assert set(names) == set(members(checkpoint))
        with pytest.raises(archive_layout.LayoutError, match="entries overlap"):
            archive_layout.check_entries(archive, 100)
