"""OpenCV recognition of the coloured markers in a rendered RGB-D image: a colour threshold per
marker, the marker's blob (an outer contour), its centroid and the median of its depth.

A marker is lost, the same way as a marker out of view, when

* no blob of its colour covers ``min_area`` pixels, or its blob touches the image border (it
  is leaving the image);
* it is ambiguous: two blobs of its colour cover ``min_area`` pixels each (a duplicate, or a
  marker split by an occluder) -- it is never relabelled to either;
* fewer than ``min_area`` of its pixels have a usable depth (finite and > 0). The marker's
  depth is the median over the usable pixels only: a depth map with holes (NaN, inf, 0, < 0
  where the sensor saw nothing) still gives the depth of the marker's other pixels, and a
  found marker always has a finite positive depth, so the servo law can run on it.

Markers whose colours could share a pixel (their threshold boxes overlap) are refused when the
extractor is built, so one blob never fits two markers. ``lose_relabelled`` loses every marker
of an image whose markers are ordered unlike a reference image's (two colours swapped).

An image that is not ``(H, W, 3)`` (or RGBA ``(H, W, 4)``) ``uint8`` with an ``(H, W)`` float
depth map raises ``ImageError`` naming what was given and what is expected.
"""

from __future__ import annotations

from itertools import combinations

import cv2
import numpy as np

from .features import Features


class ImageError(ValueError):
    """An RGB image or a depth map the extractor cannot read (dtype, shape, channels)."""


def check_image(rgb, depth) -> tuple[np.ndarray, np.ndarray]:
    """``(rgb (H, W, 3) uint8, depth (H, W))`` of an RGB or RGBA ``uint8`` image and its metric
    depth map, or ``ImageError`` saying what was given and what is expected."""
    rgb, depth = np.asarray(rgb), np.asarray(depth)
    if rgb.dtype != np.uint8:
        hint = " (a float image in [0, 1] needs (rgb * 255).round().astype(np.uint8))" \
            if np.issubdtype(rgb.dtype, np.floating) else ""
        raise ImageError(f"rgb image of dtype {rgb.dtype}: expected uint8 (0-255){hint}")
    if rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
        raise ImageError(f"rgb image of shape {rgb.shape}: expected (H, W, 3) RGB or (H, W, 4) RGBA")
    if not np.issubdtype(depth.dtype, np.floating):
        raise ImageError(f"depth map of dtype {depth.dtype}: expected floating-point metres")
    if depth.shape != rgb.shape[:2]:
        raise ImageError(f"depth map of shape {depth.shape}: expected {rgb.shape[:2]}, the image's (H, W)")
    if rgb.shape[2] == 4:
        rgb = np.ascontiguousarray(rgb[..., :3])
    return rgb, depth


class ContourExtractor:
    """OpenCV recognition of coloured markers in an RGB image.

    ``colours`` is ``(N, 3)`` in ``[0, 1]``; a pixel belongs to marker ``i`` when each channel
    lies within ``tolerance`` (0-255 scale) of its colour; no pixel may belong to two markers
    (a ``ValueError`` otherwise). ``min_area`` rejects specks.

    ``crop=True`` first finds, in one threshold pass, every pixel that any marker's range could
    hold (one with a channel at or below ``max_i min_c upper_i[c]``; the grey board and the white
    background have none) and runs the per-marker passes on their bounding box plus one pixel
    only. The features are the same as without it; it needs every marker colour to have a
    channel at most ``254 - tolerance``.
    """

    def __init__(
        self, colours: np.ndarray, *, tolerance: int = 60, min_area: float = 4.0, crop: bool = False
    ) -> None:
        colours = np.asarray(colours, dtype=np.float64) * 255.0
        self._lower = np.clip(colours - tolerance, 0, 255).astype(np.uint8)
        self._upper = np.clip(colours + tolerance, 0, 255).astype(np.uint8)
        for i, j in combinations(range(len(colours)), 2):
            if np.all(self._lower[i] <= self._upper[j]) and np.all(self._lower[j] <= self._upper[i]):
                raise ValueError(
                    f"marker colours {i} and {j} are not allowed together with tolerance={tolerance}: "
                    f"a pixel could match both; colours must differ by more than 2 * tolerance "
                    f"in some channel (0-255 scale)"
                )
        self.min_area = float(min_area)
        self.crop = bool(crop)
        # every pixel within a marker's range has some channel <= this
        self._candidate_below = int(self._upper.min(axis=1).max()) + 1
        if self.crop and self._candidate_below > 255:
            raise ValueError(
                f"crop=True is not allowed with these colours and tolerance={tolerance}: every "
                f"marker colour needs a channel <= {254 - tolerance} (0-255 scale)"
            )

    @property
    def num_markers(self) -> int:
        return int(self._lower.shape[0])

    def extract(self, rgb: np.ndarray, depth: np.ndarray) -> Features:
        """Features of one ``(H, W, 3)`` (or RGBA ``(H, W, 4)``) ``uint8`` image and its
        ``(H, W)`` metric depth; ``ImageError`` for anything else."""
        rgb, depth = check_image(rgb, depth)
        h, w = rgb.shape[:2]
        ox = oy = 0
        if self.crop:
            t = self._candidate_below
            background = cv2.inRange(rgb, (t, t, t), (255, 255, 255))
            x, y, cw, ch = cv2.boundingRect(cv2.bitwise_not(background))
            if cw == 0:  # no marker-coloured pixel
                n = self.num_markers
                return Features(np.full((n, 2), np.nan), np.full(n, np.nan), np.zeros(n, bool))
            ox, oy = max(x - 1, 0), max(y - 1, 0)
            x1, y1 = min(x + cw + 1, w), min(y + ch + 1, h)
            rgb, depth = rgb[oy:y1, ox:x1], depth[oy:y1, ox:x1]
        masks = [cv2.inRange(rgb, lo, hi) for lo, hi in zip(self._lower, self._upper, strict=True)]
        return features_from_masks(masks, depth, (ox, oy), (w, h), min_area=self.min_area)


