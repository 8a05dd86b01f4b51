"""The rendered-path study's ways to get features from a pose (``Variant``): the baseline
(the simulator's full render with four colour passes) and the alternatives it is measured
against, each named in ``VARIANTS``; the target and depth they all render. Used by
``render_study.py`` and ``render_measures.py``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from vbc_trl import load_scenario
from vbc_trl.sim.camera import CameraModel
from vbc_trl.sim.extraction import ContourExtractor, features_from_masks
from vbc_trl.sim.features import Features
from vbc_trl.sim.render_window import image_window, window_projection_matrix
from vbc_trl.sim.robot import camera_height
from vbc_trl.sim.scene import PyBulletScene
from vbc_trl.sim.target import MARKER_COLOURS

SCENARIO = "paper"
TARGET = load_scenario(SCENARIO).target
DEPTH = TARGET.ceiling_height - camera_height()
#: (direction of the robot's slide in the world, yaw in degrees), as in tests/sim/test_features.py
SWEEPS = (((1, 0), 0.0), ((-1, 0), 0.0), ((0, 1), 0.0), ((0, -1), 0.0), ((0.6, 0.8), 25.0))


@dataclass
class Variant:
    """A way to get features from a pose: ``render(pose) -> image``, ``extract(image)``."""

    render: Callable
    extract: Callable[..., Features]
    close: Callable[[], None]


def make_scene(width: int, height: int, *, window: str = "full", board: bool = True) -> PyBulletScene:
    camera = CameraModel(width=width, height=height)
    return PyBulletScene(TARGET, camera, window=window, board=board)


def _scene_variant(width, height, *, window="full", board=True, crop=False) -> Variant:
    scene = make_scene(width, height, window=window, board=board)
    extractor = ContourExtractor(MARKER_COLOURS, crop=crop)
    return Variant(scene.render, lambda image: extractor.extract(*image), scene.close)


def _seg_mask_render_variant(width, height) -> Variant:
    """Today's extraction; the render asks for the segmentation mask and drops it."""
    scene = make_scene(width, height)
    extractor = ContourExtractor(MARKER_COLOURS)
    projection = scene.camera.projection_matrix()

    def render(pose):
        rgba, buffer, _ = scene.camera_buffers(pose, width, height, projection, segmentation=True)
        rgb = cv2.cvtColor(
            np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4), cv2.COLOR_RGBA2RGB
        )
        return rgb, scene.camera.depth_from_buffer(np.asarray(buffer).reshape(height, width))

    return Variant(render, lambda image: extractor.extract(*image), scene.close)


def _seg_mask_variant(width, height) -> Variant:
    """Markers found by body id in the segmentation mask instead of by colour; no RGB."""
    scene = make_scene(width, height)
    projection = scene.camera.projection_matrix()
    ids = [int(b) for b in scene.marker_bodies]

    def render(pose):
        _, buffer, seg = scene.camera_buffers(pose, width, height, projection, segmentation=True)
        depth = scene.camera.depth_from_buffer(np.asarray(buffer).reshape(height, width))
        return np.asarray(seg, dtype=np.int32).reshape(height, width), depth

    def extract(image):
        seg, depth = image
        masks = [cv2.compare(seg, b, cv2.CMP_EQ) for b in ids]
        return features_from_masks(masks, depth, (0, 0), (width, height))

    return Variant(render, extract, scene.close)


def _window_only_variant(width, height, *, board=True) -> Variant:
    """The marker window rendered and extracted on its own, with no full-size canvas: what
    ``window='markers'`` could give if the extractor took a window and its origin."""
    scene = make_scene(width, height, board=board)
    camera = scene.camera
    k = camera.intrinsics()
    projection = camera.projection_matrix()
    extractor = ContourExtractor(MARKER_COLOURS)
    empty = (np.zeros((1, 1, 3), np.uint8), np.ones((1, 1)), (0, 0))

    def render(pose):
        window = image_window(pose, TARGET, k, scene.camera_height, board=False)
        if window is None:
            return empty
        j0, i0, w, h = window
        rgb, depth = scene.draw(pose, w, h, window_projection_matrix(projection, width, height, window))
        return rgb, depth, (j0, i0)

    def extract(image):
        rgb, depth, origin = image
        masks = [
            cv2.inRange(rgb, lo, hi)
            for lo, hi in zip(extractor._lower, extractor._upper, strict=True)
        ]
        return features_from_masks(masks, depth, origin, (width, height))

    return Variant(render, extract, scene.close)


def _half_variant(width, height) -> Variant:
    """Render at half the width and height; centroids mapped to the full image:
    ``u = 2 u_half``, ``v = 2 v_half + 1`` (both principal points follow
    ``cx = W / 2``, ``cy = H / 2 - 1``)."""
    scene = make_scene(width // 2, height // 2)
    extractor = ContourExtractor(MARKER_COLOURS, crop=True)

    def extract(image):
        f = extractor.extract(*image)
        return Features(f.s * 2.0 + np.array([0.0, 1.0]), f.depth, f.found)

    return Variant(scene.render, extract, scene.close)


#: name -> (builder(width, height), what it is)
VARIANTS: dict[str, tuple[Callable[[int, int], Variant], str]] = {
    "baseline": (lambda w, h: _scene_variant(w, h), "today: full render, 4 colour passes"),
    "seg_mask_render": (
        _seg_mask_render_variant,
        "baseline, but the render also returns the segmentation mask",
    ),
    "seg_mask": (_seg_mask_variant, "segmentation mask, markers found by body id"),
    "crop": (
        lambda w, h: _scene_variant(w, h, crop=True),
        "full render, ContourExtractor(crop=True)",
    ),
    "roi_target": (
        lambda w, h: _scene_variant(w, h, window="target"),
        "PyBulletScene(window='target')",
    ),
    "roi_target_crop": (
        lambda w, h: _scene_variant(w, h, window="target", crop=True),
        "window='target' + crop=True",
    ),
    "roi_markers": (
        lambda w, h: _scene_variant(w, h, window="markers", crop=True),
        "window='markers' + crop=True",
    ),
    "roi_markers_window_only": (
        _window_only_variant,
        "marker window rendered and extracted alone (no canvas)",
    ),
    "half": (_half_variant, "render at half size + crop=True, centroids scaled up"),
    "no_board": (
        lambda w, h: _scene_variant(w, h, board=False, crop=True),
        "PyBulletScene(board=False) + crop=True",
    ),
    "no_board_roi_markers": (
        lambda w, h: _scene_variant(w, h, window="markers", board=False, crop=True),
        "board=False + window='markers' + crop=True",
    ),
}
