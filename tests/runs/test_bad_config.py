"""Every bad config value is refused at start-up through the recipes' real command lines
(``python recipes/<learner>.py OVERRIDES``): exit code 2, one stderr line that names the key,
torch never imported, nothing written.

One subprocess runs every case in turn, each through the clone's wrapper as ``python
recipes/<learner>.py`` runs it (``runpy`` with ``sys.argv`` set), with its own
``checkpoint.dir`` and working directory, and reports the exit code, stderr and whether torch
was imported; the cases share the interpreter's start-up, so the whole list takes seconds."""

from __future__ import annotations

import pytest
from recipe_runs import run_in_turn

#: ``(learner, overrides, the keys the line must name)``; the first group is the list of
#: the fault-tolerance issue, the others more values per group and learner.
CASES = {
    "dynamics_maybe": ("dspg", ["env.dynamics=maybe"], ["env.dynamics"]),
    "epochs_fraction": ("dspg", ["optim.epochs=2.5"], ["optim.epochs"]),
    "normalize_returns_maybe": ("dspg", ["loss.normalize_returns=maybe"], ["loss.normalize_returns"]),
    "hidden_empty": ("dspg", ["policy.hidden=[]"], ["policy.hidden"]),
    "appended_momentum": ("dspg", ["+optim.momentum=0.9"], ["optim.momentum"]),
    "epochs_word": ("dspg", ["optim.epochs=abc"], ["optim.epochs"]),
    "lr_max_inf": ("dspg", ["optim.lr_max=inf"], ["optim.lr_max"]),
    "reward_scale_nan": ("dspg", ["loss.reward_scale=nan"], ["loss.reward_scale"]),
    "max_steps_zero": ("dspg", ["env.max_steps=0"], ["env.max_steps"]),
    "seed_word": ("dspg", ["seed=abc"], ["seed"]),
    "hidden_word": ("dspg", ["policy.hidden=abc"], ["policy.hidden"]),
    "eval_features_foo": ("dspg", ["eval.features=foo"], ["eval.features"]),
    "steps_per_batch_float": ("dspg", ["collector.steps_per_batch=1e9"], ["collector.steps_per_batch"]),
    "steps_per_batch_memory": ("dspg", ["collector.steps_per_batch=1_000_000_000"],
                               ["env.batch_size", "collector.num_workers", "collector.steps_per_batch", "GiB"]),
    "batch_size_float": ("dspg", ["env.batch_size=1e8"], ["env.batch_size"]),
    "batch_size_bound": ("dspg", ["env.batch_size=100_000_000"], ["env.batch_size"]),
    # DSPG, more per group
    "forced_key": ("dspg", ["++optim.lr=0.1"], ["optim.lr"]),
    "unknown_group": ("dspg", ["+model.depth=3"], ["model"]),
    "group_as_value": ("dspg", ["env=3"], ["env"]),
    "hidden_fraction": ("dspg", ["policy.hidden=[64,1.5]"], ["policy.hidden[1]"]),
    "action_unknown": ("dspg", ["env.action=speed"], ["env.action"]),
    "gain_negative": ("dspg", ["env.gain=-1"], ["env.gain"]),
    "workers_word": ("dspg", ["collector.num_workers=two"], ["collector.num_workers"]),
    "grad_norm_word": ("dspg", ["optim.max_grad_norm=abc"], ["optim.max_grad_norm"]),
    "checkpoint_every_zero": ("dspg", ["checkpoint.every=0"], ["checkpoint.every"]),
    "logger_unknown": ("dspg", ["logger.backend=neptune"], ["logger.backend"]),
    "eval_episodes_zero": ("dspg", ["eval.episodes=0"], ["eval.episodes"]),
    "sweep_bad_job": ("dspg", ["-m", "seed=0,1,x"], ["seed"]),
    # PPO and REINFORCE
    "ppo_sweep_bad_job": ("ppo", ["-m", "seed=0,1", "loss.gamma=0.9,nan"], ["loss.gamma"]),
    "ppo_appended_key": ("ppo", ["+critic.activation=relu"], ["critic.activation"]),
    "ppo_critic_layer_zero": ("ppo", ["critic.hidden=[64,0]"], ["critic.hidden[1]"]),
    "ppo_clip_one": ("ppo", ["loss.clip_epsilon=1"], ["loss.clip_epsilon"]),
    "ppo_epochs_fraction": ("ppo", ["loss.ppo_epochs=1.5"], ["loss.ppo_epochs"]),
    "ppo_anneal_sometimes": ("ppo", ["optim.anneal_lr=sometimes"], ["optim.anneal_lr"]),
    "ppo_optimizer_unknown": ("ppo", ["optim.name=rmsprop"], ["optim.name"]),
    "ppo_dspg_key": ("ppo", ["optim.epochs=10"], ["optim.epochs"]),
    # the seeds of a batched job
    "seeds_empty": ("ppo", ["seeds=[]"], ["seeds"]),
    "seeds_twice": ("ppo", ["seeds=[1,1]"], ["seeds", "seed 1"]),
    "seeds_and_seed": ("ppo", ["seeds=[0]", "seed=3"], ["seeds", "seed="]),
    "seeds_negative": ("reinforce", ["seeds=[0,-2]"], ["seeds"]),
    "seeds_word": ("ppo", ["seeds=[0,x]"], ["seeds"]),
    "seeds_memory": ("ppo", ["seeds=[0,1,2,3,4,5,6,7]", "env.batch_size=10_000", "collector.steps_per_batch=10_000"],
                     ["seeds", "8 seeds", "env.batch_size", "GiB"]),
    "seeds_dspg": ("dspg", ["seeds=[0,1]"], ["seeds", "dspg"]),
    "seeds_wandb": ("ppo", ["seeds=[0,1]", "logger.backend=wandb"], ["logger.backend", "seeds"]),
    "seeds_sweep": ("ppo", ["-m", "seed=0,1", "seeds=[2,3]"], ["seeds", "seed="]),
    "ppo_batch_memory": ("ppo", ["collector.steps_per_batch=10_000_000", "collector.total_frames=1_000_000_000"],
                         ["env.batch_size", "collector.num_workers", "collector.steps_per_batch"]),
    "reinforce_frames_float": ("reinforce", ["collector.total_frames=1e6"], ["collector.total_frames"]),
    "reinforce_lambda_nan": ("reinforce", ["loss.gae_lambda=nan"], ["loss.gae_lambda"]),
    "reinforce_ppo_key": ("reinforce", ["+loss.clip_epsilon=0.2"], ["loss.clip_epsilon"]),
    "reinforce_backend_unknown": ("reinforce", ["collector.backend=slurm"], ["collector.backend"]),
}

@pytest.fixture(scope="module")
def refusals(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("bad_config")
    return run_in_turn(root, {name: (learner, overrides) for name, (learner, overrides, _) in CASES.items()})


@pytest.mark.parametrize("case", list(CASES))
def test_a_bad_value_is_refused_at_start_up_naming_its_key(refusals, case):
    _, overrides, keys = CASES[case]
    result = refusals[case]
    assert result["code"] == 2, result
    lines = result["stderr"].splitlines()
    assert len(lines) == 1, result["stderr"]
    assert lines[0].startswith("error: ") and "Traceback" not in lines[0]
    assert lines[0].startswith(f"error: {keys[0]}") or lines[0].startswith("error: bad override"), lines[0]
    for key in keys:
        assert key in lines[0], lines[0]
    assert " is not allowed" in lines[0] or "Could not override" in lines[0], lines[0]
    assert not result["torch"], "torch was imported before the refusal"
    assert result["stdout"] == ""
    assert result["written"] == [], result["written"]
