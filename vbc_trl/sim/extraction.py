"""OpenCV contour recognition of the coloured markers in a rendered RGB-D image: a colour
threshold per marker, the largest outer contour, its image moments for the centroid and the
median of the depth buffer inside it. A marker that is not found, or whose contour touches
the image border (it is leaving the image), counts as lost.
"""

from __future__ import annotations

import cv2
import numpy as np

from .features import Features


class ContourExtractor:
    """OpenCV contour recognition of coloured markers in an RGB image.

    ``colours`` is ``(N, 3)`` in ``[0, 1]``; a pixel belongs to marker ``i`` when each channel
    lies within ``tolerance`` (0-255 scale) of its colour. ``min_area`` rejects specks.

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
        """Features of one ``(H, W, 3) uint8`` image and its ``(H, W)`` metric depth."""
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
    """The per-marker rule of ``ContourExtractor`` on binary masks ``(h, w) uint8`` (one per
    marker) of a window at ``origin`` ``(x, y)`` of an image of ``size`` ``(W, H)``: the
    largest outer contour, lost if it touches the image border or is under ``min_area``
    pixels; centroid from its moments; median depth inside it."""
    (ox, oy), (w, h) = origin, size
    n = len(masks)
    s, z, found = np.full((n, 2), np.nan), np.full(n, np.nan), np.zeros(n, dtype=bool)
    for i, mask in enumerate(masks):
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        if not contours:
            continue
        x0, y0, cw, ch = cv2.boundingRect(max(contours, key=cv2.contourArea))
        if x0 + ox == 0 or y0 + oy == 0 or x0 + ox + cw == w or y0 + oy + ch == h:
            continue  # touching the border: part of the marker is outside the image
        m = cv2.moments(mask[y0 : y0 + ch, x0 : x0 + cw], binaryImage=True)
        if m["m00"] < min_area:
            continue
        s[i] = (x0 + ox + m["m10"] / m["m00"], y0 + oy + m["m01"] / m["m00"])
        inside = mask[y0 : y0 + ch, x0 : x0 + cw] > 0
        z[i] = float(np.median(depth[y0 : y0 + ch, x0 : x0 + cw][inside]))
        found[i] = True
    return Features(s, z, found)
