"""The recipe's config check: every bad value is refused naming its key, before any heavy
import; ``vbc_trl.runs.config`` loads none of torch, tensordict, TorchRL, PyBullet or OpenCV."""

import re
import subprocess
import sys

import pytest
from factories import CONFIG_DIR, recipe_config, with_overrides
from recipe_runs import ROOT

from vbc_trl.runs.config import validate_config
from vbc_trl.store.options import OptionError


@pytest.fixture(scope="module")
def base_cfg() -> dict:
    return recipe_config()


_cfg = with_overrides


def test_default_config_is_valid(base_cfg):
    validate_config(base_cfg)


@pytest.mark.parametrize(
    "value", [{"loss.gamma": 1.0}, {"loss.gamma": 0.5}, {"optim.lr_min": 0.0},
              {"optim.lr_min": 0.5, "optim.lr_max": 0.5}, {"collector.num_workers": 1}],
    ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()),
)
def test_edge_values_are_accepted(base_cfg, value):
    validate_config(_cfg(base_cfg, **value))


@pytest.mark.parametrize(
    ("overrides", "names"),
    [
        ({"loss.gamma": 0}, ["loss.gamma"]),
        ({"loss.gamma": 0.0}, ["loss.gamma"]),
        ({"loss.gamma": 1.5}, ["loss.gamma"]),
        ({"loss.gamma": -0.1}, ["loss.gamma"]),
        ({"optim.lr_max": 0}, ["optim.lr_max"]),
        ({"optim.lr_max": -0.1}, ["optim.lr_max"]),
        ({"optim.lr_min": 1.0, "optim.lr_max": 0.5}, ["optim.lr_min", "optim.lr_max"]),
        ({"optim.lr_min": -0.001}, ["optim.lr_min"]),
        ({"collector.num_workers": 0}, ["collector.num_workers"]),
        ({"collector.num_workers": -1}, ["collector.num_workers"]),
        ({"resume": "/no/such/file.ckpt"}, ["resume"]),
    ],
    ids=lambda v: ",".join(f"{k}={x}" for k, x in v.items()) if isinstance(v, dict) else None,
)
def test_bad_values_are_rejected_naming_the_key(base_cfg, overrides, names):
    with pytest.raises(OptionError) as info:
        validate_config(_cfg(base_cfg, **overrides))
    message = str(info.value)
    assert "\n" not in message
    for name in names:
        assert name in message, message
    # the message starts with the offending key (the first one, for a pair)
    assert any(message.startswith(f"{name}=") for name in names), message


def test_missing_resume_path_message_names_the_path(base_cfg, tmp_path):
    missing = tmp_path / "nope" / "epoch_000002.ckpt"
    with pytest.raises(OptionError, match=r"^resume=") as info:
        validate_config(_cfg(base_cfg, resume=str(missing)))
    assert str(missing) in str(info.value)
    # an existing file that is not a checkpoint is rejected too, naming the key
    missing.parent.mkdir()
    missing.write_bytes(b"")
    with pytest.raises(OptionError, match=r"^resume=.*not a readable"):
        validate_config(_cfg(base_cfg, resume=str(missing)))


def test_config_error_is_a_value_error():
    assert issubclass(OptionError, ValueError)


@pytest.mark.parametrize("learner", ["reinforce", "ppo"])
def test_value_learner_defaults_are_valid_and_their_keys_checked(learner):
    cfg = recipe_config(learner)
    validate_config(cfg, learner)
    bad = [({"loss.gae_lambda": 1.5}, "loss.gae_lambda"), ({"optim.lr": 0}, "optim.lr"),
           ({"optim.anneal_lr": "yes"}, "optim.anneal_lr"), ({"critic.hidden": []}, "critic.hidden"),
           ({"critic.hidden": [64, 0]}, "critic.hidden[1]"), ({"collector.total_frames": 10}, "collector.total_frames"),
           ({"loss.critic_coeff": -1}, "loss.critic_coeff")]
    if learner == "ppo":
        bad += [({"loss.clip_epsilon": 0}, "loss.clip_epsilon"), ({"loss.mini_batch_size": 0}, "loss.mini_batch_size"),
                ({"loss.entropy_coeff": -0.1}, "loss.entropy_coeff")]
    for overrides, key in bad:
        with pytest.raises(OptionError, match="^" + re.escape(f"{key}=")):
            validate_config(with_overrides(cfg, **overrides), learner)
    with pytest.raises(OptionError, match=r"^learner="):
        validate_config(cfg, "sac")


