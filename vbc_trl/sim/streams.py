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
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: Noise rows drawn at once per robot.
BLOCK_ROWS = 64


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
        self._rows = np.empty((len(generators), BLOCK_ROWS, self.width))
        self._next_row = np.full(len(generators), BLOCK_ROWS)

    def next(self, robots: np.ndarray) -> np.ndarray:
        """The next row of each robot in ``robots`` (distinct indices): ``(len(robots),
        width)``. A robot whose block is used up draws its next block in place, in one
        generator call."""
        robots = np.asarray(robots, dtype=np.int64)
        rows = self._next_row[robots]
        used_up = rows >= BLOCK_ROWS
        if used_up.any():
            for r in robots[used_up].tolist():
                self.generators[r].standard_normal(out=self._rows[r])
            rows[used_up] = 0
        self._next_row[robots] = rows + 1
        # row r * BLOCK_ROWS + k of the flat view is robot r's row k; the view is taken here, not
        # kept, so that a pickled and restored stream (a resumed run) still reads its own blocks
        flat = self._rows.reshape(-1, self.width)
        return flat.take(robots * BLOCK_ROWS + rows, axis=0)


class RobotStreams:
    """The start, noise and exploration generators of B robots; see the module doc."""

    def __init__(self, seeds: Sequence[int], noise_width: int) -> None:
        self.noise_width = int(noise_width)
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
        self._exploration_generators = [np.random.Generator(np.random.PCG64(c[3])) for c in children]
        self._exploration: _Blocks | None = None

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

    def exploration(self, robots: np.ndarray, width: int) -> np.ndarray:
        """The next exploration row of each robot in ``robots``: ``(len(robots), width)``
        standard normals from a fourth stream of the robot's seed, which a policy turns into
        its sampled action (``vbc_trl.rl.actors``), so that what a robot explores depends on
        its seed alone, not on the process, worker or batch it runs in. The width is fixed by
        the first call after a seeding."""
        if self._exploration is None:
            self._exploration = _Blocks(self._exploration_generators, width)
        elif self._exploration.width != int(width):
            raise ValueError(f"exploration rows of width {width} asked of streams drawing {self._exploration.width}")
        return self._exploration.next(robots)
