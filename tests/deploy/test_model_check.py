"""An export's files are checked before they are used (``vbc_trl.deploy.model_check``, through
``ServoController.load``): a ``controller.json`` whose policy path leaves the folder (absolute,
``../``, a link out) and an ONNX file that is not what the exporter writes (external data,
another operator or domain, a function, other inputs) are refused in one line naming the
file, and nothing outside the folder is read; a hypothesis fuzz of ``controller.json`` finds
no other outcome than a controller or a ``ValueError`` naming the file."""

from __future__ import annotations

import json
import os

import numpy as np
import onnx
import pytest
from hypothesis import given
from hypothesis import strategies as st
from onnx import TensorProto, helper, numpy_helper

from vbc_trl.deploy.controller import ServoController
from vbc_trl.deploy.model_check import EXPORTED_OPS, check_model, inside
from vbc_trl.deploy.spec import ONNX_FILE, SPEC_FILE, ControllerSpec

FIELDS = {"observation": "paper", "action": "mix", "motion": "kinematic",
          "camera": {"width": 320, "height": 240, "fx": 300.0, "fy": 300.0, "cx": 160.0, "cy": 120.0},
          "s_star": [[110.0, 80.0], [210.0, 80.0], [210.0, 160.0], [110.0, 160.0]], "depth_star": 2.0,
          "control_period": 0.1, "gain": 0.35, "gain_min": 0.05, "gain_max": 8.0, "mix": 1.0,
          "w_fluctuation": 0.0, "observation_dim": 4, "action_dim": 1, "twist_dim": 3}


def model(nodes=None, *, opset=("", 17), external=False, inputs=("observation",), functions=()) -> onnx.ModelProto:
    """A policy ``action = tanh(observation @ W + b)`` (4 -> 1), or ``nodes`` instead."""
    weights = numpy_helper.from_array(np.full((4, 1), 0.5, dtype=np.float32), "W")
    if external:
        weights.data_location = TensorProto.EXTERNAL
        weights.ClearField("raw_data")
        entry = weights.external_data.add()
        entry.key, entry.value = "location", "../outside.bin"
    graph = helper.make_graph(
        nodes or [helper.make_node("Gemm", [inputs[0], "W", "b"], ["z"]), helper.make_node("Tanh", ["z"], ["action"])],
        "policy", [helper.make_tensor_value_info(name, TensorProto.FLOAT, ["batch", 4]) for name in inputs],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", 1])],
        initializer=[weights, numpy_helper.from_array(np.zeros(1, dtype=np.float32), "b")])
    made = helper.make_model(graph, opset_imports=[helper.make_opsetid(*opset)], ir_version=9)
    made.functions.extend(functions)
    return made


def export(folder, *, spec=None, onnx_model=None):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / SPEC_FILE).write_text(json.dumps({**FIELDS, **(spec or {})}))
    onnx.save(onnx_model or model(), str(folder / ONNX_FILE))
    return folder


def test_a_clean_export_loads_and_acts(tmp_path):
    controller = ServoController.load(export(tmp_path / "x"))
    action = controller.act(np.ones((1, 4), dtype=np.float32))
    np.testing.assert_allclose(action, np.tanh([[2.0]]), rtol=1e-6)


@pytest.mark.parametrize(("policy", "words"), [
    ("/etc/hostname", "points outside the export folder"),
    ("../elsewhere/policy.onnx", "points outside the export folder"),
    ("sub/../../policy.onnx", "points outside the export folder"),
    ("", "must be the name of a file"),
    (5, "policy=5 is not allowed: must be a string"),
])
def test_a_policy_path_out_of_the_folder_is_refused(tmp_path, policy, words):
    outside = export(tmp_path / "elsewhere")
    assert outside.is_dir()
    folder = export(tmp_path / "x", spec={"policy": policy})
    with pytest.raises(ValueError, match=words) as err:
        ServoController.load(folder)
    assert str(folder / SPEC_FILE) in str(err.value)


