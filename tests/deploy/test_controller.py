"""ServoController (vbc_trl.deploy.controller) against closed forms: a linear ONNX policy
written with onnx's helpers (no torch), eq. 15's observation and its rate, the full
observation's terms (``||L^+ e||_inf``, the log error, the executed twist and share of the
last command), eq. 16's maps and the servo law; the state a reset clears; bad measurements;
and that it runs with torch unavailable."""

import subprocess
import sys

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from vbc_trl.control.law import control_law, servo_direction
from vbc_trl.deploy.controller import ServoController
from vbc_trl.deploy.spec import ONNX_FILE, ControllerSpec
from vbc_trl.sim.camera import CameraIntrinsics

CAMERA = {"width": 320, "height": 240, "fx": 300.0, "fy": 310.0, "cx": 160.0, "cy": 120.0}
S_STAR = np.array([[110.0, 80.0], [210.0, 80.0], [210.0, 160.0], [110.0, 160.0]])
DT = 0.1


def _spec(**overrides) -> ControllerSpec:
    fields = {"observation": "paper", "action": "mix_gain", "motion": "kinematic", "camera": CAMERA,
              "s_star": S_STAR.tolist(), "depth_star": 2.0, "control_period": DT, "gain": 0.35,
              "gain_min": 0.05, "gain_max": 8.0, "mix": 1.0, "w_fluctuation": 0.0,
              "observation_dim": 4, "action_dim": 2, "twist_dim": 3}
    fields.update(overrides)
    return ControllerSpec(**fields)


def _linear_policy(folder, weights: np.ndarray, bias: np.ndarray):
    """``action = observation @ weights + bias`` as ONNX, in ``folder/policy.onnx``."""
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["observation", "W"], ["z"]), helper.make_node("Add", ["z", "b"], ["action"])],
        "linear",
        [helper.make_tensor_value_info("observation", TensorProto.FLOAT, ["batch", weights.shape[0]])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", weights.shape[1]])],
        initializer=[numpy_helper.from_array(weights.astype(np.float32), "W"),
                     numpy_helper.from_array(bias.astype(np.float32), "b")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], ir_version=9)
    onnx.save(model, str(folder / ONNX_FILE))
    return folder / ONNX_FILE


def _controller(tmp_path, spec, weights, bias):
    spec.write(tmp_path)
    _linear_policy(tmp_path, weights, bias)
    return ServoController.load(tmp_path)


def _eq15(s, previous=None):
    """Eq. 15 in closed form: the mean error over the markers over ``(W, H)``, and its rate."""
    size = np.array([CAMERA["width"], CAMERA["height"]])
    mean = (s - S_STAR).mean(0) / size
    rate = np.zeros(2) if previous is None else (mean - (previous - S_STAR).mean(0) / size) / DT
    return np.array([mean[0], rate[0], mean[1], rate[1]])


def _eq16(a, low=0.0, high=1.0):
    return low + (high - low) * (np.arctan(float(a)) / np.pi + 0.5)


RNG = np.random.default_rng(5)
W4 = RNG.normal(size=(4, 2)) * 20
B2 = np.array([0.3, -0.2])


def test_paper_observation_policy_and_servo_law_in_closed_form(tmp_path):
    controller = _controller(tmp_path, _spec(), W4, B2)
    camera = CameraIntrinsics(**CAMERA)
    first = S_STAR + np.array([[12.0, -7.0], [9.0, -5.0], [11.0, -3.0], [14.0, -8.0]])
    second = first - np.array([2.0, -1.0])
    depth = np.array([2.1, 2.2, 1.9, 2.0])
    controller.reset()
    previous = None
    for s in (first, second):
        command = controller.step(s, depth)
        observation = _eq15(s, previous)
        np.testing.assert_allclose(command.observation, observation, rtol=1e-6, atol=1e-7)
        action = observation.astype(np.float32) @ W4.astype(np.float32) + B2.astype(np.float32)
        np.testing.assert_allclose(command.action, action, rtol=1e-5)
        mix, gain = _eq16(command.action[0]), _eq16(command.action[1], 0.05, 8.0)
        assert (command.mix, command.gain) == pytest.approx((mix, gain), rel=1e-12)
        twist = control_law(s, S_STAR, depth, camera, mix, gain, depth_star=2.0)
        np.testing.assert_allclose(command.twist, twist, rtol=1e-12, atol=1e-15)
        previous = s
    # a reset forgets the episode: the rate is zero again
    controller.reset()
    np.testing.assert_allclose(controller.step(second, depth).observation, _eq15(second), atol=1e-7)


