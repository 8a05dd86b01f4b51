"""A checkpoint's ``collection`` component is data: a crafted one, rehashed as anyone can,
is refused with a ``CheckpointDamaged`` naming the file and the entry, and through
``resume=`` in one line with exit 2, before the collector changes; pickle bytes placed where
the env's state lies never run (their canary file is never made), though ``pickle.loads``
of the same bytes runs them.

The crafted files are a real resumable DSPG checkpoint whose collection component is
rewritten (``torchrl.checkpoint`` writes the new one, spliced into the archive, which is then
rehashed)."""

from __future__ import annotations

import json
import pickle
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from recipe_runs import ROOT, Runs, checkpoints
from torchrl.checkpoint import Checkpoint

from vbc_trl import make_env
from vbc_trl.rl.checkpoint import actor_from_checkpoint, restore_collection
from vbc_trl.rl.collectors import make_collector
from vbc_trl.rl.continuation import MAX_SCALARS_BYTES, Collection, world_state, world_tensors
from vbc_trl.rl.episodes import EpisodeAssembler
from vbc_trl.store.checkpoint_archive import (
    INTEGRITY_MEMBER,
    MANIFEST_MEMBER,
    CheckpointDamaged,
    add_integrity_record,
)

RECIPE = ROOT / "recipes" / "dspg.py"
TINY = ["optim.epochs=3", "collector.num_workers=1", "env.batch_size=2", "collector.episodes_per_epoch=2",
        "env.features=analytic", "env.max_steps=20", "eval.every=0", "logger.backend=csv", "checkpoint.every=1",
        "seed=4"]


@pytest.fixture(scope="module")
def resumable(tmp_path_factory) -> Path:
    """The epoch-1 checkpoint of a tiny DSPG run of one local worker (its collection captured)."""
    root = tmp_path_factory.mktemp("crafted_collection")
    runs = Runs(root, RECIPE)
    runs.start("base", TINY)
    return checkpoints(runs.wait("base").check().run_dir)[1]


class _Stored:
    """A component that saves the state it is given (and loads none)."""

    def __init__(self, state: dict) -> None:
        self.state = state

    def state_dict(self) -> dict:
        return self.state

    def load_state_dict(self, state: dict) -> None:
        raise AssertionError("a crafted state is only written")


