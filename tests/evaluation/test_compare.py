"""An evaluation's parts: methods by name with their specs, and the paired comparison of
every learned method against every baseline."""

from types import SimpleNamespace

import pytest
from factories import make_record

from vbc_trl.evaluation.compare import method_specs, paired_comparisons
from vbc_trl.evaluation.statistics import frontier, paired_difference


def test_method_specs_name_the_fixed_jacobians_and_the_sweep():
    specs, learned, baselines, sweep = method_specs([], ["c-jm", "a-jm", "const:0.25"], sweep=True)
    assert list(specs)[:3] == ["C-JM", "A-JM", "const:0.25"]
    assert specs["C-JM"] == "c-jm" and learned == [] and baselines == ["C-JM", "A-JM", "const:0.25"]
    assert list(sweep) == ["constant x", "constant gain (c-jm)", "adaptive gain (c-jm)"]
    assert list(sweep["constant x"].values()) == [f"const:{round(0.1 * k, 1):g}" for k in range(11)]
    assert sweep["constant x"]["x=0.5"] == "const:0.5" and specs["const:0.5"] == "const:0.5"
    assert sweep["constant gain (c-jm)"]["0.35"] == "c-jm@0.35"
    assert len(specs) == 3 + sum(len(m) for m in sweep.values())
    tuned = {"best_constant": {"name": "a-jm@2"}, "best_adaptive": {"name": "d-jm@adaptive:3:1:20"}}
    specs, _, baselines, sweep = method_specs([], [], sweep=True, tuning=tuned)
    assert baselines == ["tuned a-jm@2", "tuned d-jm@adaptive:3:1:20"]
    assert "constant gain (a-jm)" in sweep and "adaptive gain (d-jm)" in sweep


def test_frontier_fronts_and_hypervolume():
    """Two families over the same reference point: the dominated point is off the front, a
    member that lost the target is left out, and the area is the staircase's."""
    def summary(cycles, fluct, success=1.0):
        return {"cycles_mean": cycles, "fluctuation_mean": fluct, "success_rate": success}

    summaries = {"a": summary(10, 2.0), "b": summary(20, 1.0), "c": summary(25, 1.5),
                 "d": summary(5, 0.5, success=0.9)}
    out = frontier(summaries, {"F": {"a": "a", "b": "b", "c": "c"}, "G": {"d": "d"}})
    ref = out["reference"]
    assert ref == pytest.approx([27.5, 2.2])
    assert out["families"]["F"]["front"] == ["a", "b"] and out["families"]["G"]["excluded"] == ["d"]
    area = (20 - 10) * (2.2 - 2.0) + (27.5 - 20) * (2.2 - 1.0)
    assert out["families"]["F"]["hypervolume"] == pytest.approx(area)
    assert out["families"]["G"]["hypervolume"] == 0.0


@pytest.mark.parametrize(("checkpoints", "names", "message"), [
    ([], ["x-jm"], "unknown policy name"),
    (["/no/such.ckpt"], [], "does not exist"),
])
def test_method_specs_refuse_bad_names_and_checkpoints(checkpoints, names, message):
    with pytest.raises(ValueError, match=message):
        method_specs(checkpoints, names, sweep=False)


def test_paired_comparisons_pair_episodes_by_index():
    def result(cycles, success=True):
        return SimpleNamespace(records=[make_record(c, success=success) for c in cycles])

    results = {"L": result([3, 4, 6]), "B1": result([4, 4, 8]), "B2": result([3, 5, 6])}
    rows = paired_comparisons(results, ["L"], ["B1", "B2"], seed=0)
    assert [(r["method"], r["baseline"]) for r in rows] == [("L", "B1"), ("L", "B2")]
    assert rows[0]["mean"] == pytest.approx(-1.0)
    assert rows[0] == {"method": "L", "baseline": "B1", **paired_difference([3, 4, 6], [4, 4, 8], seed=0)}
