"""The short-axis reductions give numpy's own bits: against ``np.sum``, ``np.mean``,
``np.linalg.norm``, ``np.min``, ``np.max`` and ``np.all`` on every combination of special values (signed zeros, NaN,
infinities, overflow, subnormals) and on random data of spread magnitudes, where any other
order of the additions would round differently."""

import itertools

import numpy as np
import pytest

from vbc_trl.sim.reductions import (
    PAIRWISE_FROM,
    axis_all,
    axis_max,
    axis_mean,
    axis_min,
    axis_norm,
    axis_sum,
)

SPECIAL = [-0.0, 0.0, 1.0, -1.0, np.nan, -np.nan, np.inf, -np.inf, 1e308, -1e308, 5e-324, 0.1]


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def spread(rng, shape):
    """Values whose sums depend on the order of the additions."""
    return rng.standard_normal(shape) * 10.0 ** rng.integers(-8, 9, shape)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_sum_of_every_special_combination(n):
    combos = np.array(list(itertools.product(SPECIAL, repeat=n)))  # (K, n)
    with np.errstate(all="ignore"):
        assert same_bits(axis_sum(combos, -1), combos.sum(-1))
        columns = np.ascontiguousarray(combos.T)
        assert same_bits(axis_sum(columns, 0), columns.sum(0))


@pytest.mark.parametrize("shape,axis", [((256, 4), -1), ((256, 4, 2), -2), ((256, 4, 2), -1),
                                        ((64, 7), -1), ((5, 6, 3), 1), ((9, 3), 0), ((256, 8), -1),
                                        ((3, 12), -1), ((2, 0), -1), ((4,), -1), ((3,), 0)])
def test_sum_mean_of_spread_values(shape, axis):
    rng = np.random.default_rng(sum(shape))
    for _ in range(20):
        a = spread(rng, shape)
        assert same_bits(axis_sum(a, axis), a.sum(axis))
        if a.shape[axis]:
            assert same_bits(axis_mean(a, axis), a.mean(axis))


def test_chains_stop_where_numpy_sums_pairwise():
    """From eight elements on numpy adds pairwise, and so does ``axis_sum`` (it hands over)."""
    a = spread(np.random.default_rng(1), (4096, PAIRWISE_FROM))
    chain = a[:, 0] + 0.0
    for k in range(1, PAIRWISE_FROM):
        chain = chain + a[:, k]
    assert not same_bits(chain, a.sum(-1))  # the chain would differ here
    assert same_bits(axis_sum(a, -1), a.sum(-1))


@pytest.mark.parametrize("shape", [(256, 4, 2), (256, 3), (17, 6), (3, 2), (3,)])
def test_norm(shape):
    rng = np.random.default_rng(2)
    a = spread(rng, shape)
    a.flat[::7] = np.nan
    a.flat[::11] = -0.0
    assert same_bits(axis_norm(a), np.linalg.norm(a, axis=-1))


def test_bool_sum_and_all():
    b = np.array(list(itertools.product([False, True], repeat=4)))
    assert same_bits(axis_sum(b, -1), b.sum(-1))
    assert same_bits(axis_all(b, -1), b.all(-1))
    assert same_bits(axis_all(b.T, 0), b.T.all(0))
    wide = np.random.default_rng(3).random((50, 12)) > 0.1
    assert same_bits(axis_all(wide, -1), wide.all(-1))
    assert axis_all(b[5], -1) == b[5].all() and axis_sum(b[7], -1) == b[7].sum()  # 1-D: scalars


def same_bits_or_both_nan(a, b) -> bool:
    nan = np.isnan(a)
    return (nan == np.isnan(b)).all() and same_bits(a[~nan], b[~nan])


@pytest.mark.parametrize("n", [1, 2, 3])
def test_min_max_of_every_special_combination(n):
    combos = np.array(list(itertools.product(SPECIAL, repeat=n)))
    columns = np.ascontiguousarray(combos.T)
    for ours, theirs in [(axis_min(combos, -1), combos.min(-1)), (axis_max(combos, -1), combos.max(-1)),
                         (axis_min(columns, 0), columns.min(0)), (axis_max(columns, 0), columns.max(0)),
                         (axis_min(combos[-1], -1), combos[-1].min()), (axis_max(combos[1], 0), combos[1].max())]:
        assert same_bits_or_both_nan(ours, theirs)  # signed zeros kept; a NaN's sign may differ
