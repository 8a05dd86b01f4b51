"""Checkpoint integrity: every member is checked against the SHA-256 written with it, and each
way a checkpoint can be damaged is one line naming the file and what is wrong, exit code 2,
from every command that reads one (``evaluate --checkpoint``, ``vbc-export``, ``resume=``).

The damaged checkpoints are copies of a real one, from a two-epoch DSPG run through its
command line. "Rehashed" damage rebuilds the integrity record after the change, as a buggy
writer would: the hashes pass, and the part's own checks must catch it."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from recipe_runs import ROOT, checkpoints, load_recipe, run_recipe_main

from vbc_trl.store.checkpoint_archive import (
    INTEGRITY_MEMBER,
    CheckpointDamaged,
    add_integrity_record,
    read_json_part,
    read_verified,
    remove_leftovers,
    verify,
)

TINY = ["optim.epochs=2", "collector.num_workers=1", "env.batch_size=4", "collector.episodes_per_epoch=4",
        "eval.every=0", "logger.backend=csv", "checkpoint.every=1"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """The epoch-1 checkpoint of a tiny DSPG run (it has epochs left, so it can be resumed)."""
    root = tmp_path_factory.mktemp("archive")
    subprocess.run([sys.executable, str(ROOT / "recipes" / "dspg.py"), *TINY, f"checkpoint.dir={root}",
                    f"hydra.run.dir={root}/run"], check=True, capture_output=True, cwd=root)
    return checkpoints(root / "run")[1]


def members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as archive:
        return {name: archive.read(name) for name in archive.namelist()}


def component(path: Path, name: str) -> str:
    """The folder of component ``name`` inside the archive."""
    return json.loads(members(path)["manifest.json"])["components"][name]["path"]


def rebuild(path: Path, out: Path, changes: dict[str, bytes | None], *, rehash: bool) -> Path:
    """A copy of the archive ``path`` with members replaced (bytes) or dropped (``None``); with
    ``rehash`` its integrity record rebuilt for the new members."""
    with zipfile.ZipFile(out, "w") as archive:
        for name, data in members(path).items():
            if rehash and name == INTEGRITY_MEMBER:
                continue
            data = changes.get(name, data)
            if data is not None:
                archive.writestr(name, data)
    if rehash:
        add_integrity_record(out)
    return out


def edit_json(path: Path, member: str, edit) -> bytes:
    value = json.loads(members(path)[member])
    edit(value)
    return json.dumps(value).encode()


def drop_component(path: Path, name: str) -> dict[str, bytes | None]:
    folder = component(path, name)
    changes: dict[str, bytes | None] = {m: None for m in members(path) if m.startswith(folder + "/")}
    changes["manifest.json"] = edit_json(path, "manifest.json", lambda m: m["components"].pop(name))
    return changes


def drop_tensor(path: Path) -> dict[str, bytes | None]:
    folder = component(path, "policy")
    tensor = sorted(m for m in members(path) if m.startswith(folder + "/state/tensor_"))[-1]

    def edit(manifest):
        files = manifest["components"]["policy"]["files"]
        files.remove(tensor[len(folder) + 1:])

    return {tensor: None, "manifest.json": edit_json(path, "manifest.json", edit)}


def flip_byte(path: Path, out: Path) -> Path:
    """One byte of a policy tensor's data flipped in the archive file itself."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(largest_policy_tensor(path))
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    data[start + info.file_size // 2] ^= 0xFF
    out.write_bytes(bytes(data))
    return out


def largest_policy_tensor(path: Path) -> str:
    tensors = {m: d for m, d in members(path).items() if m.startswith(component(path, "policy") + "/state/tensor_")}
    return max(tensors, key=lambda m: len(tensors[m]))


def truncate_tensor(path: Path) -> dict[str, bytes | None]:
    """The largest policy tensor's file cut to half its bytes, the archive rebuilt around it."""
    name = largest_policy_tensor(path)
    return {name: members(path)[name][: len(members(path)[name]) // 2]}


def set_epoch_zero(path: Path) -> dict[str, bytes | None]:
    """``progress.epoch`` edited in place (same size) from 1 to 0."""
    name = f"{component(path, 'progress')}/value.json"
    data = members(path)[name]
    assert b'"epoch": 1' in data
    return {name: data.replace(b'"epoch": 1', b'"epoch": 0')}


#: Each damage: how it is made from the trained checkpoint, and what the message must say.
DAMAGE = {
    "policy_removed": (lambda p, o: rebuild(p, o, drop_component(p, "policy"), rehash=True),
                       "has no policy component"),
    "tensor_entry_removed": (lambda p, o: rebuild(p, o, drop_tensor(p), rehash=True),
                             "and its file holds 0"),
    "flipped_byte": (flip_byte, "is damaged (Bad CRC-32"),
    "progress_epoch_removed": (
        lambda p, o: rebuild(p, o, {f"{component(p, 'progress')}/value.json": edit_json(
            p, f"{component(p, 'progress')}/value.json", lambda v: v.pop("epoch"))}, rehash=True),
        "progress.epoch is missing"),
    "wrong_env_hidden": (
        lambda p, o: rebuild(p, o, {f"{component(p, 'env')}/value.json": edit_json(
            p, f"{component(p, 'env')}/value.json", lambda v: v.update(hidden=[20, 41]))}, rehash=True),
        "env.hidden=[20, 41] is not the network its run trained"),
    "truncated_tensor": (lambda p, o: rebuild(p, o, truncate_tensor(p), rehash=False),
                         "were written (truncated or altered)"),
    "edited_not_rehashed": (lambda p, o: rebuild(p, o, set_epoch_zero(p), rehash=False),
                            "does not match its SHA-256"),
    "integrity_record_removed": (lambda p, o: rebuild(p, o, {INTEGRITY_MEMBER: None}, rehash=False),
                                 "has no integrity record"),
}


def damaged(trained: Path, tmp_path: Path, case: str) -> tuple[Path, str]:
    make, expected = DAMAGE[case]
    return make(trained, tmp_path / f"{case}.ckpt"), expected


def assert_one_line(code, err: str, path: Path, expected: str) -> None:
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert str(path) in lines[0] and expected in lines[0], lines[0]
    assert "Traceback" not in err


# ------------------------------------------------------------------------------------------
# The archive itself


def test_a_signed_checkpoint_verifies_and_its_parts_read_without_torch(trained):
    manifest = verify(trained, ("policy", "optimizer", "scheduler", "rng", "collection"))
    record = json.loads(members(trained)[INTEGRITY_MEMBER])
    assert set(record["sha256"]) == set(members(trained)) - {INTEGRITY_MEMBER}
    assert set(manifest["components"]) >= {"policy", "collection"}
    assert read_json_part(trained, "progress")["epoch"] == 1
    assert read_json_part(trained, "config")["env"]["batch_size"] == 4


def test_a_verified_archive_holds_the_bytes_it_checked_and_reads_its_parts_from_them(trained, tmp_path):
    from torchrl.checkpoint import Checkpoint

    copy = tmp_path / trained.name
    copy.write_bytes(trained.read_bytes())
    archive = read_verified(copy, ("policy", "collection"))
    assert archive.data == trained.read_bytes()
    expected = {name: Checkpoint.read_component(trained, name) for name in ("progress", "config", "env")}
    copy.unlink()  # every part below comes from the bytes read
    assert {name: archive.json_part(name) for name in expected} == expected
    with archive.local_copy() as local:
        assert local.read_bytes() == archive.data
        assert local.parent != tmp_path  # a private file, not the checkpoint's place
    assert not local.exists()
    assert not local.parent.exists()
    with pytest.raises(CheckpointDamaged, match="has no value component"):
        archive.holds(["policy", "value"])


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_damage_is_named_before_use(trained, tmp_path, case):
    from vbc_trl.rl.checkpoint import actor_from_checkpoint

    path, expected = damaged(trained, tmp_path, case)
    with pytest.raises(CheckpointDamaged, match=r"^checkpoint '") as info:
        actor_from_checkpoint(path)
    assert str(path) in str(info.value) and expected in str(info.value)


def test_killed_writes_leftovers_are_removed_and_nothing_else(tmp_path):
    kept = [tmp_path / "epoch_000001.ckpt", tmp_path / "notes.txt"]
    left = [tmp_path / ".epoch_000002.ckpt.stage-0a1b", tmp_path / ".epoch_000002.ckpt.archive-0a1b",
            tmp_path / ".epoch_000002.ckpt.0a1b.tmp"]
    for path in kept + left[1:]:
        path.write_text("x")
    (left[0] / "components").mkdir(parents=True)
    assert sorted(remove_leftovers(tmp_path)) == sorted(left)
    assert sorted(tmp_path.iterdir()) == sorted(kept)


# ------------------------------------------------------------------------------------------
# Through the command lines


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_evaluate_refuses_a_damaged_checkpoint_in_one_line(trained, tmp_path, capsys, case):
    path, expected = damaged(trained, tmp_path, case)
    code, _, err = run_recipe_main(load_recipe("evaluate"), ["--checkpoint", path, "--episodes", "1"], capsys)
    assert_one_line(code, err, path, expected)


@pytest.mark.parametrize("case", sorted(DAMAGE))
def test_export_refuses_a_damaged_checkpoint_in_one_line(trained, tmp_path, capsys, case):
    path, expected = damaged(trained, tmp_path, case)
    code, _, err = run_recipe_main(load_recipe("export"), [path, tmp_path / "out"], capsys)
    assert_one_line(code, err, path, expected)
    assert not (tmp_path / "out").exists()


RESUME_DAMAGE = {**DAMAGE, "optimizer_removed": (lambda p, o: rebuild(p, o, drop_component(p, "optimizer"),
                                                                       rehash=True), "has no optimizer component"),
                 "collection_removed": (lambda p, o: rebuild(p, o, drop_component(p, "collection"), rehash=True),
                                        "has no collection component")}


@pytest.mark.parametrize("case", sorted(RESUME_DAMAGE))
def test_resume_refuses_a_damaged_checkpoint_in_one_line(trained, tmp_path, case):
    make, expected = RESUME_DAMAGE[case]
    path = make(trained, tmp_path / f"{case}.ckpt")
    run = subprocess.run([sys.executable, str(ROOT / "recipes" / "dspg.py"), f"resume={path}",
                          f"checkpoint.dir={tmp_path}/runs"], capture_output=True, text=True, cwd=tmp_path)
    assert_one_line(run.returncode, run.stderr, path, expected)
    assert not list(tmp_path.rglob("runs/**/*.ckpt"))
