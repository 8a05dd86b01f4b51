"""The TorchRL env: TorchRL's own spec check first, then hand computations of the paper's
eqs. 15-17, its episode ends, and its use in batched envs and a multi-process collector."""

import functools
import math

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv
from torchrl.envs.utils import check_env_specs

from vbc_trl import control_law, load_scenario, make_env
from vbc_trl.rl.env import VisualServoEnv

SMALL = dict(width=160, height=120)
DEPTH_STAR = load_scenario("paper").target.ceiling_height - 0.25  # camera 0.25 m up


@pytest.mark.parametrize("batch_size", [1, 3])
@pytest.mark.parametrize("features", ["analytic", "rendered"])
def test_check_env_specs(features, batch_size):
    env = make_env(features=features, batch_size=batch_size, width=160, height=120)
    try:
        assert env.batch_size == torch.Size([batch_size])
        check_env_specs(env, seed=0)
        td = env.rollout(3, break_when_any_done=False)
        assert td.batch_size == torch.Size([batch_size, 3])
        assert td["next", "observation"].shape == (batch_size, 3, 4)
        assert td["action"].shape == (batch_size, 3, 1)
    finally:
        env.close()


def _policy(action):
    """A policy writing ``action(observation)`` into "action"."""
    return TensorDictModule(action, in_keys=["observation"], out_keys=["action"])


def _constant_policy(value):
    return _policy(lambda obs: torch.full((*obs.shape[:-1], 1), float(value)))


def _hand_reward(td, width, height, R=10.0):
    """Eq. 17 from the tensordict alone: s, s_star and the previous step's s."""
    s = td["next", "s"].double()
    s_prev = td["s"].double()
    s_star = td["next", "s_star"].double()
    e = torch.linalg.norm(s - s_star, dim=-1)
    de = torch.linalg.norm((s - s_prev) / 0.1, dim=-1)
    n = s.shape[-2]
    return -(R / 2) * (e + de).sum(-1, keepdim=True) / (n * math.sqrt(width**2 + height**2))


def _hand_observation(td, width, height):
    """Eq. 15: mean error over markers along x and y, over the image size, and its rate."""

    def mean_error(s, s_star):
        return (s - s_star).mean(-2) / torch.tensor([width, height], dtype=torch.float64)

    now = mean_error(td["next", "s"].double(), td["next", "s_star"].double())
    before = mean_error(td["s"].double(), td["s_star"].double())
    rate = (now - before) / 0.1
    return torch.stack((now[..., 0], rate[..., 0], now[..., 1], rate[..., 1]), dim=-1)


@pytest.mark.parametrize("features", ["analytic", "rendered"])
def test_reward_and_observation_match_eqs_15_and_17(features):
    env = make_env("random", features=features, seed=3, batch_size=2, **SMALL)
    try:
        torch.manual_seed(0)
        td = env.rollout(6, policy=_policy(lambda obs: 2.0 * torch.randn(*obs.shape[:-1], 1)))
        assert td.batch_size == (2, 6)
        assert not td["next", "done"].any()
        reward = td["next", "reward"].double()
        np.testing.assert_allclose(reward, _hand_reward(td, 160, 120), rtol=1e-5, atol=1e-7)
        assert (reward < 0).all() and (reward > -10).all()
        np.testing.assert_allclose(
            td["next", "observation"].double(),
            _hand_observation(td, 160, 120),
            rtol=1e-4,
            atol=1e-6,
        )
        # the reset observation has the error and zero rate
        first = td[:, 0]
        e0 = (first["s"].double() - first["s_star"].double()).mean(-2) / torch.tensor(
            [160.0, 120.0]
        )
        np.testing.assert_allclose(
            first["observation"][:, [0, 2]].double(), e0, rtol=1e-5, atol=1e-7
        )
        assert (first["observation"][:, [1, 3]] == 0).all()
    finally:
        env.close()


