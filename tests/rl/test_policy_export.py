"""The exported policy and controller (vbc_trl.rl.policy_export): the torch.export program and
the ONNX policy give the actor's deterministic action, and the ServoController fed the
measurements the env gave its policy commands the env's twists, cycle for cycle, over whole
episodes with disturbances on (planar and 6-DOF; mix, gain, mix_gain and residual actions; paper, full
and preference observations); a failed check writes nothing."""

import json

import numpy as np
import pytest
import torch
from factories import policy_checkpoint
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from vbc_trl.deploy.controller import ServoController
from vbc_trl.deploy.spec import ControllerSpec
from vbc_trl.rl import policy_export
from vbc_trl.rl.checkpoint import actor_from_checkpoint
from vbc_trl.rl.env import make_env
from vbc_trl.rl.policy_export import PROGRAM_FILE, export_checkpoint, onnx_difference

#: name -> (learner, env overrides): planar and free camera, the paper's and the full
#: observation and the preference observation, the mix, the gain, both, and a residual
CASES = {
    "hard_dspg_mix_full": ("dspg", {"scenario": "hard", "action": "mix", "observation": "full"}),
    "hard_ppo_mix_gain_full": ("ppo", {"scenario": "hard", "action": "mix_gain", "observation": "full"}),
    "visp_random_ppo_mix_gain_full": ("ppo", {"scenario": "visp_random", "action": "mix_gain",
                                              "observation": "full"}),
    "visp_random_reinforce_mix_paper": ("reinforce", {"scenario": "visp_random", "action": "mix",
                                                      "observation": "paper"}),
    "hard_ppo_gain_preference": ("ppo", {"scenario": "hard", "action": "gain", "observation": "preference"}),
    "visp_random_ppo_residual_full": ("ppo", {"scenario": "visp_random", "action": "residual", "observation": "full",
                                              "base": "a-jm@adaptive:5.228:2.749:42.09"}),
}
#: each episode draws its fluctuation weight in [0, 20] (what the preference observation shows)
LOSS = {"loss.w_fluctuation_max": 20.0}
TWIST_TOLERANCE = 1e-5


@pytest.fixture(scope="module", params=sorted(CASES))
def exported(request, tmp_path_factory):
    learner, env = CASES[request.param]
    root = tmp_path_factory.mktemp(request.param)
    checkpoint = policy_checkpoint(root / "policy.ckpt", learner, seed=3, weight_scale=2.0, overrides=LOSS,
                                   features="analytic", dynamics="on", **env)
    return checkpoint, export_checkpoint(checkpoint, root / "exported")


def _episode(checkpoint, seed: int):
    """One deterministic episode of the checkpoint's policy in the env it was trained on: per
    cycle, the measurement the policy was given (float64, as the loop made it), the
    observation it saw (float32), the twist the env then commanded, and the mix and gain; and
    the episode's fluctuation weight."""
    actor, meta = actor_from_checkpoint(checkpoint)
    env = make_env(**{**meta["make_env"], "batch_size": 1}, seed=seed)
    commands = []
    sim_step = env.sim.step

    def recording_step(command):
        commands.append(command[0].copy())
        return sim_step(command)

    env.sim.step = recording_step
    cycles = []
    try:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            td = env.reset()
            weight = float(env.loop.signals.weights[0])
            while True:
                measurement = env.loop.cycle.measurement
                observation = td["observation"][0].numpy().copy()
                td = env.step(actor(td))
                step = td["next"]
                cycles.append({"s": measurement.s[0].copy(), "depth": measurement.depth[0].copy(),
                               "found": measurement.found[0].copy(), "twist": measurement.twist[0].copy(),
                               "observation": observation, "command": commands[-1],
                               "mix": float(step["mix"][0, 0]), "gain": float(step["gain"][0, 0])})
                if bool(step["done"].any()):
                    break
                td = step_mdp(td)
    finally:
        env.close()
    return cycles, weight


def test_the_controller_commands_the_envs_twist_cycle_for_cycle(exported):
    checkpoint, folder = exported
    controller = ServoController.load(folder)
    for seed in (0, 1):
        cycles, weight = _episode(checkpoint, seed)
        assert len(cycles) >= 10
        controller.reset(weight)
        mixes, gains = [], []
        for k, cycle in enumerate(cycles):
            command = controller.step(cycle["s"], cycle["depth"], found=cycle["found"], twist=cycle["twist"])
            np.testing.assert_allclose(command.observation, cycle["observation"], rtol=1e-6, atol=1e-6,
                                       err_msg=f"observation of cycle {k}")
            np.testing.assert_allclose(command.twist, cycle["command"], rtol=0, atol=TWIST_TOLERANCE,
                                       err_msg=f"twist of cycle {k}")
            np.testing.assert_allclose([command.mix, command.gain], [cycle["mix"], cycle["gain"]],
                                       rtol=1e-6, err_msg=f"mix and gain of cycle {k}")
            mixes.append(command.mix)
            gains.append(command.gain)
        # the policy's choice depends on the state: a constant would not test the observation
        spec = controller.spec
        chosen = gains if spec.action == "gain" else mixes
        assert np.ptp(chosen) > 1e-3
        assert np.ptp(gains) > 1e-3 or spec.action == "mix"


def test_the_program_and_the_onnx_policy_give_the_deterministic_action(exported):
    checkpoint, folder = exported
    actor, meta = actor_from_checkpoint(checkpoint)
    assert onnx_difference(actor, folder / "policy.onnx", meta["observation_dim"], seed=7) <= 1e-6
    program = torch.export.load(folder / PROGRAM_FILE).module()
    for batch in (1, 5):  # a dynamic batch
        observation = torch.randn(batch, meta["observation_dim"], generator=torch.Generator().manual_seed(batch))
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            expected = actor(TensorDict(observation=observation, batch_size=[batch]))["action"]
            torch.testing.assert_close(program(observation), expected, rtol=0, atol=1e-7)


def test_controller_json_describes_the_training_env(exported):
    checkpoint, folder = exported
    _, meta = actor_from_checkpoint(checkpoint)
    spec = ControllerSpec.read(folder)
    trained = meta["make_env"]
    env = make_env(**{**trained, "batch_size": 1})
    try:
        assert (spec.observation, spec.action) == (trained["observation"], trained["action"])
        assert (spec.gain, spec.gain_min, spec.gain_max, spec.mix) == (
            trained["gain"], trained["gain_min"], trained["gain_max"], trained["mix"])
        assert spec.twist_dim == (6 if trained["scenario"] == "visp_random" else 3)
        np.testing.assert_array_equal(spec.s_star, env.sim.s_star)
        np.testing.assert_array_equal(spec.depth_star, env.sim.depth_star)
        assert spec.source["scenario"] == trained["scenario"]
    finally:
        env.close()
    assert json.loads((folder / "controller.json").read_text())["policy"] == "policy.onnx"


def test_a_failed_onnx_check_writes_nothing(tmp_path, monkeypatch):
    checkpoint = policy_checkpoint(tmp_path / "policy.ckpt", "dspg", scenario="paper", features="analytic")
    tmp_path = tmp_path / "exports"
    out = tmp_path / "out"
    out.mkdir(parents=True)
    (out / "keep.txt").write_text("earlier export")
    monkeypatch.setattr(policy_export, "onnx_difference", lambda *a, **k: 1e-3)
    with pytest.raises(RuntimeError, match="differs from the torch policy by 0.001"):
        export_checkpoint(checkpoint, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    assert [p.name for p in out.iterdir()] == ["keep.txt"]