def test_a_multirun_is_checked_job_by_job(monkeypatch):
    """``-m`` expands the sweeps into Hydra's jobs, and a bad value in any job is refused."""
    from vbc_trl.runs.cli import _sweep_combinations, load_recipe_config

    assert _sweep_combinations(["seed=0,1", "loss.gamma=0.9,0.99", "env.batch_size=4"]) == [
        ["seed=0", "loss.gamma=0.9", "env.batch_size=4"], ["seed=0", "loss.gamma=0.99", "env.batch_size=4"],
        ["seed=1", "loss.gamma=0.9", "env.batch_size=4"], ["seed=1", "loss.gamma=0.99", "env.batch_size=4"]]
    assert _sweep_combinations(["seed=range(3)"]) == [["seed=0"], ["seed=1"], ["seed=2"]]
    config_dir = str(CONFIG_DIR)
    cfg = load_recipe_config(config_dir, "ppo", ["-m", "seed=3,4"])
    assert cfg.seed == 3
    with pytest.raises(SystemExit) as exit_:
        load_recipe_config(config_dir, "ppo", ["-m", "seed=0,1", "loss.gamma=0.9,1.5"])
    assert exit_.value.code == 2



@pytest.mark.parametrize(("overrides", "key"), [
    ({"env.dynamics": "maybe"}, "env.dynamics"),
    ({"env.max_steps": 0}, "env.max_steps"),
    ({"optim.epochs": 2.5}, "optim.epochs"),
    ({"optim.epochs": "abc"}, "optim.epochs"),
    ({"optim.lr_max": float("inf")}, "optim.lr_max"),
    ({"loss.reward_scale": float("nan")}, "loss.reward_scale"),
    ({"loss.baseline": "median"}, "loss.baseline"),
    ({"loss.step_cost": -0.5}, "loss.step_cost"),
    ({"seed": "x"}, "seed"),
    ({"seed": -1}, "seed"),
    ({"loss.w_fluctuation": 1.0, "loss.w_fluctuation_max": 0.5}, "loss.w_fluctuation_max"),
    ({"env.observation": "wishes"}, "env.observation"),
    ({"eval.features": "foo"}, "eval.features"),
    ({"collector.ray_address": "nohost"}, "collector.ray_address"),
    ({"env.scenario": "moon"}, "env.scenario"),
    ({"env.action": "residual", "env.base": ""}, "env.base"),
    ({"env.action": "residual", "env.base": "a-jm"}, "env.base"),
    ({"env.action": "residual", "env.base": "a-jm@adaptive:1:2:3"}, "env.base"),
    ({"env.residual_scale": 1.0}, "env.residual_scale"),
])
def test_more_bad_values_are_refused_at_start_up_naming_the_key(base_cfg, overrides, key):
    with pytest.raises(OptionError, match=rf"^{key}="):
        validate_config(_cfg(base_cfg, **overrides))


def test_a_run_root_that_is_a_file_or_a_dangling_link_is_refused(base_cfg, tmp_path):
    (tmp_path / "file").write_text("")
    (tmp_path / "nowhere").symlink_to(tmp_path / "missing")
    for root, what in ((tmp_path / "file" / "runs", "is not a folder"),
                       (tmp_path / "nowhere", "is a symbolic link to a missing target"),
                       (tmp_path / "nowhere" / "runs", "is a symbolic link to a missing target")):
        with pytest.raises(OptionError, match=rf"^checkpoint.dir='{re.escape(str(root))}' is not allowed: .*{what}"):
            validate_config(_cfg(base_cfg, **{"checkpoint.dir": str(root)}))
    validate_config(_cfg(base_cfg, **{"checkpoint.dir": str(tmp_path / "new" / "runs")}))