def test_action_picks_the_mix_of_eq_16_and_the_servo_uses_it():
    env = make_env(features="analytic", dynamics="off", **SMALL)
    try:
        td = env.reset()
        for a in (-3.0, 0.0, 0.4, 25.0):
            td["action"] = torch.tensor([[a]])
            out = env.step(td)["next"]
            x = math.atan(a) / math.pi + 0.5
            assert out["mix"].item() == pytest.approx(x, rel=1e-6)
            expected = control_law(
                td["s"].double().numpy(),
                td["s_star"][0].double().numpy(),
                td["depth"].double().numpy(),
                env.sim.camera,
                x,
                0.35,
                depth_star=DEPTH_STAR,
            )
            np.testing.assert_allclose(
                out["twist"].double().numpy(), expected, rtol=1e-4, atol=1e-7
            )
            td = out
    finally:
        env.close()


def test_lost_marker_terminates_with_failure_reward():
    """gain 30 with a 0.1 s period (phi dt = 3 > 2) and no limits: the error overshoots and
    grows by a factor 2 per cycle until a marker leaves the image."""
    env = make_env(features="analytic", gain=30.0, dynamics="off", **SMALL)
    try:
        td = env.rollout(20, policy=_constant_policy(0.0))
        last = td[0, -1]["next"]
        assert td.shape[-1] < 20
        assert last["lost"].item() and not last["found"].all()
        assert last["terminated"].item() and last["done"].item() and not last["truncated"].item()
        assert last["reward"].item() == -10.0
        assert not td["next", "done"][0, :-1].any()
        assert (td["next", "reward"][0, :-1] > -10).all()
    finally:
        env.close()


def test_truncation_at_max_steps():
    env = make_env(features="analytic", max_steps=5, **SMALL)
    try:
        td = env.rollout(50, policy=_constant_policy(0.0))
        assert td.shape == (1, 5)
        nxt = td["next"][0]
        assert nxt["truncated"][-1].item() and nxt["done"][-1].item()
        assert not nxt["terminated"][-1].item() and not nxt["lost"][-1].item()
        assert nxt["reward"][-1].item() == -10.0
        assert not nxt["done"][:-1].any()
        np.testing.assert_allclose(
            nxt["reward"][:-1].double(), _hand_reward(td[0, :-1], 160, 120), rtol=1e-5
        )
        assert nxt["cycle"][-1].item() == 5
    finally:
        env.close()


def test_success_terminates_with_the_shaped_reward():
    env = make_env(features="analytic", gain=2.0, dynamics="off", **SMALL)
    try:
        td = env.rollout(200, policy=_constant_policy(0.0))
        last = td[0, -1]["next"]
        assert td.shape[-1] < 200
        assert last["success"].item() and not last["lost"].item()
        assert last["terminated"].item() and last["done"].item() and not last["truncated"].item()
        assert last["error_px"].item() < 2.0
        assert (td["next", "error_px"][0, -5:] < 2.0).all()  # held for 5 cycles
        reward = last["reward"].item()
        assert -10.0 < reward < 0.0
        assert reward == pytest.approx(_hand_reward(td[0, -1:], 160, 120).item(), rel=1e-5)
    finally:
        env.close()


def test_start_pose_in_reset_is_honoured():
    env = make_env("random", features="analytic", batch_size=2, dynamics="off", **SMALL)
    try:
        start = torch.tensor([[0.1, 0.2, 0.3], [0.25, 0.35, -0.5]])
        td = env.reset(TensorDict(start_pose=start, batch_size=[2]))
        np.testing.assert_allclose(td["pose"], start, atol=1e-7)
        # and a partial reset keeps the other robot where it is (TorchRL's contract: the
        # reset tensordict carries the current data of the robots not being reset)
        td["action"] = torch.zeros(2, 1)
        state = env.step(td)["next"]
        moved = state["pose"].clone()
        state["start_pose"] = torch.tensor([[0.0, 0.0, 0.0], [0.3, 0.3, 0.2]])
        state["_reset"] = torch.tensor([[False], [True]])
        td = env.reset(state)
        assert env.sim.cycle.tolist() == [1, 0]
        np.testing.assert_allclose(env.sim.pose[0], moved[0].double(), atol=1e-7)
        np.testing.assert_allclose(td["pose"][0], moved[0])
        np.testing.assert_allclose(td["pose"][1], [0.3, 0.3, 0.2], atol=1e-7)
    finally:
        env.close()


def _factory(seed):
    return functools.partial(make_env, "random", features="analytic", seed=seed, **SMALL)


