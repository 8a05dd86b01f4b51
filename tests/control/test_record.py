"""Episode records: their shape contract, and the recorder that cuts each robot's episode at
its first done, written out by hand for a tiny batch."""

import numpy as np
import pytest
from factories import make_record

from vbc_trl.control.record import EpisodeRecorder


def _frame(t, done_at):
    B = len(done_at)
    done = np.array([t >= d for d in done_at])
    return {
        "s": np.full((B, 1, 2), float(t)), "found": np.ones((B, 1), bool),
        "pose": np.full((B, 3), float(t)), "twist": np.full((B, 3), 0.1 * t),
        "mix": np.full((B, 1), 0.5), "gain": np.full(B, 0.2 + t), "reward": np.full(B, -float(t)),
        "error_px": np.full((B, 1), 10.0 - t), "success": done, "lost": np.zeros(B, bool),
        "truncated": np.zeros(B, bool),
    }, done


def _recorder(B):
    first = {"s": np.zeros((B, 1, 2)), "found": np.ones((B, 1), bool), "pose": np.zeros((B, 3)),
             "error_px": np.full(B, 10.0)}
    return EpisodeRecorder("M", first, goal_pose=np.ones(3), s_star=np.zeros((1, 2)), dt=0.1,
                           image_size=(64, 48))


def test_each_record_ends_at_its_robots_first_done():
    done_at = [2, 4]
    recorder = _recorder(2)
    for t in range(1, 6):  # robot 0 keeps stepping after its end
        recorder.add(*_frame(t, done_at))
        if t == 4:
            assert recorder.all_done
    first, second = recorder.records()
    assert (first.cycles, second.cycles) == (2, 4)
    np.testing.assert_array_equal(first.pose[:, 0], [0, 1, 2])
    np.testing.assert_array_equal(second.error_px, [10, 9, 8, 7, 6])
    np.testing.assert_array_equal(second.reward, [-1, -2, -3, -4])
    np.testing.assert_array_equal(second.gain, [1.2, 2.2, 3.2, 4.2])
    assert first.success and not first.lost and first.method == "M"


def test_unfinished_episodes_end_where_the_recording_stopped():
    recorder = _recorder(1)
    for t in range(1, 4):
        recorder.add(*_frame(t, [10]))
    (record,) = recorder.records()
    assert record.cycles == 3 and not (record.success or record.lost or record.truncated)


def test_images_go_to_the_first_robots():
    recorder = _recorder(2)
    recorder.add(*_frame(1, [1, 1]))
    records = recorder.records([[b"a", b"b", b"c"]])
    assert records[0].images == [b"a", b"b"] and records[1].images is None


def test_record_rejects_wrong_shapes():
    with pytest.raises(ValueError, match="twist"):
        make_record(3, twist=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="no cycle recorded"):
        _recorder(1).records()
