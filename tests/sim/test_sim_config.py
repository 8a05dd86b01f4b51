"""A simulator's configuration: the motion model follows the scenario's kind and the feature
mode, a scenario file's ``sim:`` block sets the defaults, and bad values are refused naming
them."""

import pytest

from vbc_trl.sim.dynamics import DynamicsConfig
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.sim_config import SIM_DEFAULTS, SIM_FIELDS, SimConfig
from vbc_trl.store.options import OptionError


def test_the_motion_model_follows_the_feature_mode():
    assert SimConfig(features="analytic").motion == "kinematic"
    assert SimConfig(features="rendered").motion == "pybullet"


def test_a_field_left_out_takes_the_scenario_value_else_the_default():
    hard = load_scenario("hard").sim_defaults
    config = SimConfig(scenario="hard", features="analytic")
    for name, default in SIM_DEFAULTS.items():
        if name == "dynamics":
            continue
        assert getattr(config, name) == hard.get(name, default), name
    assert SimConfig(scenario="hard", features="analytic", max_steps=7).max_steps == 7


def test_dynamics_on_is_the_scenario_s_and_off_is_ideal():
    assert SimConfig(features="analytic", dynamics="off").dynamics == DynamicsConfig.ideal()
    assert SimConfig(features="analytic", dynamics="on").dynamics == DynamicsConfig()


def test_the_make_sim_options_are_the_config_fields():
    assert {"scenario", "features", "motion", "dynamics", "max_steps", "render_window"} <= SIM_FIELDS
    assert "gain" not in SIM_FIELDS  # the controller's, not the simulator's


@pytest.mark.parametrize(("options", "message"), [
    ({"render_window": "all"}, "render_window='all' is not allowed: choose one of full"),
    ({"features": "analytic", "motion": "boat"}, "motion='boat' is not allowed"),
    ({"features": "rendered", "motion": "kinematic"}, "renders with motion='pybullet'"),
    ({"max_steps": 0}, "max_steps=0 is not allowed"),
    ({"control_period": 0.0}, "control_period=0.0 is not allowed"),
])
def test_bad_config_values_are_refused_naming_them(options, message):
    with pytest.raises(OptionError, match=message):
        SimConfig(**options)


