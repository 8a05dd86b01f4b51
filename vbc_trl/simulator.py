"""The visual-servo loop of B robots, without TorchRL: features -> servo law -> dynamics ->
motion -> features, one control cycle per ``step``.

Motion backends: ``pybullet`` (one ``PyBulletScene`` per robot, velocity-controlled joints)
and ``kinematic`` (a vectorised numpy twin of the same substep integration, which skips
PyBullet). Feature modes: ``rendered`` (PyBullet camera + OpenCV contours; needs the
``pybullet`` backend) and ``analytic`` (pinhole projection of the known marker centres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .dynamics import ActuationStage, CycleNoise, DynamicsConfig, SensorStage
from .features import AnalyticProjector, ContourExtractor, Features
from .scenarios import Scenario, load_scenario
from .scene import (
    MARKER_COLOURS,
    RENDER_WINDOWS,
    CameraModel,
    PyBulletScene,
    camera_frame_points,
)
from .servo import check_gain, control_law
from .streams import RobotStreams, robot_seeds

FEATURE_MODES = ("rendered", "analytic")
MOTION_BACKENDS = ("pybullet", "kinematic")
#: Height of the camera above the floor, fixed by ``envs/assets/holonomic_base.urdf`` and
#: checked against PyBullet's forward kinematics in the tests.
CAMERA_HEIGHT = 0.25


@dataclass(frozen=True)
class SimConfig:
    """Everything that fixes the physical loop; RL settings live in the env."""

    scenario: str = "paper"
    features: str = "rendered"
    motion: str = "pybullet"
    width: int = 320
    height: int = 240
    fov_deg: float = 45.0
    control_period: float = 0.1  # s, 10 Hz
    substeps: int = 4
    gain: float = 0.35  # phi, 1/s
    max_steps: int = 300
    success_threshold_px: float = 2.0
    success_hold_cycles: int = 5
    start_margin_px: float = 10.0
    #: How much of the image the renderer draws (``scene.RENDER_WINDOWS``): ``markers``, the
    #: window of the marker discs, gives the same features as ``full`` for 2.6x less at
    #: 320x240 but leaves the board cut off outside that window; ``target`` keeps the whole
    #: image (``docs/rendered_path.md``).
    render_window: str = "markers"
    #: Run the per-marker OpenCV passes on the bounding box of marker-coloured pixels only
    #: (same features).
    extractor_crop: bool = True
    dynamics: DynamicsConfig = field(default_factory=DynamicsConfig)

    def __post_init__(self) -> None:
        if self.features not in FEATURE_MODES:
            raise ValueError(
                f"features={self.features!r} is not allowed: choose one of {', '.join(FEATURE_MODES)}"
            )
        if self.motion not in MOTION_BACKENDS:
            raise ValueError(
                f"motion={self.motion!r} is not allowed: choose one of {', '.join(MOTION_BACKENDS)}"
            )
        if self.render_window not in RENDER_WINDOWS:
            raise ValueError(
                f"render_window={self.render_window!r} is not allowed: choose one of "
                f"{', '.join(RENDER_WINDOWS)}"
            )
        if self.features == "rendered" and self.motion != "pybullet":
            raise ValueError("features='rendered' needs motion='pybullet' (a scene to render)")
        check_gain(self.gain)
        for name in ("max_steps", "success_hold_cycles", "substeps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}={getattr(self, name)!r} is not allowed: must be >= 1")
        if not self.control_period > 0:
            raise ValueError(f"control_period={self.control_period!r} is not allowed: must be > 0")
        self.camera_model().intrinsics()  # validates the image size

    def camera_model(self) -> CameraModel:
        return CameraModel(width=self.width, height=self.height, fov_deg=self.fov_deg)

    def with_overrides(self, **overrides) -> SimConfig:
        return replace(self, **overrides)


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


class StartNotVisibleError(ValueError):
    """A start pose from which the target is not fully visible."""


def integrate_twist(pose: np.ndarray, twist: np.ndarray, dt: float, substeps: int) -> np.ndarray:
    """The kinematic twin of ``PyBulletScene.apply_twist``: the body twist re-expressed in the
    world frame at each substep, explicit Euler, for poses ``(B, 3)``."""
    pose = pose.copy()
    h = dt / substeps
    for _ in range(substeps):
        c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
        pose[:, 0] += (c * twist[:, 0] - s * twist[:, 1]) * h
        pose[:, 1] += (s * twist[:, 0] + c * twist[:, 1]) * h
        pose[:, 2] += twist[:, 2] * h
    return pose


class ServoSimulator:
    """B robots servoing on the ceiling target of one scenario. Robot ``r`` draws its starts
    and noise from its own streams, seeded ``seed + r`` (``vbc_trl.streams``)."""

    def __init__(self, config: SimConfig, batch_size: int = 1, seed: int | None = 0) -> None:
        if int(batch_size) < 1:
            raise ValueError(f"batch_size={batch_size!r} is not allowed: must be >= 1")
        self.config = config
        self.batch_size = B = int(batch_size)
        self.scenario: Scenario = load_scenario(config.scenario)
        self.camera = config.camera_model().intrinsics()
        target = self.scenario.target
        self.depth_star = target.ceiling_height - CAMERA_HEIGHT
        radius_px = target.marker_radius * self.camera.fx / self.depth_star
        self.projector = AnalyticProjector(self.camera, marker_radius_px=radius_px)
        self.extractor = ContourExtractor(
            MARKER_COLOURS[: target.num_markers], crop=config.extractor_crop
        )
        self.scenes: list[PyBulletScene] = []
        if config.motion == "pybullet":
            self.scenes = [
                PyBulletScene(
                    target, config.camera_model(), control_period=config.control_period,
                    substeps=config.substeps, window=config.render_window,
                )
                for _ in range(B)
            ]
        self.actuation = ActuationStage(config.dynamics, B, config.control_period)
        self.sensor = SensorStage(config.dynamics)
        self._num_markers = target.num_markers
        self.streams = RobotStreams(robot_seeds(seed, B), CycleNoise.width(target.num_markers))
        self.last_rgb: list[np.ndarray | None] = [None] * B
        self.s_star = self._measure(self.scenario.goal[None], force_analytic=False).s[0]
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
    def _measure(self, poses: np.ndarray, force_analytic: bool = False, robots=None) -> Features:
        """True (undelayed, noise-free) features of robots ``robots`` at ``poses`` (k, 3)."""
        if self.config.features == "analytic" or force_analytic:
            points = camera_frame_points(poses, self.scenario.target, CAMERA_HEIGHT)
            return self.projector.project(points)
        robots = range(len(poses)) if robots is None else robots
        out = []
        for pose, r in zip(poses, robots, strict=True):
            scene = self.scenes[r]
            rgb, depth = scene.render(pose)
            self.last_rgb[r] = rgb
            out.append(self.extractor.extract(rgb, depth))
        return Features(
            np.stack([f.s for f in out]), np.stack([f.depth for f in out]),
            np.stack([f.found for f in out]),
        )

    def visible_with_margin(self, poses: np.ndarray) -> np.ndarray:
        """Whether every marker lies ``start_margin_px`` inside the image from ``poses``."""
        points = camera_frame_points(poses, self.scenario.target, CAMERA_HEIGHT)
        s = self.camera.project(points)
        return self.camera.contains(s, margin=self.projector.margin + self.config.start_margin_px).all(-1)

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
            if self.scenes:
                self.scenes[r].reset(self.pose[r])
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

    def step(self, mix) -> Measurement:
        """One control cycle with the Jacobian mix ``mix`` (scalar or ``(B,)``)."""
        cfg = self.config
        m = self.measurement
        mix = np.broadcast_to(np.asarray(mix, dtype=np.float64), (self.batch_size,))
        command = np.zeros((self.batch_size, 3))
        ok = np.all(np.isfinite(m.s), axis=(-1, -2)) & np.all(np.isfinite(m.depth), axis=-1)
        if ok.any():
            command[ok] = control_law(
                m.s[ok], self.s_star, m.depth[ok], self.camera, mix[ok], cfg.gain,
                depth_star=self.depth_star,
            )
        robots = np.arange(self.batch_size)
        noise = self._noise(robots)
        self.twist = self.actuation(command, noise.slip)
        if self.scenes:
            for r, scene in enumerate(self.scenes):
                self.pose[r] = scene.apply_twist(self.twist[r])
        else:
            self.pose = integrate_twist(self.pose, self.twist, cfg.control_period, cfg.substeps)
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
        for scene in self.scenes:
            scene.close()
        self.scenes = []
