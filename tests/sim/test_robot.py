"""The robot's one fact, the camera height: read from the URDF's joint chain, equal to
PyBullet's forward kinematics, and refused for a chain the reader does not model."""

import numpy as np
import pybullet
import pytest

from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.robot import ROBOT_URDF, camera_height
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.scene import PyBulletScene

TARGET = load_scenario("paper").target


def test_camera_height_from_forward_kinematics():
    scene = PyBulletScene(TARGET, CameraModel(width=160, height=120))
    try:
        for pose in ([0.0, 0.0, 0.0], [0.3, -0.2, 1.2]):
            scene.reset(np.array(pose))
            state = pybullet.getLinkState(
                scene.robot, 3, computeForwardKinematics=True, physicsClientId=scene.client
            )
            assert state[4][2] == pytest.approx(camera_height(), abs=1e-9)
            # the camera sits on the yaw axis, at the robot's (x, y)
            np.testing.assert_allclose(state[4][:2], pose[:2], atol=1e-9)
        assert scene.camera_height == pytest.approx(camera_height(), abs=1e-9)
    finally:
        scene.close()



def test_height_is_the_sum_of_the_chain_offsets(tmp_path):
    """A URDF whose camera sits 0.1 + 0.3 m up, with an unrelated joint beside the chain."""
    text = ROBOT_URDF.read_text().replace('<origin xyz="0 0 0.25"/>', '<origin xyz="0 0 0.3"/>')
    text = text.replace('<parent link="slide_y"/><child link="chassis"/>',
                        '<parent link="slide_y"/><child link="chassis"/>\n    <origin xyz="0 0 0.1"/>')
    path = tmp_path / "robot.urdf"
    path.write_text(text)
    assert camera_height(path) == pytest.approx(0.4)
    rotated = tmp_path / "rotated.urdf"
    rotated.write_text(text.replace('<origin xyz="0 0 0.3"/>', '<origin xyz="0 0 0.3" rpy="0 0.1 0"/>'))
    with pytest.raises(ValueError, match="rotated origin"):
        camera_height(rotated)
