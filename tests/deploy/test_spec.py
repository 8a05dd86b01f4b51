"""controller.json (vbc_trl.deploy.spec): written and read back field for field; a missing
file, bad JSON, unknown fields, bad values and another version are refused naming the file."""

import json

import pytest

from vbc_trl.deploy.spec import SPEC_FILE, ControllerSpec

FIELDS = {"observation": "full", "action": "mix_gain", "motion": "free_camera",
          "camera": {"width": 320, "height": 240, "fx": 300.0, "fy": 300.0, "cx": 160.0, "cy": 119.5},
          "s_star": [[1.5, 2.25], [3.0, 4.0]], "depth_star": [0.5, 0.625], "control_period": 0.04,
          "gain": 0.5, "gain_min": 0.1, "gain_max": 4.0, "mix": 0.5, "w_fluctuation": 2.0,
          "observation_dim": 13, "action_dim": 2, "twist_dim": 6,
          "source": {"checkpoint": "/x/epoch_000003.ckpt", "epoch": 3}}


def test_round_trip(tmp_path):
    spec = ControllerSpec(**FIELDS)
    assert spec.write(tmp_path) == tmp_path / SPEC_FILE
    assert ControllerSpec.read(tmp_path) == spec
    assert json.loads((tmp_path / SPEC_FILE).read_text())["version"] == 1


@pytest.mark.parametrize(("text", "message"), [
    (None, "is not a readable controller description"),
    ("{not json", "is not a readable controller description"),
    (json.dumps({**FIELDS, "extra": 1}), r"has unknown fields \['extra'\]"),
    (json.dumps({k: v for k, v in FIELDS.items() if k != "gain"}), "missing 1 required"),
    (json.dumps({**FIELDS, "action": "twist"}), "action='twist' is not allowed: choose one of mix, gain, mix_gain"),
    (json.dumps({**FIELDS, "version": 2}), "version=2 is not allowed: this vbc-trl reads version 1"),
])
def test_bad_files_are_refused_naming_the_file(tmp_path, text, message):
    if text is not None:
        (tmp_path / SPEC_FILE).write_text(text)
    with pytest.raises(ValueError, match=message) as err:
        ControllerSpec.read(tmp_path)
    assert str(tmp_path / SPEC_FILE) in str(err.value)
