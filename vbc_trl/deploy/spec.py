"""``controller.json``: everything ``ServoController`` needs besides the policy's weights.

The exporter (``vbc_trl.rl.policy_export``) fills it from the env a checkpoint was trained
on; the controller reads it back. It holds what the policy observes and chooses (observation
and action kinds, gain bounds, the fixed mix or gain of the part it does not choose, the
classical controller a residual action corrects), the
servo law's settings (motion model, camera intrinsics, desired features and depths, the
control period that turns error differences into rates) and where the numbers came from.
It is data: read within bounds (``MAX_SPEC_BYTES``, ``archive_layout.load_json``'s depth), its
fields checked, and its ``policy`` a file name inside the export folder
(``vbc_trl.deploy.model_check.inside``); ``source`` is a record, never opened.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from ..store import options
from ..store.archive_layout import LayoutError, load_json

SPEC_FILE = "controller.json"
ONNX_FILE = "policy.onnx"
#: The version of ``controller.json``'s fields; a reader refuses another one.
SPEC_VERSION = 1
#: The largest ``controller.json`` read.
MAX_SPEC_BYTES = 1 << 20


@dataclass(frozen=True)
class ControllerSpec:
    """The settings of an exported controller (see the module docstring)."""

    observation: str  # options.OBSERVATIONS
    action: str  # options.ACTIONS
    motion: str  # options.MOTION_MODELS: the servo law's form (planar 2x3 or 2x6 point)
    camera: dict  # CameraIntrinsics fields: width, height (px), fx, fy, cx, cy (px)
    s_star: list  # (N, 2) desired features, px
    depth_star: float | list  # depth(s) of L(s_star), m: one number (planar) or one per point
    control_period: float  # s
    gain: float  # 1/s, the gain when the policy chooses the mix only
    gain_min: float  # 1/s: a gain action maps into (gain_min, gain_max)
    gain_max: float
    mix: float  # the Jacobian mix when the policy chooses the gain only
    w_fluctuation: float  # the fluctuation weight a preference observation shows by default
    observation_dim: int
    action_dim: int
    twist_dim: int  # 3: planar (vx, vy, wz); 6: free camera (v, w)
    base: str = ""  # the classical controller MIX@GAIN a residual action corrects
    residual_scale: float = 4.0  # a residual action scales the base gain within [1/this, this]
    policy: str = ONNX_FILE
    source: dict = field(default_factory=dict)  # checkpoint, learner, epoch, scenario, features
    version: int = SPEC_VERSION

    def __post_init__(self) -> None:
        options.choice("observation", self.observation, options.OBSERVATIONS)
        options.choice("action", self.action, options.ACTIONS)
        options.choice("motion", self.motion, options.MOTION_MODELS)
        if self.version != SPEC_VERSION:
            raise options.OptionError(
                f"version={self.version!r} is not allowed: this vbc-trl reads version {SPEC_VERSION}"
            )
        _check_types(self)

    def write(self, folder: str | Path) -> Path:
        """Write ``controller.json`` into ``folder``; returns its path."""
        path = Path(folder) / SPEC_FILE
        path.write_text(json.dumps(asdict(self), indent=2) + "\n")
        return path

    @classmethod
    def read(cls, folder: str | Path) -> ControllerSpec:
        """The spec in ``folder/controller.json``; a ``ValueError`` naming the file if it is
        missing, not JSON, or has unknown, missing or bad fields."""
        path = Path(folder) / SPEC_FILE
        try:
            with path.open("rb") as file:
                text = file.read(MAX_SPEC_BYTES + 1)
            if len(text) > MAX_SPEC_BYTES:
                raise LayoutError(f"it has more than {MAX_SPEC_BYTES} bytes")
            data = load_json(text, "it")
        except (OSError, LayoutError) as err:
            raise ValueError(f"{str(path)!r} is not a readable controller description: {err}") from None
        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - known:
            extra = sorted(set(data) - known) if isinstance(data, dict) else data
            raise ValueError(f"{str(path)!r} has unknown fields {extra}: allowed are {', '.join(sorted(known))}")
        try:
            return cls(**data)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{str(path)!r}: {err}") from None


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_types(spec: ControllerSpec) -> None:
    """Each field of ``spec`` of the type the controller uses (the reader's check of a file
    from elsewhere: a wrong type is refused here, not met later as a crash)."""
    for name in ("control_period", "gain", "gain_min", "gain_max", "mix", "w_fluctuation", "residual_scale"):
        if not _is_number(getattr(spec, name)):
            raise options.OptionError(f"{name}={getattr(spec, name)!r} is not allowed: must be a finite number")
    for name in ("observation_dim", "action_dim", "twist_dim"):
        options.integer(name, getattr(spec, name), minimum=1)
    camera = spec.camera
    keys = ("width", "height", "fx", "fy", "cx", "cy")
    if not (isinstance(camera, dict) and set(camera) == set(keys) and all(_is_number(camera[k]) for k in keys)):
        raise options.OptionError(f"camera={camera!r} is not allowed: must hold the numbers {', '.join(keys)}")
    points = spec.s_star
    if not (isinstance(points, list) and points and all(isinstance(p, list) and len(p) == 2
                                                        and all(map(_is_number, p)) for p in points)):
        raise options.OptionError(f"s_star={points!r} is not allowed: must be a list of [u, v] pixel pairs")
    depth = spec.depth_star
    if not (_is_number(depth) or (isinstance(depth, list) and len(depth) == len(points)
                                  and all(map(_is_number, depth)))):
        raise options.OptionError(f"depth_star={depth!r} is not allowed: must be a number, or one per point of s_star")
    for name, kind in (("base", str), ("policy", str), ("source", dict)):
        if not isinstance(getattr(spec, name), kind):
            raise options.OptionError(f"{name}={getattr(spec, name)!r} is not allowed: must be "
                                      + ("a mapping" if kind is dict else "a string"))
