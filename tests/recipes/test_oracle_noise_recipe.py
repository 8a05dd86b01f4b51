"""recipes/oracle_noise.py on the committed ladders: the oracle's schedules replayed with their
own noise give the searched cycles, and the baseline's episodes there are the ladder's own
(the evaluate recipe's records, a second path); under other noise every episode is the one a
lone robot of that seed runs; the noise-blind schedules are searched and replayed on request;
bad input is one line and exit 2."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest
from recipe_runs import ROOT, load_recipe, run_recipe_main

from vbc_trl.control.controllers import controller_from_name
from vbc_trl.control.loop import make_loop
from vbc_trl.control.rollout import rollout
from vbc_trl.evaluation.oracle_noise import OTHER_NOISE_SEED, replay_with_other_noise

run_main = functools.partial(run_recipe_main, load_recipe("oracle_noise"))  # (code, stdout, stderr)

LADDERS = {name: ROOT / "docs" / "results" / "ladder" / name / "results.json" for name in ("hard", "visp_random")}


@pytest.mark.parametrize("scenario", sorted(LADDERS))
def test_own_noise_is_the_ladders_and_other_noise_is_a_lone_robots(scenario):
    ladder = json.loads(LADDERS[scenario].read_text())
    oracle = ladder["oracle"]
    baseline = oracle["baseline"].removeprefix("tuned ")
    result = replay_with_other_noise(oracle, scenario=scenario, baseline=baseline, draws=2,
                                     overrides={"dynamics": ladder["config"]["dynamics"]})
    n = len(oracle["per_episode"])
    np.testing.assert_array_equal(result["oracle_own"], [row["cycles"] for row in oracle["per_episode"]])
    recorded = {row["episode"]: row["cycles"] for row in ladder["episodes"] if row["method"] == oracle["baseline"]}
    np.testing.assert_array_equal(result["baseline_own"], [recorded[e] for e in result["episodes"]])
    assert result["oracle_other"].shape == result["baseline_other"].shape == (2, n)
    assert result["seeds"][1][0] == OTHER_NOISE_SEED + n
    # the other draws: episode 3 of draw 1 is a batch-1 loop seeded with its seed, from its start
    loop = make_loop(scenario, "analytic", result["seeds"][1][3], dynamics=ladder["config"]["dynamics"])
    try:
        record = rollout(loop, controller_from_name(baseline), starts=np.array([oracle["per_episode"][3]["start_pose"]]))[0]
    finally:
        loop.close()
    assert record.success and record.cycles == result["baseline_other"][1, 3]
    assert not np.array_equal(result["oracle_other"][0], result["oracle_own"])  # the noise moved the schedules' ends


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_the_recipe_prints_every_row(capsys):
    code, out, err = run_main(["--ladder", str(LADDERS["hard"]), "--draws", "1", "--blind-draws", "1"], capsys)
    assert code == 0, err
    assert "noise-blind schedules (1 draws)" in out
    assert "| the oracle's own (searched on) | 25.8 | " in out and "| other draws |" in out


@pytest.mark.parametrize("argv,message", [
    (["--ladder", "missing.json"], "--ladder missing.json: unreadable"),
    (["--ladder", str(ROOT / "pyproject.toml")], "unreadable"),
    (["--ladder", str(ROOT / "docs" / "learners" / "hard" / "results.json")], "not a ladder's results.json with an oracle"),
    (["--ladder", str(LADDERS["hard"]), "--draws", "0"], "'0' is not allowed: must be an integer >= 1"),
    (["--ladder", str(LADDERS["hard"]), "--blind-draws", "-1"], "'-1' is not allowed: must be an integer >= 0"),
])
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys):
    code, out, err = run_main(argv, capsys)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
