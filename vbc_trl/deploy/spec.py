"""``controller.json``: everything ``ServoController`` needs besides the policy's weights.

The exporter (``vbc_trl.rl.policy_export``) fills it from the env a checkpoint was trained
on; the controller reads it back. It holds what the policy observes and chooses (observation
and action kinds, gain bounds, the fixed mix or gain of the part it does not choose, the
classical controller a residual action corrects), the
servo law's settings (motion model, camera intrinsics, desired features and depths, the
control period that turns error differences into rates) and where the numbers came from.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from .. import options

SPEC_FILE = "controller.json"
ONNX_FILE = "policy.onnx"
#: The version of ``controller.json``'s fields; a reader refuses another one.
SPEC_VERSION = 1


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
            data = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{str(path)!r} is not a readable controller description: {err}") from None
        known = {f.name for f in fields(cls)}
        if not isinstance(data, dict) or set(data) - known:
            extra = sorted(set(data) - known) if isinstance(data, dict) else data
            raise ValueError(f"{str(path)!r} has unknown fields {extra}: allowed are {', '.join(sorted(known))}")
        try:
            return cls(**data)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{str(path)!r}: {err}") from None
