"""The preference front's report: one row per weight in the order evaluated, the front's
members marked, and its hypervolume beside each ladder family's."""

from vbc_trl.evaluation.preference import markdown, weight_label


def _summary(cycles, fluctuation, success=1.0):
    return {"cycles_mean": cycles, "cycles_ci_low": cycles - 1, "cycles_ci_high": cycles + 1, "success_rate": success,
            "target_losses": 0 if success == 1.0 else 1, "fluctuation_mean": fluctuation}


def test_markdown_marks_the_front_and_lists_every_hypervolume():
    result = {"scenario": "hard", "checkpoint": "c.ckpt", "episodes": 50, "seed": 0,
              "summaries": {weight_label(0.0): _summary(30.0, 3.0), weight_label(2.5): _summary(33.0, 2.0),
                            weight_label(10.0): _summary(35.0, 2.5, success=0.98)},
              "front": ["w=0", "w=2.5"], "reference": [255.8, 44.43], "hypervolume": 9600.44,
              "families": {"constant gain (d-jm)": 9571.1, "adaptive gain (d-jm)": 9590.5}}
    text = markdown(result, "python recipes/preference_front.py c.ckpt")
    rows = [line for line in text.splitlines() if line.startswith("| w=")]
    assert [r.split("|")[1].strip() for r in rows] == ["w=0", "w=2.5", "w=10"]
    assert [r.rstrip(" |").endswith("yes") for r in rows] == [True, True, False]
    assert "| 0.98 | 1 |" in rows[2]
    assert "| this policy, every weight | 9600.4 |" in text
    assert "| adaptive gain (d-jm) (ladder) | 9590.5 |" in text and "(255.8, 44.43)" in text
