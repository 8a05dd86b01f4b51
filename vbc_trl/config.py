"""The training recipe's config check. Light on purpose (the standard library and
``vbc_trl.options`` only; no numpy, torch, TorchRL, PyBullet or OpenCV): the recipe runs it
before its heavy imports, so a bad value exits at once."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from . import options
from .options import OptionError


def validate_config(cfg: Mapping) -> None:
    """Check every value the recipe uses; raise ``OptionError`` naming the first bad key."""
    env, loss, optim, col = cfg["env"], cfg["loss"], cfg["optim"], cfg["collector"]
    options.choice("env.scenario", env["scenario"], options.scenario_names())
    options.choice("env.features", env["features"], options.FEATURE_MODES)
    options.integer("env.batch_size", env["batch_size"], minimum=1)
    options.dynamics_switch(env["dynamics"], "env.dynamics")
    options.number("env.gain", env["gain"], low=0.0)
    options.integer("env.max_steps", env["max_steps"], minimum=1)
    options.choice("env.action", env["action"], options.ACTIONS)
    options.choice("env.observation", env["observation"], options.OBSERVATIONS)
    gain_min = options.number("env.gain_min", env["gain_min"], low=0.0)
    if options.number("env.gain_max", env["gain_max"]) <= gain_min:
        raise OptionError(f"env.gain_max={env['gain_max']!r} is not allowed: must be > env.gain_min={gain_min:g}")
    options.number("env.mix", env["mix"], low=0.0, high=1.0)
    options.number("loss.w_fluctuation", loss["w_fluctuation"], low=0.0)
    options.gamma(loss["gamma"], "loss.gamma")
    options.loss_baseline(loss["baseline"], "loss.baseline")
    options.number("loss.reward_scale", loss["reward_scale"])
    options.number("loss.failure_reward", loss["failure_reward"])
    lr_max = options.number("optim.lr_max", optim["lr_max"], low=0.0, low_open=True)
    if options.number("optim.lr_min", optim["lr_min"], low=0.0) > lr_max:
        raise OptionError(f"optim.lr_min={optim['lr_min']!r} is not allowed: must lie in "
                          f"[0, optim.lr_max={lr_max:g}]")
    options.choice("optim.name", optim["name"], options.OPTIMIZERS)
    epochs = options.integer("optim.epochs", optim["epochs"], minimum=1)
    if optim["max_grad_norm"] not in (None, ""):
        options.number("optim.max_grad_norm", optim["max_grad_norm"], low=0.0, low_open=True)
    options.integer("collector.num_workers", col["num_workers"], minimum=1)
    options.choice("collector.backend", col["backend"], options.COLLECTOR_BACKENDS)
    options.ray_address(col.get("ray_address"), "collector.ray_address")
    options.number("collector.cpus_per_worker", col.get("cpus_per_worker", 1), low=0.0, low_open=True)
    options.integer("collector.max_restarts", col.get("max_restarts", 0), minimum=0)
    options.integer("collector.episodes_per_epoch", col["episodes_per_epoch"], minimum=1)
    options.integer("collector.steps_per_batch", col["steps_per_batch"], minimum=1)
    for key in ("std", "std_final"):
        options.number(f"policy.{key}", cfg["policy"][key], low=0.0, low_open=True)
    options.integer("checkpoint.every", cfg["checkpoint"]["every"], minimum=1)
    options.choice("logger.backend", cfg["logger"]["backend"] or "", ("", *options.LOGGERS))
    options.integer("eval.every", cfg["eval"]["every"], minimum=0)
    options.integer("eval.episodes", cfg["eval"]["episodes"], minimum=1)
    options.choice("eval.features", cfg["eval"]["features"], options.FEATURE_MODES)
    if cfg["resume"]:
        _check_resume(str(cfg["resume"]), epochs)


def _check_resume(resume: str, epochs: int) -> None:
    """A resume path must be a readable checkpoint of a run with the same ``optim.epochs``
    (the T_max of eq. 13) that has epochs left to train."""
    if not Path(resume).exists():
        raise OptionError(f"resume={resume!r} is not allowed: no such checkpoint file")
    from .rl.checkpoint import read_checkpoint  # TorchRL: only once there is a file to read

    try:
        info = read_checkpoint(resume)
    except ValueError as err:
        raise OptionError(f"resume={resume!r} is not allowed: {err}") from None
    done, planned = int(info["progress"]["epoch"]), int(info["config"]["optim"]["epochs"])
    if planned != epochs:
        raise OptionError(
            f"optim.epochs={epochs} is not allowed with resume={resume!r}: the checkpoint's run "
            f"anneals over optim.epochs={planned}"
        )
    if done >= epochs:
        raise OptionError(f"resume={resume!r} is not allowed: its run already finished all {epochs} epochs")
