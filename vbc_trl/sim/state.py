"""The state of a live part of the servo loop as plain data, and the checks that let a state
come from a file.

A state is a flat dict under dotted names (``sim.streams.rows``) of numpy arrays, each with
the robot as its leading axis, and JSON scalars (``bool``, ``int``, ``float``, ``str``) for
what belongs to no robot. Every stateful part of the loop (``vbc_trl.control.loop.ServoLoop``,
the simulator and what it holds) has ``state_spec()``, the ``Entry`` of each name its state
holds, computed from the live object's sizes; ``state_dict()``; and
``load_state_dict(state)``. The loop and the simulator check a state against their spec
(``check_state``) before they change anything, so a state read from a file is data only: a
name, dtype, shape or value other than the spec's is a ``ValueError`` naming the entry.
``ArraysState`` gives the three methods to a part whose state is a few float arrays.

Because every array leads with the robots, ``select_robots`` cuts the state of some robots
out of a batch's and ``merge_robots`` puts such a part back into a batch's rows: one batch of
S x B robots splits into S states of B robots and joins again.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

#: The types a scalar entry may hold (exactly: ``True`` is no ``int`` here).
SCALAR_TYPES = (bool, int, float, str)


@dataclass(frozen=True)
class Entry:
    """One entry of a state: an array of ``dtype`` and ``shape``, or (``shape`` ``None``) a
    JSON scalar of the Python type ``dtype``; numbers within ``[low, high]`` where given
    (numbers, or arrays that broadcast over the shape's trailing axes)."""

    dtype: type
    shape: tuple[int, ...] | None = None
    low: float | np.ndarray | None = None
    high: float | np.ndarray | None = None

    def describe(self) -> str:
        if self.shape is None:
            return _a(self.dtype.__name__)
        return _a(f"{np.dtype(self.dtype).name} array of shape {self.shape}")


def array(dtype, *shape: int, low=None, high=None) -> Entry:
    """An array entry of ``dtype`` and ``shape`` (the robots first)."""
    return Entry(dtype, tuple(int(n) for n in shape), low, high)


def scalar(kind: type, *, low=None, high=None) -> Entry:
    """A JSON scalar entry of the Python type ``kind``."""
    if kind not in SCALAR_TYPES:
        raise TypeError(f"a scalar entry holds one of {SCALAR_TYPES}, not {kind}")
    return Entry(kind, None, low, high)


class ArraysState:
    """``state_spec``, ``state_dict`` and ``load_state_dict`` of an object whose whole state is
    its float64 arrays named in ``state_arrays``, each with the robot as its leading axis."""

    state_arrays: tuple[str, ...] = ()

    def state_spec(self) -> dict:
        return {name: array(np.float64, *getattr(self, name).shape) for name in self.state_arrays}

    def state_dict(self) -> dict:
        return {name: getattr(self, name).copy() for name in self.state_arrays}

    def load_state_dict(self, state: Mapping) -> None:
        """Go on from ``state``, a ``state_dict`` checked against ``state_spec``."""
        for name in self.state_arrays:
            setattr(self, name, state[name].copy())


def prefixed(prefix: str, entries: Mapping) -> dict:
    """``entries`` (a spec or a state) under ``prefix.``."""
    return {f"{prefix}.{name}": value for name, value in entries.items()}


def part(state: Mapping, prefix: str) -> dict:
    """The entries of ``state`` under ``prefix.``, without it."""
    head = f"{prefix}."
    return {name[len(head):]: value for name, value in state.items() if name.startswith(head)}


def check_state(state: Mapping, spec: Mapping[str, Entry], what: str = "state") -> None:
    """Raise ``ValueError`` naming the first entry of ``state`` that ``spec`` does not hold,
    the first entry of ``spec`` missing from it, or the first entry whose type, dtype, shape
    or values are not its ``Entry``'s."""
    if not isinstance(state, Mapping):
        raise ValueError(f"{what} is a {type(state).__name__}: must be a mapping of names to arrays and scalars")
    for name in state:
        if name not in spec:
            raise ValueError(f"{what} entry {str(name)[:80]!r} is not allowed: the live object has no such entry")
    for name, entry in spec.items():
        if name not in state:
            raise ValueError(f"{what} entry {name!r} is missing: must be {entry.describe()}")
        _check_entry(f"{what} entry {name!r}", state[name], entry)


def _check_entry(where: str, value, entry: Entry) -> None:
    if entry.shape is None:
        if type(value) is not entry.dtype:
            raise ValueError(f"{where} is {_describe(value)}: must be {entry.describe()}")
        if entry.dtype is float and not np.isfinite(value):
            raise ValueError(f"{where}={value!r} is not allowed: must be a finite float")
    else:
        if not isinstance(value, np.ndarray):
            raise ValueError(f"{where} is {_describe(value)}: must be {entry.describe()}")
        if value.dtype != np.dtype(entry.dtype) or value.shape != entry.shape:
            raise ValueError(f"{where} is {_describe(value)}: must be {entry.describe()}")
    if type(value) is str:
        return
    if entry.low is not None and not np.all(value >= entry.low):
        raise ValueError(f"{where} holds a value below {_bound(entry.low)}: not allowed")
    if entry.high is not None and not np.all(value <= entry.high):
        raise ValueError(f"{where} holds a value above {_bound(entry.high)}: not allowed")


def _a(noun: str) -> str:
    return f"{'an' if noun[0] in 'aeiou' else 'a'} {noun}"


def _describe(value) -> str:
    if isinstance(value, np.ndarray):
        return _a(f"{value.dtype.name} array of shape {value.shape}")
    return _a(type(value).__name__)


def _bound(bound) -> str:
    bound = np.asarray(bound)
    return f"{bound.item():g}" if bound.ndim == 0 else f"its bound {bound.tolist()}"


def _robots(state: Mapping) -> int:
    """The number of robots of ``state``: the leading axis every array shares."""
    lengths = {len(v) for v in state.values() if isinstance(v, np.ndarray)}
    if len(lengths) != 1:
        raise ValueError(f"the arrays of a state must all lead with the same number of robots, not {sorted(lengths)}")
    return lengths.pop()


def _rows(rows, robots: int) -> np.ndarray:
    rows = np.asarray(rows)
    if rows.ndim != 1 or not np.issubdtype(rows.dtype, np.integer) or len(np.unique(rows)) != len(rows):
        raise ValueError(f"rows={rows.tolist()!r} is not allowed: must be distinct robot indices")
    if len(rows) and (rows.min() < 0 or rows.max() >= robots):
        raise ValueError(f"rows={rows.tolist()!r} is not allowed: the state has robots 0..{robots - 1}")
    return rows.astype(np.int64)


def select_robots(state: Mapping, rows) -> dict:
    """The state of the robots ``rows`` (distinct indices, in that order) of ``state``: each
    array's rows ``rows`` (copies), the scalars as they are."""
    rows = _rows(rows, _robots(state))
    return {name: value[rows] if isinstance(value, np.ndarray) else value for name, value in state.items()}


def merge_robots(state: Mapping, rows, robots_state: Mapping) -> dict:
    """A copy of ``state`` whose robots ``rows`` hold ``robots_state``, the state of
    ``len(rows)`` robots with the same entries (``select_robots`` undone); the scalars are
    ``state``'s."""
    rows = _rows(rows, _robots(state))
    if set(robots_state) != set(state):
        extra, missing = sorted(set(robots_state) - set(state)), sorted(set(state) - set(robots_state))
        raise ValueError(f"the robots' state does not hold the entries of the state it merges into "
                         f"(extra: {extra}, missing: {missing})")
    out = {}
    for name, value in state.items():
        if not isinstance(value, np.ndarray):
            out[name] = value
            continue
        rows_value = robots_state[name]
        expected = (len(rows), *value.shape[1:])
        if not isinstance(rows_value, np.ndarray) or rows_value.dtype != value.dtype or rows_value.shape != expected:
            raise ValueError(f"entry {name!r} of the robots' state is {_describe(rows_value)}: must be "
                             f"{_a(f'{value.dtype.name} array of shape {expected}')}")
        out[name] = value.copy()
        out[name][rows] = rows_value
    return out
