"""The robot's description: the URDF that PyBullet loads and the one fact the rest of the
simulator reads from it, the height of the camera above the floor."""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path

from ..store.options import ENVS_DIR

ROBOT_URDF = ENVS_DIR / "holonomic_base.urdf"
CAMERA_LINK = "camera"


@functools.cache
def camera_height(urdf: str | Path = ROBOT_URDF) -> float:
    """Height (m) of the camera link above the floor at rest: the sum of the joint origins'
    z offsets on the chain from the root to ``CAMERA_LINK`` (the chain has no rotated
    origins, which is checked). The scene tests compare it with PyBullet's forward
    kinematics."""
    root = ET.parse(urdf).getroot()
    parent_joint = {j.find("child").get("link"): j for j in root.iter("joint")}
    link, height = CAMERA_LINK, 0.0
    while link in parent_joint:
        joint = parent_joint[link]
        origin = joint.find("origin")
        if origin is not None:
            if any(float(a) != 0.0 for a in origin.get("rpy", "0 0 0").split()):
                raise ValueError(f"{urdf}: joint {joint.get('name')!r} has a rotated origin")
            height += float(origin.get("xyz", "0 0 0").split()[2])
        link = joint.find("parent").get("link")
    return height
