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
    ("data", "message"),
    [
        (b"x_m,y_m,yaw_deg\n0,0,0\n0.1,abc,0\n", "line 3: y_m='abc' is not a number"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n0.1,0.2\n", "line 3: 2 field"),
        (b"x_m,y_m\n0,0\n", "line 1: header"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n0,0,1e308\n",
         r"line 3: yaw_deg='1e308' is not allowed: must be a number in \[-180, 180\]"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n0,0,180.0001\n", "line 3: yaw_deg='180.0001' is not allowed"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n0,0,-181\n", "line 3: yaw_deg='-181' is not allowed"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n0,0,nan\n", "line 3: yaw_deg='nan' is not allowed"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n1e309,0,0\n", "line 3: x_m='1e309' is not allowed: must be a finite number"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n0,-inf,0\n", "line 3: y_m='-inf' is not allowed: must be a finite number"),
        (bytes(range(256)), r"line 2: byte 0x80 is not UTF-8 text"),
        (b"x_m,y_m,yaw_deg\n0,0,0\n\xff\xfe1,2,3\n", r"line 3: byte 0xff is not UTF-8 text"),
        ("x_m,y_m,yaw_deg\n0,0,0\n".encode("utf-16"), r"line 1: byte 0xff is not UTF-8 text"),
        (b"x_m,y_m,yaw_deg\n0,0\r1,2\n", r"line 2: not a CSV row"),
        (b"", r"no header and no rows"),
    ],
)
def test_a_bad_start_file_is_one_error_naming_the_file_and_line(tmp_path, data, message):
    path = tmp_path / "starts.csv"
    path.write_bytes(data)
    with pytest.raises(StartsFileError, match=message) as info:
        read_starts_csv(path)
    assert str(info.value).startswith(str(path)) and "\n" not in str(info.value)


def test_a_byte_order_mark_and_the_ends_of_the_yaw_range_are_read(tmp_path):
    path = tmp_path / "starts.csv"
    path.write_bytes("x_m,y_m,yaw_deg\r\n0.0289,0.062,180\r\n0,0,-180\r\n".encode("utf-8-sig"))
    rows = read_starts_csv(path)
    assert [(r.line, r.x_m, r.y_m, r.yaw_deg) for r in rows] == [(2, 0.0289, 0.062, 180.0), (3, 0.0, 0.0, -180.0)]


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