def features_from_masks(
    masks, depth: np.ndarray, origin: tuple[int, int], size: tuple[int, int], *,
    min_area: float = 4.0,
) -> Features:
    """The per-marker rule of ``ContourExtractor`` (the module doc) on binary masks
    ``(h, w) uint8`` (one per marker) of a window at ``origin`` ``(x, y)`` of an image of
    ``size`` ``(W, H)``, with the window's depth map ``(h, w)``."""
    (ox, oy), (w, h) = origin, size
    n = len(masks)
    s, z, found = np.full((n, 2), np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool)
    for i, mask in enumerate(masks):
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        blobs = [c for c in contours if blob_pixels(c) >= min_area]
        if len(blobs) != 1:
            continue  # none, or ambiguous
        x0, y0, cw, ch = cv2.boundingRect(blobs[0])
        if x0 + ox == 0 or y0 + oy == 0 or x0 + ox + cw == w or y0 + oy + ch == h:
            continue  # touching the border: part of the marker is outside the image
        box = mask[y0 : y0 + ch, x0 : x0 + cw]
        box_depth = depth[y0 : y0 + ch, x0 : x0 + cw]
        inside = (box > 0) & np.isfinite(box_depth) & (box_depth > 0)
        with np.errstate(over="ignore"):  # the mean of two middle values near the float max
            median = float(np.median(box_depth[inside])) if inside.sum() >= min_area else np.nan
        if not (np.isfinite(median) and median > 0):
            continue  # no depth to servo on
        m = cv2.moments(box, binaryImage=True)
        s[i] = (x0 + ox + m["m10"] / m["m00"], y0 + oy + m["m01"] / m["m00"])
        z[i] = median
        found[i] = True
    return Features(s, z, found)


def blob_pixels(contour: np.ndarray) -> float:
    """The pixels of the blob an outer contour (``CHAIN_APPROX_NONE``, through the centres of
    its boundary pixels) encloses, holes included: by Pick's theorem, the polygon's area plus
    half its boundary points plus one (0.5 too many for a single pixel)."""
    return cv2.contourArea(contour) + len(contour) / 2 + 1


def _orientations(s: np.ndarray, triples: np.ndarray) -> np.ndarray:
    """The signed sine of the angle at the first point of each triple of points ``s (N, 2)``."""
    a, b, c = s[triples[:, 0]], s[triples[:, 1]], s[triples[:, 2]]
    u, v = b - a, c - a
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return cross / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1), 1e-12)


def lose_relabelled(features: Features, reference: np.ndarray, *, min_sine: float = 0.05) -> Features:
    """``features`` of one image with every marker lost when its found markers are ordered
    unlike ``reference`` ``(N, 2)`` (the same markers in an image known to be right): some
    triple of found markers turns the other way round. A camera's motion before a planar
    target never turns a triple over (a rotation, translation or homography with every point
    in front of the camera keeps each triangle's orientation), two swapped colours do.
    Triples that are nearly collinear in ``reference`` (``|sin| < min_sine``) are not
    compared. A cyclic relabelling of a regular polygon looks like a rotation of the camera
    and cannot be told from one."""
    ids = np.flatnonzero(features.found)
    if len(ids) < 3:
        return features
    triples = np.array(list(combinations(ids, 3)))
    expected = _orientations(np.asarray(reference, dtype=np.float64), triples)
    seen = _orientations(features.s, triples)
    compared = np.abs(expected) >= min_sine
    if np.all(np.sign(seen[compared]) == np.sign(expected[compared])):
        return features
    n = len(features.found)
    return Features(np.full((n, 2), np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool))
