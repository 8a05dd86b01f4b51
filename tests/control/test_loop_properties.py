"""Property test of the rendered loop fed corrupt depth: from some cycle on, a share of the
pixels of some markers holds NaN, inf, 0 or a negative depth. The episode then either goes
on with every marker measured (a finite positive depth) and a non-zero command, or ends lost
at that cycle, exactly when a marker keeps fewer than ``min_area`` usable depth pixels; never
a zero command with every marker reported found. Examples: the ``HYPOTHESIS_PROFILE``
(``tests/conftest.py``)."""

import numpy as np
import pytest
from hypothesis import event, given
from hypothesis import strategies as st

from vbc_trl.control.loop import make_loop
from vbc_trl.sim.target import MARKER_COLOURS

TOLERANCE = 60  # the extractor's default colour tolerance (0-255)
MIN_AREA = 4  # and its default min_area


@pytest.fixture(scope="module")
def corrupt_loop():
    """A rendered loop whose images pass through ``fault`` (set per example): from cycle
    ``fault["cycle"]`` the depth of ``fault["share"]`` of each listed marker's pixels becomes
    ``fault["value"]``; ``fault["usable"]`` keeps the usable pixels left per marker."""
    loop = make_loop("paper", "rendered", 0, width=160, height=120)
    scene, render = loop.sim.scenes[0], loop.sim.scenes[0].render
    fault = {"cycle": np.inf, "markers": [], "share": 0.0, "value": np.nan, "rng": None, "usable": {}}

    def corrupt(pose=None):
        rgb, depth = render(pose)
        fault["usable"] = {}
        if loop.sim.cycle[0] >= fault["cycle"]:
            depth = depth.copy()
            for i in fault["markers"]:
                near = np.abs(rgb.astype(int) - MARKER_COLOURS[i] * 255).max(axis=-1) <= TOLERANCE
                pixels = np.argwhere(near)
                hit = pixels[fault["rng"].permutation(len(pixels))[: round(fault["share"] * len(pixels))]]
                depth[tuple(hit.T)] = fault["value"]
                fault["usable"][i] = len(pixels) - len(hit)
        return rgb, depth

    scene.render = corrupt
    yield loop, fault
    loop.close()


@given(
    seed=st.integers(0, 1_000),
    cycle=st.integers(0, 5),
    markers=st.sets(st.integers(0, 3), min_size=1).map(sorted),
    share=st.one_of(st.just(1.0), st.floats(0.0, 1.0)),
    value=st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -0.3]),
    mix=st.floats(0.0, 1.0),
)
def test_corrupt_depth_never_freezes_a_robot_that_sees_every_marker(corrupt_loop, seed, cycle, markers,
                                                                    share, value, mix):
    loop, fault = corrupt_loop
    fault.update(cycle=cycle, markers=markers, share=share, value=value, rng=np.random.default_rng(seed))
    loop.seed(seed)
    c = loop.reset()
    while True:
        m = c.measurement
        starved = any(n < MIN_AREA for n in fault["usable"].values())
        assert bool(m.lost[0]) == starved  # lost exactly when a marker has no depth left
        if m.lost[0] or m.cycle[0] >= cycle + 3:
            event("ended lost" if m.lost[0] else "every marker measured to the end")
            break
        assert m.found.all() and m.measured[0] and (m.depth > 0).all()
        command, _ = loop.command(mix)
        assert np.isfinite(command).all() and np.abs(command).max() > 0
        c = loop.step(mix)
    fault["cycle"] = np.inf
