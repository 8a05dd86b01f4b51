"""Scenario files: the shipped ones load into the poses they state (yaw in degrees in the
file, radians in the object), fixed and ranged starts, and one-line errors."""

import math

import numpy as np
import pytest

from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.store.options import scenario_names


def test_shipped_scenarios_load():
    assert {"paper", "random"} <= set(scenario_names())
    paper = load_scenario("paper")
    np.testing.assert_allclose(paper.goal, [0.463, 0.593, math.radians(37.8)])
    assert paper.fixed_start
    np.testing.assert_array_equal(paper.sample_start(np.random.default_rng(0)), paper.start_low)
    random = load_scenario("random")
    assert not random.fixed_start
    np.testing.assert_allclose(random.start_high[2], math.radians(45.0))
    draws = np.array([random.sample_start(np.random.default_rng(k)) for k in range(200)])
    assert (draws >= random.start_low).all() and (draws <= random.start_high).all()


def _write(tmp_path, start="{x_m: 0.1, y_m: 0.2, yaw_deg: 10}", goal="{x_m: 0.2, y_m: 0.3, yaw_deg: 0}"):
    path = tmp_path / "mine.yaml"
    path.write_text(f"goal: {goal}\nstart: {start}\ntarget: {{centre_xy_m: [0.2, 0.3], side_m: 0.3, "
                    "marker_radius_m: 0.05, ceiling_height_m: 2.25}\n")
    return path


def test_a_scenario_by_path(tmp_path):
    s = load_scenario(_write(tmp_path))
    assert s.name == "mine"
    np.testing.assert_allclose(s.start_low, [0.1, 0.2, math.radians(10)])


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"start": "{x_m: 0.1, yaw_deg: 10}"}, "start.y_m is missing"),
    ({"start": "{x_m: [0.3, 0.1], y_m: 0.2, yaw_deg: 10}"}, r"start.x_m=\[0.3, 0.1\] is not allowed"),
    ({"goal": "{x_m: [0.1, 0.2], y_m: 0.3, yaw_deg: 0}"}, "must be a single pose"),
])
def test_bad_files_are_refused_naming_the_field(tmp_path, kwargs, message):
    with pytest.raises(ValueError, match=message):
        load_scenario(_write(tmp_path, **kwargs))


def test_unknown_name_lists_the_known_ones():
    with pytest.raises(ValueError, match="scenario 'moon' is not known: choose one of .*paper"):
        load_scenario("moon")


def test_camera_scenarios_draw_starts_within_their_spreads():
    from vbc_trl.sim.se3 import homogeneous, thetau_from_rotation

    tutorial, random = load_scenario("visp_tutorial"), load_scenario("visp_random")
    assert tutorial.kind == random.kind == "free_camera" and tutorial.fixed_start and not random.fixed_start
    np.testing.assert_allclose(tutorial.goal[:3], [0.0, 0.0, -0.75])  # wMc: 0.75 m before the target
    nominal = homogeneous(random.start)
    rng = np.random.default_rng(0)
    for _ in range(100):
        move = np.linalg.inv(nominal) @ homogeneous(random.sample_start(rng))
        assert np.linalg.norm(move[:3, 3]) <= 0.2 + 1e-9
        assert np.linalg.norm(thetau_from_rotation(move[:3, :3])) <= math.radians(60.0) + 1e-9
    assert random.sim_defaults["control_period"] == 0.04
