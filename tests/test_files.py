"""Atomic output: readers see the old file (or folder) or the new one, never a part, and no
temporary is left behind, whether the write succeeds or fails."""

import pytest

from vbc_trl.files import atomic_folder, atomic_output, write_texts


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