def test_full_observation_holds_the_last_command_and_the_executed_twist(tmp_path):
    weights = RNG.normal(size=(10, 1))
    spec = _spec(observation="full", action="mix", observation_dim=10, action_dim=1)
    controller = _controller(tmp_path, spec, weights, np.zeros(1))
    camera = CameraIntrinsics(**CAMERA)
    s = S_STAR + np.array([[6.0, 4.0], [5.0, 3.0], [7.0, 4.0], [6.0, 2.0]])
    depth = 2.0
    controller.reset()
    first = controller.step(s, depth, twist=np.array([9.0, 9.0, 9.0]))  # ignored on a first step
    e1_inf = np.abs(servo_direction(s, S_STAR, depth, camera, 1.0, depth_star=2.0)).max()
    log_error = np.log(np.linalg.norm(s - S_STAR) / np.hypot(320, 240) + 1e-9)
    np.testing.assert_allclose(first.observation[4:], [e1_inf, log_error, 0, 0, 0, 1], rtol=1e-6, atol=1e-7)
    assert first.gain == 0.35
    executed = 0.5 * first.twist  # the robot ran half of the command
    second = controller.step(s, depth, twist=executed)
    np.testing.assert_allclose(second.observation[6:9], executed, rtol=1e-6, atol=1e-8)
    assert second.observation[9] == pytest.approx(0.5, rel=1e-6)
    with pytest.raises(ValueError, match="observation='full' needs the executed twist: pass twist="):
        controller.step(s, depth)


def _visp_point_law(s, depth, depth_star, x, gain):
    """ViSP's law for N points written out: normalised points ``((u - cx) / fx, (v - cy) / fy)``,
    ``vpFeaturePoint::interaction`` ``Lx = [-1/Z, 0, x/Z, x y, -(1 + x^2), y]``,
    ``Ly = [0, -1/Z, y/Z, 1 + y^2, -x y, -x]`` at the current points and depths (CURRENT) and at
    the desired ones (DESIRED), ``e = s - s*``, and ``v = -lambda pinv(J) e`` with ``J`` the
    current matrix (x = 1), the desired one (x = 0) or their mean (x = 0.5, ViSP's MEAN: one
    pseudo-inverse of ``(L + L*) / 2``)."""
    centre = np.array([CAMERA["cx"], CAMERA["cy"]])
    focal = np.array([CAMERA["fx"], CAMERA["fy"]])

    def matrix(points, depths):
        rows = []
        for (px, py), z in zip(points, np.broadcast_to(depths, len(points)), strict=True):
            rows.append([-1 / z, 0, px / z, px * py, -(1 + px**2), py])
            rows.append([0, -1 / z, py / z, 1 + py**2, -px * py, -px])
        return np.array(rows)

    current, desired = (s - centre) / focal, (S_STAR - centre) / focal
    J = x * matrix(current, depth) + (1 - x) * matrix(desired, depth_star)
    return -gain * np.linalg.pinv(J) @ (current - desired).ravel()


@pytest.mark.parametrize("mix", [1.0, 0.0, 0.5])  # CURRENT, DESIRED, MEAN
def test_free_camera_and_gain_action(tmp_path, mix):
    depth_star = [0.5, 0.55, 0.6, 0.5]
    spec = _spec(motion="free_camera", action="gain", action_dim=1, mix=mix, twist_dim=6,
                 depth_star=depth_star)
    controller = _controller(tmp_path, spec, W4[:, :1], np.zeros(1))
    s = S_STAR + np.array([[5.0, -3.0], [8.0, 2.0], [-4.0, 6.0], [1.0, -7.0]])
    depth = np.array([0.52, 0.57, 0.61, 0.49])
    command = controller.step(s, depth)
    gain = _eq16(command.action[0], 0.05, 8.0)
    assert command.twist.shape == (6,)
    assert command.mix == mix
    np.testing.assert_allclose(command.twist, _visp_point_law(s, depth, np.array(depth_star), mix, gain),
                               rtol=1e-9, atol=1e-12)


def test_the_three_matrices_give_three_twists():
    """CURRENT, DESIRED and MEAN differ on this error, so the law above tells them apart."""
    s = S_STAR + np.array([[5.0, -3.0], [8.0, 2.0], [-4.0, 6.0], [1.0, -7.0]])
    twists = [_visp_point_law(s, 0.52, 0.6, x, 1.0) for x in (1.0, 0.0, 0.5)]
    for a in range(3):
        for b in range(a):
            assert np.abs(twists[a] - twists[b]).max() > 1e-3 * np.abs(twists[a]).max()


def test_a_missing_feature_commands_no_motion(tmp_path):
    controller = _controller(tmp_path, _spec(), W4, B2)
    s = S_STAR + 3.0
    s[2] = np.nan
    command = controller.step(s, 2.0)
    assert np.array_equal(command.twist, np.zeros(3))
    assert np.isnan(command.gain)
    # the observation averages the found markers
    np.testing.assert_allclose(command.observation[[0, 2]], [3.0 / 320, 3.0 / 240], rtol=1e-6)
    with pytest.raises(ValueError, match=r"s has shape \(3, 2\): expected \(4, 2\)"):
        controller.step(S_STAR[:3], 2.0)


def test_it_runs_without_torch(tmp_path):
    controller = _controller(tmp_path, _spec(), W4, B2)
    expected = controller.step(S_STAR + 4.0, 2.0).twist
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import numpy as np\n"
        "from vbc_trl.deploy.controller import ServoController\n"
        f"c = ServoController.load({str(tmp_path)!r}); c.reset()\n"
        f"print(repr(c.step(np.array({(S_STAR + 4.0).tolist()}), 2.0).twist.tolist()))\n"
        "assert not {'torch', 'torchrl', 'tensordict'} & {m for m, v in sys.modules.items() if v}\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    np.testing.assert_array_equal(eval(done.stdout), expected)
