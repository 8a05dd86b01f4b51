"""Atomic output: readers see the old file (or folder) or the new one, never a part, and no
temporary is left behind, whether the write succeeds or fails; what a killed folder write
leaves is recovered by the next one, beside the folder or, for a mount point (a real tmpfs),
inside it; a folder that cannot take a set (read-only, forbidden, full) is named before any
write; unique folders are made exclusively."""

import contextlib
import errno
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from vbc_trl.store.files import (
    WriteError,
    atomic_folder,
    atomic_output,
    is_mount_point,
    make_unique_dir,
    recover_folder,
    remove_whole,
    write_folder,
    write_problem,
    write_texts,
)

ROOT = Path(__file__).resolve().parents[2]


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


def test_a_file_removed_whole_is_gone_with_nothing_left(tmp_path):
    """A reader holding the file still reads it whole; the folder is left empty."""
    path = tmp_path / "epoch_000004.ckpt"
    path.write_bytes(b"a whole checkpoint")
    with path.open("rb") as held:
        remove_whole(path)
        assert held.read() == b"a whole checkpoint"
    assert list(tmp_path.iterdir()) == []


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


OLD_SET = {"results.json": "old json", "results.md": "old md", "rollout_A.mcap": "old A", "shared/x.csv": "old x"}
NEW_SET = {"results.json": "new json", "results.md": "new md", "rollout_B.mcap": "new B", "shared/x.csv": "new x"}
NESTED = {"preference/results.md": "a nested set of its own"}


def _fill(folder: Path, files: dict) -> None:
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)


def _files(folder: Path) -> dict:
    """Every file under ``folder`` by relative path, with its text."""
    return {str(p.relative_to(folder)): p.read_text() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_mount_point_gets_its_contents_swapped_and_keeps_its_nested_sets(tmp_path, tmpfs):
    out = tmpfs.mount(tmp_path / "out")
    _fill(out, {**OLD_SET, **NESTED})
    assert is_mount_point(out)
    with atomic_folder(out) as staging:
        assert staging.parent == out  # staged on the mount's own filesystem
        _fill(staging, NEW_SET)
    assert _files(out) == {**NEW_SET, **NESTED}
    assert is_mount_point(out)


#: The writer killed by the test below: it swaps ``NEW_SET`` into the mount point ``argv[1]``
#: and SIGKILLs itself at the ``argv[2]``-th rename of the swap (``fill``: while filling the
#: set; ``rmtree``: while removing the old set).
KILLED_WRITER = """
import os, shutil, signal, sys
from pathlib import Path
from vbc_trl.store import files
out, at = Path(sys.argv[1]), sys.argv[2]
renames = [0]
real_replace, real_rmtree = os.replace, shutil.rmtree
def replace(src, dst):
    if str(renames[0]) == at:
        os.kill(os.getpid(), signal.SIGKILL)
    renames[0] += 1
    real_replace(src, dst)
def rmtree(path, *args, **kwargs):
    if at == "rmtree" and ".set.old-" in str(path):
        real_rmtree(Path(path) / "shared")  # a part of the old set removed, then the kill
        os.kill(os.getpid(), signal.SIGKILL)
    real_rmtree(path, *args, **kwargs)
os.replace, shutil.rmtree = replace, rmtree
with files.atomic_folder(out) as staging:
    for name, text in NEW_SET.items():
        (staging / name).parent.mkdir(parents=True, exist_ok=True)
        (staging / name).write_text(text)
        if at == "fill":
            os.kill(os.getpid(), signal.SIGKILL)
print(renames[0])
"""
#: The renames of that swap: the commit, the 4 old entries aside, the aside folder's, the 4 new.
SWAP_RENAMES = 10


@pytest.mark.parametrize("at", ["fill", *map(str, range(SWAP_RENAMES)), "rmtree", "none"])
def test_a_kill_at_each_step_of_a_swap_inside_a_mount_point_leaves_one_whole_set(at, tmp_path, tmpfs):
    """SIGKILL of a real writer process before each rename of the swap inside a tmpfs mount
    point, while it fills the set and while it removes the old one: the next recovery leaves
    the old set (killed before the commit) or the new one (after), whole, the nested set
    untouched, nothing of the swap's own."""
    out = tmpfs.mount(tmp_path / "out")
    _fill(out, {**OLD_SET, **NESTED})
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run([sys.executable, "-c", f"NEW_SET = {NEW_SET!r}\n{KILLED_WRITER}", str(out), at],
                          env=env, capture_output=True, text=True)
    if at == "none":
        assert (done.returncode, done.stdout.strip()) == (0, str(SWAP_RENAMES))
    else:
        assert done.returncode == -9, done.stderr
    recover_folder(out)
    expected = OLD_SET if at in ("fill", "0") else NEW_SET
    assert _files(out) == {**expected, **NESTED}
    assert sorted(p.name for p in out.iterdir()) == sorted({name.split("/")[0] for name in {**expected, **NESTED}})


def test_write_problem_names_a_read_only_filesystem_and_too_little_room(tmp_path, tmpfs):
    small = tmpfs.mount(tmp_path / "small", size="1m")
    assert write_problem(small / "out", 100_000) is None
    assert write_problem(small, 100_000) is None  # the mount point itself: checked inside it
    problem = write_problem(small / "out", 5_000_000)
    assert problem.startswith("needs about 5.0 MB and ") and problem.endswith(" has 1.0 MB free"), problem
    (small / "old").mkdir()
    (small / "old" / "kept.txt").write_text("a file of the old set")
    read_only = tmpfs.read_only(small)
    for target in (read_only, read_only / "out", read_only / "out.json", read_only / "a" / "b"):
        assert write_problem(target, 0) == (f"cannot be written: {read_only} refuses new files: "
                                            "Read-only file system (EROFS)")
    assert _files(read_only) == {"old/kept.txt": "a file of the old set"}


def test_write_problem_names_a_file_on_the_way_to_the_target(tmp_path):
    (tmp_path / "taken").write_text("a file where a folder would be made")
    for target in (tmp_path / "taken" / "out", tmp_path / "taken" / "a" / "b.json"):
        assert write_problem(target, 0) == f"cannot be written: {tmp_path / 'taken'} is a file, not a folder"
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    assert write_problem(tmp_path / "dangling" / "out", 0) == (
        f"cannot be written: {tmp_path / 'dangling'} is a file, not a folder")
    assert write_problem(tmp_path / "free" / "a" / "out", 0) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "taken"]


