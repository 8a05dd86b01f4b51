"""A run resumed at any epoch ends bit-identical to the run never stopped (one local worker, a
fixed seed): the checkpoint's ``collection`` part carries the collector's env, carrier and
trajectory ids, the pending episodes and the RNG into the resumed run.

Through the real command lines: a six-epoch DSPG run resumed at epochs 1, 3 and 5, and a
six-epoch PPO run (with an evaluation every two epochs) resumed at epoch 3; every tensor of
the final policy (and PPO's value network) is compared with ``torch.equal``."""

from __future__ import annotations

import pytest
import torch
from recipe_runs import ROOT, Runs, checkpoints
from torchrl.checkpoint import Checkpoint

EPOCHS = 6
COMMON = ["collector.num_workers=1", "env.batch_size=4", "logger.backend=csv", "checkpoint.every=1",
          "checkpoint.keep_last=0", "seed=3"]
TINY = {
    "dspg": [f"optim.epochs={EPOCHS}", "collector.episodes_per_epoch=4", "eval.every=0"],
    "ppo": [f"collector.total_frames={EPOCHS * 32}", "collector.steps_per_batch=8", "env.max_steps=12",
            "loss.mini_batch_size=16", "loss.ppo_epochs=2", "eval.every=2", "eval.episodes=2"],
}
RESUME_AT = {"dspg": (1, 3, 5), "ppo": (3,)}


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> dict:
    """``{(learner, epoch or None): final checkpoint}``: each uninterrupted run (None) and
    each run resumed from its checkpoint of ``epoch``."""
    root = tmp_path_factory.mktemp("continuation")
    runs = {learner: Runs(root, ROOT / "recipes" / f"{learner}.py") for learner in TINY}
    try:
        for learner, r in runs.items():
            r.start(f"{learner}_base", [*COMMON, *TINY[learner]])
        bases = {learner: checkpoints(r.wait(f"{learner}_base").check().run_dir) for learner, r in runs.items()}
        for learner, r in runs.items():
            for epoch in RESUME_AT[learner]:
                r.start(f"{learner}_from_{epoch}", [f"resume={bases[learner][epoch]}"])
        out = {(learner, None): bases[learner][EPOCHS] for learner in TINY}
        for learner, r in runs.items():
            for epoch in RESUME_AT[learner]:
                resumed = checkpoints(r.wait(f"{learner}_from_{epoch}").check().run_dir)
                assert min(resumed) == epoch + 1
                out[(learner, epoch)] = resumed[EPOCHS]
        return out
    finally:
        for r in runs.values():
            r.kill_all()


@pytest.mark.parametrize(("learner", "epoch"), [(lr, e) for lr, at in RESUME_AT.items() for e in at])
def test_a_resumed_run_ends_bit_identical(finished, learner, epoch):
    whole, resumed = finished[(learner, None)], finished[(learner, epoch)]
    for part in ("policy", "value") if learner == "ppo" else ("policy",):
        expected, got = Checkpoint.read_component(whole, part), Checkpoint.read_component(resumed, part)
        assert expected.keys() == got.keys()
        for name in expected:
            assert torch.equal(expected[name], got[name]), f"{learner} resumed at {epoch}: {part}.{name} differs"
    # the learning curve too: the same returns, epoch by epoch
    history = [Checkpoint.read_component(p, "progress")["history"] for p in (whole, resumed)]
    assert history[0] == history[1] and len(history[0]) == EPOCHS


def test_a_seeds_collection_is_its_one_seed_runs(tmp_path):
    """One worker, two seeds: seed 1's collection state after a batch (its robots' rows of
    the env's state, its carrier rows, its share of the frames) is that of the one-seed run
    of seed 1 after its first batch, bit for bit."""
    import numpy as np
    from factories import recipe_config, with_overrides

    from vbc_trl.rl.continuation import Collection, seed_collections
    from vbc_trl.rl.episodes import EpisodeTally
    from vbc_trl.rl.learners import make_seed_models
    from vbc_trl.rl.training import Progress
    from vbc_trl.runs.session import start_collector

    cfg = with_overrides(recipe_config("ppo"), **{"collector.num_workers": 1, "env.batch_size": 3,
                                                   "collector.steps_per_batch": 6})
    job = start_collector(cfg, make_seed_models(cfg, "ppo", [7, 8]).actor, tmp_path, Progress(), seeds=[7, 8])
    alone = start_collector(with_overrides(cfg, seed=8), make_seed_models(cfg, "ppo", [8]).actor,
                            tmp_path / "alone", Progress())
    try:
        next(job)
        next(alone)
        (_, ours), theirs = [part["collection"].state_dict() for part in
                             seed_collections(job.collector, [EpisodeTally(), EpisodeTally()])], \
            Collection(alone.collector, EpisodeTally()).state_dict()
    finally:
        job.shutdown()
        alone.shutdown()
    assert ours["world"].keys() == theirs["world"].keys()
    for name, value in theirs["world"].items():
        assert torch.equal(ours["world"][name], value), name
    assert torch.equal(ours["world_scalars"], theirs["world_scalars"])
    for key in ("observation", "exploration"):
        assert torch.equal(ours["carrier"][key], theirs["carrier"][key]), key
    assert ours["frames"] == theirs["frames"] == 18
    assert np.array_equal(ours["world"]["sim.streams.seeds"].numpy(), theirs["world"]["sim.streams.seeds"].numpy())
