"""B robots (or free cameras) before the target of a scenario, without TorchRL and without a
controller: each control cycle takes the commanded twists and returns what the camera
measures next.

    commanded twist -> dynamics (limits, lag, slip) -> motion -> features -> latency, noise

Feature modes (``options.FEATURE_MODES``): ``rendered`` (PyBullet camera + OpenCV contours;
needs the ``pybullet`` motion model) and ``analytic`` (pinhole projection of the known marker
centres). Motion models (``options.MOTION_MODELS``): ``pybullet`` (one ``PyBulletScene`` per
robot) and ``kinematic`` (the numpy twin of the same integration) for the planar scenarios,
``free_camera`` for the free-camera ones; by default the scenario's kind and the feature mode
choose (``options.DEFAULT_MOTION``), so analytic features never open PyBullet. A scenario file
may set the simulator's defaults (its ``sim:`` block); ``make_sim`` builds a simulator from
option values (the fields of ``vbc_trl.sim.sim_config.SimConfig``). A simulator without PyBullet scenes gives its state as arrays and resumes from
them (``vbc_trl.sim.simulator_state``).
"""

from __future__ import annotations

import numpy as np

from ..store import options
from .dynamics import ActuationStage, CycleNoise, SensorStage
from .features import AnalyticProjector, Features
from .free_camera import FreeCameraMotion
from .measurement import Measurement
from .motion import KinematicMotion, PyBulletMotion
from .reductions import axis_all, axis_mean, axis_norm
from .robot import camera_height
from .scenarios import CameraScenario, Scenario, load_scenario
from .sim_config import SIM_FIELDS, SimConfig
from .simulator_state import SimulatorState
from .streams import RobotStreams, robot_seeds
from .target import MARKER_COLOURS
from .visibility import StartNotVisibleError, describe_start, visible_with_margin


