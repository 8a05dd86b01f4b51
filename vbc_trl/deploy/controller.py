"""``ServoController``: an exported policy and the servo law, one robot, one cycle at a time.

Each cycle takes what the robot measured, the image features ``s`` ``(N, 2)`` px with their
depths ``(N,)`` m (and, for the ``full`` and ``preference`` observations, the twist the robot
executed over the last cycle, from its odometry), builds the observation the policy was
trained on (``vbc_trl.control.signals``, with the same state across cycles: the previous
error, features and command), runs the policy (ONNX, through onnxruntime), maps its action to
the Jacobian mix and the gain (eq. 16) and returns the twist of eq. 3::

    x, lambda = eq16(policy(observation)),    v = -lambda pinv(x L(s) + (1 - x) L(s*)) (s - s*)

It is the TorchRL env's controller without TorchRL: fed the measurements the env gave its
policy, it commands the env's twists cycle for cycle (``tests/rl/test_policy_export.py``).
numpy, onnx (the model's check, ``model_check``) and onnxruntime only.

    controller = ServoController.load("exported/")
    controller.reset()
    while running:
        command = controller.step(s, depth, twist=odometry_twist)
        robot.send(command.twist)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime

from ..control.actions import ActionMap
from ..control.law import DIRECTIONS
from ..control.mix import action_to_mix
from ..control.signals import Scheduling, ServoSignals
from ..sim.camera import CameraIntrinsics
from .model_check import check_model, inside
from .spec import SPEC_FILE, ControllerSpec


@dataclass(frozen=True)
class Command:
    """One cycle's output: the commanded ``twist`` ``(D,)`` (planar: vx, vy m/s, wz rad/s;
    free camera: v m/s, w rad/s in the camera frame), the Jacobian ``mix`` and the ``gain``
    (1/s) it used (NaN and a zero twist when a feature or depth is not a number), and the
    policy's ``observation`` and ``action`` (float32)."""

    twist: np.ndarray
    mix: float
    gain: float
    observation: np.ndarray
    action: np.ndarray


