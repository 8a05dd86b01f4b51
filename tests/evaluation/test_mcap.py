"""The exported MCAP decodes with ``mcap`` + ``mcap-protobuf-support`` (JSON for the scalar
topics) into the topics, counts and simulated timestamps the record implies; its calibration,
frames and scene put the markers where the simulator saw them."""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from factories import make_record
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.loop import make_loop
from vbc_trl.control.rollout import rollout
from vbc_trl.evaluation.mcap import export_rollout
from vbc_trl.sim import robot
from vbc_trl.sim.scenarios import load_scenario
from vbc_trl.sim.se3 import homogeneous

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
    path = export_rollout(record, tmp_path / "rollout.mcap", scenario="paper")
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
        "/camera/calibration": T + 1,
        "/tf": 2 * (T + 1),
        "/scene": T + 1,
        "/servo/error": T + 1,
        "/servo/twist": T,
        "/policy/mix": T,
        "/servo/gain": T,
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
    assert camera[0].parent_frame_id == "base_link" and camera[0].translation.z == robot.camera_height()
    error = by_topic["/servo/error"][-1]
    assert error["error_px"] == record.error_px[-1]
    assert error["e"][1] == {"u": None, "v": None}
    assert by_topic["/servo/twist"][0] == dict(
        zip(("vx", "vy", "wz"), record.twist[0], strict=True)
    )
    assert [m["x"] for m in by_topic["/policy/mix"]] == pytest.approx(record.mix)
    assert [m["gain"] for m in by_topic["/servo/gain"]] == pytest.approx(record.gain)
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


def _by_topic(path):
    by_topic = defaultdict(list)
    for topic, _, _, _, decoded in read_mcap(path)[0]:
        by_topic[topic].append(decoded)
    return by_topic


def test_calibration_is_the_simulated_cameras(exported):
    record, path, _ = exported
    calibrations = _by_topic(path)["/camera/calibration"]
    width, height = record.image_size
    fy = (height / 2) / np.tan(np.radians(45.0) / 2)  # the paper scenario's 45 deg vertical field of view
    for c in calibrations:
        assert (c.frame_id, c.width, c.height) == ("camera", width, height)
        np.testing.assert_allclose(c.K, [fy, 0, width / 2, 0, fy, height / 2 - 1, 0, 0, 1], rtol=1e-6)
        np.testing.assert_allclose(np.reshape(c.P, (3, 4))[:, :3], np.reshape(c.K, (3, 3)))
        assert list(c.D) == [0.0] * 5


def test_scene_holds_the_scenarios_markers_and_the_camera_path(exported):
    record, path, _ = exported
    scenes = _by_topic(path)["/scene"]
    target = load_scenario("paper").target
    entities = {e.id: e for e in scenes[-1].entities}
    discs = entities["markers"].cylinders
    np.testing.assert_allclose([(d.pose.position.x, d.pose.position.y) for d in discs], target.markers_xy)
    assert {d.pose.position.z for d in discs} == {target.ceiling_height}
    assert [(d.color.r, d.color.g, d.color.b) for d in discs] == [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0)]
    assert {d.size.x for d in discs} == {2 * target.marker_radius}
    for k, scene in enumerate(scenes):  # the path so far, at the camera's height
        line = {e.id: e for e in scene.entities}["camera_path"].lines[0]
        np.testing.assert_allclose([(p.x, p.y) for p in line.points], record.pose[: k + 1, :2])
        assert {p.z for p in line.points} == {robot.camera_height()}
    goal = entities["camera_goal"].spheres[0].pose.position
    assert (goal.x, goal.y) == pytest.approx(tuple(record.goal_pose[:2]))


def _world_to_camera(transforms):
    """The 4x4 pose of ``camera`` in ``world`` composed from decoded ``FrameTransform``s."""
    parent = {tf.child_frame_id: tf for tf in transforms}
    frame, M = "camera", np.eye(4)
    while frame in parent:
        tf = parent[frame]
        q = tf.rotation
        angle = 2 * np.arctan2(np.linalg.norm([q.x, q.y, q.z]), q.w)
        axis = np.array([q.x, q.y, q.z]) / max(np.linalg.norm([q.x, q.y, q.z]), 1e-300)
        step = homogeneous(np.concatenate([[tf.translation.x, tf.translation.y, tf.translation.z], angle * axis]))
        M, frame = step @ M, tf.parent_frame_id
    assert frame == "world"
    return M


