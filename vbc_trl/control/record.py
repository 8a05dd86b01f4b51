"""The per-episode record a visual-servoing rollout leaves behind, and how B robots' cycles
become records.

An ``EpisodeRecord`` is the contract between the code that runs an episode (the numpy
rollouts of ``vbc_trl.control.rollout``, the TorchRL rollouts of ``vbc_trl.evaluation``) and
the code that evaluates it (``metrics``), draws it (``plots``) or replays it (``mcap``): plain
numpy arrays over the control cycles ``0..T``, so that no consumer needs the simulator,
TorchRL or torch. ``EpisodeRecorder`` builds them, the same way for both kinds of rollout.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

_FLOAT_FIELDS = (
    "start_pose",
    "goal_pose",
    "s",
    "s_star",
    "pose",
    "twist",
    "mix",
    "gain",
    "reward",
    "error_px",
)


@dataclass
class EpisodeRecord:
    """One episode of ``T = cycles`` control cycles with ``N`` image features.

    Arrays indexed by cycle hold cycles ``0..T`` (``T + 1`` rows) for what is measured and
    ``0..T-1`` (``T`` rows) for what is applied between two measurements. Float arrays are
    converted to float64 and ``found`` to bool on construction, then the shapes are checked.

    Attributes:
        method: name of the controller, e.g. ``"C-JM"`` or ``"VBC-DSPG"``.
        start_pose, goal_pose: ``(P,)`` pose vectors: a planar robot's ``(x m, y m, yaw rad)``,
            or a free camera's ``wMc`` ``(tx, ty, tz m, tux, tuy, tuz rad)``.
        s: ``(T+1, N, 2)`` measured image features in pixels ``(u, v)``; rows where
            ``found`` is false carry no information.
        s_star: ``(N, 2)`` desired image features in pixels.
        found: ``(T+1, N)`` whether each marker was detected at each cycle.
        pose: ``(T+1, P)`` pose at each cycle.
        twist: ``(T, D)`` twist applied at each cycle: planar ``(vx m/s, vy m/s, wz rad/s)``,
            free camera ``(vx, vy, vz m/s, wx, wy, wz rad/s)`` in the camera frame.
        mix: ``(T,)`` Jacobian mix ``x`` used at each cycle.
        gain: ``(T,)`` servo gain ``lambda`` (1/s) used at each cycle; NaN where no command
            was computed (a marker not found).
        reward: ``(T,)`` reward received for each cycle.
        error_px: ``(T+1,)`` mean over markers of ``||s_i - s*_i||`` in pixels.
        success: the features converged.
        lost: the episode ended because a marker was lost.
        truncated: the episode ended at the step limit.
        cycles: ``T``.
        dt: control period in seconds.
        image_size: ``(W, H)`` of the camera image in pixels.
        images: optional JPEG bytes of the camera image at each cycle ``0..T``.
    """

    method: str
    start_pose: np.ndarray
    goal_pose: np.ndarray
    s: np.ndarray
    s_star: np.ndarray
    found: np.ndarray
    pose: np.ndarray
    twist: np.ndarray
    mix: np.ndarray
    gain: np.ndarray
    reward: np.ndarray
    error_px: np.ndarray
    success: bool
    lost: bool
    truncated: bool
    cycles: int
    dt: float
    image_size: tuple[int, int]
    images: list[bytes] | None = None

    def __post_init__(self) -> None:
        for name in _FLOAT_FIELDS:
            setattr(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        self.found = np.asarray(self.found, dtype=bool)
        self.validate()

    @property
    def num_features(self) -> int:
        return int(self.s_star.shape[0])

    def validate(self) -> None:
        """Raise ``ValueError`` unless every array has the shape its docstring promises."""
        T, N = self.cycles, self.num_features
        P = self.start_pose.shape[0] if self.start_pose.ndim == 1 else -1
        D = self.twist.shape[-1] if self.twist.ndim == 2 else -1
        if P not in (3, 6) or D not in (3, 6):
            raise ValueError(f"start_pose {self.start_pose.shape} and twist {self.twist.shape}: "
                             "poses of 3 or 6 numbers and twists of 3 or 6 components")
        if int(T) != T or T < 0:
            raise ValueError(f"cycles={T!r} is not allowed: must be an integer >= 0")
        expected = {
            "start_pose": (P,),
            "goal_pose": (P,),
            "s": (T + 1, N, 2),
            "s_star": (N, 2),
            "found": (T + 1, N),
            "pose": (T + 1, P),
            "twist": (T, D),
            "mix": (T,),
            "gain": (T,),
            "reward": (T,),
            "error_px": (T + 1,),
        }
        for name, shape in expected.items():
            actual = getattr(self, name).shape
            if actual != shape:
                raise ValueError(f"{name} has shape {actual}, expected {shape} (T={T}, N={N})")
        if N < 1:
            raise ValueError("s_star must hold at least one feature")
        if not self.dt > 0:
            raise ValueError(f"dt={self.dt!r} is not allowed: must be > 0")
        if len(self.image_size) != 2 or min(self.image_size) < 1:
            raise ValueError(f"image_size={self.image_size!r} must be (W, H) with W, H >= 1")
        if self.images is not None and len(self.images) != T + 1:
            raise ValueError(f"images holds {len(self.images)} frames, expected T+1={T + 1}")
        if self.success + self.lost + self.truncated > 1:
            raise ValueError("at most one of success, lost and truncated can end an episode")

    def visible_features(self) -> np.ndarray:
        """``s`` with NaN where a marker was not found, so lost markers drop out of plots and
        of NaN-aware reductions instead of contributing stale pixels."""
        return np.where(self.found[..., None], self.s, np.nan)


#: What ``EpisodeRecorder.add`` reads of every cycle, each with a leading robot axis ``B``.
FRAME_KEYS = ("s", "found", "pose", "twist", "mix", "gain", "reward", "error_px", "success", "lost",
              "truncated")
#: The frame entries that hold one value per robot (given as ``(B,)`` or ``(B, 1)``).
_SCALAR_KEYS = frozenset({"mix", "gain", "reward", "error_px", "success", "lost", "truncated"})
#: What it reads of the first measurement.
FIRST_KEYS = ("s", "found", "pose", "error_px")


def _per_robot(key: str, value, batch_size: int) -> np.ndarray:
    """A copy of ``value`` with one row per robot; scalar entries flattened to ``(B,)``."""
    value = np.array(value)
    return value.reshape(batch_size) if key in _SCALAR_KEYS else value


class EpisodeRecorder:
    """The cycles of B robots, one episode each, turned into one ``EpisodeRecord`` per robot,
    each cut at its robot's first ``done`` (or where the recording stopped).

    Args:
        method: the controller's name.
        first: the measurement after the reset: ``FIRST_KEYS`` arrays, each ``(B, ...)``.
        goal_pose, s_star, dt, image_size: as in ``EpisodeRecord``.
    """

    def __init__(self, method: str, first: Mapping[str, np.ndarray], *, goal_pose, s_star,
                 dt: float, image_size: tuple[int, int]) -> None:
        self.method = method
        self.batch_size = len(first["s"])
        self.first = {k: _per_robot(k, first[k], self.batch_size) for k in FIRST_KEYS}
        self.goal_pose = np.asarray(goal_pose, dtype=np.float64)
        self.s_star = np.asarray(s_star, dtype=np.float64)
        self.dt = float(dt)
        self.image_size = tuple(image_size)
        self.frames: list[dict] = []
        self.end = np.full(self.batch_size, -1)  # the index of each robot's first done frame

    @property
    def all_done(self) -> bool:
        return bool((self.end >= 0).all())

    def add(self, frame: Mapping[str, np.ndarray], done: np.ndarray) -> None:
        """Record one cycle: ``FRAME_KEYS`` arrays ``(B, ...)`` (copied) and ``done`` ``(B,)``."""
        self.frames.append({k: _per_robot(k, frame[k], self.batch_size) for k in FRAME_KEYS})
        done = np.asarray(done, dtype=bool).reshape(self.batch_size)
        self.end[done & (self.end < 0)] = len(self.frames) - 1

    def records(self, images: Sequence[list[bytes]] = ()) -> list[EpisodeRecord]:
        """One record per robot; ``images[b]`` (JPEG frames of cycles ``0..``) for the first
        ``len(images)`` robots."""
        if not self.frames:
            raise ValueError("no cycle recorded: step the robots at least once")
        stacked = {k: np.stack([f[k] for f in self.frames]) for k in FRAME_KEYS}  # (T, B, ...)
        out = []
        for b in range(self.batch_size):
            T = int(self.end[b]) + 1 if self.end[b] >= 0 else len(self.frames)

            def rows(key, b=b, T=T, with_first=False):
                steps = stacked[key][:T, b]
                return np.concatenate([self.first[key][b][None], steps]) if with_first else steps

            out.append(EpisodeRecord(
                method=self.method,
                start_pose=self.first["pose"][b],
                goal_pose=self.goal_pose,
                s=rows("s", with_first=True),
                s_star=self.s_star,
                found=rows("found", with_first=True),
                pose=rows("pose", with_first=True),
                twist=rows("twist"),
                mix=rows("mix"),
                gain=rows("gain"),
                reward=rows("reward"),
                error_px=rows("error_px", with_first=True),
                success=bool(stacked["success"][T - 1, b]),
                lost=bool(stacked["lost"][T - 1, b]),
                truncated=bool(stacked["truncated"][T - 1, b]),
                cycles=T,
                dt=self.dt,
                image_size=self.image_size,
                images=images[b][: T + 1] if b < len(images) else None,
            ))
        return out
