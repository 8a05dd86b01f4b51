"""Start files: rows with their line numbers, one-line errors naming the file and line, and
the split into starts that see the target and starts that do not."""

import math

import numpy as np
import pytest

from vbc_trl.evaluation.starts import StartsFileError, read_starts_csv, split_visible


def test_starts_csv_reads_rows_with_line_numbers(tmp_path):
    path = tmp_path / "starts.csv"
    path.write_text("x_m,y_m,yaw_deg\n0.0289,0.062,0.07\n\n# a comment\n0.1, 0.2, -10\n")
    rows = read_starts_csv(path)
    assert [r.line for r in rows] == [2, 5]
    np.testing.assert_allclose(rows[1].pose, [0.1, 0.2, math.radians(-10)])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("x_m,y_m,yaw_deg\n0,0,0\n0.1,abc,0\n", "line 3: y_m='abc' is not a number"),
        ("x_m,y_m,yaw_deg\n0,0,0\n0.1,0.2\n", "line 3: 2 field"),
        ("x_m,y_m\n0,0\n", "line 1: header"),
        ("x_m,y_m,yaw_deg\n0,0,0\n0,nan,0\n", "line 3"),
    ],
)
def test_starts_csv_errors_name_the_line(tmp_path, text, message):
    path = tmp_path / "starts.csv"
    path.write_text(text)
    with pytest.raises(StartsFileError, match=message) as info:
        read_starts_csv(path)
    assert str(path) in str(info.value)


def test_split_visible_flags_starts_away_from_the_target(tmp_path):
    path = tmp_path / "starts.csv"
    path.write_text("x_m,y_m,yaw_deg\n0.0289,0.062,0.07\n5.0,5.0,0\n")
    visible, hidden = split_visible(read_starts_csv(path), "paper")
    assert [r.line for r in visible] == [2]
    assert [r.line for r in hidden] == [3]


def test_split_visible_follows_the_camera_fields(tmp_path):
    """A start near the edge of view is visible with the default margin and not with a
    larger one; fields that do not change the view are ignored."""
    path = tmp_path / "starts.csv"
    path.write_text("x_m,y_m,yaw_deg\n-0.25,-0.20,0\n")
    rows = read_starts_csv(path)
    visible, _ = split_visible(rows, "random", gain=3.0, dynamics="off")
    narrow, _ = split_visible(rows, "random", start_margin_px=60.0)
    assert [len(visible), len(narrow)] == [1, 0]
