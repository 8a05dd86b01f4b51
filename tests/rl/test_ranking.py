"""The ranking of a run's checkpoints: by the evaluation when the run evaluates (success rate,
then fewer cycles), by the training return otherwise; an epoch without the first metric does
not rank."""

import math

from vbc_trl.rl.ranking import BEST_BY, checkpoint_score, ranking_of


def test_a_run_that_evaluates_ranks_by_the_evaluation_and_one_that_does_not_by_its_return():
    assert ranking_of({"eval": {"every": 5}}) == (("eval/success_rate", 1), ("eval/cycles_mean", -1))
    assert ranking_of({"eval": {"every": 0}}) == (("train/return", 1),)


def test_success_first_then_fewer_cycles_and_a_never_successful_epoch_ranks_lowest():
    rank = BEST_BY["eval"]
    fast = checkpoint_score({"eval/success_rate": 1.0, "eval/cycles_mean": 40.0}, rank)
    slow = checkpoint_score({"eval/success_rate": 1.0, "eval/cycles_mean": 45.0}, rank)
    half = checkpoint_score({"eval/success_rate": 0.5, "eval/cycles_mean": 20.0}, rank)
    never = checkpoint_score({"eval/success_rate": 0.0, "eval/cycles_mean": math.nan}, rank)
    assert sorted([slow, never, fast, half]) == [never, half, slow, fast]
    assert fast == (1.0, -40.0)
    assert never == (0.0, -math.inf)


def test_an_epoch_without_the_first_metric_does_not_rank():
    assert checkpoint_score({"train/return": 99.0}, BEST_BY["eval"]) is None
    assert checkpoint_score({"train/return": math.nan}, BEST_BY["train"]) is None
    assert checkpoint_score({"train/return": -2.0}, BEST_BY["train"]) == (-2.0,)
