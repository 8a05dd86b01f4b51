"""Collector construction: the workers of a multi-process collector draw from disjoint robot
seeds, so no two robots anywhere in a run share a stream."""

import functools

import torch
from tensordict.nn import TensorDictModule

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
