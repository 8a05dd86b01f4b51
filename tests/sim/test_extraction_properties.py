"""Property tests of the contour extractor on synthetic images (discs drawn by OpenCV) with
arbitrary depth maps: it raises nothing but ``ImageError``, reports a marker found only with
a finite positive depth and a centroid inside the image, and gives the same features with and
without the crop. Examples per test: the ``HYPOTHESIS_PROFILE`` (``tests/conftest.py``)."""

import cv2
import numpy as np
from hypothesis import event, given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vbc_trl.sim.extraction import ContourExtractor, ImageError
from vbc_trl.sim.target import MARKER_COLOURS

W, H = 96, 72
FULL = ContourExtractor(MARKER_COLOURS)
CROPPED = ContourExtractor(MARKER_COLOURS, crop=True)


def _disc(colour):
    """A disc ``(marker colour index, u, v, radius)``, somewhere in or just past the image."""
    return st.tuples(colour, st.integers(-3, W + 2), st.integers(-3, H + 2), st.integers(0, 8))


#: one disc per marker, then up to three that may repeat a colour; any may overlap another
#: or the border
discs = st.tuples(*(_disc(st.just(i)) for i in range(4)), st.lists(_disc(st.integers(0, 3)), max_size=3)
                  ).map(lambda d: [*d[:4], *d[4]])
depth_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, -1.0, np.nan, np.inf, -np.inf, 1e-300, 1e308]),
    st.floats(0.1, 5.0),
)


@st.composite
def faulty_depth(draw) -> np.ndarray:
    """A flat ceiling depth with a random share of its pixels replaced by fault values."""
    depth = np.full((H, W), draw(st.floats(0.2, 5.0)))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    hit = rng.random((H, W)) < draw(st.floats(0.0, 1.0))
    depth[hit] = rng.choice(draw(st.lists(depth_values, min_size=1, max_size=4)), hit.sum())
    return depth


depth_maps = st.one_of(
    faulty_depth(),
    hnp.arrays(np.float64, (H, W), elements=depth_values),
    hnp.arrays(np.float32, (H, W), elements=st.floats(width=32, allow_nan=True, allow_infinity=True)),
)


def _draw(placements) -> np.ndarray:
    rgb = np.full((H, W, 3), 230, dtype=np.uint8)
    for colour, u, v, radius in placements:
        cv2.circle(rgb, (u, v), radius, tuple(int(c) for c in MARKER_COLOURS[colour] * 255), -1)
    return rgb


@given(discs, depth_maps)
def test_found_markers_have_a_finite_positive_depth_whatever_the_depth_map(placements, depth):
    rgb = _draw(placements)
    f = FULL.extract(rgb, depth)
    event(f"{f.found.sum()} marker(s) found")
    assert np.all(np.isfinite(f.depth[f.found])) and np.all(f.depth[f.found] > 0)
    assert np.all(np.isfinite(f.s[f.found]))
    assert np.all((f.s[f.found] >= 0) & (f.s[f.found] <= [W - 1, H - 1]))
    assert np.isnan(f.s[~f.found]).all() and np.isnan(f.depth[~f.found]).all()
    # a marker drawn as two discs apart from each other and from every other disc is lost
    for colour in range(4):
        own = [p for p in placements if p[0] == colour]
        if len(own) == 2 and _isolated(own, placements):
            assert not f.found[colour]
    g = CROPPED.extract(rgb, depth)
    np.testing.assert_array_equal(g.found, f.found)
    np.testing.assert_array_equal(g.s, f.s)
    np.testing.assert_array_equal(g.depth, f.depth)


def _isolated(two, placements) -> bool:
    """Whether two discs of radius >= 2 (13 px or more each) lie fully inside the image, 3 px
    or more apart from each other and from every other disc."""
    inside = all(r >= 2 and r < u < W - 1 - r and r < v < H - 1 - r for _, u, v, r in two)
    others = list(placements)
    for disc in two:
        others.remove(disc)
    apart = all(np.hypot(a[1] - b[1], a[2] - b[2]) > a[3] + b[3] + 3
                for a in two for b in [*others, *(d for d in two if d is not a)])
    return inside and apart


dtypes = st.sampled_from([np.uint8, np.uint16, np.int32, np.float32, np.float64, np.bool_])
shapes = st.sampled_from([(H, W, 3), (H, W, 4), (H, W), (H, W, 1), (H, W, 2), (W, H, 3), (H, W, 3, 1), (0, 0, 3)])
depth_shapes = st.sampled_from([(H, W), (W, H), (H, W, 1), (H,), (H - 1, W)])


@given(dtypes, shapes, dtypes, depth_shapes)
def test_any_array_gives_features_or_one_image_error(rgb_dtype, shape, depth_dtype, depth_shape):
    rgb = np.zeros(shape, dtype=rgb_dtype)
    depth = np.ones(depth_shape, dtype=depth_dtype)
    readable = (rgb_dtype is np.uint8 and len(shape) == 3 and shape[2] in (3, 4)
                and np.issubdtype(depth_dtype, np.floating) and depth_shape == shape[:2])
    try:
        f = FULL.extract(rgb, depth)
    except ImageError as err:
        assert not readable and "\n" not in str(err)
    else:
        assert readable and not f.found.any()