def test_a_residual_action_around_a_classical_controller_is_accepted(base_cfg):
    validate_config(_cfg(base_cfg, **{"env.action": "residual", "env.base": "d-jm@adaptive:2.651:1.231:60.31"}))
    validate_config(_cfg(base_cfg, **{"env.action": "residual", "env.base": "const:0.3@1.5"}))


def test_dynamics_accepts_yaml_booleans(base_cfg):
    for value in (True, False, "on", "off"):
        validate_config(_cfg(base_cfg, **{"env.dynamics": value}))


def test_config_check_loads_no_heavy_library():
    code = ("import sys, vbc_trl.runs.config, vbc_trl.runs.cli, vbc_trl.store.options; "
            "heavy = ('torch', 'tensordict', 'torchrl', 'pybullet', 'cv2'); "
            "print(','.join(m for m in heavy if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("backend", ["", "csv", "tensorboard", "wandb", "mlflow"])
def test_every_installed_logger_backend_is_accepted(base_cfg, backend):
    validate_config(_cfg(base_cfg, **{"logger.backend": backend}))


@pytest.mark.parametrize(("backend", "package"), [("tensorboard", "tensorboard"), ("wandb", "wandb"),
                                                  ("mlflow", "mlflow")])
def test_a_logger_backend_whose_package_is_missing_is_refused_naming_its_extra(base_cfg, monkeypatch,
                                                                               backend, package):
    """A ``None`` in ``sys.modules`` is how Python marks a package as not importable."""
    monkeypatch.setitem(sys.modules, package, None)
    with pytest.raises(OptionError) as info:
        validate_config(_cfg(base_cfg, **{"logger.backend": backend}))
    assert str(info.value) == (f"logger.backend={backend!r} is not allowed: the {package} package is not "
                               f'installed (pip install "vbc-trl[{backend}]")')
    validate_config(_cfg(base_cfg, **{"logger.backend": "csv"}))  # the other backends still run


@pytest.mark.parametrize(("overrides", "key"), [
    ({"logger.backend": "neptune"}, "logger.backend"),
    ({"logger.wandb_mode": "cloud"}, "logger.wandb_mode"),
    ({"logger.project": ""}, "logger.project"),
    ({"logger.mlflow_uri": 5}, "logger.mlflow_uri"),
])
def test_bad_logger_values_are_refused_naming_the_key(base_cfg, overrides, key):
    with pytest.raises(OptionError, match=rf"^{key}="):
        validate_config(_cfg(base_cfg, **overrides))


def test_a_missing_logger_package_stops_the_recipe_before_it_builds_anything(tmp_path):
    """Through the real command line: one line naming the key and the extra, exit 2, nothing
    written, and neither torch nor the env loaded (the check runs before ``main``)."""
    code = ("import runpy, sys; sys.modules['mlflow'] = None; "
            f"sys.argv = ['ppo.py', 'logger.backend=mlflow', 'checkpoint.dir={tmp_path / 'runs'}']; "
            "import atexit; atexit.register(lambda: print('torch' in sys.modules)); "
            f"runpy.run_path({str(ROOT / 'recipes' / 'ppo.py')!r}, run_name='__main__')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "error: logger.backend='mlflow' is not allowed: the mlflow package is not installed "
        '(pip install "vbc-trl[mlflow]")']
    assert out.stdout.strip() == "False"
    assert not (tmp_path / "runs").exists()


# ------------------------------------------------------------------------------------------
# A collector batch must fit in the memory the machine has


def _meminfo(tmp_path, available_kb: int):
    path = tmp_path / "meminfo"
    path.write_text(f"MemTotal:       99999999 kB\nMemFree:          123 kB\nMemAvailable:   {available_kb} kB\n")
    return path


def test_available_memory_reads_meminfo(tmp_path):
    from vbc_trl.runs.config import available_memory

    assert available_memory(_meminfo(tmp_path, 2048)) == 2048 * 1024
    assert available_memory(tmp_path / "none") is None
    (tmp_path / "short").write_text("MemTotal: 5 kB\n")
    assert available_memory(tmp_path / "short") is None


def test_a_batch_beyond_the_available_memory_is_refused_naming_its_keys(base_cfg, tmp_path, monkeypatch):
    """The default batch (workers x robots x steps of dspg.yaml) needs some MiB: refused with
    1 MiB available, accepted with 1 GiB, and not checked where the memory is not known."""
    import vbc_trl.runs.config as config

    monkeypatch.setattr(config, "MEMINFO", _meminfo(tmp_path, 1024))
    with pytest.raises(OptionError) as info:
        validate_config(base_cfg)
    message = str(info.value)
    env, collector = base_cfg["env"], base_cfg["collector"]
    sizes = (f"env.batch_size={env['batch_size']} x collector.num_workers={collector['num_workers']}"
             f" x collector.steps_per_batch={collector['steps_per_batch']} ")
    assert message.startswith(sizes + "is not allowed: one collector batch needs about "), message
    assert message.endswith("and this machine has 0.0 GiB available"), message
    monkeypatch.setattr(config, "MEMINFO", _meminfo(tmp_path, 2**20))
    validate_config(base_cfg)
    monkeypatch.setattr(config, "MEMINFO", tmp_path / "no_meminfo")
    validate_config(_cfg(base_cfg, **{"collector.steps_per_batch": 10**12}))


def test_a_ray_batch_counts_the_gathered_frames_only(base_cfg):
    """Ray's workers hold their simulators on their own machines: the same batch needs
    ``ROBOT_BYTES`` per robot less here."""
    from vbc_trl.runs.config import ROBOT_BYTES, batch_memory

    local = batch_memory(base_cfg)
    ray = batch_memory(_cfg(base_cfg, **{"collector.backend": "ray"}))
    robots = base_cfg["collector"]["num_workers"] * base_cfg["env"]["batch_size"]
    assert local - ray == robots * ROBOT_BYTES
    doubled = batch_memory(_cfg(base_cfg, **{"collector.steps_per_batch": 2 * base_cfg["collector"]["steps_per_batch"]}))
    assert doubled - local == ray  # the frames' part doubles with the steps, the robots' does not


@pytest.mark.parametrize(("learner", "overrides"), [
    ("dspg", {}),
    ("ppo", {"env.observation": "preference", "loss.w_fluctuation_max": 5.0}),
    ("ppo", {"env.scenario": "visp_random"}),
    ("reinforce", {"env.action": "gain", "env.scenario": "paper"}),
])
def test_frame_bytes_bound_a_real_collector_batch(learner, overrides, tmp_path):
    """Every entry of a real collector batch (observation, next observation, features,
    action and its distribution, reward, done flags, the collector's own keys) per frame
    stays under ``FRAME_BYTES``, and the bound is at most 4 times what is measured."""
    from vbc_trl.rl.learners import make_models
    from vbc_trl.rl.training import make_training_collector
    from vbc_trl.runs.config import FRAME_BYTES

    cfg = with_overrides(recipe_config(learner), **{"collector.num_workers": 1, "env.batch_size": 2,
                                                    "collector.steps_per_batch": 4, **overrides})
    collector = make_training_collector(cfg, make_models(cfg, learner).actor, tmp_path, [0])
    try:
        batch = next(iter(collector))
    finally:
        collector.shutdown()
    per_frame = sum(v.numel() * v.element_size() for v in batch.values(True, True)) / batch.numel()
    assert FRAME_BYTES / 4 < per_frame <= FRAME_BYTES


@pytest.mark.parametrize("scenario", ["random", "hard", "visp_random"])
def test_robot_bytes_bound_what_the_simulator_holds_per_robot(scenario):
    """The numpy memory ``tracemalloc`` sees the simulator hold, per robot added, stays
    under ``ROBOT_BYTES`` and above half of it."""
    import gc
    import tracemalloc

    from vbc_trl.runs.config import ROBOT_BYTES
    from vbc_trl.sim.simulator import make_sim

    held = {}
    for robots in (1, 401):
        gc.collect()
        tracemalloc.start()
        sim = make_sim(scenario, "analytic", 0, batch_size=robots)
        sim.reset()
        held[robots] = tracemalloc.get_traced_memory()[0]
        tracemalloc.stop()
        sim.close()
    per_robot = (held[401] - held[1]) / 400
    assert ROBOT_BYTES / 2 < per_robot <= ROBOT_BYTES
