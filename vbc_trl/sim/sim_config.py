"""What fixes a simulator's physical loop: ``SimConfig``, its fields' defaults (a scenario
file's ``sim:`` block, else ``SIM_DEFAULTS``) and the checks of their values, apart from the
simulator that runs it (``vbc_trl.sim.simulator``), so that a recipe sizes a run (its image,
its step limit) without building one.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..store import options
from .camera import CameraModel
from .dynamics import DynamicsConfig
from .scenarios import load_scenario

#: The defaults of the ``SimConfig`` fields a scenario file's ``sim:`` block may set.
SIM_DEFAULTS = {
    "width": 320, "height": 240, "fov_deg": 45.0,
    "control_period": 0.1,  # s, 10 Hz
    "max_steps": 300,
    "success_error": "mean_px", "success_threshold": 2.0, "success_hold_cycles": 5,
    "start_margin_px": 10.0,
    "dynamics": "on",
}


@dataclass(frozen=True)
class SimConfig:
    """Everything that fixes the physical loop; the controller's settings (the gain) live in
    ``vbc_trl.control.loop`` and the RL settings in the env. A field left ``None`` takes the
    scenario's value (its file's ``sim:`` block), else ``SIM_DEFAULTS``."""

    scenario: str = "paper"
    features: str = "rendered"
    #: ``None``: the scenario kind's and feature mode's model (``options.DEFAULT_MOTION``).
    motion: str | None = None
    width: int | None = None
    height: int | None = None
    fov_deg: float | None = None
    control_period: float | None = None  # s
    substeps: int = 4
    max_steps: int | None = None
    #: What the success test measures (``options.SUCCESS_ERRORS``): ``mean_px``, the mean
    #: over markers of ``|s_i - s*_i|`` in pixels, or ``norm2``, ViSP's ``||e||^2`` in
    #: normalised coordinates; below ``success_threshold`` for ``success_hold_cycles`` cycles.
    success_error: str | None = None
    success_threshold: float | None = None
    success_hold_cycles: int | None = None
    start_margin_px: float | None = None
    #: How much of the image the renderer draws (``options.RENDER_WINDOWS``): ``markers``, the
    #: window of the marker discs, gives the same features as ``full`` for 2.6x less at
    #: 320x240 but leaves the board cut off outside that window; ``target`` keeps the whole
    #: image (``docs/rendered_path.md``).
    render_window: str = "markers"
    #: ``False`` leaves the grey board out of the scene: the markers are then seen on the white
    #: background (``vbc_trl.sim.scene.PyBulletScene``).
    board: bool = True
    #: Run the per-marker OpenCV passes on the bounding box of marker-coloured pixels only
    #: (same features).
    extractor_crop: bool = True
    #: Anything ``DynamicsConfig.from_option`` takes, resolved to a ``DynamicsConfig``; ``on``
    #: (or ``True``) means the scenario's disturbances (its ``sim:`` block), ``off`` none.
    dynamics: DynamicsConfig | str | dict | bool | None = None

    def __post_init__(self) -> None:
        options.choice("features", self.features, options.FEATURE_MODES)
        kind = load_scenario(self.scenario).kind
        defaults = {**SIM_DEFAULTS, **load_scenario(self.scenario).sim_defaults}
        for name, value in defaults.items():
            if getattr(self, name, None) is None:
                object.__setattr__(self, name, value)
        dynamics = self.dynamics
        if dynamics is True or (isinstance(dynamics, str) and dynamics == "on"):
            dynamics = defaults["dynamics"]  # "on": the scenario's disturbances
        object.__setattr__(self, "dynamics", DynamicsConfig.from_option(dynamics))
        if self.motion is None:
            object.__setattr__(self, "motion", options.DEFAULT_MOTION[(kind, self.features)])
        options.choice("motion", self.motion, options.SCENARIO_KINDS[kind])
        options.choice("render_window", self.render_window, options.RENDER_WINDOWS)
        options.choice("success_error", self.success_error, options.SUCCESS_ERRORS)
        if self.features == "rendered" and self.motion == "kinematic":
            raise options.OptionError(
                "features='rendered' is not allowed with motion='kinematic': a planar base renders "
                "with motion='pybullet' (a scene to render)"
            )
        if self.motion == "free_camera" and self.render_window == "target":
            raise options.OptionError(
                "render_window='target' is not allowed for a free camera: choose full or markers"
            )
        for name in ("max_steps", "success_hold_cycles", "substeps"):
            options.integer(name, getattr(self, name), minimum=1)
        options.number("control_period", self.control_period, low=0.0, low_open=True)
        options.number("success_threshold", self.success_threshold, low=0.0, low_open=True)
        self.camera_model().intrinsics()  # validates the image size

    def camera_model(self) -> CameraModel:
        return CameraModel(width=self.width, height=self.height, fov_deg=self.fov_deg)


#: The ``make_sim`` options that are fields of ``SimConfig``.
SIM_FIELDS = frozenset(f.name for f in fields(SimConfig))