def _check_batched(env):
    try:
        td = env.rollout(5, policy=_constant_policy(0.5), break_when_any_done=False)
        assert td.batch_size == (2, 1, 5)  # workers, each env's batch of 1, time
        assert td["next", "observation"].shape == (2, 1, 5, 4)
        assert td["next", "reward"].shape == (2, 1, 5, 1)
        assert torch.isfinite(td["next", "reward"]).all()
        # two workers, two different starts
        assert not torch.equal(td["pose"][0, 0, 0], td["pose"][1, 0, 0])
    finally:
        env.close()


def test_serial_env():
    _check_batched(SerialEnv(2, [_factory(1), _factory(2)]))


@pytest.mark.long  # slow: run by hand (python -m pytest -m long)
def test_parallel_env():
    _check_batched(ParallelEnv(2, [_factory(1), _factory(2)], mp_start_method="spawn"))


def test_multi_sync_collector():
    from torchrl.collectors import MultiSyncCollector
    from torchrl.weight_update import SharedMemWeightSyncScheme

    policy = TensorDictModule(nn.Linear(4, 1), in_keys=["observation"], out_keys=["action"])
    collector = MultiSyncCollector(
        [_factory(1), _factory(2)],
        policy,
        frames_per_batch=20,
        total_frames=40,
        cat_results="stack",
        auto_register_policy_transforms=False,
        weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=True)},
    )
    try:
        batches = [b.clone() for b in collector]
    finally:
        collector.shutdown()
    assert len(batches) == 2
    for batch in batches:
        assert batch["next", "observation"].shape[-1] == 4
        assert batch.numel() == 20
        assert batch.shape[0] == 2  # one row per worker
        assert batch["action"].shape[-1] == 1
        assert torch.isfinite(batch["next", "reward"]).all()
    first = batches[0]
    assert not torch.equal(first[0]["pose"], first[1]["pose"])


def _state_dependent_policy():
    """Different robots pick different mixes, from what they see."""
    return _policy(lambda obs: 40.0 * obs[..., :1] - 25.0 * obs[..., 2:3] + 0.3)


@pytest.mark.parametrize("features,batch,steps", [("analytic", 4, 90), ("rendered", 2, 40)])
def test_batched_env_replays_batch_one_envs_with_the_same_seeds(features, batch, steps):
    """Robot r of a batch seeded s follows a batch-1 env seeded s + r exactly, through
    partial resets (with a high gain and a loose threshold, episodes end by success at
    different cycles for different robots), new starts, noise and slip."""
    kwargs = dict(features=features, gain=1.0, success_threshold=8.0, max_steps=60, **SMALL)
    policy = _state_dependent_policy()
    env = make_env("random", seed=11, batch_size=batch, **kwargs)
    try:
        batched = env.rollout(steps, policy=policy, break_when_any_done=False)
    finally:
        env.close()
    done = batched["next", "done"].squeeze(-1)
    assert done.sum() >= batch and not torch.equal(done[0], done[1])  # resets at other times
    for r in range(batch):
        single = make_env("random", seed=11 + r, batch_size=1, **kwargs)
        try:
            alone = single.rollout(steps, policy=policy, break_when_any_done=False)[0]
        finally:
            single.close()
        for key in alone.keys(include_nested=True, leaves_only=True):
            torch.testing.assert_close(
                batched[r][key], alone[key], rtol=0, atol=0, equal_nan=True,
                msg=lambda m, key=key: f"{key}: {m}",
            )


def test_set_seed_returns_the_first_seed_no_robot_uses():
    env = make_env("random", features="analytic", seed=0, batch_size=3, **SMALL)
    try:
        assert env.set_seed(5) == 8
        assert env.set_seed(5, static_seed=True) == 5
        poses = env.reset()["pose"]
        # robot 2 of seed 5 is robot 0 of seed 7
        env.set_seed(7)
        assert torch.equal(env.reset()["pose"][0], poses[2])
    finally:
        env.close()


def test_recorded_images_show_the_whole_target():
    env = make_env("paper", features="rendered", record_images=True, **SMALL)
    try:
        assert env.config.render_window == "target"
    finally:
        env.close()
    with pytest.raises(ValueError, match="render_window='markers' is not allowed"):
        make_env("paper", features="rendered", record_images=True, render_window="markers")