@pytest.mark.parametrize("scenario", ["paper", "visp_tutorial"])
def test_markers_project_through_the_frames_and_the_calibration_onto_the_features(tmp_path, scenario):
    """What Foxglove's panels compute: the scene's markers, moved into the camera frame by
    ``/tf`` and projected with the calibration's K, land on the features the simulator
    measured (analytic features, no noise or latency), cycle by cycle."""
    loop = make_loop(scenario, "analytic", 0, dynamics="off")
    record = rollout(loop, controller_from_name("c-jm"), method="C-JM", max_cycles=5)[0]
    by_topic = _by_topic(export_rollout(record, tmp_path / "r.mcap", scenario=scenario))
    per_cycle = len(by_topic["/tf"]) // (record.cycles + 1)
    for k in range(record.cycles + 1):
        M = _world_to_camera(by_topic["/tf"][k * per_cycle: (k + 1) * per_cycle])
        markers = by_topic["/scene"][k].entities[0].cylinders
        world = np.array([[d.pose.position.x, d.pose.position.y, d.pose.position.z, 1.0] for d in markers])
        camera = (np.linalg.inv(M) @ world.T).T[:, :3]
        K = np.reshape(by_topic["/camera/calibration"][k].K, (3, 3))
        pixels = (K @ camera.T).T
        np.testing.assert_allclose(pixels[:, :2] / pixels[:, 2:], record.s[k], atol=1e-6)


def test_a_free_cameras_twist_has_six_components(tmp_path):
    loop = make_loop("visp_tutorial", "analytic", 0, dynamics="off")
    record = rollout(loop, controller_from_name("c-jm"), max_cycles=2)[0]
    twists = _by_topic(export_rollout(record, tmp_path / "r.mcap", scenario="visp_tutorial"))["/servo/twist"]
    np.testing.assert_allclose([list(t.values()) for t in twists], record.twist)
    assert list(twists[0]) == ["vx", "vy", "vz", "wx", "wy", "wz"]


LAYOUT = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "vbc-trl-layout.json"


def _panels(node):
    """The panel ids of a layout's mosaic tree."""
    if isinstance(node, str):
        return [node]
    return _panels(node["first"]) + _panels(node["second"])


def _resolve(message, path):
    """The value of a Foxglove message path's field part (``e[1].u``) in a decoded JSON
    message; ``KeyError`` or ``IndexError`` if it names nothing."""
    value = message
    for name, index in re.findall(r"(\w+)(?:\[(\d+)\])?", path):
        value = value[name]
        if index:
            value = value[int(index)]
    return value


@pytest.fixture(scope="module")
def rollouts(tmp_path_factory):
    """The decoded messages of a planar and of a free-camera rollout."""
    out = tmp_path_factory.mktemp("rollouts")
    decoded = {}
    for scenario in ("paper", "visp_tutorial"):
        record = rollout(make_loop(scenario, "analytic", 0), controller_from_name("a-jm"), max_cycles=3)[0]
        decoded[scenario] = _by_topic(export_rollout(record, out / f"{scenario}.mcap", scenario=scenario))
    return decoded


def test_the_shipped_layout_shows_what_the_writer_writes(rollouts):
    layout = json.loads(LAYOUT.read_text())
    config = layout["configById"]
    assert sorted(_panels(layout["layout"])) == sorted(config)
    kinds = [panel.split("!")[0] for panel in config]
    assert kinds.count("Image") == 1 and kinds.count("3D") == 1 and kinds.count("Plot") >= 4
    written = set(rollouts["paper"]) | set(rollouts["visp_tutorial"])
    image = next(c for p, c in config.items() if p.startswith("Image!"))["imageMode"]
    assert (image["imageTopic"], image["calibrationTopic"]) == ("/camera/image", "/camera/calibration")
    assert set(image["annotations"]) == {"/camera/annotations"}
    three_d = next(c for p, c in config.items() if p.startswith("3D!"))
    assert {"/scene", "/camera/calibration"} <= set(three_d["topics"]) <= written
    plotted = set()
    for panel, c in config.items():
        if not panel.startswith("Plot!"):
            continue
        for entry in c["paths"]:
            topic, _, field = entry["value"].partition(".")
            plotted.add(topic)
            # the field exists in the messages of a planar or of a free-camera rollout
            values = []
            for by_topic in rollouts.values():
                for message in by_topic[topic]:
                    try:
                        values.append(_resolve(message, field))
                    except (KeyError, IndexError):
                        pass
            assert values, entry["value"]
    assert {"/servo/error", "/servo/twist", "/policy/mix", "/servo/gain"} <= plotted