def _members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def crafted(checkpoint: Path, out: Path, edit) -> Path:
    """A copy of ``checkpoint`` whose collection state is ``edit``ed (a function of the state
    dict that changes it in place, or returns the state to write instead), written by torchrl
    and rehashed."""
    state = Checkpoint.read_component(checkpoint, "collection")
    replaced = edit(state)
    state = state if replaced is None else replaced
    alone = out.with_name(out.name + ".alone")
    Checkpoint(format="archive", collection=_Stored(state)).save(alone)
    new, old = _members(alone), _members(checkpoint)
    record = json.loads(new[MANIFEST_MEMBER])["components"]["collection"]
    manifest = json.loads(old[MANIFEST_MEMBER])
    where = manifest["components"]["collection"]["path"]
    manifest["components"]["collection"] = {**record, "path": where}
    members = {name: data for name, data in old.items()
               if not name.startswith(f"{where}/") and name not in (INTEGRITY_MEMBER, MANIFEST_MEMBER)}
    members.update({where + name[len(record["path"]):]: data for name, data in new.items()
                    if name.startswith(f"{record['path']}/")})
    members[MANIFEST_MEMBER] = json.dumps(manifest).encode()
    with zipfile.ZipFile(out, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    add_integrity_record(out)
    return out


@pytest.fixture(scope="module")
def live(resumable) -> Collection:
    """A collection of the checkpoint's env and policy, as a resumed run builds it."""
    actor, env = actor_from_checkpoint(resumable)
    collector = make_collector(lambda: make_env(**env["make_env"]), actor, num_workers=1, frames_per_batch=8)
    try:
        yield Collection(collector, EpisodeAssembler())
    finally:
        collector.shutdown()


def _bytes(data: bytes) -> torch.Tensor:
    return torch.frombuffer(bytearray(data), dtype=torch.uint8)


def _short(text: str) -> bytes:  # SHORT_BINUNICODE
    data = text.encode()
    return b"\x8c" + bytes([len(data)]) + data


def payloads(canary: Path) -> dict[str, bytes]:
    """Pickles that make ``canary`` when unpickled, through the opcodes and the dotted names
    (protocol 4 follows them from an allowed-looking module) of the vulnerability report."""
    command = _short(f"touch {canary}")
    code = _short(f"open({str(canary)!r}, 'w').close()")
    system = _short("numpy.lib._format_impl") + _short("os.system") + b"\x93"  # STACK_GLOBAL
    return {
        "stack_global_reduce": b"\x80\x04" + system + command + b"\x85R.",  # TUPLE1 REDUCE
        "global_exec": b"\x80\x04cnumpy._core.numeric\nbuiltins.exec\n" + code + b"\x85R.",  # GLOBAL
        "inst": b"(V" + f"touch {canary}".encode() + b"\nios\nsystem\n.",  # MARK UNICODE INST
        "obj": b"\x80\x04(" + system + command + b"o.",  # MARK ... OBJ
        "reduce_build": b"\x80\x04" + system + command + b"\x85R}b.",  # REDUCE, then BUILD on the result
    }


def test_the_payloads_run_when_unpickled(tmp_path):
    """The corpus is live: plain ``pickle.loads`` of each payload makes its canary."""
    for name, data in payloads(tmp_path / "unpickled").items():
        canary = tmp_path / "unpickled"
        canary.unlink(missing_ok=True)
        try:
            pickle.loads(data)
        except Exception:  # noqa: BLE001 - REDUCE+BUILD fails after it ran
            pass
        assert canary.exists(), name


def test_a_clean_checkpoint_restores(resumable, live):
    restore_collection(resumable, live)
    state = live.collector.env.loop.state_dict()
    saved = world_state(*(Checkpoint.read_component(resumable, "collection")[k] for k in ("world", "world_scalars")))
    assert state.keys() == saved.keys()
    for name, value in saved.items():
        np.testing.assert_array_equal(state[name], value, err_msg=name)


def _set(key, value):
    return lambda state: state.__setitem__(key, value)


def _set_world(key, value):
    return lambda state: state["world"].__setitem__(key, value(state["world"]) if callable(value) else value)


CRAFTED = {
    "unknown_key": (_set_world("sim.payload", torch.zeros(2, dtype=torch.float64)), "'sim.payload' is not allowed"),
    "missing_key": (lambda s: s["world"].__delitem__("sim.streams.rows"), "'sim.streams.rows' is missing"),
    "wrong_dtype": (_set_world("sim.pose", lambda w: w["sim.pose"].long()), "'sim.pose' is an int64 array"),
    "uint8_array": (_set_world("sim.pose", _bytes(b"\x80\x04N.")), "'world/sim.pose' is a torch.uint8 tensor"),
    "wrong_shape": (_set_world("sim.pose", torch.zeros(3, 3, dtype=torch.float64)),
                    "'sim.pose' is a float64 array of shape \\(3, 3\\)"),
    "huge_shape": (_set_world("sim.streams.rows", torch.zeros(2, 2**21, dtype=torch.float64)),
                   "'sim.streams.rows' is a float64 array of shape \\(2, 2097152\\)"),
    "nan_for_an_int": (_set_world("sim.cycle", torch.tensor([np.nan, 1.0], dtype=torch.float64)),
                       "'sim.cycle' is a float64 array"),
    "row_beyond_the_block": (_set_world("sim.streams.next_row", torch.tensor([0, 10**6])),
                             "'sim.streams.next_row' holds a value above 64"),
    "scalar_nan": (_set("world_scalars", _bytes(b'{"sim.fixed_start_seen": NaN}')), "holds NaN"),
    "scalar_int_for_a_bool": (_set("world_scalars", _bytes(b'{"sim.fixed_start_seen": 1}')),
                              "'sim.fixed_start_seen' is an int: must be a bool"),
    "scalars_deep": (_set("world_scalars", _bytes(b"[" * 2000 + b"]" * 2000)), "'world_scalars' nests too deep"),
    "scalars_huge": (_set("world_scalars", _bytes(b'{"a": "' + b"x" * MAX_SCALARS_BYTES + b'"}')),
                     f"at most {MAX_SCALARS_BYTES} are read"),
    "scalars_nested": (_set("world_scalars", _bytes(b'{"sim.fixed_start_seen": {"a": [1]}}')),
                       "must be a flat JSON object"),
    "scalars_not_json": (_set("world_scalars", _bytes(b"\xff\xfe")), "'world_scalars' is not JSON text"),
    "scalars_float": (_set("world_scalars", torch.zeros(3, dtype=torch.float64)), "must be a 1-D uint8 tensor"),
    "world_a_list": (_set("world", [1, 2]), "'world' is a list: must be a mapping"),
}


def test_a_collection_that_is_no_mapping_is_refused(resumable, live, tmp_path):
    path = crafted(resumable, tmp_path / "list.ckpt", lambda state: [1, 2])
    with pytest.raises(CheckpointDamaged, match="the collection component is a list: must be a mapping"):
        restore_collection(path, live)


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_a_crafted_collection_is_refused_naming_the_file_and_entry(resumable, live, tmp_path, case):
    edit, message = CRAFTED[case]
    path = crafted(resumable, tmp_path / f"{case}.ckpt", edit)
    before = live.collector.env.loop.state_dict()
    with pytest.raises(CheckpointDamaged, match=message) as caught:
        restore_collection(path, live)
    after = live.collector.env.loop.state_dict()
    assert str(path) in str(caught.value)
    for name, value in before.items():  # refused before the loop changed
        np.testing.assert_array_equal(after[name], value, err_msg=name)


@pytest.mark.parametrize(("payload", "where"), [
    *((name, "world") for name in sorted(payloads(Path("canary")))),
    ("stack_global_reduce", "world_scalars"), ("stack_global_reduce", "world/sim.pose"),
])
def test_pickle_bytes_where_the_env_was_never_run(resumable, live, tmp_path, payload, where):
    canary = tmp_path / "canary"
    data = _bytes(payloads(canary)[payload])
    edit = _set_world("sim.pose", data) if where == "world/sim.pose" else _set(where, data)
    path = crafted(resumable, tmp_path / "pickled.ckpt", edit)
    with pytest.raises(CheckpointDamaged, match=re.escape(f"checkpoint {str(path)!r}") + f".*collection entry '{where}"):
        restore_collection(path, live)
    assert not canary.exists()


def test_the_world_is_no_pickle():
    """What ``Collection`` saves for the env: tensors of three dtypes and a JSON text."""
    env = make_env(scenario="paper", features="analytic", batch_size=2)
    try:
        env.reset()
        part = world_tensors(env.loop.state_dict())
    finally:
        env.close()
    assert set(part) == {"world", "world_scalars"}
    assert {t.dtype for t in part["world"].values()} <= {torch.float64, torch.int64, torch.bool}
    assert json.loads(part["world_scalars"].numpy().tobytes()) == {"sim.fixed_start_seen": True}


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_resume_from_a_crafted_collection_is_one_line_and_exit_2(resumable, tmp_path):
    canary = tmp_path / "canary"
    resumed = {
        "pickle": (_set("world", _bytes(payloads(canary)["stack_global_reduce"])),
                   "collection entry 'world' is a uint8 tensor"),
        "unknown_key": CRAFTED["unknown_key"],
        "scalars_deep": CRAFTED["scalars_deep"],
    }
    runs = Runs(tmp_path, RECIPE)
    paths = {}
    for case, (edit, _) in resumed.items():
        paths[case] = crafted(resumable, tmp_path / f"{case}.ckpt", edit)
        runs.start(case, [f"resume={paths[case]}"])
    try:
        for case, (_, message) in resumed.items():
            result = runs.wait(case)
            assert result.returncode == 2, (case, result.stderr[-2000:])
            lines = result.stderr.splitlines()
            assert len(lines) == 1, result.stderr
            assert lines[0].startswith(f"error: checkpoint {str(paths[case])!r}"), lines[0]
            assert re.search(message, lines[0]), lines[0]
    finally:
        runs.kill_all()
    assert not canary.exists()
