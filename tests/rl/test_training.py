"""Builders of the DSPG recipe: LR schedule (eq. 13), seeds, exploration std."""

import math

import pytest
import torch
from factories import recipe_config, with_overrides

from vbc_trl.rl.ranking import BEST_BY, checkpoint_score
from vbc_trl.rl.training import (
    CheckpointWriter,
    Progress,
    derive_seed,
    exploration_std,
    make_optimizer,
    make_scheduler,
)


@pytest.fixture(scope="module")
def base_cfg() -> dict:
    return recipe_config()


_cfg = with_overrides


def eq13(t: int, *, eta_max: float, eta_min: float, t_max: int) -> float:
    """Eq. 13, written out here independently of ``vbc_trl.rl.training.cosine_lr``."""
    return eta_min + 0.5 * (1.0 + math.cos(math.pi * t / t_max)) * (eta_max - eta_min)


# ------------------------------------------------------------------------------------------
# LR schedule (eq. 13)


@pytest.mark.parametrize("optim_name", ["sgd", "adam"])
@pytest.mark.parametrize(("t_max", "eta_max", "eta_min"), [(10, 0.5, 0.001), (7, 0.2, 0.0), (1000, 0.5, 0.001)])
def test_scheduler_follows_eq13(base_cfg, optim_name, t_max, eta_max, eta_min):
    cfg = _cfg(base_cfg, **{"optim.epochs": t_max, "optim.lr_max": eta_max,
                            "optim.lr_min": eta_min, "optim.name": optim_name})
    param = torch.nn.Parameter(torch.zeros(3))
    optimizer = make_optimizer(cfg, [param])
    scheduler = make_scheduler(cfg, optimizer)
    checked = set()
    for t in range(t_max + 1):
        expected = eq13(t, eta_max=eta_max, eta_min=eta_min, t_max=t_max)
        assert optimizer.param_groups[0]["lr"] == pytest.approx(expected, rel=1e-9, abs=1e-12), t
        assert scheduler.get_last_lr()[0] == pytest.approx(expected, rel=1e-9, abs=1e-12), t
        assert scheduler.last_epoch == t
        checked.add(t)
        if t < t_max:
            param.grad = torch.ones(3)
            optimizer.step()
            scheduler.step()
    # the landmarks of eq. 13: eta_max at 0, the midpoint at T_max/2, eta_min at T_max
    assert {0, t_max // 2, t_max} <= checked
    assert eq13(0, eta_max=eta_max, eta_min=eta_min, t_max=t_max) == pytest.approx(eta_max)
    assert optimizer.param_groups[0]["lr"] == pytest.approx(eta_min, abs=1e-12)


def test_scheduler_midpoint_is_the_mean(base_cfg):
    cfg = _cfg(base_cfg, **{"optim.epochs": 10, "optim.lr_max": 0.5, "optim.lr_min": 0.1})
    optimizer = make_optimizer(cfg, [torch.nn.Parameter(torch.zeros(1))])
    scheduler = make_scheduler(cfg, optimizer)
    for _ in range(5):
        optimizer.step()
        scheduler.step()
    assert optimizer.param_groups[0]["lr"] == pytest.approx(0.3, rel=1e-9)


def test_optimizer_choice(base_cfg):
    params = [torch.nn.Parameter(torch.zeros(1))]
    assert isinstance(make_optimizer(_cfg(base_cfg, **{"optim.name": "sgd"}), params), torch.optim.SGD)
    assert isinstance(make_optimizer(_cfg(base_cfg, **{"optim.name": "adam"}), params), torch.optim.Adam)
    lr = make_optimizer(_cfg(base_cfg, **{"optim.lr_max": 0.25}), params).param_groups[0]["lr"]
    assert lr == 0.25


# ------------------------------------------------------------------------------------------
# Seeds


def test_derive_seed_is_deterministic_and_32_bit():
    assert derive_seed(0, 3) == derive_seed(0, 3)
    for seed in (derive_seed(0, 0), derive_seed(123456, 999, 1)):
        assert isinstance(seed, int)
        assert 0 <= seed < 2**32


def test_derive_seed_differs_across_keys():
    # the keys the recipe uses: (epoch,) for the collector, (epoch, 1) for evaluation
    keys = [(e,) for e in range(5)] + [(e, 1) for e in range(5)] + [(0, 2), (3, 7)]
    seeds = {(run, *key): derive_seed(run, *key) for run in (0, 1, 7) for key in keys}
    assert len(set(seeds.values())) == len(seeds), seeds
    assert derive_seed(0, 5) != derive_seed(0, 5, 1)
    # the run seed matters, not only the key
    assert derive_seed(0, 5) != derive_seed(1, 5)


def test_derive_seed_keys_differing_by_trailing_zero():
    assert derive_seed(3, 5) != derive_seed(3, 5, 0)
    assert derive_seed(0) != derive_seed(0, 0)


# ------------------------------------------------------------------------------------------
# Exploration std (eq. 14's noise), annealed linearly over optim.epochs


def test_exploration_std_endpoints(base_cfg):
    cfg = _cfg(base_cfg, **{"policy.std": 0.5, "policy.std_final": 0.1, "optim.epochs": 11})
    assert exploration_std(cfg, 0) == pytest.approx(0.5)
    assert exploration_std(cfg, 5) == pytest.approx(0.3)  # halfway through epochs 0..10
    assert exploration_std(cfg, 10) == pytest.approx(0.1)  # the last epoch
    assert exploration_std(cfg, 11) == pytest.approx(0.1)  # clamped after the end
    assert exploration_std(cfg, 1000) == pytest.approx(0.1)
    values = [exploration_std(cfg, t) for t in range(12)]
    assert values == sorted(values, reverse=True)


def test_exploration_std_constant_when_equal(base_cfg):
    cfg = _cfg(base_cfg, **{"policy.std": 0.5, "policy.std_final": 0.5, "optim.epochs": 4})
    assert [exploration_std(cfg, t) for t in range(6)] == [0.5] * 6


def test_exploration_std_single_epoch(base_cfg):
    cfg = _cfg(base_cfg, **{"policy.std": 0.4, "policy.std_final": 0.2, "optim.epochs": 1})
    assert exploration_std(cfg, 0) == pytest.approx(0.4)
    assert exploration_std(cfg, 1) == pytest.approx(0.2)


def _writer(tmp_path, eval_every: int, keep_last: int = 0) -> CheckpointWriter:
    cfg = with_overrides(recipe_config("dspg"), **{"eval.every": eval_every, "checkpoint.keep_last": keep_last})
    actor = torch.nn.Linear(4, 1)
    optimizer = torch.optim.SGD(actor.parameters(), lr=0.1)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda epoch: 1.0)
    return CheckpointWriter(tmp_path / "checkpoints", actor=actor, optimizer=optimizer, scheduler=scheduler,
                            config=cfg, env={"learner": "dspg"})


