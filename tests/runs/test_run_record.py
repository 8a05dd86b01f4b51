"""A run directory's record, from run directories laid out as the trainers lay them out and
filled in here: the best checkpoint by the evaluation when the run evaluates (by hand:
success first, then fewer cycles, among the checkpoints on disk), the epochs of a resumed
run's log, the learner from a job's folder, and every file that is not what a trainer writes
named in one ``Unreadable``. The checkpoints are junk bytes: the record opens none."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import yaml

from vbc_trl.runs.run_record import Unreadable, read_record


def _run(path: Path, *, every: int = 0, resume: str = "", state: dict | None = None, scalars: dict | None = None,
         checkpoints=(), learner: str | None = "ppo", seeds=None) -> Path:
    """A run directory: its config, its Hydra record naming ``learner``, ``state`` as its
    ``state.json``, ``scalars`` (name -> rows) as its CSV log and ``checkpoints`` (epochs) as
    files of junk."""
    (path / ".hydra").mkdir(parents=True)
    config = {"seed": 3, "seeds": seeds, "resume": resume, "env": {"scenario": "hard"}, "eval": {"every": every},
              "logger": {"backend": "csv" if scalars else ""}}
    (path / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    if learner:
        (path / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump({"hydra": {"job": {"config_name": learner}}}))
    if state is not None:
        (path / "state.json").write_text(json.dumps(state))
    for name, rows in (scalars or {}).items():
        csv = path / "logs" / "scalars" / f"{name}.csv"
        csv.parent.mkdir(parents=True, exist_ok=True)
        csv.write_text("".join(f"{step},{value}\n" for step, value in rows))
    (path / "checkpoints").mkdir()
    for epoch in checkpoints:
        (path / "checkpoints" / f"epoch_{epoch:06d}.ckpt").write_bytes(b"\x80\x04junk, never to be opened")
    return path


RETURNS = [(10 * e, -float(e)) for e in range(1, 7)]   # epochs 1..6, 10 frames each
EVALUATED = {2: (0.5, 30.0), 4: (1.0, 50.0), 6: (1.0, 40.0)}   # epoch: (success rate, cycles)


def _evaluating(path: Path, checkpoints) -> Path:
    return _run(path, every=2, state={"state": "finished", "epoch": 6}, checkpoints=checkpoints, scalars={
        "train/return": RETURNS, "eval/success_rate": [(10 * e, s) for e, (s, _) in EVALUATED.items()],
        "eval/cycles_mean": [(10 * e, c) for e, (_, c) in EVALUATED.items()]})


@pytest.mark.parametrize("checkpoints", [(2, 4, 6), (2, 4), (1, 3, 5, 6)])
def test_the_best_checkpoint_of_an_evaluating_run_succeeds_most_then_fastest(tmp_path, checkpoints):
    record = read_record(_evaluating(tmp_path / "run", checkpoints))
    ranked = [e for e in checkpoints if e in EVALUATED]
    by_hand = max(ranked, key=lambda e: (EVALUATED[e][0], -EVALUATED[e][1]))
    assert record.best_epoch == by_hand
    assert record.best_checkpoint == tmp_path / "run" / "checkpoints" / f"epoch_{by_hand:06d}.ckpt"
    assert record.best_metrics == {"eval/success_rate": EVALUATED[by_hand][0],
                                   "eval/cycles_mean": EVALUATED[by_hand][1]}
    assert record.last_checkpoint.name == f"epoch_{max(checkpoints):06d}.ckpt"
    assert (record.learner, record.scenario, record.seed, record.state.state) == ("ppo", "hard", 3, "finished")
    assert (record.epoch, record.frames) == (6, 60)
    assert record.metrics == {"train/return": -6.0, "eval/success_rate": 1.0, "eval/cycles_mean": 40.0}


def test_a_run_resumed_from_a_checkpoint_logs_from_the_epoch_after_it(tmp_path):
    """A failed run resumed from epoch 4, evaluating every 2 epochs: its log's rows are
    epochs 5, 6 and 7, its evaluations epoch 6 only."""
    run = _run(tmp_path / "run", every=2, resume="RUNS/old/checkpoints/epoch_000004.ckpt",
               state={"state": "failed", "error": "RuntimeError: out of memory"}, checkpoints=(6,),
               scalars={"train/return": [(50, -1.0), (60, -2.0), (70, math.nan)],
                        "eval/success_rate": [(60, 0.25)], "eval/cycles_mean": [(60, 80.0)]})
    record = read_record(run)
    assert (record.epoch, record.frames, record.best_epoch) == (7, 70, 6)
    assert math.isnan(record.metrics["train/return"])


def test_without_a_csv_log_no_best_checkpoint_is_named(tmp_path):
    record = read_record(_run(tmp_path / "run", state={"state": "finished", "epoch": 4}, checkpoints=(2, 4)))
    assert (record.best_checkpoint, record.epoch, record.frames) == (None, 4, None)
    assert record.best_note == "no CSV log to rank by (logger.backend=empty)"
    assert record.last_checkpoint.name == "epoch_000004.ckpt"


def test_a_seed_of_a_job_takes_the_learner_from_the_jobs_folder(tmp_path):
    job = _run(tmp_path / "job", seeds=[3])
    seed = _run(job / "seed3", learner=None)
    assert read_record(seed, job).learner == "ppo"
    assert read_record(seed).learner == "ppo"
    alone = _run(tmp_path / "alone", learner=None)
    assert read_record(alone).learner is None


def test_a_last_row_cut_short_is_left_out(tmp_path):
    run = _run(tmp_path / "run", state={"state": "finished", "epoch": 2}, checkpoints=(1, 2),
               scalars={"train/return": [(10, -3.0), (20, -1.0)]})
    with (run / "logs" / "scalars" / "train" / "return.csv").open("a") as file:
        file.write("30,-0.")
    record = read_record(run)
    assert (record.frames, record.metrics["train/return"], record.best_epoch) == (20, -1.0, 2)


@pytest.mark.parametrize(("damage", "reason"), [
    ("config", "{run}/.hydra/config.yaml is no training run's config: it needs env.scenario, seed, eval.every and "
               "seeds (null or a list of whole numbers)"),
    ("yaml", "{run}/.hydra/config.yaml is not YAML"),
    ("csv", "{run}/logs/scalars/train/return.csv line 2 is not a step,value row of a CSV log"),
    ("hydra", "{run}/.hydra/hydra.yaml names no hydra.job.config_name"),
    ("hydra_list", "{run}/.hydra/hydra.yaml names no hydra.job.config_name"),
    ("state", "{run}/state.json is no run state vbc-trl writes"),
    ("no_config", "{run} has no .hydra/config.yaml: not a training run's directory"),
    ("deep_yaml", "{run}/.hydra/config.yaml is nested deeper than a trainer writes"),
    ("deep_state", "{run}/state.json is no run state vbc-trl writes"),
])
def test_a_file_that_is_not_what_a_trainer_writes_is_named(tmp_path, damage, reason):
    run = _run(tmp_path / "run", state={"state": "finished", "epoch": 1}, checkpoints=(1,),
               scalars={"train/return": [(10, -3.0)]})
    config = run / ".hydra" / "config.yaml"
    if damage == "config":
        config.write_text(yaml.safe_dump({"seed": "three", "env": {"scenario": "hard"}, "eval": {"every": 0}}))
    elif damage == "yaml":
        config.write_text("seed: [3\n")
    elif damage == "csv":
        with (run / "logs" / "scalars" / "train" / "return.csv").open("a") as file:
            file.write("20,-1.0,extra\n")
    elif damage == "hydra":
        (run / ".hydra" / "hydra.yaml").write_text("hydra: {job: {}}\n")
    elif damage == "hydra_list":
        (run / ".hydra" / "hydra.yaml").write_text("hydra: [job]\n")
    elif damage == "state":
        (run / "state.json").write_text('{"state": "paused"}')
    elif damage == "deep_yaml":
        config.write_text("[" * 100_000 + "]" * 100_000)
    elif damage == "deep_state":
        (run / "state.json").write_text("[" * 30_000 + "]" * 30_000)
    else:
        config.unlink()
    with pytest.raises(Unreadable) as err:
        read_record(run)
    assert str(err.value).startswith(reason.format(run=run))
