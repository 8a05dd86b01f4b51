"""The exported MCAP decodes with ``mcap`` + ``mcap-protobuf-support`` (JSON for the scalar
topics) into the topics, counts and simulated timestamps the record implies."""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import pytest
from factories import make_record
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from vbc_trl.evaluation.mcap import export_rollout

T = 4
DT_NS = 100_000_000
JPEG_MAGIC = b"\xff\xd8\xff"


def read_mcap(path):
    """Every message in file order as ``(topic, schema encoding, log_time, publish_time,
    decoded)`` and the file's metadata records by name."""
    messages = []
    protobuf = DecoderFactory()
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                decoded = json.loads(message.data)
            else:
                decoded = protobuf.decoder_for(channel.message_encoding, schema)(message.data)
            messages.append(
                (channel.topic, schema.encoding, message.log_time, message.publish_time, decoded)
            )
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    return messages, metadata


@pytest.fixture
def exported(tmp_path):
    found = np.ones((T + 1, 2), dtype=bool)
    found[3:, 1] = False
    record = make_record(T, found=found, success=False, lost=True)
    path = export_rollout(record, tmp_path / "rollout.mcap", camera_height=0.2)
    return record, path, tmp_path


def test_file_is_final_and_no_temporary_remains(exported):
    _, path, directory = exported
    assert path == directory / "rollout.mcap"
    assert [p.name for p in directory.iterdir()] == ["rollout.mcap"]


def test_topics_encodings_and_counts(exported):
    messages, metadata = read_mcap(exported[1])
    by_topic = defaultdict(list)
    for topic, encoding, *_ in messages:
        by_topic[topic].append(encoding)
    assert {topic: len(v) for topic, v in by_topic.items()} == {
        "/camera/image": T + 1,
        "/camera/annotations": T + 1,
        "/tf": 2 * (T + 1),
        "/servo/error": T + 1,
        "/servo/twist": T,
        "/policy/mix": T,
        "/rl/reward": T,
    }
    assert set(by_topic["/camera/image"]) == {"protobuf"}
    assert set(by_topic["/servo/twist"]) == {"jsonschema"}
    assert metadata["episode"]["lost"] == "True"
    assert metadata["episode"]["cycles"] == str(T)


def test_timestamps_are_simulated_time_and_monotonic(exported):
    messages, _ = read_mcap(exported[1])
    log_times = [log_time for _, _, log_time, _, _ in messages]
    assert log_times == sorted(log_times)
    assert all(log_time == publish_time for _, _, log_time, publish_time, _ in messages)
    images = [
        (log_time, msg) for topic, _, log_time, _, msg in messages if topic == "/camera/image"
    ]
    assert [log_time for log_time, _ in images] == [k * DT_NS for k in range(T + 1)]
    for log_time, image in images:
        assert image.timestamp.ToNanoseconds() == log_time
        assert image.frame_id == "camera" and image.format == "jpeg"
        assert image.data.startswith(JPEG_MAGIC)  # the synthetic frame: the record has no images


def test_message_contents(exported):
    record, path, _ = exported
    messages, _ = read_mcap(path)
    by_topic = defaultdict(list)
    for topic, _, _, _, decoded in messages:
        by_topic[topic].append(decoded)
    first, last = by_topic["/camera/annotations"][0], by_topic["/camera/annotations"][-1]
    assert len(first.circles) == 2 and len(last.circles) == 1  # marker 1 lost from cycle 3
    desired, *trails = last.points
    # Foxglove's origin is the corner of pixel (0, 0), the record's its centre
    assert [(p.x, p.y) for p in desired.points] == [tuple(p + 0.5) for p in record.s_star]
    assert [len(trail.points) for trail in trails] == [T + 1, 3]
    world_to_base = [tf for tf in by_topic["/tf"] if tf.child_frame_id == "base_link"]
    assert world_to_base[-1].translation.x == pytest.approx(record.pose[-1, 0])
    assert world_to_base[-1].rotation.z == pytest.approx(np.sin(record.pose[-1, 2] / 2))
    camera = [tf for tf in by_topic["/tf"] if tf.child_frame_id == "camera"]
    assert camera[0].parent_frame_id == "base_link" and camera[0].translation.z == 0.2
    error = by_topic["/servo/error"][-1]
    assert error["error_px"] == record.error_px[-1]
    assert error["e"][1] == {"u": None, "v": None}
    assert by_topic["/servo/twist"][0] == dict(
        zip(("vx", "vy", "wz"), record.twist[0], strict=True)
    )
    assert [m["x"] for m in by_topic["/policy/mix"]] == pytest.approx(record.mix)
    assert [m["reward"] for m in by_topic["/rl/reward"]] == pytest.approx(record.reward)


def test_recorded_images_are_passed_through(tmp_path):
    images = [JPEG_MAGIC + bytes([k]) for k in range(T + 1)]
    path = export_rollout(make_record(T, images=images), tmp_path / "rollout.mcap")
    messages, _ = read_mcap(path)
    assert [msg.data for topic, *_, msg in messages if topic == "/camera/image"] == images


def test_failed_export_keeps_the_previous_file_and_no_temporary(tmp_path):
    path = export_rollout(make_record(T), tmp_path / "rollout.mcap")
    before = path.read_bytes()
    broken = make_record(T, images=["not bytes"] * (T + 1))
    with pytest.raises(TypeError):
        export_rollout(broken, path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["rollout.mcap"]