def _save_all(writer, metrics_by_epoch) -> dict:
    return {epoch: writer.save(Progress(epoch=epoch), {"epoch": epoch, **m}) for epoch, m in metrics_by_epoch.items()}


def test_the_best_checkpoint_of_an_evaluating_run_succeeds_most_then_fastest(tmp_path):
    """Ranked by eval/success_rate, then the fewest eval/cycles_mean; an epoch that was not
    evaluated (no eval metrics) never ranks, a run that never succeeded (NaN cycles) ranks
    below any that did at the same rate."""
    evaluated = {1: {"eval/success_rate": 0.5, "eval/cycles_mean": 20.0},
                 2: {"eval/success_rate": 1.0, "eval/cycles_mean": 45.0},
                 3: {"train/return": 99.0},
                 4: {"eval/success_rate": 1.0, "eval/cycles_mean": 40.0},
                 5: {"eval/success_rate": 1.0, "eval/cycles_mean": 41.0},
                 6: {"eval/success_rate": 0.0, "eval/cycles_mean": math.nan}}
    writer = _writer(tmp_path, eval_every=1)
    paths = _save_all(writer, evaluated)
    by_hand = max((e for e, m in evaluated.items() if "eval/success_rate" in m),
                  key=lambda e: (evaluated[e]["eval/success_rate"], -evaluated[e]["eval/cycles_mean"]))
    _, path, metrics = writer.best
    assert by_hand == 4 and path == paths[4] and path.is_file() and metrics["epoch"] == 4
    assert checkpoint_score(evaluated[6], BEST_BY["eval"]) < checkpoint_score(evaluated[1], BEST_BY["eval"])
    assert checkpoint_score(evaluated[3], BEST_BY["eval"]) is None


