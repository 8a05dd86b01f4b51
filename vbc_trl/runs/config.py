"""The training recipes' config check. Light on purpose (the standard library,
``vbc_trl.store.options`` and the schema's dataclasses only; no torch, TorchRL, PyBullet or OpenCV,
and numpy only to parse a ``residual`` action's base controller): a recipe runs it before
its heavy imports, so a bad value exits at once.

``validate_config(cfg, learner)`` checks what the schema's types cannot say
(``vbc_trl.runs.schema``: Hydra has checked the types while composing): that no key lies beyond
the schema, the bounds and option lists of the keys every recipe shares (``env``,
``collector``, the reward's ``loss`` keys, ``policy``, ``checkpoint``, ``logger``, ``eval``,
``resume``) and of the learner's (``options.LEARNERS``), and that a collector batch fits in
the memory the machine has (``batch_memory``)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ..store import options
from ..store.options import OptionError
from .schema import unknown_keys

#: Robots one env instance steps at most: each robot's random streams are built one by one
#: (about 0.3 ms a robot on a planar scenario, 3 ms on ``visp_random``), so that a larger
#: batch would start in minutes; more workers scale further.
MAX_ROBOTS_PER_ENV = 10_000
#: Bytes of one frame of a collector batch (the training entries of the observation and the
#: next one, the action and its distribution, reward, done flags, the trajectory ids), rounded
#: up over the scenario kinds, observations and actions (86 to 170 measured);
#: ``tests/runs/test_config.py`` measures real batches against it.
FRAME_BYTES = 320
#: Bytes the simulator holds per robot (its three random streams, a block of noise rows,
#: poses and dynamics state), rounded up over the shipped scenarios; measured the same way.
ROBOT_BYTES = 20_000
#: Where Linux tells the memory that can be had without swapping (``MemAvailable``).
MEMINFO = Path("/proc/meminfo")


def validate_config(cfg: Mapping, learner: str = "dspg") -> None:
    """Check every value the recipe of ``learner`` uses; raise ``OptionError`` naming the
    first bad key."""
    options.choice("learner", learner, options.LEARNERS)
    unknown = next(unknown_keys(cfg, learner), None)
    if unknown:
        key, value, allowed = unknown
        raise OptionError(f"{key}={value!r} is not allowed: no such key (allowed here: {', '.join(allowed)})")
    options.integer("seed", cfg["seed"], minimum=0)
    _check_seeds(cfg.get("seeds"), learner)
    _check_env(cfg["env"])
    _check_collector(cfg["collector"])
    _check_batch_memory(cfg)
    loss = cfg["loss"]
    options.gamma(loss["gamma"], "loss.gamma")
    options.number("loss.reward_scale", loss["reward_scale"])
    options.number("loss.failure_reward", loss["failure_reward"])
    w_fluctuation = options.number("loss.w_fluctuation", loss["w_fluctuation"], low=0.0)
    if loss["w_fluctuation_max"] not in (None, ""):
        options.number("loss.w_fluctuation_max", loss["w_fluctuation_max"], low=w_fluctuation)
    options.number("loss.step_cost", loss["step_cost"], low=0.0)
    options.layers("policy.hidden", cfg["policy"]["hidden"])
    options.number("policy.std", cfg["policy"]["std"], low=0.0, low_open=True)
    _LEARNER_CHECKS[learner](cfg)
    options.integer("checkpoint.every", cfg["checkpoint"]["every"], minimum=1)
    options.integer("checkpoint.keep_last", cfg["checkpoint"]["keep_last"], minimum=0)
    _check_run_root(str(cfg["checkpoint"]["dir"]))
    key = options.required_key(cfg["checkpoint"]["signing_key"], cfg["checkpoint"]["require_signature"])
    _check_logger(cfg["logger"])
    if num_seeds(cfg) > 1 and cfg["logger"]["backend"] in ONE_RUN_PER_PROCESS:
        raise OptionError(f"logger.backend={cfg['logger']['backend']!r} is not allowed with several seeds: its "
                          "client logs one run per process; use csv or tensorboard, or one job per seed (-m seed=...)")
    ev = cfg["eval"]
    options.integer("eval.every", ev["every"], minimum=0)
    options.integer("eval.episodes", ev["episodes"], minimum=1)
    options.choice("eval.features", ev["features"], options.FEATURE_MODES)
    options.choice("eval.scenario", ev["scenario"], options.scenario_names())
    if cfg["resume"]:
        _check_resume(str(cfg["resume"]), learner, cfg, key)


#: Seeds one batched job trains at most: each adds its robots to every worker's env and its
#: networks to every update; a sweep over more is a multirun.
MAX_SEEDS = 64


def _check_seeds(seeds, learner: str) -> None:
    """``seeds``: null, or distinct seeds >= 0, at least one, for a learner that trains on
    collector batches."""
    if seeds is None:
        return
    shown = f"seeds={list(seeds)!r}".replace(" ", "")
    if learner == "dspg":
        raise OptionError(f"{shown} is not allowed for dspg: it learns from whole episodes, one seed per run "
                          "(seed=N; a sweep: -m seed=0,1,2)")
    if not len(seeds):
        raise OptionError(f"{shown} is not allowed: give at least one seed, or seeds=null for the one seed of seed")
    if len(seeds) > MAX_SEEDS:
        raise OptionError(f"{shown} is not allowed: at most {MAX_SEEDS} seeds in one job")
    for seed in seeds:
        options.integer("seeds", seed, minimum=0)
    repeated = sorted({s for s in seeds if list(seeds).count(s) > 1})
    if repeated:
        raise OptionError(f"{shown} is not allowed: seed {repeated[0]} is given twice; the seeds must differ")


#: Loggers whose client holds one active run per process, so that a job of several seeds
#: cannot give each seed its own.
ONE_RUN_PER_PROCESS = ("wandb", "mlflow")


def num_seeds(cfg: Mapping) -> int:
    """The seeds a job trains side by side: ``len(seeds)``, or 1."""
    return 1 if cfg.get("seeds") is None else len(cfg["seeds"])


def run_seeds(cfg: Mapping) -> list[int]:
    """The seeds a job trains, in order: ``seeds``, or ``[seed]``."""
    return [int(cfg["seed"])] if cfg.get("seeds") is None else [int(s) for s in cfg["seeds"]]


def _check_env(env: Mapping) -> None:
    options.choice("env.scenario", env["scenario"], options.scenario_names())
    options.choice("env.features", env["features"], options.FEATURE_MODES)
    options.integer("env.batch_size", env["batch_size"], minimum=1, maximum=MAX_ROBOTS_PER_ENV)
    options.dynamics_switch(env["dynamics"], "env.dynamics")
    options.number("env.gain", env["gain"], low=0.0)
    options.integer("env.max_steps", env["max_steps"], minimum=1)
    options.choice("env.action", env["action"], options.ACTIONS)
    options.choice("env.observation", env["observation"], options.OBSERVATIONS)
    gain_min = options.number("env.gain_min", env["gain_min"], low=0.0)
    if options.number("env.gain_max", env["gain_max"]) <= gain_min:
        raise OptionError(f"env.gain_max={env['gain_max']!r} is not allowed: must be > env.gain_min={gain_min:g}")
    options.number("env.mix", env["mix"], low=0.0, high=1.0)
    options.number("env.residual_scale", env["residual_scale"], low=1.0, low_open=True)
    if env["action"] == "residual":  # the one check that imports numpy: it parses the base's name
        from ..control.actions import residual_base

        residual_base(env["base"], "env.base")


def _check_run_root(path: str) -> None:
    """``checkpoint.dir`` must be a folder or a path one can make: not a file, and not a
    symbolic link to nowhere (the run folder is made below it before the run starts)."""
    root = Path(path)
    for part in (root, *root.parents):
        if part.is_symlink() and not part.exists():
            raise OptionError(f"checkpoint.dir={path!r} is not allowed: {str(part)!r} is a symbolic link "
                              "to a missing target; give a folder, or a path to make one at")
        if part.exists():
            if not part.is_dir():
                raise OptionError(f"checkpoint.dir={path!r} is not allowed: {str(part)!r} is not a folder")
            return


def _check_collector(col: Mapping) -> None:
    options.integer("collector.num_workers", col["num_workers"], minimum=1)
    options.choice("collector.backend", col["backend"], options.COLLECTOR_BACKENDS)
    options.ray_address(col.get("ray_address"), "collector.ray_address")
    options.number("collector.cpus_per_worker", col.get("cpus_per_worker", 1), low=0.0, low_open=True)
    options.integer("collector.max_restarts", col.get("max_restarts", 0), minimum=0)
    options.integer("collector.steps_per_batch", col["steps_per_batch"], minimum=1)


def _check_logger(logger: Mapping) -> None:
    options.logger_backend(logger["backend"], "logger.backend")
    if not isinstance(logger["project"], str) or not logger["project"]:
        raise OptionError(f"logger.project={logger['project']!r} is not allowed: must be a non-empty name")
    options.choice("logger.wandb_mode", logger["wandb_mode"], options.WANDB_MODES)
    if not isinstance(logger["mlflow_uri"] or "", str):
        raise OptionError(f"logger.mlflow_uri={logger['mlflow_uri']!r} is not allowed: must be a tracking URI, "
                          "or empty for <run>/mlflow.db")


def _check_grad_norm(optim: Mapping) -> None:
    if optim["max_grad_norm"] not in (None, ""):
        options.number("optim.max_grad_norm", optim["max_grad_norm"], low=0.0, low_open=True)


def _check_dspg(cfg: Mapping) -> None:
    loss, optim = cfg["loss"], cfg["optim"]
    options.boolean("loss.normalize_returns", loss["normalize_returns"])
    options.loss_baseline(loss["baseline"], "loss.baseline")
    lr_max = options.number("optim.lr_max", optim["lr_max"], low=0.0, low_open=True)
    if options.number("optim.lr_min", optim["lr_min"], low=0.0) > lr_max:
        raise OptionError(f"optim.lr_min={optim['lr_min']!r} is not allowed: must lie in "
                          f"[0, optim.lr_max={lr_max:g}]")
    options.choice("optim.name", optim["name"], options.OPTIMIZERS)
    options.integer("optim.epochs", optim["epochs"], minimum=1)
    _check_grad_norm(optim)
    options.number("policy.std_final", cfg["policy"]["std_final"], low=0.0, low_open=True)
    options.integer("collector.episodes_per_epoch", cfg["collector"]["episodes_per_epoch"], minimum=1)


def _check_value_learner(cfg: Mapping) -> None:
    """What REINFORCE and PPO share: the critic, GAE's lambda, Adam or SGD at ``optim.lr``,
    and a run of ``collector.total_frames`` frames."""
    loss, optim, col = cfg["loss"], cfg["optim"], cfg["collector"]
    options.layers("critic.hidden", cfg["critic"]["hidden"])
    options.number("loss.gae_lambda", loss["gae_lambda"], low=0.0, high=1.0)
    options.number("loss.critic_coeff", loss["critic_coeff"], low=0.0)
    options.number("optim.lr", optim["lr"], low=0.0, low_open=True)
    options.choice("optim.name", optim["name"], options.OPTIMIZERS)
    options.boolean("optim.anneal_lr", optim["anneal_lr"])
    _check_grad_norm(optim)
    options.integer("collector.total_frames", col["total_frames"], minimum=frames_per_batch(cfg))


def _check_ppo(cfg: Mapping) -> None:
    _check_value_learner(cfg)
    loss = cfg["loss"]
    options.number("loss.clip_epsilon", loss["clip_epsilon"], low=0.0, high=1.0, low_open=True,
                   high_open=True)
    options.number("loss.entropy_coeff", loss["entropy_coeff"], low=0.0)
    options.integer("loss.ppo_epochs", loss["ppo_epochs"], minimum=1)
    options.integer("loss.mini_batch_size", loss["mini_batch_size"], minimum=1)


_LEARNER_CHECKS = {"dspg": _check_dspg, "reinforce": _check_value_learner, "ppo": _check_ppo}
#: The key whose value fixes the length of a learner's run (and its LR schedule): a resumed
#: run must keep it.
RUN_LENGTH_KEYS = {"dspg": ("optim", "epochs"), "reinforce": ("collector", "total_frames"),
                   "ppo": ("collector", "total_frames")}


def _check_resume(resume: str, learner: str, cfg: Mapping, key: bytes | None) -> None:
    """A resume path must be a readable checkpoint of the same learner, of a run of the same
    length (the LR schedule's), with epochs left to train, signed with ``key`` if given
    (``checkpoint.require_signature``); or a batched job's folder whose seeds' checkpoints
    of one epoch are each such a checkpoint (``vbc_trl.runs.seed_runs.job_checkpoints``)."""
    if not Path(resume).exists():
        raise OptionError(f"resume={resume!r} is not allowed: no such checkpoint file or batched job's folder")
    from .seed_runs import job_checkpoints

    try:
        paths = job_checkpoints(resume) if Path(resume).is_dir() else [resume]
    except ValueError as err:
        raise OptionError(f"resume={resume!r} is not allowed: {err}") from None
    for path in paths:
        _check_resumed_checkpoint(str(path), resume, learner, cfg, key)


def _check_resumed_checkpoint(path: str, resume: str, learner: str, cfg: Mapping, key: bytes | None) -> None:
    from ..rl.checkpoint import read_checkpoint  # TorchRL: only once there is a file to read
    from ..store.checkpoint_archive import read_verified

    try:  # read once: its signature, layout and parts checked on the same bytes
        info = read_checkpoint(read_verified(path, (), key=key))
    except ValueError as err:
        raise OptionError(f"resume={resume!r} is not allowed: {err}") from None
    trained = info["env"].get("learner", "dspg")
    if trained != learner:
        raise OptionError(f"resume={resume!r} is not allowed: it is a {trained} checkpoint, and this is "
                          f"the {learner} recipe (recipes/{trained}.py resumes it)")
    group, key = RUN_LENGTH_KEYS[learner]
    planned, wanted = info["config"][group][key], cfg[group][key]
    if int(planned) != int(wanted):
        raise OptionError(
            f"{group}.{key}={wanted} is not allowed with resume={resume!r}: the checkpoint's run "
            f"is scheduled over {group}.{key}={planned}"
        )
    epochs = int(wanted) if learner == "dspg" else run_iterations(cfg)
    if int(info["progress"]["epoch"]) >= epochs:
        raise OptionError(f"resume={resume!r} is not allowed: its run already finished all {epochs} epochs")


def batch_memory(cfg: Mapping) -> int:
    """Bytes one collector batch takes on this machine, roughly: its frames twice (the
    workers' buffers and the batch gathered from them) and, with local workers, every
    worker's simulator; for every seed of the job."""
    col = cfg["collector"]
    robots = int(col["num_workers"]) * int(cfg["env"]["batch_size"]) if col["backend"] == "local" else 0
    return num_seeds(cfg) * (2 * frames_per_batch(cfg) * FRAME_BYTES + robots * ROBOT_BYTES)


def available_memory(meminfo: Path = MEMINFO) -> int | None:
    """The bytes of memory available without swapping (``MemAvailable``), or ``None`` where
    ``meminfo`` does not tell it (not Linux)."""
    try:
        lines = meminfo.read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        name, _, value = line.partition(":")
        if name == "MemAvailable":
            return int(value.split()[0]) * 1024  # kB
    return None


def _check_batch_memory(cfg: Mapping) -> None:
    available, needed = available_memory(MEMINFO), batch_memory(cfg)
    if available is not None and needed > available:
        col = cfg["collector"]
        seeds = f"seeds=[{','.join(str(s) for s in cfg['seeds'])}] ({num_seeds(cfg)} seeds) x " \
            if cfg.get("seeds") is not None else ""
        raise OptionError(
            f"{seeds}env.batch_size={cfg['env']['batch_size']} x collector.num_workers={col['num_workers']} x "
            f"collector.steps_per_batch={col['steps_per_batch']} is not allowed: one collector batch needs "
            f"about {needed / 2**30:,.1f} GiB, and this machine has {available / 2**30:,.1f} GiB available"
        )


def frames_per_batch(cfg: Mapping) -> int:
    """Robot-steps per collector batch and seed: workers x robots per env x steps per worker
    (a batched job's batch holds this many for each of its seeds)."""
    col = cfg["collector"]
    return int(col["num_workers"]) * int(cfg["env"]["batch_size"]) * int(col["steps_per_batch"])


def run_iterations(cfg: Mapping) -> int:
    """The epochs (collector batches) of a REINFORCE or PPO run: ``collector.total_frames``
    over the frames of one batch."""
    return max(1, int(cfg["collector"]["total_frames"]) // frames_per_batch(cfg))
