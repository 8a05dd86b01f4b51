"""Per-robot random streams: each robot's rows are its own generator's sequence, whatever
the other robots draw, across block boundaries."""

import numpy as np
import pytest

from vbc_trl.sim.streams import BLOCK_ROWS, RobotStreams, robot_seeds


def _plain_rows(seed, count, width):
    """Robot seeded ``seed``'s noise rows, drawn in one go from a generator built by hand."""
    _, noise = np.random.SeedSequence(seed).spawn(2)
    return np.random.Generator(np.random.PCG64(noise)).standard_normal((count, width))


def test_rows_follow_each_robots_own_sequence_whatever_the_others_draw():
    width, rng = 7, np.random.default_rng(0)
    streams = RobotStreams([5, 9, 12], width)
    got = {r: [] for r in range(3)}
    for _ in range(3 * BLOCK_ROWS):
        robots = np.flatnonzero(rng.random(3) < 0.6)  # a random subset, as partial resets
        for r, row in zip(robots, streams.noise(robots), strict=True):
            got[int(r)].append(row)
    for r, seed in enumerate([5, 9, 12]):
        count = len(got[r])
        assert count > BLOCK_ROWS  # crossed a block boundary
        np.testing.assert_array_equal(np.stack(got[r]), _plain_rows(seed, count, width))


def test_starts_and_noise_are_separate_streams_and_reseeding_restarts_them():
    streams = RobotStreams([3], 4)
    first = streams.noise(np.array([0]))
    streams.start_generator(0).random(10)  # start draws do not shift the noise
    second = streams.noise(np.array([0]))
    np.testing.assert_array_equal(np.concatenate([first, second]), _plain_rows(3, 2, 4))
    streams.seed([3])
    np.testing.assert_array_equal(streams.noise(np.array([0])), first)


def test_robot_seeds_are_consecutive_and_reject_negatives():
    assert robot_seeds(10, 3).tolist() == [10, 11, 12]
    assert len(set(robot_seeds(None, 2).tolist())) == 2
    with pytest.raises(ValueError, match="seed=-1"):
        robot_seeds(-1, 2)


def test_the_episode_stream_leaves_starts_and_noise_as_they_were():
    """A third child of each robot's seed: the first two, starts and noise, are those of two
    children (SeedSequence children depend on their index only)."""
    streams = RobotStreams([7], 4)
    start, noise = np.random.SeedSequence(7).spawn(2)
    np.testing.assert_array_equal(streams.start_generator(0).uniform(size=5),
                                  np.random.Generator(np.random.PCG64(start)).uniform(size=5))
    rows = streams.noise(np.array([0]))
    np.testing.assert_array_equal(rows[0], np.random.Generator(np.random.PCG64(noise)).standard_normal((BLOCK_ROWS, 4))[0])
    assert streams.episode_generator(0).uniform() != np.random.Generator(np.random.PCG64(start)).uniform()


def test_block_rows_are_the_per_cycle_draws_of_a_second_code_path():
    """Blocks drawn ahead give each robot the row one ``standard_normal(width)`` call per
    cycle would give, for a batch whose robots run out of their blocks at different cycles."""
    width, seeds, rng = 23, [0, 1, 40, 255], np.random.default_rng(1)
    streams = RobotStreams(seeds, width)
    by_hand = [np.random.Generator(np.random.PCG64(np.random.SeedSequence(s).spawn(2)[1])) for s in seeds]
    for _ in range(2 * BLOCK_ROWS + 5):
        robots = np.flatnonzero(rng.random(len(seeds)) < 0.7)
        rows = streams.noise(robots)
        expected = np.array([by_hand[r].standard_normal(width) for r in robots]).reshape(len(robots), width)
        np.testing.assert_array_equal(rows, expected)


def test_a_restored_stream_goes_on_with_the_same_rows_across_its_block_ends():
    """A resumed run restores its streams from their state: the copy must read the blocks it
    draws after the restore, not a stale copy of the block it was saved in."""
    streams = RobotStreams([4, 8], 3)
    for _ in range(BLOCK_ROWS // 2):
        streams.noise(np.array([0, 1]))
    restored = RobotStreams([0, 0], 3)
    restored.load_state_dict(streams.state_dict())
    np.testing.assert_array_equal(restored.seeds, [4, 8])
    for _ in range(2 * BLOCK_ROWS):
        np.testing.assert_array_equal(restored.noise(np.array([0, 1])), streams.noise(np.array([0, 1])))


def test_the_generators_state_round_trips_exactly():
    """Every PCG64 state, a buffered half-word too, comes back as it was, as 64-bit words."""
    streams = RobotStreams([2**40, 0], 5)
    streams.episode_generator(0).integers(0, 2**31, dtype=np.uint32)  # leaves a uint32 buffered
    streams.start_generator(1).random(7)
    state = streams.state_dict()
    assert state["generators"].dtype == np.int64
    assert state["generators"].shape == (2, 4, 6)
    restored = RobotStreams([1, 1], 5)
    restored.load_state_dict(state)
    np.testing.assert_array_equal(restored.state_dict()["generators"], state["generators"])
    for r in range(2):
        for draw in (RobotStreams.start_generator, RobotStreams.episode_generator):
            assert draw(restored, r).bit_generator.state == draw(streams, r).bit_generator.state
    assert streams.episode_generator(0).bit_generator.state["has_uint32"] == 1
    assert restored.episode_generator(0).integers(0, 2**31, dtype=np.uint32) == \
        streams.episode_generator(0).integers(0, 2**31, dtype=np.uint32)


def test_exploration_rows_are_the_robots_fourth_stream_and_round_trip():
    """A robot's exploration rows come from the fourth child of its seed's ``SeedSequence``
    (not from the other streams, nor from its batch), and a saved state goes on with the same
    rows across the end of a block."""
    streams = RobotStreams([11, 12], 3, exploration_width=2)
    first = np.stack([streams.exploration(np.array([0, 1])) for _ in range(BLOCK_ROWS + 3)], 1)
    for r, seed in enumerate((11, 12)):
        own = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed).spawn(4)[3]))
        np.testing.assert_array_equal(first[r], own.standard_normal((2 * BLOCK_ROWS, 2))[: BLOCK_ROWS + 3])
    alone = RobotStreams([12], 3, exploration_width=2)
    np.testing.assert_array_equal(alone.exploration(np.array([0])), first[1, :1])
    restored = RobotStreams([0, 0], 3, exploration_width=2)
    restored.load_state_dict(streams.state_dict())
    for _ in range(BLOCK_ROWS):
        np.testing.assert_array_equal(restored.exploration(np.array([1, 0])), streams.exploration(np.array([1, 0])))
    restored.seed([5, 6])  # a new seeding keeps the width
    assert restored.exploration(np.array([0, 1])).shape == (2, 2)