class ServoSimulator(SimulatorState):
    """B robots (or free cameras) before the target of one scenario. Robot ``r`` draws its
    starts and noise from its own streams, seeded ``seed + r`` (``vbc_trl.sim.streams``)."""

    def __init__(self, config: SimConfig, batch_size: int = 1, seed: int | None = 0) -> None:
        B = options.integer("batch_size", batch_size, minimum=1)
        self.config = config
        self.batch_size = B
        self.scenario: Scenario | CameraScenario = load_scenario(config.scenario)
        self.camera = config.camera_model().intrinsics()
        self.scenes: list = []
        self.motion = self._make_motion(config, B)
        self.extractor = None
        if config.features == "rendered":
            from .extraction import ContourExtractor

            self.extractor = ContourExtractor(
                MARKER_COLOURS[: self.scenario.num_markers], crop=config.extractor_crop
            )
        self.projector = AnalyticProjector(self.camera, marker_radius_m=self.scenario.marker_radius)
        self.actuation = ActuationStage(config.dynamics, B, config.control_period,
                                        saturate=self.motion.saturate,
                                        linear_axes=self.motion.linear_axes)
        self.sensor = SensorStage(config.dynamics, B, self.scenario.num_markers)
        self._num_markers = self.scenario.num_markers
        self._twist_dim = self.motion.twist_dim
        self.streams = RobotStreams(robot_seeds(seed, B), CycleNoise.width(self._num_markers, self._twist_dim))
        self.last_rgb: list[np.ndarray | None] = [None] * B
        self.s_star: np.ndarray | None = None  # the rendered path compares each image's marker order with it
        goal = self.motion.points_at(self.scenario.goal[None])
        self.s_star = self._measure_points(goal, self.scenario.goal[None]).s[0]
        if not np.all(np.isfinite(self.s_star)):
            raise ValueError(f"the goal pose of scenario {self.scenario.name!r} does not see all markers")
        self.depth_star = self._depth_star(goal[0])
        self.pose = np.zeros((B, self.motion.pose_dim))
        self.twist = np.zeros((B, self._twist_dim))
        self.cycle = np.zeros(B, dtype=np.int64)
        self.hold = np.zeros(B, dtype=np.int64)
        self.measurement: Measurement | None = None
        self._fixed_start_seen = False  # whether a fixed-start scenario's start passed check_starts

    def _make_motion(self, config: SimConfig, B: int):
        if config.motion == "free_camera":
            self.camera_height = None
            if config.features == "rendered":
                from .camera_scene import CameraScene

                self.scenes = [CameraScene(self.scenario.points, self.scenario.marker_radius,
                                           config.camera_model(), window=config.render_window,
                                           board=config.board) for _ in range(B)]
            return FreeCameraMotion(B, config.control_period, self.scenario.points)
        self.camera_height = camera_height()
        target = self.scenario.target
        if config.motion == "kinematic":
            return KinematicMotion(B, config.control_period, config.substeps, target, self.camera_height)
        from .scene import PyBulletScene

        self.scenes = [
            PyBulletScene(
                target, config.camera_model(), control_period=config.control_period,
                substeps=config.substeps, window=config.render_window, board=config.board,
            )
            for _ in range(B)
        ]
        return PyBulletMotion(self.scenes, target, self.camera_height)

    def _depth_star(self, goal_points: np.ndarray):
        """The desired depths for ``L(s_star)``: one number for the planar target (every marker
        lies at the ceiling's depth), one per point for a free camera."""
        if self.config.motion == "free_camera":
            return goal_points[:, 2].copy()
        return self.scenario.target.ceiling_height - self.camera_height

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
        return CycleNoise.from_rows(self.streams.noise(robots), self._num_markers, self._twist_dim)

    # -- features --------------------------------------------------------------------------
    def _measure_points(self, points: np.ndarray, poses: np.ndarray, robots=None) -> Features:
        """True (undelayed, noise-free) features of the camera-frame target ``points``
        ``(k, N, 3)``, seen by robots ``robots`` at ``poses`` ``(k, P)``. A rendered image
        whose markers are ordered unlike the goal image's loses them all
        (``extraction.lose_relabelled``)."""
        if self.extractor is None:
            return self.projector.project(points)
        from .extraction import lose_relabelled

        robots = range(len(poses)) if robots is None else robots
        out = []
        for pose, r in zip(poses, robots, strict=True):
            rgb, depth = self.scenes[r].render(pose)
            self.last_rgb[r] = rgb
            f = self.extractor.extract(rgb, depth)
            out.append(f if self.s_star is None else lose_relabelled(f, self.s_star))
        return Features(
            np.stack([f.s for f in out]), np.stack([f.depth for f in out]),
            np.stack([f.found for f in out]),
        )

    def visible_with_margin(self, poses: np.ndarray) -> np.ndarray:
        """Whether every marker lies ``start_margin_px`` inside the image from ``poses``."""
        return visible_with_margin(self.motion.points_at(poses), self.scenario.marker_radius,
                                   self.camera, self.config.start_margin_px)

    def check_starts(self, poses: np.ndarray, where: str = "") -> None:
        """Raise ``StartNotVisibleError`` naming the first of ``poses`` ``(k, P)`` that does not
        see every marker with margin."""
        visible = self.visible_with_margin(np.asarray(poses, dtype=np.float64))
        if not visible.all():
            pose = poses[int(np.argmin(visible))]
            raise StartNotVisibleError(
                f"{where}{describe_start(pose)} does not see all {self._num_markers} markers "
                f"{self.config.start_margin_px:g} px inside the image: choose a start in view of the target"
            )

    def check_start(self, pose: np.ndarray, where: str = "") -> None:
        self.check_starts(np.asarray(pose, dtype=np.float64)[None], where)

    def draw_starts(self, robots: np.ndarray) -> np.ndarray:
        """The next start ``(k, P)`` of each robot in ``robots`` that sees every marker with
        margin. Each robot draws from its own generator until its pose is visible, exactly as
        one robot alone would; the robots still drawing share one visibility test a round."""
        robots = np.asarray(robots, dtype=np.int64)
        poses = np.empty((len(robots), self.pose.shape[1]))
        if self.scenario.fixed_start:  # one pose, drawn from no stream: checked at its first draw
            poses[:] = self.scenario.sample_start(self.streams.start_generator(0))
            if not self._fixed_start_seen:
                self.check_starts(poses[:1], where=f"scenario {self.scenario.name!r}: ")
                self._fixed_start_seen = True
            return poses
        drawing = np.arange(len(robots))
        for _ in range(1000):
            for k in drawing:
                poses[k] = self.scenario.sample_start(self.streams.start_generator(robots[k]))
            drawing = drawing[~self.visible_with_margin(poses[drawing])]
            if not len(drawing):
                return poses
        raise StartNotVisibleError(
            f"scenario {self.scenario.name!r}: no visible start in 1000 draws; narrow its start box"
        )

    def draw_start(self, robot: int) -> np.ndarray:
        """The next start of robot ``robot`` that sees every marker with margin."""
        return self.draw_starts(np.array([robot]))[0]

    # -- loop ------------------------------------------------------------------------------
    def reset(self, mask: np.ndarray | None = None, starts: np.ndarray | None = None) -> Measurement:
        """Start new episodes for the robots in ``mask`` (default: all), from ``starts``
        ``(B, P)`` where given (rows of other robots are ignored) or from the scenario."""
        B = self.batch_size
        mask = np.ones(B, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        idx = np.flatnonzero(mask)
        depth_scale = None
        error = self.config.dynamics.depth_error
        if error > 0:
            depth_scale = np.empty(len(idx))
        if starts is not None:
            self.check_starts(starts[idx])
            self.pose[idx] = starts[idx]
        elif len(idx):
            self.pose[idx] = self.draw_starts(idx)
        for k, r in enumerate(idx):
            if depth_scale is not None:
                depth_scale[k] = 1.0 + self.streams.episode_generator(r).uniform(-error, error)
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
        s[idx], depth[idx] = self.sensor.reset(idx, fresh.s, fresh.depth, fresh.found, noise, depth_scale)
        return self._record(s, depth, fresh.found, mask)

    def _fresh_features(self, idx: np.ndarray, extractor_normals: np.ndarray) -> Features:
        """Full-batch features where only robots ``idx`` are re-measured; in analytic mode
        with the rendered extractor's error drawn from ``extractor_normals`` ``(len(idx), N, 2)``."""
        B, N = self.batch_size, self._num_markers
        if len(idx):
            points = None if self.extractor is not None else self.motion.camera_points(idx)
            f = self._measure_points(points, self.pose[idx], robots=idx)
            extractor_noise = self.config.dynamics.extractor_noise_px
            if self.config.features == "analytic" and extractor_noise > 0:
                f.s = f.s + extractor_noise * extractor_normals
            if len(idx) == B:  # every robot measured anew (idx is sorted and distinct)
                self._fresh = f
                return f
        if self.measurement is None:
            s, depth, found = np.full((B, N, 2), np.nan), np.full((B, N), np.nan), np.zeros((B, N), bool)
        else:
            s, depth, found = self._fresh.s.copy(), self._fresh.depth.copy(), self._fresh.found.copy()
        if len(idx):
            s[idx], depth[idx], found[idx] = f.s, f.depth, f.found
        self._fresh = Features(s, depth, found)
        return self._fresh

    def step(self, command: np.ndarray) -> Measurement:
        """One control cycle under the commanded twists ``command`` ``(B, D)`` (planar: vx m/s,
        vy m/s, wz rad/s; free camera: vx, vy, vz m/s, wx, wy, wz rad/s in the camera frame),
        which the dynamics limit before the robots move."""
        robots = np.arange(self.batch_size)
        noise = self._noise(robots)
        self.twist = self.actuation(command, noise.slip)
        self.pose = self.motion.advance(self.twist)
        self.cycle += 1
        fresh = self._fresh_features(robots, noise.extractor)
        s, depth, found = self.sensor(fresh.s, fresh.depth, fresh.found, noise)
        return self._record(s, depth, fresh.found)

    def success_error(self, s: np.ndarray) -> np.ndarray:
        """``(B,)`` what the success test compares with ``success_threshold``: the mean pixel
        error, or ``||e||^2`` in normalised coordinates (ViSP's stop test)."""
        if self.config.success_error == "norm2":
            scale = np.array([self.camera.fx, self.camera.fy])
            return (((s - self.s_star) / scale) ** 2).sum(axis=(-1, -2))
        return axis_mean(axis_norm(s - self.s_star), -1)

    def _record(self, s, depth, found, updated: np.ndarray | None = None) -> Measurement:
        """The measurement of the cycle; the success count moves for the robots ``updated``
        (``None``: all)."""
        cfg = self.config
        error_px = axis_mean(axis_norm(s - self.s_star), -1)
        error = error_px if cfg.success_error == "mean_px" else self.success_error(s)
        usable = (depth > 0.0) & (depth < np.inf)  # finite and > 0; NaN fails both
        if found.all() and usable.all():
            lost = np.zeros(len(found), dtype=bool)
        else:
            lost = ~(axis_all(found, -1) & axis_all(usable, -1))
        below = error < cfg.success_threshold  # False for a NaN error
        hold = np.where(below, self.hold + 1, 0)
        self.hold = hold if updated is None else np.where(updated, hold, self.hold)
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
        for scene in self.scenes:
            scene.close()
        self.scenes = []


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
    config = SimConfig(scenario=scenario, features=features, **overrides)
    return ServoSimulator(config, batch_size=batch_size, seed=seed)