@pytest.mark.parametrize("action", ["gain", "mix_gain"])
def test_gain_actions_reach_the_servo_law(action):
    """The gain an action maps to is the bounded map of eq. 16 into (gain_min, gain_max), and
    the executed twist is the servo law's with that gain (dynamics off)."""
    env = make_env(features="analytic", dynamics="off", action=action, gain_min=0.1, gain_max=3.0,
                   mix=0.5, **SMALL)
    try:
        td = env.reset()
        width = 2 if action == "mix_gain" else 1
        assert env.action_spec.shape == (1, width)
        a = torch.tensor([[0.7, -1.5]])[:, :width] if width == 2 else torch.tensor([[-1.5]])
        td["action"] = a
        out = env.step(td)["next"]
        gain = 0.1 + 2.9 * (math.atan(-1.5) / math.pi + 0.5)
        x = math.atan(0.7) / math.pi + 0.5 if width == 2 else 0.5
        assert out["gain"].item() == pytest.approx(gain, rel=1e-6)
        assert out["mix"].item() == pytest.approx(x, rel=1e-6)
        expected = control_law(td["s"].double().numpy(), td["s_star"][0].double().numpy(),
                               td["depth"].double().numpy(), env.sim.camera, x, gain, depth_star=DEPTH_STAR)
        np.testing.assert_allclose(out["twist"].double().numpy(), expected, rtol=1e-4, atol=1e-7)
    finally:
        env.close()


def test_full_observation_and_reward_terms():
    """The full observation holds eq. 15, ||L^+ e||_inf, log(||e|| / diag), the executed twist
    and its executed share; the reward's terms sum to the reward, the fluctuation term being
    minus the weight times the L1 change of the executed twist and the time term minus the step
    cost, which lowers every step's reward by exactly that against the same run without it."""
    env = make_env("random", features="analytic", seed=2, observation="full", w_fluctuation=0.5,
                   step_cost=0.25, **SMALL)
    try:
        assert env.observation_spec["observation"].shape == (1, 10)
        check_env_specs(env, seed=0)
        td = env.rollout(6, policy=_constant_policy(0.0))
        obs = td["next", "observation"][0].double()
        np.testing.assert_allclose(obs[:, 6:9], td["next", "twist"][0].double(), rtol=1e-6)
        assert (obs[:, 4] > 0).all() and ((obs[:, 9] > 0) & (obs[:, 9] < 1.5)).all()  # slip: above 1 too
        assert obs[0, 9] < 0.9  # the first command is cut by the acceleration limit
        error = torch.linalg.norm((td["next", "s"][0] - td["next", "s_star"][0]).reshape(6, -1).double(), dim=-1)
        np.testing.assert_allclose(obs[:, 5], torch.log(error / math.hypot(160, 120) + 1e-9), rtol=1e-5)
        terms = td["next", "reward_terms"][0].double()
        np.testing.assert_allclose(terms.sum(-1), td["next", "reward"][0, :, 0].double(), rtol=1e-5, atol=1e-6)
        twist = td["next", "twist"][0].double()
        change = (twist[1:] - twist[:-1]).abs().sum(-1)
        np.testing.assert_allclose(terms[1:, 2], -0.5 * change, rtol=1e-5, atol=1e-7)
        assert terms[0, 2] == 0  # the first twist of an episode has nothing to change from
        assert not td["next", "done"].any()
        np.testing.assert_allclose(terms[:, 3], -0.25)
    finally:
        env.close()
    free = make_env("random", features="analytic", seed=2, observation="full", w_fluctuation=0.5,
                    **SMALL)
    try:
        check_env_specs(free, seed=0)  # the same draws as above
        reward_free = free.rollout(6, policy=_constant_policy(0.0))["next", "reward"][0, :, 0].double()
        np.testing.assert_allclose(td["next", "reward"][0, :, 0].double() - reward_free, -0.25, rtol=1e-5)
    finally:
        free.close()


def test_preference_observation_ends_with_the_episodes_weight():
    env = make_env("random", features="analytic", seed=4, observation="preference", w_fluctuation=1.0,
                   w_fluctuation_max=3.0, batch_size=2, **SMALL)
    try:
        assert env.observation_spec["observation"].shape == (2, 11)
        check_env_specs(env, seed=0)
        td = env.rollout(3, policy=_constant_policy(0.0))
        weights = td["observation"][:, 0, -1]
        assert ((weights >= 1.0) & (weights <= 3.0)).all() and weights[0] != weights[1]
        torch.testing.assert_close(td["next", "observation"][..., -1], weights[:, None].expand(2, 3))
    finally:
        env.close()


