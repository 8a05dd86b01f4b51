"""The cross-entropy method finds the closed-form minimum of small objectives, inside the box
and on its faces, never returns worse than its initial points, and is reproducible for a
seed."""

import numpy as np
import pytest

from vbc_trl.evaluation import cem

UNIT = cem.Box(low=(0.0, 0.0, -3.0), high=(1.0, 1.0, 3.0), mean=(0.5, 0.5, 0.0), spread=(0.5, 0.5, 1.0))


def quadratic(centre, weights=(1.0, 4.0, 0.25)):
    """``sum_k w_k (z_k - c_k)^2``: its minimum over a box is ``centre`` clipped into the box."""
    centre, weights = np.asarray(centre), np.asarray(weights)

    def objective(z, best):
        return ((z - centre) ** 2 * weights).sum(axis=1)

    return objective


def search(objective, seed=0, **kwargs):
    return cem.minimise(objective, UNIT, **{"rounds": 15, "population": 64, "elite": 8, "seed": seed, **kwargs})


def test_it_finds_an_interior_minimum():
    found = search(quadratic((0.3, 0.72, -1.4)))
    assert np.allclose(found["point"], (0.3, 0.72, -1.4), atol=0.02)
    assert found["score"] < 1e-3


def test_a_minimum_outside_the_box_is_found_exactly_on_its_face():
    found = search(quadratic((-0.4, 1.7, 0.5)))  # clipped: (0, 1, 0.5)
    assert found["point"][0] == 0.0
    assert found["point"][1] == 1.0
    assert found["point"][2] == pytest.approx(0.5, abs=0.05)


def test_the_result_is_the_best_point_of_any_round():
    found = search(quadratic((0.3, 0.72, -1.4)))
    assert found["score"] == min(found["history"])
    assert found["evaluated"] == 15 * 64


def test_an_initial_point_no_sample_reaches_is_kept():
    """A pit of width 1e-9 at an initial point: sampling cannot find it, the first round scores it."""
    pit = np.array([0.9, 0.1, 2.0])

    def objective(z, best):
        return np.where(np.all(np.abs(z - pit) < 1e-9, axis=1), -1.0, quadratic((0.3, 0.5, 0.0))(z, best))

    found = search(objective, initial=pit[None, :], rounds=3)
    assert found["point"] == list(pit)
    assert found["score"] == -1.0
    assert found["evaluated"] == 1 + 3 * 64


def test_the_objective_is_told_the_best_score_so_far():
    told = []

    def objective(z, best):
        told.append(best)
        return quadratic((0.3, 0.72, -1.4))(z, best)

    found = search(objective, rounds=4)
    assert told[0] is None
    assert told[1:] == [min(found["history"][:k]) for k in range(1, 4)]


def test_the_same_seed_gives_the_same_search_and_another_seed_another():
    objective = quadratic((0.3, 0.72, -1.4))
    assert search(objective, seed=5) == search(objective, seed=5)
    assert search(objective, seed=5)["history"] != search(objective, seed=6)["history"]


@pytest.mark.parametrize(("kwargs", "match"), [({"elite": 65}, "elite <= population"),
                                               ({"rounds": 0}, "rounds >= 1")])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        search(quadratic((0, 0, 0)), **kwargs)


def test_a_box_of_mismatched_sizes_is_refused():
    with pytest.raises(ValueError, match="sizes"):
        cem.Box(low=(0.0,), high=(1.0, 1.0), mean=(0.5,), spread=(0.1,))
    with pytest.raises(ValueError, match="low <= high"):
        cem.Box(low=(1.0,), high=(0.0,), mean=(0.5,), spread=(0.1,))