@contextlib.contextmanager
def _as_another_user(folder: Path):
    """Inside, this process writes as a user without permission on ``folder``: as root, with
    the effective user ``nobody`` (the kernel checks permissions against it; root's own would
    pass any mode bits); as another user, with ``folder`` made read-only to its owner."""
    if os.geteuid() != 0:
        folder.chmod(0o555)
        try:
            yield
        finally:
            folder.chmod(0o755)
        return
    os.seteuid(65534)
    try:
        yield
    finally:
        os.seteuid(0)


def test_write_problem_names_a_folder_this_user_may_not_write():
    """A real EACCES from the kernel: the folder belongs to another user (mode 0755)."""
    folder = Path(tempfile.mkdtemp(prefix="vbc-eacces-"))  # not under pytest's 0700 folders
    try:
        folder.chmod(0o755)
        with _as_another_user(folder):
            problem = write_problem(folder / "out", 0)
        assert problem == f"cannot be written: {folder} refuses new files: Permission denied (EACCES)"
        assert list(folder.iterdir()) == []
    finally:
        shutil.rmtree(folder)


def test_a_full_disk_is_a_write_error_naming_the_file_and_leaves_the_old_one(tmp_path, tmpfs):
    full = tmpfs.mount(tmp_path / "full", size="1m")
    (full / "state.json").write_text("the old state")
    with pytest.raises(WriteError) as raised, atomic_output(full / "state.json") as tmp:
        tmp.write_bytes(b"x" * 2_000_000)
    assert raised.value.errno == errno.ENOSPC
    assert str(raised.value) == f"cannot write {full / 'state.json'}: No space left on device (ENOSPC)"
    assert _files(full) == {"state.json": "the old state"}
