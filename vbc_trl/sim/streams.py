"""Per-robot random streams, so that a robot's episodes do not depend on the batch it runs in.

Robot ``r`` of a simulator seeded with ``seed`` owns the seed ``seed + r`` and four generators
spawned from it: one for its start poses, one for its noise, one for what is drawn once per
episode (the depth error), so that a given start draws the same episode as a drawn one, and
one for the exploration of the policy that drives it. The noise stream hands out one
fixed-width row of standard normals per control cycle (a reset or a step), whether or not the
cycle uses every column. So a batch-1 simulator seeded ``seed + r`` replays robot ``r`` of a
batch seeded ``seed`` draw for draw, an evaluation of 10 episodes is the prefix of one of 50,
and a search can give many candidates exactly the noise of one episode by giving them all its
seed. Rows are drawn per robot in blocks, so a batched step costs one gather, not B draws.

The streams' state (``RobotStreams.state_dict``) is arrays: each robot's seed, the PCG64 state
of its four generators as 64-bit words, its blocks of noise and exploration rows and how far
it has read them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .state import array

#: Noise rows drawn at once per robot.
BLOCK_ROWS = 64
#: A PCG64 state as words: its 128-bit state and increment, each as two 64-bit halves (high
#: first, held as int64 of the same bits), then ``has_uint32`` and ``uinteger``.
GENERATOR_WORDS = 6
_INT64 = np.iinfo(np.int64)
_WORD_LOW = np.array([_INT64.min] * 4 + [0, 0])
_WORD_HIGH = np.array([_INT64.max] * 4 + [1, 2**32 - 1])
_HALF = 2**64 - 1


def robot_seeds(seed: int | None, batch_size: int) -> np.ndarray:
    """Seeds of the robots of a batch seeded ``seed``: ``seed, seed + 1, ...``; ``None`` takes
    a fresh seed from the operating system's entropy."""
    if seed is None:
        seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> 1)
    if int(seed) < 0:
        raise ValueError(f"seed={seed!r} is not allowed: must be >= 0")
    return int(seed) + np.arange(int(batch_size), dtype=np.int64)


class _Blocks:
    """Fixed-width rows of standard normals drawn per robot in blocks of ``BLOCK_ROWS``, one
    generator per robot: robot ``r``'s ``k``-th row does not depend on which other robots
    drew theirs, nor when."""

    def __init__(self, generators: list[np.random.Generator], width: int) -> None:
        self.generators, self.width = generators, int(width)
        self.rows = np.empty((len(generators), BLOCK_ROWS, self.width))
        self.next_row = np.full(len(generators), BLOCK_ROWS)

    def next(self, robots: np.ndarray) -> np.ndarray:
        """The next row of each robot in ``robots`` (distinct indices): ``(len(robots),
        width)``. A robot whose block is used up draws its next block in place, in one
        generator call."""
        robots = np.asarray(robots, dtype=np.int64)
        rows = self.next_row[robots]
        used_up = rows >= BLOCK_ROWS
        if used_up.any():
            for r in robots[used_up].tolist():
                self.generators[r].standard_normal(out=self.rows[r])
            rows[used_up] = 0
        self.next_row[robots] = rows + 1
        # row r * BLOCK_ROWS + k of the flat view is robot r's row k; the view is taken here, not
        # kept, so that blocks given a new row array (load_state) read their own rows
        flat = self.rows.reshape(-1, self.width)
        return flat.take(robots * BLOCK_ROWS + rows, axis=0)

    def state_spec(self, prefix: str) -> dict:
        B = len(self.generators)
        return {f"{prefix}rows": array(np.float64, B, BLOCK_ROWS, self.width),
                f"{prefix}next_row": array(np.int64, B, low=0, high=BLOCK_ROWS)}

    def state_dict(self, prefix: str) -> dict:
        return {f"{prefix}rows": self.rows.copy(), f"{prefix}next_row": self.next_row.copy()}

    def load_state(self, state: dict, prefix: str) -> None:
        self.rows = np.array(state[f"{prefix}rows"], order="C")
        self.next_row = state[f"{prefix}next_row"].copy()


