"""Eq. 16, x = atan(a) / pi + 0.5, its inverse, the mixes the TorchRL path applies, and the
fixed mixes by name."""

import math

import numpy as np
import pytest

from vbc_trl.control.mix import MAX_ACTION, action_to_mix, applied_mix, mix_from_name, mix_to_action


@pytest.mark.parametrize("a", [-1e3, -2.0, -0.3, 0.0, 0.7, 5.0, 1e6])
def test_eq_16_and_its_inverse(a):
    x = action_to_mix(a)
    assert x == pytest.approx(math.atan(a) / math.pi + 0.5, abs=1e-15)
    assert 0.0 < x < 1.0
    assert mix_to_action(float(x)) == pytest.approx(a, rel=1e-6)


def test_the_ends_are_finite_actions():
    assert mix_to_action(1.0) == MAX_ACTION and mix_to_action(0.0) == -MAX_ACTION
    assert action_to_mix(MAX_ACTION) == pytest.approx(1.0, abs=1e-12)
    with pytest.raises(ValueError, match=r"x=1.5 is not allowed"):
        mix_to_action(1.5)


def test_applied_mix_is_the_float32_round_trip():
    x = np.array([0.0, 0.1, 0.5, 0.73, 1.0])
    expected = np.arctan(np.array([mix_to_action(v) for v in x], dtype=np.float32).astype(np.float64)) / math.pi + 0.5
    np.testing.assert_array_equal(applied_mix(x), expected)
    assert applied_mix(0.5) == 0.5
    np.testing.assert_allclose(applied_mix([0.0, 1.0]), [0.0, 1.0], rtol=0, atol=3.2e-13)
    np.testing.assert_allclose(applied_mix(x), x, atol=1e-7)


@pytest.mark.parametrize(("name", "x"), [("c-jm", 1.0), ("d-jm", 0.0), ("a-jm", 0.5), ("const:0.25", 0.25)])
def test_names(name, x):
    assert mix_from_name(name) == x


@pytest.mark.parametrize(("name", "message"), [("x-jm", "unknown policy name"), ("const:abc", "cannot parse"),
                                                ("const:1.5", "outside")])
def test_bad_names(name, message):
    with pytest.raises(ValueError, match=message):
        mix_from_name(name)
