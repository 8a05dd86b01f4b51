"""The Gymnasium env: Gymnasium's own checker first; then, as a second code path, the TorchRL
env of batch 1 (same scenario, seed, options and actions) giving the same episodes with the
disturbances on; Gymnasium's seeding rules; the info against the episode's record; and the
one-line errors on bad arguments."""

import math
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.seeding import np_random

import vbc_trl  # noqa: F401  (registers vbc_trl/VisualServo-v0)
from vbc_trl.evaluation.metrics import velocity_fluctuation
from vbc_trl.gymnasium_env import servo_env
from vbc_trl.gymnasium_env.registration import ENV_ID
from vbc_trl.gymnasium_env.scoring import gym_episodes
from vbc_trl.rl.env import make_env

#: the base controller of the residual cases (the tuned adaptive gain of visp_random)
RESIDUAL_BASE = "a-jm@adaptive:5.228:2.749:42.09"
#: check_env's warnings an unbounded observation (eq. 15's rates, the twist) must give
INFINITE_OBSERVATION = ("A Box observation space minimum value is -infinity",
                        "A Box observation space maximum value is infinity")


@pytest.mark.parametrize("scenario,action,observation", [
    ("paper", "mix", "paper"), ("hard", "mix_gain", "full"), ("visp_random", "gain", "preference"),
    ("visp_random", "residual", "full"),
])
def test_gymnasium_check_env_passes_with_no_other_warning(scenario, action, observation):
    extra = {"w_fluctuation_max": 2.0} if observation == "preference" else {}
    if action == "residual":
        extra["base"] = RESIDUAL_BASE
    env = gymnasium.make(ENV_ID, scenario=scenario, action=action, observation=observation, **extra)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(env.unwrapped)
        others = [str(w.message) for w in caught
                  if not any(text in str(w.message) for text in INFINITE_OBSERVATION)]
        assert others == []
        size = {"paper": 4, "full": 7 + 3, "preference": 8 + 3}[observation]
        if scenario == "visp_random":
            size += 3  # the free camera's twist has 6 components
        assert env.observation_space.shape == (size,) and env.observation_space.dtype == np.float32
        assert env.action_space.shape == (2 if action in ("mix_gain", "residual") else 1,)
        assert (env.action_space.low == -1).all() and (env.action_space.high == 1).all()
    finally:
        env.close()


def _torchrl_actions(seed: int, width: int, steps: int) -> np.ndarray:
    """A state-free sequence of TorchRL actions ``a`` (float32), spread over mixes and gains."""
    return np.random.default_rng(seed).normal(0.0, 1.5, (steps, width)).astype(np.float32)


def _gym_episode(env, actions, seed):
    obs, info = env.reset(seed=seed)
    observations, rewards, ends = [obs], [], []
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(2.0 * np.arctan(a.astype(np.float64)) / math.pi)
        observations.append(obs)
        rewards.append(reward)
        ends.append((terminated, truncated))
        if terminated or truncated:
            break
    return np.array(observations), np.array(rewards), ends, info


def _torchrl_episode(env, actions):
    td = env.reset()
    observations, rewards, ends = [td["observation"][0].numpy()], [], []
    for a in actions:
        td["action"] = torch.from_numpy(a[None])
        out = env.step(td)["next"]
        observations.append(out["observation"][0].numpy())
        rewards.append(out["reward"].item())
        ends.append((out["terminated"].item(), out["truncated"].item()))
        if out["done"].item():
            break
        td = out
    return np.array(observations), np.array(rewards), ends


@pytest.mark.parametrize("scenario,action,observation,options", [
    ("hard", "mix_gain", "full", {"w_fluctuation": 0.5, "step_cost": 0.1}),
    ("visp_random", "mix", "paper", {}),
    ("hard", "gain", "preference", {"w_fluctuation_max": 3.0, "mix": 0.5}),
    ("visp_random", "residual", "full", {"base": RESIDUAL_BASE, "residual_scale": 3.0}),
])
def test_same_episodes_as_the_torchrl_env(scenario, action, observation, options):
    """Two whole episodes in a row (the second from the continued streams), disturbances on:
    the same observations, rewards and ends, to the bit; the TorchRL action ``a`` is the
    Gymnasium action ``2 atan(a) / pi`` (``(1 + u) / 2`` is then ``atan(a) / pi + 0.5`` exactly,
    the scalings by 2 being exact)."""
    kwargs = dict(action=action, observation=observation, **options)
    seed = 11
    gym_env = gymnasium.make(ENV_ID, scenario=scenario, features="analytic", **kwargs)
    torch_env = make_env(scenario, "analytic", seed, **kwargs)
    try:
        width = gym_env.action_space.shape[0]
        for episode in range(2):
            actions = _torchrl_actions(episode, width, 400)
            gym_obs, gym_rewards, gym_ends, _ = _gym_episode(gym_env, actions, seed if episode == 0 else None)
            rl_obs, rl_rewards, rl_ends = _torchrl_episode(torch_env, actions)
            assert gym_ends == rl_ends and any(gym_ends[-1])
            assert gym_obs.dtype == np.float32 and gym_obs.shape == rl_obs.shape
            np.testing.assert_array_equal(gym_obs, rl_obs)
            # the TorchRL reward is float32, the Gymnasium one a Python float
            np.testing.assert_array_equal(gym_rewards.astype(np.float32), rl_rewards.astype(np.float32))
    finally:
        gym_env.close()
        torch_env.close()


