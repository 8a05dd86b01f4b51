"""Atomic output: readers see the old file (or folder) or the new one, never a part, and no
temporary is left behind, whether the write succeeds or fails; what a killed folder write
leaves is recovered by the next one; unique folders are made exclusively."""

import os
import subprocess
import sys

import pytest

from vbc_trl.files import (
    atomic_folder,
    atomic_output,
    make_unique_dir,
    recover_folder,
    write_folder,
    write_texts,
)


def test_success_replaces_the_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "out.json"
    path.write_text("old")
    with atomic_output(path) as tmp:
        assert tmp.parent == tmp_path and not tmp.exists()
        tmp.write_text("new")
        assert path.read_text() == "old"  # not yet
    assert path.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_failure_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "out.json"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_output(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed mid-write")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.json"]


def test_write_texts_makes_the_folder_and_writes_each_file_whole(tmp_path):
    out = tmp_path / "new" / "set"
    (tmp_path / "new").mkdir()
    written = write_texts(out, {"b.md": "second\n", "a.json": "{}"})
    assert written == [out / "b.md", out / "a.json"]
    assert (out / "b.md").read_text() == "second\n" and (out / "a.json").read_text() == "{}"
    assert sorted(p.name for p in out.iterdir()) == ["a.json", "b.md"]  # no temporary left


@pytest.mark.parametrize("existing", [None, [], ["old.txt"]])
def test_atomic_folder_takes_the_place_of_the_folder(tmp_path, existing):
    path = tmp_path / "deep" / "out"
    if existing is not None:
        path.mkdir(parents=True)
        for name in existing:
            (path / name).write_text("old")
    with atomic_folder(path) as tmp:
        assert tmp.parent == path.parent and tmp.is_dir() and not any(tmp.iterdir())
        (tmp / "new.txt").write_text("new")
        assert not (path / "new.txt").exists()  # not yet
    assert [p.name for p in path.iterdir()] == ["new.txt"]
    assert [p.name for p in path.parent.iterdir()] == ["out"]


def test_atomic_folder_failure_keeps_the_old_folder_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "out"
    path.mkdir()
    (path / "old.txt").write_text("old")
    with pytest.raises(RuntimeError), atomic_folder(path) as tmp:
        (tmp / "half.txt").write_text("half")
        raise RuntimeError("killed mid-write")
    assert [p.name for p in path.iterdir()] == ["old.txt"]
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def _dead_pid() -> int:
    """The PID of a process that has ended."""
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_kill_between_the_two_renames_is_undone_by_the_next_write(tmp_path):
    """Between ``path -> .path.old-*`` and ``.path.tmp-* -> path`` a kill leaves ``path``
    missing; the next ``atomic_folder`` (or ``recover_folder``) puts the old set back first,
    and removes the killed write's temporary."""
    pid = _dead_pid()
    (tmp_path / f".out.old-{pid}-abcd").mkdir()
    (tmp_path / f".out.old-{pid}-abcd" / "results.md").write_text("old")
    (tmp_path / f".out.tmp-{pid}-abcd").mkdir()
    (tmp_path / f".out.tmp-{pid}-abcd" / "results.md").write_text("new, never swapped in")
    recover_folder(tmp_path / "out")
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
    assert (tmp_path / "out" / "results.md").read_text() == "old"


def test_a_kill_while_removing_the_old_set_leaves_the_new_one(tmp_path):
    pid = _dead_pid()
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "results.md").write_text("new")
    (tmp_path / f".out.old-{pid}-abcd").mkdir()  # half removed
    with atomic_folder(tmp_path / "out") as tmp:
        assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".out.old")] == []
        (tmp / "results.md").write_text("newer")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert (tmp_path / "out" / "results.md").read_text() == "newer"


def test_the_siblings_of_a_running_writer_are_left_to_it(tmp_path):
    mine = [tmp_path / f".out.tmp-{os.getpid()}-abcd", tmp_path / f".out.old-{os.getpid()}-abcd"]
    for path in mine:
        path.mkdir()
    recover_folder(tmp_path / "out")
    assert sorted(tmp_path.iterdir()) == sorted(mine)


def test_the_folders_inside_are_other_sets_and_are_kept(tmp_path):
    path = tmp_path / "hard"
    (path / "preference").mkdir(parents=True)
    (path / "preference" / "results.md").write_text("a nested set")
    (path / "score_reward").mkdir()
    (path / "score_reward" / "results.md").write_text("replaced by the new set's own")
    (path / "rollout_OLD.mcap").write_text("a file of the old set")

    def write(folder):
        return [*write_texts(folder, {"results.md": "new"}),
                *write_texts(folder / "score_reward", {"results.md": "new nested"})]

    written = write_folder(path, write)
    assert written == [path / "results.md", path / "score_reward" / "results.md"]
    assert sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file()) == [
        "preference/results.md", "results.md", "score_reward/results.md"]
    assert (path / "preference" / "results.md").read_text() == "a nested set"
    assert (path / "score_reward" / "results.md").read_text() == "new nested"
    assert [p.name for p in tmp_path.iterdir()] == ["hard"]


def test_unique_dirs_add_a_number_to_a_name_taken(tmp_path):
    made = [make_unique_dir(tmp_path / "runs" / "ppo_hard_seed0_20260101-000000") for _ in range(3)]
    assert [p.name for p in made] == ["ppo_hard_seed0_20260101-000000", "ppo_hard_seed0_20260101-000000-2",
                                      "ppo_hard_seed0_20260101-000000-3"]
    assert all(p.is_dir() for p in made)
