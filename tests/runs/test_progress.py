"""Progress on a terminal and elsewhere: the schedule of the plain lines (every
``LINE_EVERY_FRACTION`` of the total, fixed from 0, or every ``LINE_EVERY_S`` seconds, one at
the end), their text, tqdm's bar on a real terminal (a pseudo-terminal), and the epochs of a
training job through ``ProgressBar``, and a real training run logged to a file."""

import io
import os
import re

import tqdm
from recipe_runs import ROOT, Runs

from vbc_trl.runs.progress import LINE_EVERY_S, LineSchedule, ProgressBar, ProgressLines, progress


class _Clock:
    """A clock the test sets: ``now`` seconds."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def _due_counts(total, steps, *, initial=0, seconds_per_step=0.0):
    schedule = LineSchedule(total, start=0.0, initial=initial)
    due, count = [], initial
    for k, step in enumerate(steps, start=1):
        count += step
        if schedule.due(count, k * seconds_per_step):
            due.append(count)
    return due


def test_a_line_each_time_the_count_passes_another_twentieth_of_the_total():
    assert _due_counts(200, [1] * 200) == list(range(10, 201, 10))
    assert _due_counts(1000, [1] * 1000) == list(range(50, 1001, 50))
    assert len(_due_counts(7, [1] * 7)) == 7  # a total under 20: every step passes a mark


def test_a_jump_over_several_marks_is_one_line_and_the_marks_stay_fixed_from_zero():
    assert _due_counts(200, [37, 1, 1, 1, 5, 100, 55]) == [37, 40, 145, 200]
    assert _due_counts(200, [1] * 120, initial=80) == list(range(90, 201, 10))  # a resumed run


def test_without_a_total_a_line_every_interval():
    assert _due_counts(None, [3] * 10, seconds_per_step=LINE_EVERY_S / 3) == [9, 18, 27]


def test_a_slow_count_adds_a_line_per_interval_between_the_marks():
    steps = [1] * 20
    assert _due_counts(200, steps, seconds_per_step=LINE_EVERY_S / 2) == [2, 4, 6, 8, 10, 12, 14, 16, 18, 20]


def test_plain_lines_say_the_count_the_share_the_time_and_the_values_and_end_once():
    out, clock = io.StringIO(), _Clock()
    lines = ProgressLines(40, desc="2 methods x 10 episodes", unit="cycle", file=out, clock=clock)
    for k in range(1, 31):
        clock.now = 10.0 * k
        lines.set_postfix(ret="-1.50")
        lines.update(1)
    lines.close()
    lines.close()
    text = out.getvalue()
    assert "\r" not in text
    assert text.splitlines()[0] == "2 methods x 10 episodes: 2/40 cycles (5%), 0:00:20 elapsed, ret -1.50"
    assert text.splitlines()[-1] == "2 methods x 10 episodes: 30/40 cycles (75%), 0:05:00 elapsed, ret -1.50"
    assert len(text.splitlines()) == 15


def test_plain_lines_without_a_total_end_with_the_count():
    out = io.StringIO()
    with ProgressLines(desc="3 runs", unit="cycle", file=out, clock=_Clock()) as lines:
        lines.update(1234)
    assert out.getvalue() == "3 runs: 1,234 cycles, 0:00:00 elapsed\n"


def test_a_terminal_gets_tqdm_and_a_file_plain_lines(tmp_path):
    main, other = os.openpty()
    with os.fdopen(other, "w") as terminal:
        bar = progress(10, desc="oracle", unit="start", file=terminal)
        assert isinstance(bar, tqdm.tqdm)
        bar.close()
    os.close(main)
    with (tmp_path / "log").open("w") as file:
        assert isinstance(progress(10, file=file), ProgressLines)


def test_the_epochs_of_a_resumed_job_with_the_last_epochs_metrics():
    out = io.StringIO()
    bar = ProgressBar(60, 100, "ppo", file=out)
    seen = []
    for epoch in bar:
        seen.append(epoch)
        bar.show([{"train/return": -float(epoch), "train/success_rate": 1.0, "train/lr": 0.01},
                  {"train/return": float("nan"), "train/success_rate": 0.0, "train/lr": 0.01}])
    assert seen == list(range(60, 100))
    lines = out.getvalue().splitlines()
    assert len(lines) == 8  # 65%, 70%, ..., 100%
    assert lines[-1].startswith("ppo: 100/100 epochs (100%), ")
    assert lines[-1].endswith(", ret -99.00, success 0.50, lr 0.01")


EPOCHS = 100
PROGRESS_LINE = re.compile(r"reinforce: (\d+)/100 epochs \((\d+)%\), (\d+):(\d\d):(\d\d) elapsed, ret \S+, "
                           r"success \S+, lr \S+")


def test_a_training_run_logged_to_a_file_writes_a_line_every_twentieth_and_no_refresh(tmp_path):
    """A real REINFORCE run of 100 short epochs with stdout and stderr sent to files: no
    carriage return anywhere, one progress line per 5 % (plus at most one per
    ``LINE_EVERY_S`` of the run's own elapsed time), the last at 100 %."""
    runs = Runs(tmp_path, ROOT / "recipes" / "reinforce.py")
    try:
        runs.start("run", ["collector.num_workers=1", "env.batch_size=2", "collector.steps_per_batch=4",
                           f"collector.total_frames={EPOCHS * 8}", "env.max_steps=12", "eval.every=0",
                           "logger.backend=", "checkpoint.every=1000"])
        result = runs.wait("run").check()
    finally:
        runs.kill_all()
    assert "\r" not in result.stdout + result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("reinforce: ")]
    found = [PROGRESS_LINE.fullmatch(line) for line in lines]
    assert all(found), lines
    counts = [int(m[1]) for m in found]
    h, mm, ss = (int(v) for v in found[-1].groups()[2:])
    allowed_by_time = (3600 * h + 60 * mm + ss) // LINE_EVERY_S
    assert set(range(5, EPOCHS + 1, 5)) <= set(counts)
    assert len(lines) <= EPOCHS // 5 + allowed_by_time
    assert counts == sorted(counts)
    assert counts[-1] == EPOCHS