def test_seeding_follows_gymnasium():
    env = gymnasium.make(ENV_ID, scenario="random")
    other = gymnasium.make(ENV_ID, scenario="random")
    try:
        a = [env.reset(seed=4)[0], env.reset()[0], env.reset()[0]]
        b = [other.reset(seed=4)[0], other.reset()[0], other.reset()[0]]
        np.testing.assert_array_equal(np.array(a), np.array(b))  # same seed, same episodes
        assert not np.array_equal(a[0], a[1]) and not np.array_equal(a[1], a[2])  # streams go on
        assert not np.array_equal(env.reset(seed=5)[0], a[0])
    finally:
        env.close()
        other.close()


def test_the_first_unseeded_reset_draws_from_np_random():
    envs = [gymnasium.make(ENV_ID, scenario="random") for _ in range(3)]
    try:
        for env, seed in zip(envs, (9, 9, 10), strict=True):
            env.unwrapped.np_random, _ = np_random(seed)
        first = [env.reset()[0] for env in envs]
        np.testing.assert_array_equal(first[0], first[1])
        assert not np.array_equal(first[0], first[2])
    finally:
        for env in envs:
            env.close()


def test_info_matches_the_recorded_episode():
    """``info`` at the episode's end against its ``EpisodeRecord`` (``gym_episodes``, same seed
    and actions): cycles, success, the fluctuation metric, the rewards; on every step that did
    not fail, the reward terms sum to the reward."""
    env = gymnasium.make(ENV_ID, scenario="hard", action="mix_gain", observation="full",
                         w_fluctuation=0.3, step_cost=0.2)
    action = np.array([0.1, 0.2], np.float32)
    try:
        env.reset(seed=2)
        steps = []
        while True:
            _, reward, terminated, truncated, info = env.step(action)
            steps.append((reward, truncated, info))
            if terminated or truncated:
                break
        (record,) = gym_episodes(env, lambda obs: action, 1, seed=2)
        last = steps[-1][2]
        assert last["cycles"] == record.cycles == len(steps) > 1
        assert last["success"] == record.success and last["lost"] == record.lost
        assert last["fluctuation"] == pytest.approx(velocity_fluctuation(record), rel=1e-12)
        assert last["fluctuation"] > 0
        np.testing.assert_array_equal(record.reward, [reward for reward, _, _ in steps])
        for reward, truncated, info in steps:
            if not (info["lost"] or truncated):
                terms = (info["reward_error"] + info["reward_rate"] + info["reward_fluctuation"]
                         + info["reward_time"])
                assert terms == pytest.approx(reward, rel=1e-9)
    finally:
        env.close()


@pytest.mark.parametrize("kwargs,message", [
    ({"scenario": "nope"}, "scenario 'nope' is not known"),
    ({"features": "nope"}, "features='nope' is not allowed"),
    ({"action": "nope"}, "action='nope' is not allowed: choose one of mix, gain, mix_gain"),
    ({"observation": "nope"}, "observation='nope' is not allowed: choose one of paper, full, preference"),
    ({"gain_min": 2.0, "gain_max": 1.0}, "gain_max=1.0 is not allowed: must be > gain_min=2.0"),
    ({"nope": 1}, "unknown option.s. nope: allowed are"),
    ({"render_mode": "ansi"}, "render_mode='ansi' is not allowed: choose None or rgb_array"),
])
def test_bad_arguments_raise_one_value_error(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gymnasium.make(ENV_ID, **kwargs)


def test_bad_action_and_reset_option_are_refused():
    env = gymnasium.make(ENV_ID, action="mix_gain").unwrapped
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match=r"an action of shape \(1,\) is not allowed: must be \(2,\)"):
            env.step(np.zeros(1, np.float32))
        with pytest.raises(ValueError, match="reset option.s. 'nope' not allowed: allowed are start_pose"):
            env.reset(options={"nope": 1})
    finally:
        env.close()


def test_render_draws_the_current_and_desired_features_where_they_are():
    env = gymnasium.make(ENV_ID, scenario="random", render_mode="rgb_array", width=160, height=120)
    try:
        env.reset(seed=1)
        env.step(np.zeros(1, np.float32))
        image = env.render()
        assert image.shape == (120, 160, 3) and image.dtype == np.uint8
        m, servo = env.unwrapped.loop.cycle.measurement, env.unwrapped
        assert m.found[0].all()
        for u, v in m.s[0]:
            np.testing.assert_array_equal(image[round(v), round(u)], servo_env.CURRENT_RGB)
        for u, v in servo.loop.sim.s_star:  # the ring passes RENDER_RADIUS_PX to the right
            np.testing.assert_array_equal(image[round(v), round(u) + servo_env.RENDER_RADIUS_PX],
                                          servo_env.DESIRED_RGB)
        assert (image == servo_env.RENDER_BACKGROUND).all(axis=-1).mean() > 0.9
    finally:
        env.close()


def test_start_pose_option_is_the_episodes_start():
    env = gymnasium.make(ENV_ID, scenario="random")
    try:
        env.reset(seed=0, options={"start_pose": [0.1, 0.2, 0.3]})
        np.testing.assert_allclose(env.unwrapped.loop.cycle.measurement.pose[0], [0.1, 0.2, 0.3])
    finally:
        env.close()
