"""Property tests of the start-file reader on generated files (extreme floats, text that is
not a number, a byte-order mark, CRLF, binary bytes): it returns exactly the rows written, each
in its column's range, or raises one ``StartsFileError`` line that starts with the file's name;
``split_visible`` takes any rows it returns. Examples per test: the ``HYPOTHESIS_PROFILE``
(``tests/conftest.py``)."""

import math
import tempfile
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from vbc_trl.evaluation.starts import (
    COLUMNS,
    RANGES,
    StartsFileError,
    read_starts_csv,
    split_visible,
)

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 180.0, -180.0, 180.0000001, 1e308, -1e308, 5e-324, 0.05, -0.1]),
    st.floats(-0.3, 0.3),
)
cells = st.one_of(numbers.map(repr), numbers.map(lambda v: f"{v:g}"),
                  st.text(alphabet=st.characters(codec="utf-8"), max_size=6))
rows = st.lists(st.tuples(cells, cells, cells), max_size=5)


def _in_range(column: str, text: str) -> bool:
    try:
        value = float(text.strip())
    except ValueError:
        return False
    low, high = RANGES[column]
    return math.isfinite(value) and low <= value <= high


def _read(data: bytes):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "starts.csv"
        path.write_bytes(data)
        try:
            return path, read_starts_csv(path)
        except StartsFileError as err:
            message = str(err)
            assert message.startswith(str(path)) and "\n" not in message, message
            return path, err


@given(rows, st.booleans(), st.sampled_from(["\n", "\r\n"]))
def test_generated_rows_are_read_back_or_refused_with_the_file_named(table, bom, newline):
    text = newline.join([",".join(COLUMNS), *(",".join(r) for r in table)]) + newline
    _, result = _read(text.encode("utf-8-sig" if bom else "utf-8"))
    plain = all(not any(c in cell for c in ',"\r\n#') and cell.strip() == cell and cell for r in table for cell in r)
    valid = plain and table and all(_in_range(c, cell) for r in table for c, cell in zip(COLUMNS, r, strict=True))
    if isinstance(result, StartsFileError):
        assert not valid
        return
    assert valid or not plain  # quoted or split cells may still read as numbers
    for row in result:
        for c in COLUMNS:
            low, high = RANGES[c]
            assert math.isfinite(getattr(row, c)) and low <= getattr(row, c) <= high
    if valid:
        assert [r.line for r in result] == list(range(2, len(table) + 2))
        assert [(r.x_m, r.y_m, r.yaw_deg) for r in result] == [tuple(float(v) for v in r) for r in table]
    visible, hidden = split_visible(result, "paper")
    assert len(visible) + len(hidden) == len(result)


@given(st.binary(max_size=64), st.binary(max_size=64))
def test_arbitrary_bytes_after_a_header_are_read_or_refused_with_the_file_named(head, tail):
    path, result = _read(head + b"x_m,y_m,yaw_deg\n" + tail)
    if not isinstance(result, StartsFileError):
        assert all(-180 <= r.yaw_deg <= 180 and math.isfinite(r.x_m + r.y_m) for r in result)