def test_a_link_out_of_the_folder_is_refused(tmp_path):
    export(tmp_path / "elsewhere")
    folder = export(tmp_path / "x", spec={"policy": "linked.onnx"})
    os.symlink(tmp_path / "elsewhere" / ONNX_FILE, folder / "linked.onnx")
    with pytest.raises(ValueError, match="points outside the export folder"):
        ServoController.load(folder)
    (folder / SPEC_FILE).rename(tmp_path / "spec.json")
    os.symlink(tmp_path / "spec.json", folder / SPEC_FILE)
    with pytest.raises(ValueError, match="controller.json='controller.json' is not allowed: it points outside"):
        ServoController.load(folder)


@pytest.mark.parametrize(("onnx_model", "words"), [
    (model(external=True), "keeps weights in external data"),
    (model([helper.make_node("Gemm", ["observation", "W", "b"], ["z"]),
            helper.make_node("Shell", ["z"], ["action"], domain="evil.ops")], opset=("evil.ops", 1)),
     "uses operator domains"),
    (model([helper.make_node("Gemm", ["observation", "W", "b"], ["z"]), helper.make_node("Relu", ["z"], ["action"])]),
     "has the operator ai.onnx.Relu"),
    (model(functions=[helper.make_function("local", "F", ["x"], ["y"], [helper.make_node("Tanh", ["x"], ["y"])],
                                           [helper.make_opsetid("", 17)])]), "or functions"),
    (model(inputs=("obs",)), r"has inputs \['obs'\]"),
])
def test_an_onnx_model_the_exporter_does_not_write_is_refused(tmp_path, onnx_model, words):
    folder = export(tmp_path / "x", onnx_model=onnx_model)
    with pytest.raises(ValueError, match=words) as err:
        ServoController.load(folder)
    assert str(folder / ONNX_FILE) in str(err.value)


def test_a_file_that_is_no_model_is_refused(tmp_path):
    folder = export(tmp_path / "x")
    (folder / ONNX_FILE).write_bytes(b"\x08\x07garbage" * 10)
    with pytest.raises(ValueError, match="is not a readable ONNX model"):
        check_model(folder / ONNX_FILE)


def test_what_the_exporter_writes_passes(tmp_path):
    """A policy exported from a real checkpoint uses only ``EXPORTED_OPS``."""
    from factories import policy_checkpoint

    from vbc_trl.rl.policy_export import export_checkpoint

    out = export_checkpoint(policy_checkpoint(tmp_path / "p.ckpt", "dspg"), tmp_path / "exported")
    check_model(out / ONNX_FILE)
    ops = {node.op_type for node in onnx.load(str(out / ONNX_FILE)).graph.node}
    assert ops <= set(EXPORTED_OPS)
    assert inside(out, ONNX_FILE, "policy") == (out / ONNX_FILE).resolve()


@pytest.mark.parametrize("text", ["[" * 100_000 + "]" * 100_000, '{"a": "' + "x" * (2 << 20) + '"}'])
def test_deep_or_huge_json_is_refused(tmp_path, text):
    folder = export(tmp_path / "x")
    (folder / SPEC_FILE).write_text(text)
    with pytest.raises(ValueError, match="is not a readable controller description"):
        ControllerSpec.read(folder)


JSON = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats() | st.text(max_size=12),
                    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                    max_leaves=12)


@given(field=st.sampled_from(sorted({*FIELDS, "policy", "source", "base", "residual_scale", "version"})),
       value=JSON, whole=st.none() | JSON)
def test_fuzzed_controller_json_loads_or_is_refused_naming_the_file(tmp_path_factory, field, value, whole):
    folder = export(tmp_path_factory.mktemp("fuzz") / "x")
    document = whole if whole is not None else {**FIELDS, field: value}
    (folder / SPEC_FILE).write_text(json.dumps(document))
    try:
        ServoController.load(folder)
    except ValueError as err:
        assert str(folder) in str(err)
        assert "\n" not in str(err)
