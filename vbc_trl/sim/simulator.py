"""B robots under the ceiling target, without TorchRL and without a controller: each control
cycle takes the commanded body twists and returns what the camera measures next.

    commanded twist -> dynamics (limits, slip) -> motion -> features -> latency, noise

Feature modes (``options.FEATURE_MODES``): ``rendered`` (PyBullet camera + OpenCV contours;
needs the ``pybullet`` motion model) and ``analytic`` (pinhole projection of the known marker
centres). Motion models (``options.MOTION_MODELS``): ``pybullet`` (one ``PyBulletScene`` per
robot) and ``kinematic`` (the numpy twin of the same integration); by default each feature
mode takes its own (``options.DEFAULT_MOTION``), so analytic features never open PyBullet.
``make_sim`` builds a simulator from option values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .. import options
from .camera import CameraIntrinsics, CameraModel
from .dynamics import ActuationStage, CycleNoise, DynamicsConfig, SensorStage
from .features import AnalyticProjector, Features
from .motion import KinematicMotion, PyBulletMotion
from .robot import camera_height
from .scenarios import Scenario, load_scenario
from .streams import RobotStreams, robot_seeds
from .target import MARKER_COLOURS, TargetGeometry, camera_frame_points


@dataclass(frozen=True)
class SimConfig:
    """Everything that fixes the physical loop; the controller's settings (the gain) live in
    ``vbc_trl.control.loop`` and the RL settings in the env."""

    scenario: str = "paper"
    features: str = "rendered"
    #: ``None``: the feature mode's motion model (``options.DEFAULT_MOTION``).
    motion: str | None = None
    width: int = 320
    height: int = 240
    fov_deg: float = 45.0
    control_period: float = 0.1  # s, 10 Hz
    substeps: int = 4
    max_steps: int = 300
    success_threshold_px: float = 2.0
    success_hold_cycles: int = 5
    start_margin_px: float = 10.0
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
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)

    def __post_init__(self) -> None:
        options.choice("features", self.features, options.FEATURE_MODES)
        if self.motion is None:
            object.__setattr__(self, "motion", options.DEFAULT_MOTION[self.features])
        options.choice("motion", self.motion, options.MOTION_MODELS)
        options.choice("render_window", self.render_window, options.RENDER_WINDOWS)
        if self.features == "rendered" and self.motion != "pybullet":
            raise options.OptionError(
                "features='rendered' needs motion='pybullet' (a scene to render)"
            )
        for name in ("max_steps", "success_hold_cycles", "substeps"):
            options.integer(name, getattr(self, name), minimum=1)
        options.number("control_period", self.control_period, low=0.0, low_open=True)
        self.camera_model().intrinsics()  # validates the image size

    def camera_model(self) -> CameraModel:
        return CameraModel(width=self.width, height=self.height, fov_deg=self.fov_deg)


@dataclass
class Measurement:
    """What the controller knows after a reset or a step, for all B robots."""

    s: np.ndarray  # (B, N, 2) measured (delayed, noisy) features
    depth: np.ndarray  # (B, N)
    found: np.ndarray  # (B, N) markers visible in the newest image
    pose: np.ndarray  # (B, 3)
    twist: np.ndarray  # (B, 3) executed body twist of the last cycle
    error_px: np.ndarray  # (B,) mean over markers of |s_i - s*_i|
    cycle: np.ndarray  # (B,)
    lost: np.ndarray  # (B,) a marker left the image or was not found
    success: np.ndarray  # (B,) error under threshold for hold_cycles cycles
    truncated: np.ndarray  # (B,) max_steps reached without success or loss

    @property
    def measured(self) -> np.ndarray:
        """``(B,)`` whether every feature and depth is a number: the servo law can run."""
        return np.all(np.isfinite(self.s), axis=(-1, -2)) & np.all(np.isfinite(self.depth), axis=-1)


class StartNotVisibleError(ValueError):
    """A start pose from which the target is not fully visible."""


def marker_radius_px(target: TargetGeometry, camera: CameraIntrinsics, height: float) -> float:
    """The image radius (px) of a marker disc seen from a camera ``height`` above the floor."""
    return target.marker_radius * camera.fx / (target.ceiling_height - height)


def visible_with_margin(
    poses: np.ndarray, target: TargetGeometry, camera: CameraIntrinsics, margin_px: float
) -> np.ndarray:
    """Whether, from each robot pose ``(..., 3)``, every marker disc lies ``margin_px`` inside
    the image: a start from which all markers are in view."""
    height = camera_height()
    s = camera.project(camera_frame_points(poses, target, height))
    return camera.contains(s, margin=marker_radius_px(target, camera, height) + margin_px).all(-1)


class ServoSimulator:
    """B robots under the ceiling target of one scenario. Robot ``r`` draws its starts and
    noise from its own streams, seeded ``seed + r`` (``vbc_trl.sim.streams``)."""

    def __init__(self, config: SimConfig, batch_size: int = 1, seed: int | None = 0) -> None:
        B = options.integer("batch_size", batch_size, minimum=1)
        self.config = config
        self.batch_size = B
        self.scenario: Scenario = load_scenario(config.scenario)
        self.camera = config.camera_model().intrinsics()
        target = self.scenario.target
        self.camera_height = camera_height()
        self.depth_star = target.ceiling_height - self.camera_height
        self.projector = AnalyticProjector(
            self.camera, marker_radius_px=marker_radius_px(target, self.camera, self.camera_height)
        )
        self.scenes: list = []
        if config.motion == "pybullet":
            from .scene import PyBulletScene

            self.scenes = [
                PyBulletScene(
                    target, config.camera_model(), control_period=config.control_period,
                    substeps=config.substeps, window=config.render_window, board=config.board,
                )
                for _ in range(B)
            ]
            self.motion = PyBulletMotion(self.scenes)
        else:
            self.motion = KinematicMotion(config.control_period, config.substeps)
        self.extractor = None
        if config.features == "rendered":
            from .extraction import ContourExtractor

            self.extractor = ContourExtractor(
                MARKER_COLOURS[: target.num_markers], crop=config.extractor_crop
            )
        self.actuation = ActuationStage(config.dynamics, B, config.control_period)
        self.sensor = SensorStage(config.dynamics)
        self._num_markers = target.num_markers
        self.streams = RobotStreams(robot_seeds(seed, B), CycleNoise.width(target.num_markers))
        self.last_rgb: list[np.ndarray | None] = [None] * B
        self.s_star = self._measure(self.scenario.goal[None]).s[0]
        if not np.all(np.isfinite(self.s_star)):
            raise ValueError(f"the goal pose of scenario {self.scenario.name!r} does not see all markers")
        self.pose = np.zeros((B, 3))
        self.twist = np.zeros((B, 3))
        self.cycle = np.zeros(B, dtype=np.int64)
        self.hold = np.zeros(B, dtype=np.int64)
        self.measurement: Measurement | None = None

    # -- seeding ---------------------------------------------------------------------------
    def seed(self, seed: int | None) -> None:
        """Fix every random draw (starts, noise, slip): robot ``r`` draws from ``seed + r``."""
        self.streams.seed(robot_seeds(seed, self.batch_size))

    def seed_robots(self, seeds) -> None:
        """Seed each robot on its own, ``seeds`` ``(B,)``: a robot seeded ``k`` replays robot 0
        of a simulator seeded ``k``."""
        if len(seeds) != self.batch_size:
            raise ValueError(f"{len(seeds)} seeds for {self.batch_size} robots: give one per robot")
        self.streams.seed(seeds)

    def _noise(self, robots: np.ndarray) -> CycleNoise:
        return CycleNoise.from_rows(self.streams.noise(robots), self._num_markers)

    # -- features --------------------------------------------------------------------------
    def _measure(self, poses: np.ndarray, robots=None) -> Features:
        """True (undelayed, noise-free) features of robots ``robots`` at ``poses`` (k, 3)."""
        if self.extractor is None:
            points = camera_frame_points(poses, self.scenario.target, self.camera_height)
            return self.projector.project(points)
        robots = range(len(poses)) if robots is None else robots
        out = []
        for pose, r in zip(poses, robots, strict=True):
            rgb, depth = self.scenes[r].render(pose)
            self.last_rgb[r] = rgb
            out.append(self.extractor.extract(rgb, depth))
        return Features(
            np.stack([f.s for f in out]), np.stack([f.depth for f in out]),
            np.stack([f.found for f in out]),
        )

    def visible_with_margin(self, poses: np.ndarray) -> np.ndarray:
        """Whether every marker lies ``start_margin_px`` inside the image from ``poses``."""
        return visible_with_margin(
            poses, self.scenario.target, self.camera, self.config.start_margin_px
        )

    def check_start(self, pose: np.ndarray) -> None:
        if not self.visible_with_margin(np.asarray(pose, dtype=np.float64)[None])[0]:
            x, y, yaw = pose
            raise StartNotVisibleError(
                f"start pose (x={x:.4f} m, y={y:.4f} m, yaw={math.degrees(yaw):.2f} deg) does not "
                f"see all {self.scenario.target.num_markers} markers "
                f"{self.config.start_margin_px:g} px inside the image: choose a start under the target"
            )

    def draw_start(self, robot: int) -> np.ndarray:
        """The next start of robot ``robot`` that sees every marker with margin."""
        rng = self.streams.start_generator(robot)
        for _ in range(1000):
            pose = self.scenario.sample_start(rng)
            if self.visible_with_margin(pose[None])[0]:
                return pose
        raise StartNotVisibleError(
            f"scenario {self.scenario.name!r}: no visible start in 1000 draws; narrow its start box"
        )

    # -- loop ------------------------------------------------------------------------------
    def reset(self, mask: np.ndarray | None = None, starts: np.ndarray | None = None) -> Measurement:
        """Start new episodes for the robots in ``mask`` (default: all), from ``starts``
        ``(B, 3)`` where given (rows of other robots are ignored) or from the scenario."""
        B = self.batch_size
        mask = np.ones(B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(mask)
        for r in idx:
            if starts is not None:
                self.check_start(starts[r])
                self.pose[r] = starts[r]
            else:
                self.pose[r] = self.draw_start(r)
        self.motion.place(idx, self.pose[idx])
        self.twist[mask] = 0.0
        self.cycle[mask] = 0
        self.hold[mask] = 0
        self.actuation.reset(mask)
        noise = self._noise(idx)
        fresh = self._fresh_features(idx, noise.extractor)
        if self.measurement is None:
            s, depth = fresh.s.copy(), fresh.depth.copy()
        else:  # robots outside the mask keep what they saw
            s, depth = self.measurement.s.copy(), self.measurement.depth.copy()
        s[idx], depth[idx] = self.sensor.reset(idx, fresh.s, fresh.depth, fresh.found, noise)
        return self._record(s, depth, fresh.found, mask)

    def _fresh_features(self, idx: np.ndarray, extractor_normals: np.ndarray) -> Features:
        """Full-batch features where only robots ``idx`` are re-measured; in analytic mode
        with the rendered extractor's error drawn from ``extractor_normals`` ``(len(idx), N, 2)``."""
        prev = self.measurement
        B, N = self.batch_size, self.scenario.target.num_markers
        if prev is None:
            s, depth, found = np.full((B, N, 2), np.nan), np.full((B, N), np.nan), np.zeros((B, N), bool)
        else:
            s, depth, found = self._fresh.s.copy(), self._fresh.depth.copy(), self._fresh.found.copy()
        if len(idx):
            f = self._measure(self.pose[idx], robots=idx)
            extractor_noise = self.config.dynamics.extractor_noise_px
            if self.config.features == "analytic" and extractor_noise > 0:
                f.s = f.s + extractor_noise * extractor_normals
            s[idx], depth[idx], found[idx] = f.s, f.depth, f.found
        self._fresh = Features(s, depth, found)
        return self._fresh

    def step(self, command: np.ndarray) -> Measurement:
        """One control cycle under the commanded body twists ``command`` ``(B, 3)`` (vx m/s,
        vy m/s, wz rad/s), which the dynamics limit before the robots move."""
        robots = np.arange(self.batch_size)
        noise = self._noise(robots)
        self.twist = self.actuation(command, noise.slip)
        self.pose = self.motion.advance(self.pose, self.twist)
        self.cycle += 1
        fresh = self._fresh_features(robots, noise.extractor)
        s, depth, found = self.sensor(fresh.s, fresh.depth, fresh.found, noise)
        return self._record(s, depth, fresh.found, np.ones(self.batch_size, dtype=bool))

    def _record(self, s, depth, found, updated: np.ndarray) -> Measurement:
        cfg = self.config
        error_px = np.linalg.norm(s - self.s_star, axis=-1).mean(-1)
        lost = ~found.all(-1)
        below = np.nan_to_num(error_px, nan=np.inf) < cfg.success_threshold_px
        self.hold = np.where(updated, np.where(below, self.hold + 1, 0), self.hold)
        success = ~lost & (self.hold >= cfg.success_hold_cycles)
        truncated = ~lost & ~success & (self.cycle >= cfg.max_steps)
        self.measurement = Measurement(
            s=s, depth=depth, found=found, pose=self.pose.copy(), twist=self.twist.copy(),
            error_px=error_px, cycle=self.cycle.copy(), lost=lost, success=success,
            truncated=truncated,
        )
        return self.measurement

    def close(self) -> None:
        self.motion.close()
        self.scenes = []


#: The ``make_sim`` options that are fields of ``SimConfig``.
SIM_FIELDS = frozenset(f.name for f in fields(SimConfig))


def make_sim(
    scenario: str = "paper", features: str = "rendered", seed: int | None = 0, *,
    batch_size: int = 1, **overrides,
) -> ServoSimulator:
    """A simulator of ``batch_size`` robots. ``overrides`` are ``SimConfig`` fields, with
    ``dynamics`` given as anything ``DynamicsConfig.from_option`` takes (``on``, ``off``, a
    dict, a ``DynamicsConfig``)."""
    unknown = set(overrides) - SIM_FIELDS
    if unknown:
        raise options.OptionError(
            f"unknown simulator option(s) {', '.join(sorted(unknown))}: allowed are "
            f"{', '.join(sorted(SIM_FIELDS))}"
        )
    if "dynamics" in overrides:
        overrides["dynamics"] = DynamicsConfig.from_option(overrides["dynamics"])
    config = SimConfig(scenario=scenario, features=features, **overrides)
    return ServoSimulator(config, batch_size=batch_size, seed=seed)
