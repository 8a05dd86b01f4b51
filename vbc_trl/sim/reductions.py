"""Sums, means, norms, minima, maxima and ``all`` over one short axis (a robot's markers,
a point's two coordinates), written as a chain of slice operations.

A numpy reduction over a short axis of a batch (``(B, 4, 2).sum(-2)``) costs several times
the arithmetic it does: the reduction loop is entered once per batch row. The chain
``((0 + a_0) + a_1) + ...`` is what numpy adds below eight elements (from eight on it sums
pairwise), so these functions give numpy's own bits, signed zeros and NaNs included
(``tests/sim/test_reductions.py`` compares them), at a few whole-array operations each.
Minima and maxima take the elements in numpy's order too, which keeps the sign of an equal
zero; where an element is NaN they give a NaN, not always with numpy's sign bit. Longer axes
and dtypes other than float and bool go to numpy.
"""

from __future__ import annotations

import numpy as np

#: From this length on numpy sums pairwise, which no left-to-right chain reproduces.
PAIRWISE_FROM = 8


def _parts(a: np.ndarray, axis: int) -> list | None:
    """The views ``a`` takes along ``axis``, in order; ``None`` where numpy's own reduction
    must do it (an empty or a long axis, a dtype other than float and bool)."""
    n = a.shape[axis]
    if not 0 < n < PAIRWISE_FROM or a.dtype.kind not in "fb":
        return None
    head = (slice(None),) * (axis % a.ndim)
    return [a[(*head, k)] for k in range(n)]


def axis_sum(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """``a.sum(axis)``, bit for bit (a bool array sums to ``int64``, as numpy's does)."""
    a = np.asarray(a)
    parts = _parts(a, axis)
    if parts is None:
        return a.sum(axis)
    if a.dtype.kind == "b":
        total = parts[0].astype(np.int64)
    else:
        total = parts[0] + 0.0  # numpy starts from +0.0: a sum of -0.0 alone is +0.0
    for part in parts[1:]:
        total += part
    return total


def axis_mean(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """``a.mean(axis)`` of a float array, bit for bit: the sum divided by the count."""
    a = np.asarray(a)
    return axis_sum(a, axis) / a.shape[axis]


def axis_norm(v: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(v, axis=-1)`` of a real float array, bit for bit: the square root
    of the sum of the squares."""
    v = np.asarray(v)
    return np.sqrt(axis_sum(v * v, -1))


def _folded(ufunc: np.ufunc, a: np.ndarray, axis: int) -> np.ndarray:
    """``ufunc.reduce(a, axis)`` as a chain over the slices, or numpy's where no chain applies."""
    a = np.asarray(a)
    parts = _parts(a, axis)
    if parts is None:
        return ufunc.reduce(a, axis=axis)
    out = parts[0].copy()  # a numpy scalar where a is 1-D
    for part in parts[1:]:
        out = ufunc(out, part)
    return out


def axis_min(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """``a.min(axis)``; NaN (of either sign) where any element is NaN."""
    return _folded(np.minimum, a, axis)


def axis_max(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """``a.max(axis)``; NaN (of either sign) where any element is NaN."""
    return _folded(np.maximum, a, axis)


def axis_all(a: np.ndarray, axis: int = -1) -> np.ndarray:
    """``a.all(axis)`` of a bool array."""
    return _folded(np.logical_and, a, axis)
