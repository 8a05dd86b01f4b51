"""recipes/preference_front.py on a real (tiny) preference-conditioned PPO run: the weight
reaches the policy (two weights, two behaviours), the hypervolume is the area its converged
points dominate up to the ladder's reference (computed here by inclusion-exclusion), the
ladder's families are carried over, and bad input is one line and exit 2."""

from __future__ import annotations

import functools
import json
import subprocess
import sys

import pytest
from recipe_runs import ROOT, TIMEOUT_S, load_recipe, run_recipe_main

pytestmark = pytest.mark.long  # a training run to set up: run by hand with -m long

run_main = functools.partial(run_recipe_main, load_recipe("preference_front"))  # (code, stdout, stderr)

LADDER = ROOT / "docs" / "results" / "ladder" / "hard" / "results.json"
TINY = ["collector.total_frames=128", "collector.num_workers=1", "env.batch_size=4", "collector.steps_per_batch=8",
        "logger.backend=", "env.max_steps=60", "loss.mini_batch_size=16", "env.observation=preference",
        "loss.w_fluctuation_max=5.0"]


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    root = tmp_path_factory.mktemp("preference_run")
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "ppo.py"), *TINY, f"checkpoint.dir={root}"],
                          cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return next(root.rglob("checkpoints/epoch_*.ckpt"))


@pytest.fixture(scope="module")
def ladder(tmp_path_factory):
    """The hard ladder's results, on its first 4 starts."""
    data = json.loads(LADDER.read_text())
    data["config"]["episodes"] = 4
    path = tmp_path_factory.mktemp("ladder") / "results.json"
    path.write_text(json.dumps(data))
    return path



def dominated_area(points, reference) -> float:
    """The union of the rectangles from each point to ``reference``, by inclusion-exclusion
    (points at or beyond the reference dominate nothing)."""
    boxes = [(p[0], p[1]) for p in points if p[0] < reference[0] and p[1] < reference[1]]

    def area(x, y):
        return (reference[0] - x) * (reference[1] - y)

    total = sum(area(x, y) for x, y in boxes)
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            total -= area(max(boxes[i][0], boxes[j][0]), max(boxes[i][1], boxes[j][1]))
    return total


def test_front_over_weights(checkpoint, ladder, tmp_path, capsys):
    out = tmp_path / "front"
    code, stdout, err = run_main([checkpoint, "--ladder", ladder, "--weights", "0,4", "--out", out], capsys)
    assert code == 0, err
    result = json.loads((out / "results.json").read_text())
    assert result["weights"] == [0.0, 4.0] and list(result["summaries"]) == ["w=0", "w=4"]
    a, b = result["summaries"].values()
    assert a["episodes"] == b["episodes"] == 4
    assert (a["cycles_mean"], a["fluctuation_mean"]) != (b["cycles_mean"], b["fluctuation_mean"])
    converged = [(s["cycles_mean"], s["fluctuation_mean"]) for s in (a, b) if s["success_rate"] == 1.0]
    assert result["hypervolume"] == pytest.approx(dominated_area(converged, result["reference"]))
    reference = json.loads(LADDER.read_text())["frontier"]
    assert result["reference"] == reference["reference"]
    assert result["families"] == {k: v["hypervolume"] for k, v in reference["families"].items()}
    assert "| w=4 |" in stdout and (out / "results.md").read_text() in stdout + "\n"


PAPER_CHECKPOINT = ROOT / "docs" / "results" / "dspg_seed0_epoch_001000.ckpt"
TUNED = ROOT / "docs" / "results" / "ladder" / "hard" / "tuned.json"


@pytest.mark.parametrize(("argv", "message"), [
    (lambda ckpt, ladder: [ckpt, "--ladder", ladder, "--weights", "1,-1"],
     "'1,-1' is not allowed: must be distinct numbers >= 0"),
    (lambda ckpt, ladder: [ckpt, "--ladder", ladder, "--weights", "2,2"], "'2,2' is not allowed"),
    (lambda ckpt, ladder: [ckpt, "--ladder", TUNED], "not a ladder's results.json with a frontier"),
    (lambda ckpt, ladder: [ckpt, "--ladder", ladder.parent / "nope.json"], "unreadable"),
    (lambda ckpt, ladder: [PAPER_CHECKPOINT, "--ladder", ladder], "not a preference-conditioned policy"),
], ids=["negative weight", "repeated weight", "not a ladder", "missing ladder", "not a preference policy"])
def test_bad_input_is_one_line_and_exit_2(checkpoint, ladder, capsys, argv, message):
    code, _, err = run_main(argv(checkpoint, ladder), capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err
