"""Tuning the baselines on training starts: candidates are paired (the same law scores the
same), a tuned name is exactly the controller scored, the search is reproducible for a seed,
its results are at least as good as the fixed-mix grid's on the same starts and beat the
untuned gains, and the file round-trips (version 1 files still read) with one-line errors for
bad files."""

import json

import numpy as np
import pytest

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.gains import AdaptiveGain
from vbc_trl.control.loop import make_loop
from vbc_trl.control.mix import NAMED_MIXES
from vbc_trl.control.rollout import rollout
from vbc_trl.evaluation import tuning

EPISODES = 4


@pytest.fixture
def small(monkeypatch):
    monkeypatch.setattr(tuning, "GAIN_GRID", 6)
    monkeypatch.setattr(tuning, "CEM_ROUNDS", 2)
    monkeypatch.setattr(tuning, "CEM_POPULATION", 8)
    monkeypatch.setattr(tuning, "CEM_ELITE", 3)


@pytest.fixture
def tuned(small):
    return tuning.tune_baselines(scenario="hard", episodes=EPISODES, seed=1)


def score_by_name(name: str, scenario: str = "hard", episodes: int = EPISODES) -> float:
    """The training-start score of a controller name, through ``controller_from_name`` and a
    rollout of its own: the path the evaluations take, not the tuner's batch."""
    loop = make_loop(scenario, "analytic", tuning.TRAIN_SEED, batch_size=episodes)
    try:
        loop.sim.seed_robots(tuning.TRAIN_SEED + np.arange(episodes))
        records = rollout(loop, controller_from_name(name))
        failed = tuning.FAILURE_CYCLES * loop.config.max_steps
        return float(np.mean([r.cycles if r.success else failed for r in records]))
    finally:
        loop.close()


def test_candidates_are_paired_on_the_training_starts():
    rows = np.array([[0.0, 0.35], [0.3, 1.3], [0.0, 0.35]])
    scores = tuning.score_laws("hard", "analytic", rows, EPISODES, {})
    assert scores[0] == scores[2]
    assert scores[1] < scores[0]


@pytest.mark.parametrize("row", [(0.0, 1.321), (0.5, 2.0), (1.0, 0.05), (0.2752, 1.258),
                                 (0.25, 1.981, 1.223, 22.5), (1.0, 4.0, 4.0, 30.0)])
def test_a_law_name_reads_back_as_the_law(row):
    base = controller_from_name(tuning.law_name(row))
    assert base.x == row[0]
    if len(row) == 2:
        assert base.gain == row[1]
    else:
        assert isinstance(base.gain, AdaptiveGain)
        assert (base.gain.gain_at_zero, base.gain.gain_at_infinity, base.gain.slope_at_zero) == row[1:]


def test_the_fixed_mixes_keep_their_names():
    names = [tuning.law_name((x, 1.0)) for x in NAMED_MIXES.values()]
    assert names == [f"{m}@1" for m in NAMED_MIXES]


def test_search_points_become_laws_rounded_as_their_names():
    points = np.array([[0.123456, np.log(2.345678), np.log(0.5), np.log(33.33333)]])
    assert tuning.laws("adaptive", points).tolist() == [[0.1235, 2.346, 1.173, 33.33]]
    assert tuning.laws("constant", points[:, :2]).tolist() == [[0.1235, 2.346]]


def test_a_tuned_name_is_the_controller_scored(tuned):
    for family in ("constant", "adaptive"):
        best = tuned[f"best_{family}"]
        assert score_by_name(best["name"]) == best["score"]


def test_the_search_is_reproducible_for_a_seed(tuned, small):
    assert tuning.tune_baselines(scenario="hard", episodes=EPISODES, seed=1) == tuned
    other = tuning.tune_baselines(scenario="hard", episodes=EPISODES, seed=2)
    assert other["families"]["adaptive"]["history"] != tuned["families"]["adaptive"]["history"]


def test_it_is_at_least_as_good_as_the_fixed_mix_grid_on_the_same_starts(tuned):
    """The grid's candidates (C-JM, D-JM, A-JM at each of the log grid's gains) are inside the
    search, so neither family may score worse than the grid's best, scored here by name."""
    gains = np.geomspace(0.05, 8.0, tuning.GAIN_GRID)
    grid = min(score_by_name(f"{mix}@{g:.4g}") for mix in NAMED_MIXES for g in gains)
    assert tuned["best_constant"]["score"] <= grid
    assert tuned["best_adaptive"]["score"] <= tuned["best_constant"]["score"]


def test_tuned_gains_beat_the_paper_gain_and_round_trip(tmp_path, tuned):
    paper = score_by_name("c-jm@0.35")
    assert tuned["best_constant"]["score"] < paper
    assert tuned["best_adaptive"]["score"] < paper
    assert set(tuned["fixed_mix_grid"]) == set(NAMED_MIXES)
    path = tmp_path / "tuned.json"
    tuning.write_tuning(tuned, path)
    assert tuning.read_tuning(path) == json.loads(json.dumps(tuned))


def test_a_version_1_file_is_still_read(tmp_path):
    old = {"version": 1, "scenario": "hard", "episodes": 50, "train_seed": tuning.TRAIN_SEED,
           "mixes": {}, "best_constant": {"name": "d-jm@1.321", "score": 32.44},
           "best_adaptive": {"name": "d-jm@adaptive:2.651:1.231:60.31", "score": 31.54}}
    path = tmp_path / "tuned.json"
    path.write_text(json.dumps(old))
    assert tuning.read_tuning(path) == old


@pytest.mark.parametrize("text", ["not json", '{"version": 99}', "[]", '{"version": 2}'])
def test_bad_files_are_refused_naming_them(tmp_path, text):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=str(path)):
        tuning.read_tuning(path)
