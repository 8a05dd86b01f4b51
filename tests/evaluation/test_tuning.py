"""Tuning the baselines on training starts: candidates are paired (the same law scores the
same), the tuned gains beat the untuned ones on the training starts, and the file round-trips
with one-line errors for bad files."""

import json

import numpy as np
import pytest

from vbc_trl.control.gains import ConstantGain
from vbc_trl.evaluation import tuning


@pytest.fixture
def small(monkeypatch):
    monkeypatch.setattr(tuning, "GAIN_GRID", 6)
    monkeypatch.setattr(tuning, "CEM_ROUNDS", 2)
    monkeypatch.setattr(tuning, "CEM_POPULATION", 8)
    monkeypatch.setattr(tuning, "CEM_ELITE", 3)


def test_candidates_are_paired_on_the_training_starts():
    gains = np.array([0.35, 1.3, 0.35])
    scores = tuning.score_candidates("hard", "analytic", 0.0, ConstantGain(np.repeat(gains, 4)), 3, 4, {})
    assert scores[0] == scores[2] and scores[1] < scores[0]


def test_tuned_gains_beat_the_paper_gain_and_round_trip(tmp_path, small):
    result = tuning.tune_baselines(scenario="hard", episodes=4, seed=1)
    paper = tuning.score_candidates("hard", "analytic", 1.0, ConstantGain(np.full(4, 0.35)), 1, 4, {})[0]
    assert result["best_constant"]["score"] < paper and result["best_adaptive"]["score"] < paper
    assert set(result["mixes"]) == {"c-jm", "d-jm", "a-jm"}
    path = tmp_path / "tuned.json"
    tuning.write_tuning(result, path)
    assert tuning.read_tuning(path) == json.loads(json.dumps(result))


@pytest.mark.parametrize("text", ["not json", '{"version": 99}', "[]"])
def test_bad_files_are_refused_naming_them(tmp_path, text):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=str(path)):
        tuning.read_tuning(path)
