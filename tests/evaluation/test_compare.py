"""An evaluation's parts: methods by name with their specs, and the paired comparison of
every learned method against every baseline."""

from types import SimpleNamespace

import pytest
from factories import make_record

from vbc_trl.evaluation.compare import method_specs, paired_comparisons
from vbc_trl.evaluation.statistics import paired_difference


def test_method_specs_name_the_fixed_jacobians_and_the_sweep():
    specs, learned, baselines, sweep = method_specs([], ["c-jm", "a-jm", "const:0.25"], sweep=True)
    assert list(specs)[:3] == ["C-JM", "A-JM", "const:0.25"]
    assert specs["C-JM"] == "c-jm" and learned == [] and baselines == ["C-JM", "A-JM", "const:0.25"]
    assert list(sweep) == [round(0.1 * k, 1) for k in range(11)]
    assert sweep[0.5] == "const:0.5" and specs["const:0.5"] == "const:0.5"
    assert len(specs) == 3 + 11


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
