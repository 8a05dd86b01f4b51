"""Start poses from a CSV file: columns ``x_m,y_m,yaw_deg``, one episode per row (the goal
stays the scenario's), and which of them see the target.

A malformed file raises ``StartsFileError`` naming the file and line; a start from which
the target is not visible with margin is not an error here but is split off by
``split_visible`` so that the evaluation can report it as skipped.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

COLUMNS = ("x_m", "y_m", "yaw_deg")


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
        text = path.read_text()
    except OSError as err:
        raise StartsFileError(f"cannot read starts file {where}: {err.strerror or err}") from None
    lines = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
             if line.strip() and not line.lstrip().startswith("#")]
    if not lines:
        raise StartsFileError(f"{where}: no header and no rows; expected columns {','.join(COLUMNS)}")
    header_line, header = lines[0]
    names = [h.strip() for h in next(csv.reader([header]))]
    missing = [c for c in COLUMNS if c not in names]
    if missing:
        raise StartsFileError(
            f"{where} line {header_line}: header {header.strip()!r} lacks column(s) "
            f"{', '.join(missing)}; expected {','.join(COLUMNS)}"
        )
    index = {c: names.index(c) for c in COLUMNS}
    rows = []
    for n, line in lines[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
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
            if not math.isfinite(value):
                raise StartsFileError(f"{where} line {n}: {c}={text!r} is not a finite number")
            values[c] = value
        rows.append(StartRow(line=n, **values))
    if not rows:
        raise StartsFileError(f"{where}: a header but no start rows")
    return rows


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
    from ..sim.simulator import SimConfig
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
