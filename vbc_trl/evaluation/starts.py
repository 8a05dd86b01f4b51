"""Start poses from a CSV file: columns ``x_m,y_m,yaw_deg``, one episode per row (the goal
stays the scenario's), and which of them see the target.

The file is UTF-8, with or without a byte-order mark. Each column has its allowed range
(``RANGES``: a finite position, a yaw in ``[-180, 180]`` degrees). A file that cannot be read
or decoded, or a malformed row, raises ``StartsFileError`` naming the file (and the line); a
start from which the target is not visible with margin is not an error here but is split off
by ``split_visible`` so that the evaluation can report it as skipped.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

COLUMNS = ("x_m", "y_m", "yaw_deg")
#: The allowed closed range of each column; every value must also be finite.
RANGES = {"x_m": (-math.inf, math.inf), "y_m": (-math.inf, math.inf), "yaw_deg": (-180.0, 180.0)}


class StartsFileError(ValueError):
    """A starts CSV that cannot be read; the message names the file and line."""


@dataclass(frozen=True)
class StartRow:
    line: int  # 1-based line number in the file
    x_m: float
    y_m: float
    yaw_deg: float

    @property
    def pose(self) -> np.ndarray:
        """``(x m, y m, yaw rad)``."""
        return np.array([self.x_m, self.y_m, math.radians(self.yaw_deg)])

    def as_dict(self) -> dict:
        return {"line": self.line, "x_m": self.x_m, "y_m": self.y_m, "yaw_deg": self.yaw_deg}


def read_starts_csv(path: str | os.PathLike) -> list[StartRow]:
    """The rows of a starts CSV. The header must name the columns ``x_m,y_m,yaw_deg`` (any
    order, extra columns ignored); blank lines and lines starting with ``#`` are skipped."""
    path = Path(path)
    where = str(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise StartsFileError(f"cannot read starts file {where}: {err.strerror or err}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise StartsFileError(
            f"{where} line {line}: byte {data[err.start]:#04x} is not UTF-8 text; expected a CSV "
            f"file with columns {','.join(COLUMNS)}"
        ) from None
    lines = [(n, line.rstrip("\r")) for n, line in enumerate(text.split("\n"), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise StartsFileError(f"{where}: no header and no rows; expected columns {','.join(COLUMNS)}")
    header_line, header = lines[0]
    names = _cells(where, header_line, header)
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        raise StartsFileError(
            f"{where} line {header_line}: header {header.strip()!r} lacks column(s) "
            f"{', '.join(missing)}; expected {','.join(COLUMNS)}"
        )
    index = {c: names.index(c) for c in COLUMNS}
    rows = []
    for n, line in lines[1:]:
        cells = _cells(where, n, line)
        if len(cells) != len(names):
            raise StartsFileError(
                f"{where} line {n}: {len(cells)} field(s), expected {len(names)} ({','.join(names)})"
            )
        values = {}
        for c in COLUMNS:
            text = cells[index[c]]
            try:
                value = float(text)
            except ValueError:
                raise StartsFileError(f"{where} line {n}: {c}={text!r} is not a number") from None
            low, high = RANGES[c]
            if not (math.isfinite(value) and low <= value <= high):
                allowed = "a finite number" if math.isinf(low) else f"a number in [{low:g}, {high:g}]"
                raise StartsFileError(f"{where} line {n}: {c}={text!r} is not allowed: must be {allowed}")
            values[c] = value
        rows.append(StartRow(line=n, **values))
    if not rows:
        raise StartsFileError(f"{where}: a header but no start rows")
    return rows


def _cells(where: str, n: int, line: str) -> list[str]:
    """The stripped fields of line ``n`` of a CSV file, or ``StartsFileError``."""
    try:
        return [c.strip() for c in next(csv.reader([line]))]
    except csv.Error as err:
        raise StartsFileError(f"{where} line {n}: not a CSV row ({err})") from None


#: ``SimConfig`` fields that decide whether a start sees the target.
_VISIBILITY_FIELDS = ("width", "height", "fov_deg", "start_margin_px")


def split_visible(
    rows: list[StartRow], scenario: str, **sim_overrides
) -> tuple[list[StartRow], list[StartRow]]:
    """``(visible, not_visible)``: the rows from which every marker of ``scenario`` lies
    inside the image with the start margin, and the others. Only the camera fields of
    ``sim_overrides`` (width, height, fov_deg, start_margin_px) matter; others are ignored.
    A geometric check: no simulator is built."""
    from ..sim.robot import camera_height
    from ..sim.scenarios import load_scenario
    from ..sim.sim_config import SimConfig
    from ..sim.target import camera_frame_points
    from ..sim.visibility import visible_with_margin

    loaded = load_scenario(scenario)
    if loaded.kind != "planar":
        raise ValueError(f"start files give planar poses (x_m, y_m, yaw_deg): scenario {scenario!r} "
                         f"is a {loaded.kind} scenario")
    target = loaded.target
    geometry = {k: v for k, v in sim_overrides.items() if k in _VISIBILITY_FIELDS}
    config = SimConfig(scenario=scenario, features="analytic", **geometry)
    if not rows:
        return [], []
    points = camera_frame_points(np.stack([r.pose for r in rows]), target, camera_height())
    ok = visible_with_margin(points, target.marker_radius, config.camera_model().intrinsics(),
                             config.start_margin_px)
    return [r for r, v in zip(rows, ok, strict=True) if v], [
        r for r, v in zip(rows, ok, strict=True) if not v
    ]