def test_bad_gain_range_is_refused():
    with pytest.raises(ValueError, match="gain_max=0.1 is not allowed: must be > gain_min=0.2"):
        make_env(features="analytic", action="gain", gain_min=0.2, gain_max=0.1)


@pytest.mark.parametrize("features", ["analytic", "rendered"])
def test_free_camera_env_specs_and_gain_action(features):
    """The 6-DOF camera through the TorchRL env: specs, 6-component twists and poses, and the
    gain action with the full observation (7 + 6 entries)."""
    env = make_env("visp_random", features=features, seed=1, action="mix_gain", observation="full",
                   batch_size=2)
    try:
        check_env_specs(env, seed=0)
        assert env.observation_spec["observation"].shape == (2, 13)
        td = env.rollout(4, policy=_policy(lambda obs: torch.zeros(*obs.shape[:-1], 2)), break_when_any_done=False)
        assert td["next", "twist"].shape == (2, 4, 6) and td["next", "pose"].shape == (2, 4, 6)
        gain = 0.05 + (8.0 - 0.05) * 0.5
        np.testing.assert_allclose(td["next", "gain"].numpy(), gain, rtol=1e-6)
    finally:
        env.close()


def _exploration_row(robot_seed: int, k: int, width: int) -> np.ndarray:
    """Row ``k`` of a robot's exploration stream, from numpy alone: the fourth child of its
    seed's ``SeedSequence``, drawn in blocks of ``BLOCK_ROWS``."""
    from vbc_trl.sim.streams import BLOCK_ROWS

    generator = np.random.Generator(np.random.PCG64(np.random.SeedSequence(robot_seed).spawn(4)[3]))
    return generator.standard_normal(((k // BLOCK_ROWS + 1) * BLOCK_ROWS, width))[k]


def _cycle_entries(env, cycle, exploration):
    """The entries a reset or step of ``env`` reports for the loop's ``cycle`` (and the
    ``exploration`` rows), built one by one with torch from the cycle's numpy values (the env
    packs them by dtype instead)."""
    m, terms, B = cycle.measurement, cycle.terms, env.batch_size[0]
    terminated = m.lost | m.success
    values = {
        "observation": cycle.observation, "s": m.s, "depth": m.depth, "found": m.found,
        "pose": m.pose, "twist": m.twist, "mix": cycle.mix, "error_px": m.error_px,
        "cycle": m.cycle, "success": m.success, "lost": m.lost, "terminated": terminated,
        "truncated": m.truncated, "done": terminated | m.truncated,
        "s_star": np.broadcast_to(env.sim.s_star, m.s.shape),
        "gain": np.full(B, np.nan) if cycle.gain is None else cycle.gain,
        "reward_terms": np.zeros((B, 4)) if terms is None
        else np.stack([terms.error, terms.rate, terms.fluctuation, terms.time], -1),
        "exploration": exploration,
    }
    if cycle.reward is not None:
        values["reward"] = cycle.reward
    specs = {**env.observation_spec, **env.done_spec, "reward": env.reward_spec}
    return {key: torch.as_tensor(np.ascontiguousarray(value)).to(specs[key].dtype).reshape(specs[key].shape)
            for key, value in values.items()}


def _assert_entries_equal(td, expected):
    assert set(td.keys()) == set(expected)
    for key, value in expected.items():
        assert td[key].dtype == value.dtype and td[key].shape == value.shape, key
        torch.testing.assert_close(td[key], value, rtol=0, atol=0, equal_nan=True, msg=key)


def test_output_entries_are_the_loops_cycle_in_the_specs_dtypes():
    """Every entry of a reset, a step and a partial reset is the loop's cycle value in its
    spec's dtype and shape, and TorchRL's type checks pass on the output handed out unchecked."""
    env = make_env("random", features="analytic", seed=5, batch_size=4, action="mix_gain",
                   observation="full", w_fluctuation=0.2, **SMALL)
    try:
        env.run_type_checks = True
        rows = [[_exploration_row(5 + r, k, 2) for r in range(4)] for k in range(3)]
        td = env.reset()
        _assert_entries_equal(td, _cycle_entries(env, env.loop.cycle, np.stack(rows[0])))
        td["action"] = torch.tensor([[-2.0, 0.5], [0.0, -1.0], [1.5, 3.0], [0.3, 0.0]])
        out = env.step(td)["next"]
        _assert_entries_equal(out, _cycle_entries(env, env.loop.cycle, np.stack(rows[1])))
        assert torch.isfinite(out["gain"]).all()
        assert out["reward_terms"].abs().sum() > 0
        mask = torch.tensor([True, False, True, False])
        reset = env._reset(TensorDict({"_reset": mask[:, None]}, batch_size=[4]))
        drawn = np.stack([rows[2][r] if mask[r] else np.zeros(2) for r in range(4)])
        _assert_entries_equal(reset, _cycle_entries(env, env.loop.cycle, drawn))
    finally:
        env.close()


def test_training_entries_are_the_full_envs_entries_and_pass_check_env_specs():
    """``entries="training"`` writes only what the learners read, and each of those entries is
    the all-entries env's, step for step through partial resets (a second env of the same
    seed): the recipes' collectors lose nothing they use."""
    from vbc_trl.rl.env import TRAINING_ENTRIES

    def make(entries):
        return make_env("hard", features="analytic", seed=2, batch_size=4, action="mix_gain",
                        observation="full", entries=entries)

    lean, full = make("training"), make("all")
    try:
        for env in (lean, full):  # both checked, so both are seeded and stepped alike
            check_env_specs(env, seed=0)
        done_keys = {"done", "terminated", "truncated"}
        assert set(lean.observation_spec.keys()) == set(TRAINING_ENTRIES)
        policy = _policy(lambda obs: torch.tanh(obs[..., :2] * 3.0))
        a = lean.rollout(120, policy, break_when_any_done=False)
        b = full.rollout(120, policy, break_when_any_done=False)
        assert bool(a["next", "done"].any())  # the run holds partial resets
        assert set(a["next"].keys()) == set(TRAINING_ENTRIES) | done_keys | {"reward"}
        for key in (*TRAINING_ENTRIES, *done_keys):
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
            torch.testing.assert_close(a["next", key], b["next", key], rtol=0, atol=0, msg=key)
        torch.testing.assert_close(a["next", "reward"], b["next", "reward"], rtol=0, atol=0)
    finally:
        lean.close()
        full.close()
    with pytest.raises(ValueError, match="entries='some' is not allowed: choose one of all, training"):
        make_env("paper", features="analytic", entries="some")


class _TorchRLResetEnv(VisualServoEnv):
    """The env with TorchRL's own ``EnvBase.maybe_reset``: the second code path of the
    partial resets."""

    maybe_reset = EnvBase.maybe_reset


@pytest.mark.parametrize("entries,images", [("all", False), ("training", False), ("all", True)])
def test_partial_resets_match_torchrls_maybe_reset(entries, images):
    """A collector over the env gets, entry for entry and step for step through partial
    resets, the batches it gets with TorchRL's ``EnvBase.maybe_reset`` merging them (with
    every entry, the training entries, and the recorded images)."""
    from torchrl.collectors import Collector

    from vbc_trl.control.loop import make_loop
    from vbc_trl.rl.collectors import SINGLE_COLLECTOR_OPTIONS

    features, window = ("rendered", {"render_window": "target", **SMALL}) if images else ("analytic", {})

    def collect(env_class):
        loop = make_loop("hard", features, 3, batch_size=6, observation="full", **window)
        env = env_class(loop, seed=3, action="mix_gain", entries=entries, record_images=images)
        collector = Collector(env, _policy(lambda obs: torch.tanh(obs[..., :2] * 3.0)),
                              frames_per_batch=6 * 50, total_frames=6 * 150, device="cpu",
                              auto_register_policy_transforms=False, **SINGLE_COLLECTOR_OPTIONS)
        try:
            return [batch.clone() for batch in collector]
        finally:
            collector.shutdown()

    ours, torchrls = collect(VisualServoEnv), collect(_TorchRLResetEnv)
    assert sum(int(b["next", "done"].sum()) for b in ours) >= 6  # the run holds partial resets
    for a, b in zip(ours, torchrls, strict=True):
        assert set(a.keys(True, True)) == set(b.keys(True, True))
        for key in b.keys(True, True):
            torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, equal_nan=True, msg=str(key))
