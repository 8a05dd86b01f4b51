"""Collector construction: one worker hands out TorchRL's batches in fresh memory; the workers of a
multi-process collector draw from disjoint robot seeds, so no two robots anywhere in a run share
a stream, and a worker that dies is named, however its death reaches the trainer."""

import functools
import os
import signal

import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.collectors import Collector

from vbc_trl import make_env
from vbc_trl.rl.collectors import make_collector

B = 3
ENV = dict(scenario="random", features="analytic", batch_size=B, width=160, height=120)


def _constant_policy():
    return TensorDictModule(
        lambda obs: torch.zeros(*obs.shape[:-1], 1), in_keys=["observation"], out_keys=["action"]
    )


def test_two_workers_draw_from_disjoint_robot_seeds():
    factory = functools.partial(make_env, seed=0, **ENV)
    collector = make_collector(factory, _constant_policy(), num_workers=2, frames_per_batch=2 * B * 4)
    try:
        assert collector.set_seed(100) == 100 + 2 * B  # the chain: worker 1 starts at 100 + B
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    assert batch.shape == (2, B, 4)
    starts = batch["pose"][..., 0, :]
    for worker in range(2):
        for robot in range(B):
            alone = make_env(seed=100 + worker * B + robot, **{**ENV, "batch_size": 1})
            try:
                expected = alone.reset()["pose"][0]
            finally:
                alone.close()
            torch.testing.assert_close(starts[worker, robot], expected, rtol=0, atol=0)
    assert len({tuple(p.tolist()) for p in starts.reshape(-1, 3)}) == 2 * B


def test_one_process_collector_gives_torchrls_default_batches_in_fresh_memory():
    """``make_collector`` with one worker hands out the batches TorchRL's default collector
    gives (every entry, the dim names), each in memory of its own: keeping a batch while the
    next is collected leaves it as it was."""
    factory = functools.partial(make_env, seed=1, **ENV)
    policy = TensorDictModule(lambda obs: torch.tanh(3 * obs.sum(-1, keepdim=True)),
                              in_keys=["observation"], out_keys=["action"])
    ours = make_collector(factory, policy, num_workers=1, frames_per_batch=B * 64)
    default = Collector(factory, policy, frames_per_batch=B * 64, device="cpu",
                        auto_register_policy_transforms=False)
    try:
        kept, copies, ends = [], [], 0
        for batch, reference in zip(ours, default, strict=False):  # both endless
            assert batch.names == reference.names
            assert set(batch.keys(True, True)) == set(reference.keys(True, True))
            for key in reference.keys(True, True):
                torch.testing.assert_close(batch[key], reference[key], rtol=0, atol=0, equal_nan=True)
            kept.append(batch)
            copies.append(batch.clone())
            ends += int(batch["next", "done"].sum())
            if len(kept) == 4:
                break
    finally:
        ours.shutdown()
        default.shutdown()
    assert ends > 0  # the batches hold resets
    for batch, copy in zip(kept, copies, strict=True):
        for key in copy.keys(True, True):
            torch.testing.assert_close(batch[key], copy[key], rtol=0, atol=0, equal_nan=True)
    storages = [{t.untyped_storage().data_ptr() for t in b.values(True, True)} for b in kept]
    assert all(not (a & b) for i, a in enumerate(storages) for b in storages[i + 1:])


def test_a_worker_dead_before_the_next_message_is_named_not_a_broken_pipe(monkeypatch):
    """TorchRL checks the workers, then messages each one: a worker that dies in between
    breaks the message's pipe. The check is skipped here, so that the death always falls
    there; the trainer gets the worker's error, as when TorchRL's check sees it."""
    from torchrl.collectors import _multi_sync

    from vbc_trl.rl.errors import CollectorWorkerError

    factory = functools.partial(make_env, seed=0, **ENV)
    collector = make_collector(factory, _constant_policy(), num_workers=2, frames_per_batch=2 * B * 4)
    try:
        batches = iter(collector)
        next(batches)
        monkeypatch.setattr(_multi_sync, "_check_for_faulty_process", lambda procs: None)
        victim = collector.procs[1]
        os.kill(victim.pid, signal.SIGKILL)
        victim.join()
        with pytest.raises(CollectorWorkerError, match=rf"collector worker 1 \(pid {victim.pid}\) died: "
                                                       r"killed by SIGKILL") as raised:
            next(batches)
        assert isinstance(raised.value.__context__, OSError)
    finally:
        collector.shutdown()
