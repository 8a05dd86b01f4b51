"""The gain laws against ViSP: the formula of ``vpAdaptiveGain``, and the three iteration
counts ViSP publishes for its four-point IBVS tutorial (doc ``tutorial-boost-vs``): 191 with
the constant gain 0.5, 91 with ``vpAdaptiveGain(4, 0.4, 30)``, 98 with continuous sequencing
(mu = 4) on top, interaction matrix CURRENT (``envs/visp_tutorial.yaml``)."""

import math

import numpy as np
import pytest

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.gains import AdaptiveGain, ConstantGain, sequencing_term
from vbc_trl.control.loop import make_loop
from vbc_trl.control.rollout import rollout


def test_adaptive_gain_is_vispsformula():
    lam = AdaptiveGain(4.0, 0.4, 30.0)
    x = np.array([0.0, 0.01, 0.1, 1.0, 100.0])
    a, b = 3.6, 30.0 / 3.6
    np.testing.assert_allclose(lam(x), a * np.exp(-b * x) + 0.4, rtol=1e-15)
    assert lam(np.array(0.0)) == pytest.approx(4.0)
    eps = 1e-7  # the slope at zero is -slope_at_zero
    assert (lam(np.array(eps)) - lam(np.array(0.0))) / eps == pytest.approx(-30.0, rel=1e-5)
    assert lam(np.array(1e3)) == pytest.approx(0.4)
    assert ConstantGain(0.5)(np.zeros(3)).tolist() == [0.5, 0.5, 0.5]


@pytest.mark.parametrize(("values", "message"), [((0.4, 4.0, 30.0), "L0=0.4 < LINF=4"),
                                                  ((4.0, 0.4, -1.0), "must be > 0")])
def test_bad_adaptive_gains_are_refused(values, message):
    with pytest.raises(ValueError, match=message):
        AdaptiveGain(*values)


def test_sequencing_decays_the_first_command():
    e1 = np.array([[1.0, -2.0]])
    np.testing.assert_allclose(sequencing_term(e1, 4.0, np.array([0.0])), e1)
    np.testing.assert_allclose(sequencing_term(e1, 4.0, np.array([0.5])), e1 * math.exp(-2.0))


@pytest.mark.parametrize(("name", "iterations"), [
    ("c-jm@0.5", 191),
    ("c-jm@adaptive:4:0.4:30", 91),
    ("c-jm@adaptive:4:0.4:30+seq:4", 98),
])
def test_visp_tutorial_iteration_counts(name, iterations):
    """Exactly ViSP's numbers, with analytic features."""
    loop = make_loop("visp_tutorial", "analytic", 0)
    (record,) = rollout(loop, controller_from_name(name), method=name)
    assert record.success and record.cycles == iterations