class RobotStreams:
    """The start, noise, episode and exploration generators of B robots; see the module doc."""

    def __init__(self, seeds: Sequence[int], noise_width: int, exploration_width: int = 0) -> None:
        self.noise_width = int(noise_width)
        #: the width of an exploration row: the size of the action of the policy that drives
        #: the robots (``VisualServoEnv`` sets it; 0: no exploration rows)
        self.exploration_width = int(exploration_width)
        self.seed(seeds)

    @property
    def batch_size(self) -> int:
        return len(self.seeds)

    def seed(self, seeds: Sequence[int]) -> None:
        """Restart every robot's streams from its seed in ``seeds`` (one per robot)."""
        self.seeds = np.asarray(seeds, dtype=np.int64).reshape(-1).copy()
        if (self.seeds < 0).any():
            raise ValueError(f"robot seeds {self.seeds.tolist()} are not allowed: must be >= 0")
        children = [np.random.SeedSequence(int(s)).spawn(4) for s in self.seeds]
        self._starts = [np.random.Generator(np.random.PCG64(c[0])) for c in children]
        self._episodes = [np.random.Generator(np.random.PCG64(c[2])) for c in children]
        self._noise = _Blocks([np.random.Generator(np.random.PCG64(c[1])) for c in children], self.noise_width)
        self._exploration = _Blocks([np.random.Generator(np.random.PCG64(c[3])) for c in children],
                                    self.exploration_width)

    def _generators(self) -> list[list[np.random.Generator]]:
        """Each robot's generators: start, noise, episode, exploration."""
        return [list(g) for g in zip(self._starts, self._noise.generators, self._episodes,
                                     self._exploration.generators, strict=True)]

    def state_spec(self) -> dict:
        """The entries of ``state_dict`` (``vbc_trl.sim.state``)."""
        B = self.batch_size
        return {
            "seeds": array(np.int64, B, low=0),
            "generators": array(np.int64, B, 4, GENERATOR_WORDS, low=_WORD_LOW, high=_WORD_HIGH),
            **self._noise.state_spec(""),
            **self._exploration.state_spec("exploration_"),
        }

    def state_dict(self) -> dict:
        """Where every robot's streams stand, as arrays (see the module doc)."""
        words = [[_words(g.bit_generator.state) for g in robot] for robot in self._generators()]
        return {"seeds": self.seeds.copy(), "generators": np.array(words, dtype=np.uint64).view(np.int64),
                **self._noise.state_dict(""), **self._exploration.state_dict("exploration_")}

    def load_state_dict(self, state: dict) -> None:
        """Go on from ``state``, a ``state_dict`` checked against ``state_spec``."""
        self.seeds = state["seeds"].copy()
        for robot, words in zip(self._generators(), state["generators"].view(np.uint64), strict=True):
            for generator, w in zip(robot, words.tolist(), strict=True):
                generator.bit_generator.state = {
                    "bit_generator": "PCG64", "state": {"state": w[0] << 64 | w[1], "inc": w[2] << 64 | w[3]},
                    "has_uint32": w[4], "uinteger": w[5],
                }
        self._noise.load_state(state, "")
        self._exploration.load_state(state, "exploration_")

    def start_generator(self, robot: int) -> np.random.Generator:
        """The generator robot ``robot`` draws its start poses from."""
        return self._starts[robot]

    def episode_generator(self, robot: int) -> np.random.Generator:
        """The generator robot ``robot`` draws its per-episode parameters from."""
        return self._episodes[robot]

    def noise(self, robots: np.ndarray) -> np.ndarray:
        """The next noise row of each robot in ``robots`` (distinct indices):
        ``(len(robots), noise_width)``."""
        return self._noise.next(robots)

    def set_exploration_width(self, width: int) -> None:
        """Draw exploration rows of ``width`` (the action's size) from now on."""
        self.exploration_width = int(width)
        self._exploration = _Blocks(self._exploration.generators, self.exploration_width)

    def exploration(self, robots: np.ndarray) -> np.ndarray:
        """The next exploration row of each robot in ``robots``: ``(len(robots),
        exploration_width)`` standard normals from the fourth stream of the robot's seed,
        which a policy turns into its sampled action (``vbc_trl.rl.actors``), so that what a
        robot explores depends on its seed alone, not on the process, worker or batch it runs
        in."""
        return self._exploration.next(robots)


def _words(state: dict) -> list[int]:
    """A PCG64 state dict as ``GENERATOR_WORDS`` unsigned 64-bit words."""
    if state["bit_generator"] != "PCG64":
        raise ValueError(f"a robot stream is a {state['bit_generator']} generator: only PCG64 states are kept")
    s, inc = state["state"]["state"], state["state"]["inc"]
    return [s >> 64, s & _HALF, inc >> 64, inc & _HALF, state["has_uint32"], state["uinteger"]]
