"""A real external client: Stable-Baselines3 PPO trains on the registered env for a few
thousand steps, and its deterministic policy is scored two ways on the same seeded episodes:
by ``gym_episodes`` and the evaluation's ``summarise`` (what ``recipes/evaluate.py`` prints),
and by SB3's own ``evaluate_policy`` through a ``Monitor``-wrapped ``DummyVecEnv``. Both must
see the same episodes; how well PPO learned is not asserted."""

import gymnasium
import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure

import vbc_trl  # noqa: F401  (registers vbc_trl/VisualServo-v0)
from vbc_trl.evaluation.metrics import summarise
from vbc_trl.gymnasium_env.registration import ENV_ID
from vbc_trl.gymnasium_env.scoring import gym_episodes

KWARGS = dict(scenario="random", features="analytic", max_steps=100)
EPISODES, EVAL_SEED = 4, 100


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    env = gymnasium.make(ENV_ID, **KWARGS)
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=2, seed=0, device="cpu")
    # SB3's default logger makes a folder in the system's temp dir; this one is pytest's
    model.set_logger(configure(str(tmp_path_factory.mktemp("sb3_log")), []))
    model.learn(total_timesteps=2048)
    env.close()
    return model


def test_sb3_ppo_scored_by_the_evaluation_metrics_and_by_sb3(model):
    env = gymnasium.make(ENV_ID, **KWARGS)
    try:
        records = gym_episodes(env, lambda obs: model.predict(obs, deterministic=True)[0], EPISODES,
                               seed=EVAL_SEED, method="SB3-PPO")
    finally:
        env.close()
    for record in records:
        record.validate()
        assert record.success + record.lost + record.truncated == 1
        assert ((record.mix >= 0) & (record.mix <= 1)).all()
    summary = summarise(records, seed=0)
    assert summary["method"] == "SB3-PPO" and summary["episodes"] == EPISODES

    vec_env = make_vec_env(ENV_ID, n_envs=1, env_kwargs=KWARGS)  # Monitor-wrapped
    vec_env.seed(EVAL_SEED)
    successes = []

    def at_episode_end(locals_, _globals):
        if locals_["done"]:
            successes.append(locals_["info"]["is_success"])

    returns, lengths = evaluate_policy(model, vec_env, n_eval_episodes=EPISODES, deterministic=True,
                                       return_episode_rewards=True, callback=at_episode_end)
    vec_env.close()
    assert lengths == [record.cycles for record in records]
    np.testing.assert_allclose(returns, [record.reward.sum() for record in records], rtol=1e-6)
    assert sum(successes) == summary["successes"]
    assert summary["success_rate"] == pytest.approx(np.mean(successes))