def test_the_best_checkpoint_of_a_run_without_evaluation_has_the_highest_return(tmp_path):
    returns = {1: -5.0, 2: -2.0, 3: math.nan, 4: -3.0}
    writer = _writer(tmp_path, eval_every=0)
    paths = _save_all(writer, {e: {"train/return": r} for e, r in returns.items()})
    assert writer.ranking == BEST_BY["train"]
    assert writer.best[1] == paths[max((e for e in returns if not math.isnan(returns[e])), key=returns.get)]
    assert writer.last() == paths[4]


def test_rotation_keeps_the_last_k_and_the_best_and_clears_killed_writes(tmp_path):
    folder = tmp_path / "checkpoints"
    folder.mkdir()
    stage, archive = folder / ".epoch_000009.ckpt.stage-1f2e", folder / ".epoch_000009.ckpt.archive-1f2e"
    stage.mkdir()
    archive.write_bytes(b"half an archive")
    returns = {1: -5.0, 2: -1.0, 3: -4.0, 4: -3.0, 5: -6.0, 6: -7.0}
    writer = _writer(tmp_path, eval_every=0, keep_last=2)
    assert not stage.exists() and not archive.exists()
    paths = _save_all(writer, {e: {"train/return": r} for e, r in returns.items()})
    best = max(returns, key=returns.get)
    assert sorted(folder.iterdir()) == sorted(paths[e] for e in {best, 5, 6})
    assert writer.best[1] == paths[best] and writer.last() == paths[6]


def test_a_writer_ranks_the_checkpoints_its_folder_holds(tmp_path):
    """A run continued in its own folder (a new writer after epoch 3) ranks the checkpoints
    there by the metrics they were saved with, so its rotation keeps what the writer of the
    whole run keeps."""
    returns = {1: -5.0, 2: -1.0, 3: -4.0, 4: -3.0, 5: -2.0}
    whole = _writer(tmp_path / "whole", eval_every=0, keep_last=2)
    _save_all(whole, {e: {"train/return": r} for e, r in returns.items()})
    first = _writer(tmp_path / "continued", eval_every=0, keep_last=2)
    _save_all(first, {e: {"train/return": r} for e, r in returns.items() if e <= 3})
    again = _writer(tmp_path / "continued", eval_every=0, keep_last=2)
    assert again.best == first.best
    _save_all(again, {e: {"train/return": r} for e, r in returns.items() if e > 3})
    names = [sorted(p.name for p in (tmp_path / run / "checkpoints").iterdir()) for run in ("whole", "continued")]
    assert names[0] == names[1] == ["epoch_000002.ckpt", "epoch_000004.ckpt", "epoch_000005.ckpt"]
    assert again.best[1].name == whole.best[1].name == "epoch_000002.ckpt"


def test_no_best_checkpoint_before_one_ranks(tmp_path):
    writer = _writer(tmp_path, eval_every=5)
    writer.save(Progress(epoch=1), {"epoch": 1, "train/return": 1.0})
    assert writer.best is None