class ServoController:
    """The controller described by ``spec`` around the ONNX policy at ``policy_path``.

    A new controller is at the start of an episode; ``reset`` starts the next one (and, for
    the ``preference`` observation, sets its fluctuation weight). The first ``step`` of an
    episode observes a zero rate, as the env's reset does. One instance serves one robot.
    """

    def __init__(self, spec: ControllerSpec, policy_path: str | Path) -> None:
        self.spec = spec
        self.camera = CameraIntrinsics(**spec.camera)
        self.s_star = np.asarray(spec.s_star, dtype=np.float64)
        self.depth_star = np.asarray(spec.depth_star, dtype=np.float64)
        self._direction = DIRECTIONS[spec.motion]
        self._actions = ActionMap(spec.action, spec.gain_min, spec.gain_max, spec.mix, spec.base,
                                  spec.residual_scale)
        self._signals = ServoSignals(self.s_star, (self.camera.width, self.camera.height),
                                     spec.control_period, w_fluctuation=spec.w_fluctuation,
                                     observation=spec.observation)
        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = 1  # networks of a few thousand weights: threads only cost
        options.inter_op_num_threads = 1
        check_model(policy_path)  # before onnxruntime reads it: what the exporter writes, nothing else
        self._session = onnxruntime.InferenceSession(str(policy_path), options,
                                                     providers=["CPUExecutionProvider"])
        self._input = self._session.get_inputs()[0].name
        self.reset()

    @classmethod
    def load(cls, folder: str | Path) -> ServoController:
        """The controller ``vbc-export`` wrote into ``folder`` (``controller.json`` and the
        ONNX policy it names, both files inside ``folder``: ``model_check.inside``)."""
        where = f"{str(Path(folder) / SPEC_FILE)!r}"
        inside(folder, SPEC_FILE, "controller.json")
        spec = ControllerSpec.read(folder)
        policy = inside(folder, spec.policy, f"{where}: policy")
        try:
            return cls(spec, policy)
        except (TypeError, ValueError, IndexError) as err:  # settings that do not fit together
            message = " ".join(str(err).split())
            raise ValueError(message if str(folder) in message else f"{where}: {message}") from None

    def reset(self, weight: float | None = None) -> None:
        """Start an episode; ``weight``: its fluctuation weight, what a ``preference`` policy
        trades speed against (default the spec's ``w_fluctuation``)."""
        self._started = False
        self._weight = self.spec.w_fluctuation if weight is None else float(weight)
        self._command = np.zeros(self.spec.twist_dim)  # the last command: none yet

    def step(self, s, depth, *, found=None, twist=None) -> Command:
        """The command of one cycle from the features ``s`` ``(N, 2)`` px (NaN where not
        measured), their depths ``depth`` m (``(N,)`` or one number), which markers the
        newest image found (``found`` ``(N,)``, default: those whose features are numbers)
        and the twist executed over the last cycle (``twist`` ``(D,)``; needed by the
        ``full`` and ``preference`` observations, ignored on an episode's first step)."""
        spec = self.spec
        s = np.asarray(s, dtype=np.float64)
        if s.shape != self.s_star.shape:
            raise ValueError(f"s has shape {s.shape}: expected {self.s_star.shape} (N points, px)")
        depth = np.broadcast_to(np.asarray(depth, dtype=np.float64), s.shape[:-1])
        found = np.isfinite(s).all(-1) if found is None else np.asarray(found, dtype=bool)
        measured = bool(np.isfinite(s).all() and np.isfinite(depth).all())
        scheduling = None
        if spec.observation != "paper":
            scheduling = self._scheduling(s, depth, measured, twist)
        if self._started:
            observation, _ = self._signals.step(s[None], found[None], np.zeros(1, dtype=bool), scheduling)
        else:
            observation = self._signals.reset(s[None], found[None], np.ones(1, dtype=bool), scheduling,
                                              np.array([self._weight]))
            self._started = True
        observation = observation.astype(np.float32)
        action = self.act(observation)[0]
        mix, gain = self._mix_and_gain(action.astype(np.float64))
        command = np.zeros(spec.twist_dim)
        if measured:
            e1 = self._direction(s, self.s_star, depth, self.camera, mix, depth_star=self.depth_star)
            if callable(gain):  # a residual action's scaled law, of ||e1||_inf as in the loop
                gain = float(gain(np.abs(e1).max(keepdims=True))[0])
            command = -gain * e1
        else:
            gain = np.nan
        self._command = command
        return Command(command, float(mix), float(gain), observation[0], action)

    def act(self, observation: np.ndarray) -> np.ndarray:
        """The policy's actions ``(B, A)`` float32 for observations ``(B, O)`` float32."""
        return self._session.run(None, {self._input: observation})[0]

    def _scheduling(self, s, depth, measured: bool, twist) -> Scheduling:
        """What the ``full`` observation adds: ``||L^+ e||_inf`` of the current matrix (0
        without every feature), the executed twist and the last command (zeros on an
        episode's first step)."""
        e1_inf = 0.0
        if measured:
            e1 = self._direction(s, self.s_star, depth, self.camera, 1.0, depth_star=self.depth_star)
            e1_inf = float(np.abs(e1).max())
        if not self._started:
            zeros = np.zeros((1, self.spec.twist_dim))
            return Scheduling(np.array([e1_inf]), zeros, zeros)
        if twist is None:
            raise ValueError(f"observation={self.spec.observation!r} needs the executed twist: pass twist=")
        twist = np.asarray(twist, dtype=np.float64).reshape(1, self.spec.twist_dim)
        return Scheduling(np.array([e1_inf]), twist, self._command[None])

    def _mix_and_gain(self, action: np.ndarray):
        """Eq. 16 for the policy's choice, then what it commands (``control.actions``, as in the
        env): the mix, and the gain (the spec's loop gain where the policy chooses the mix
        only; a gain law of ``||e1||_inf`` for a residual action)."""
        mix, gain = self._actions.command(action_to_mix(np.asarray(action, dtype=np.float64).reshape(1, -1)))
        mix = float(np.asarray(mix).reshape(-1)[0])
        if gain is None:
            return mix, self.spec.gain
        return mix, gain if callable(gain) else float(gain[0])
