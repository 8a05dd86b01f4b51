"""Paired evaluation: every method sees the same starts and the same noise, whether it runs
through the numpy loop (classical controllers by name) or the TorchRL env (a policy module);
worker processes do not change the records."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vbc_trl.evaluation.rollouts import evaluate, evaluate_methods, work_units
from vbc_trl.rl.actors import fixed_mix_policy

METHODS = {"C-JM": "c-jm", "D-JM": "d-jm", "x=0.3": fixed_mix_policy(0.3)}


@pytest.fixture(scope="module")
def paired():
    return evaluate(METHODS, scenario="random", features="analytic", episodes=3, seed=5)


def test_every_method_sees_the_same_starts_and_noise(paired):
    reference = paired["C-JM"]
    for name, records in paired.items():
        assert [r.method for r in records] == [name] * 3
        for ref, rec in zip(reference, records, strict=True):
            # the TorchRL env's records pass through float32; the numpy loop's do not
            tolerance = 0 if name != "x=0.3" else 1e-5
            np.testing.assert_allclose(rec.start_pose, ref.start_pose, rtol=0, atol=tolerance)
            # s[0] is measured with pixel noise: the same only if the noise is paired
            np.testing.assert_allclose(rec.s[0], ref.s[0], rtol=tolerance, atol=tolerance)
    # ... and the episodes are not all the same: different starts, different noise
    assert not np.allclose(reference[0].start_pose, reference[1].start_pose)
    # the methods really differ after the first step
    assert not np.array_equal(paired["C-JM"][0].twist[5:10], paired["D-JM"][0].twist[5:10])


def test_fixed_start_episodes_differ_only_by_noise():
    records = evaluate({"A-JM": "a-jm"}, scenario="paper", features="analytic", episodes=2, seed=0)["A-JM"]
    np.testing.assert_array_equal(records[0].start_pose, records[1].start_pose)
    assert not np.array_equal(records[0].s[0], records[1].s[0])


def test_another_seed_gives_other_noise(paired):
    other = evaluate({"C-JM": "c-jm"}, scenario="random", features="analytic", episodes=3, seed=6)
    assert not np.array_equal(other["C-JM"][0].s[0], paired["C-JM"][0].s[0])


def test_given_starts_are_used_for_every_method():
    starts = np.array([[0.0289, 0.062, 0.0], [0.1, 0.1, math.radians(10.0)]])
    out = evaluate({"C-JM": "c-jm", "A-JM": "a-jm"}, scenario="paper", features="analytic",
                   episodes=50, seed=0, starts=starts)
    for records in out.values():
        assert len(records) == 2
        np.testing.assert_allclose([r.start_pose for r in records], starts)
    np.testing.assert_array_equal(out["C-JM"][1].s[0], out["A-JM"][1].s[0])


def test_classical_names_and_policy_modules_give_the_same_episodes():
    """A controller by name (numpy loop) and the TorchRL policy of the same mix (env)."""
    out = evaluate({"numpy": "const:0.3", "torchrl": fixed_mix_policy(0.3)}, scenario="random",
                   features="analytic", episodes=4, seed=5)
    for a, b in zip(out["numpy"], out["torchrl"], strict=True):
        assert (a.cycles, a.success) == (b.cycles, b.success)
        np.testing.assert_allclose(a.s, b.s, rtol=1e-5, atol=1e-4)


def test_worker_processes_give_the_same_records(paired):
    """C-JM (a spec) runs in a spawned worker, D-JM (a module) in this process."""
    done = []
    out = evaluate_methods({"C-JM": "c-jm", "x=0.3": fixed_mix_policy(0.3)}, scenario="random",
                           features="analytic", episodes=3, seed=5, workers=2, progress=done.append)
    assert sorted(done) == ["C-JM", "x=0.3"] and list(out) == ["C-JM", "x=0.3"]
    for name in ("C-JM", "x=0.3"):
        for a, b in zip(out[name].records, paired[name], strict=True):
            assert a.cycles == b.cycles
            np.testing.assert_array_equal(a.s, b.s)


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory):
    from factories import policy_checkpoint

    return policy_checkpoint(tmp_path_factory.mktemp("policy") / "epoch_000000.ckpt", "ppo", seed=3,
                             scenario="random", features="analytic")


@pytest.mark.parametrize("workers", [1, 2], ids=["in-process", "worker"])
def test_a_checkpoint_read_before_is_evaluated_from_that_read_alone(policy_file, tmp_path, workers):
    """A checkpoint handed on as its ``VerifiedArchive`` gives the episodes of the file it was
    read from, even once that file is gone: neither its env options nor its actor read the
    file again, in this process or in a worker."""
    import shutil

    from vbc_trl.rl.checkpoint import open_checkpoint

    copy = tmp_path / "epoch_000000.ckpt"
    shutil.copy(policy_file, copy)
    archive = open_checkpoint(copy)
    copy.write_bytes(b"damaged")
    options = {"scenario": "random", "features": "analytic", "episodes": 2, "seed": 5}
    from_read = evaluate_methods({"ppo": archive}, workers=workers, **options)["ppo"].records
    with pytest.raises(ValueError, match="not a ZIP archive"):
        evaluate_methods({"ppo": f"checkpoint:{copy}"}, **options)
    from_file = evaluate({"ppo": f"checkpoint:{policy_file}"}, **options)["ppo"]
    for a, b in zip(from_read, from_file, strict=True):
        assert a.cycles == b.cycles
        np.testing.assert_array_equal(a.s, b.s)


def test_progress_counts_max_steps_per_rollout():
    calls = []
    evaluate_methods({"C-JM": "c-jm", "A-JM": "a-jm"}, scenario="paper", features="analytic",
                     episodes=2, seed=0, on_cycles=calls.append, max_steps=150)
    assert sum(calls) == work_units(2, max_steps=150) == 300
    assert len(calls) > 100  # one report per step, not one per method


def test_evaluate_rejects_bad_input():
    with pytest.raises(ValueError, match="episodes"):
        evaluate({"C-JM": "c-jm"}, scenario="paper", features="analytic", episodes=0)
    with pytest.raises(ValueError, match="unknown policy"):
        evaluate({"bad": "x-jm"}, scenario="paper", features="analytic", episodes=1)
