"""The comparison's report: its Markdown cells from a result by hand, and the result set
written whole (no temporary file left)."""

import json
import math

from vbc_trl.evaluation.report import SMALL_SAMPLE_NOTE
from vbc_trl.evaluation.sweeps_report import markdown, write_comparison

REF = "tuned d-jm@adaptive:2:1:60"


def _summary(method, cycles, low, high, success=1.0, losses=0, fluctuation=3.0, episodes=50):
    return {"method": method, "episodes": episodes, "cycles_mean": cycles, "cycles_ci_low": low,
            "cycles_ci_high": high, "success_rate": success, "target_losses": losses,
            "fluctuation_mean": fluctuation, "ci_small_sample": episodes < 10}


def _interval(v, low, high):
    return {"iqm": v, "ci_low": low, "ci_high": high}


def _difference(mean, low, high, pairs=50):
    return {"mean": mean, "ci_low": low, "ci_high": high, "prob_improvement": 0.5, "pairs": pairs,
            "ci_small_sample": pairs < 10}


RESULT = {
    "scenario": "hard", "episodes": 50, "seed": 0, "train_seed": 1_000_000, "reference": REF,
    "learners": {"PPO": {
        "seeds": [0, 1, 2], "frames": [1000, 1000, 1300], "best_seed": 2,
        "aggregate": {"cycles_mean": _interval(29.04, 28.5, 30.25), "success_rate": _interval(1.0, 1.0, 1.0),
                      "target_losses": _interval(0.0, 0.0, 0.0), "fluctuation_mean": _interval(2.5, 2.4, 2.6)},
        "best_summary": _summary("PPO seed 2", 28.7, 27.9, 29.5),
        "vs_tuned_adaptive": _difference(-1.62, -2.5, -0.71), "vs_oracle": _difference(2.9, 1.0, 4.0, pairs=9)}},
    "baselines": {REF: _summary(REF, 30.3, 28.9, 31.7)},
    "oracle": {"episodes": 10, "method": "oracle (bound)", "summary": _summary("oracle (bound)", 25.8, 23.4, 29.0,
                                                                                episodes=10),
               "reference_vs_oracle": _difference(3.7, 2.0, 5.4)},
    "floor": {**_summary("floor", 15.7, 14.8, 16.7), "fluctuation_mean": math.nan},
    "runs": [{"name": "PPO seed 0", "learner": "ppo", "seed": 0, "frames": 1000, "training_score": 31.25,
              "training_success_rate": 0.98,
              "checkpoint": "runs/a/epoch_000010.ckpt", "summary": _summary("PPO seed 0", 29.0, 28, 30)}],
    "curves": {"PPO": {"seeds": 3, "frames": {"x": [0, 1000], "mean": [60, 30], "low": [55, 28], "high": [65, 33]}}},
}


def test_markdown_cells():
    text = markdown(RESULT, "python recipes/compare_learners.py runs --tune-baselines t.json")
    assert "# Learners on `hard`" in text and "    python recipes/compare_learners.py runs" in text
    # three seeds and nine pairs: flagged; 50 pairs: not
    assert ("| PPO | 3 | 1,100 | 29.0 [28.5, 30.2]† | 1.00 [1.00, 1.00]† | 0 [0, 0]† | 2.500 [2.400, 2.600]† | 2 "
            "| 28.7 | -1.6 [-2.5, -0.7] | +2.9 [+1.0, +4.0]† |") in text
    assert text.count(SMALL_SAMPLE_NOTE) == 1  # under the learners' table only
    assert f"| {REF} | 50 | 30.3 | [28.9, 31.7] | 1.00 | 0 | 3.000 |" in text
    assert "| oracle (bound): first 10 episodes | 10 | 25.8 |" in text and "| floor | 50 | 15.7 |" in text
    assert "| floor | 50 | 15.7 | [14.8, 16.7] | 1.00 | 0 | - |" in text
    assert f"{REF} against the oracle on its episodes: +3.7 [+2.0, +5.4] cycles." in text
    assert "| PPO seed 0 | 1,000 | 31.2 | 0.98 | 29.0 | 1.00 | 0 | 3.000 | `runs/a/epoch_000010.ckpt` |" in text


def test_write_comparison_writes_the_whole_set(tmp_path):
    written = write_comparison(RESULT, "cmd", tmp_path / "out")
    names = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert names == ["curves.png", "curves.svg", "results.json", "results.md"]
    assert sorted(p.name for p in written) == names
    assert json.loads((tmp_path / "out" / "results.json").read_text())["command"] == "cmd"
