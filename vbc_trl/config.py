"""The DSPG recipe's config checks. Light on purpose (no torch, no TorchRL): the recipe runs
them before its heavy imports, so a bad value exits at once."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from .scenarios import available_scenarios
from .simulator import FEATURE_MODES

COLLECTOR_BACKENDS = ("local", "ray")
OPTIMIZERS = ("sgd", "adam")
LOGGERS = ("csv", "tensorboard")
BASELINES = ("", "mean")


class ConfigError(ValueError):
    """A config value that is not allowed; the message names the key."""


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ConfigError(message)


def validate_config(cfg: Mapping) -> None:
    """Check every value the recipe uses; raise ``ConfigError`` naming the first bad key."""
    _require(cfg["env"]["scenario"] in available_scenarios(),
             f"env.scenario={cfg['env']['scenario']!r} is not allowed: choose one of "
             f"{', '.join(available_scenarios())}")
    _require(cfg["env"]["features"] in FEATURE_MODES,
             f"env.features={cfg['env']['features']!r} is not allowed: choose one of "
             f"{', '.join(FEATURE_MODES)}")
    _require(int(cfg["env"]["batch_size"]) >= 1, "env.batch_size must be >= 1")
    _require(float(cfg["env"]["gain"]) >= 0, f"env.gain={cfg['env']['gain']!r} is not allowed: must be >= 0")
    gamma = float(cfg["loss"]["gamma"])
    _require(0.0 < gamma <= 1.0, f"loss.gamma={cfg['loss']['gamma']!r} is not allowed: must lie in (0, 1]")
    _require((cfg["loss"]["baseline"] or "") in BASELINES,
             f"loss.baseline={cfg['loss']['baseline']!r} is not allowed: empty or 'mean'")
    lr_max, lr_min = float(cfg["optim"]["lr_max"]), float(cfg["optim"]["lr_min"])
    _require(lr_max > 0, f"optim.lr_max={cfg['optim']['lr_max']!r} is not allowed: must be > 0")
    _require(0 <= lr_min <= lr_max,
             f"optim.lr_min={cfg['optim']['lr_min']!r} is not allowed: must lie in [0, optim.lr_max={lr_max}]")
    _require(cfg["optim"]["name"] in OPTIMIZERS,
             f"optim.name={cfg['optim']['name']!r} is not allowed: choose one of {', '.join(OPTIMIZERS)}")
    _require(int(cfg["optim"]["epochs"]) >= 1, f"optim.epochs={cfg['optim']['epochs']!r} is not allowed: must be >= 1")
    clip = cfg["optim"]["max_grad_norm"]
    _require(clip in (None, "") or float(clip) > 0,
             f"optim.max_grad_norm={clip!r} is not allowed: > 0, or empty for no clipping")
    col = cfg["collector"]
    _require(int(col["num_workers"]) >= 1,
             f"collector.num_workers={col['num_workers']!r} is not allowed: must be >= 1")
    _require(col["backend"] in COLLECTOR_BACKENDS,
             f"collector.backend={col['backend']!r} is not allowed: choose one of {', '.join(COLLECTOR_BACKENDS)}")
    address = str(col.get("ray_address") or "").strip()
    host, _, port = address.rpartition(":")
    _require(not address or (bool(host.strip("[]")) and port.isdigit() and 0 < int(port) < 65536),
             f"collector.ray_address={address!r} is not allowed: host:port of a Ray head, or empty")
    _require(float(col.get("cpus_per_worker", 1)) > 0,
             f"collector.cpus_per_worker={col.get('cpus_per_worker')!r} is not allowed: must be > 0")
    _require(int(col.get("max_restarts", 0)) >= 0,
             f"collector.max_restarts={col.get('max_restarts')!r} is not allowed: must be >= 0")
    _require(int(col["episodes_per_epoch"]) >= 1,
             f"collector.episodes_per_epoch={col['episodes_per_epoch']!r} is not allowed: must be >= 1")
    _require(int(col["steps_per_batch"]) >= 1,
             f"collector.steps_per_batch={col['steps_per_batch']!r} is not allowed: must be >= 1")
    for key in ("std", "std_final"):
        _require(float(cfg["policy"][key]) > 0, f"policy.{key}={cfg['policy'][key]!r} is not allowed: must be > 0")
    _require(int(cfg["checkpoint"]["every"]) >= 1,
             f"checkpoint.every={cfg['checkpoint']['every']!r} is not allowed: must be >= 1")
    backend = cfg["logger"]["backend"] or ""
    _require(backend in ("", *LOGGERS),
             f"logger.backend={backend!r} is not allowed: csv, tensorboard, or empty for none")
    _require(int(cfg["eval"]["every"]) >= 0, "eval.every must be >= 0 (0: no evaluation)")
    resume = cfg["resume"] or ""
    if resume:
        _check_resume(resume, int(cfg["optim"]["epochs"]))


def _check_resume(resume: str, epochs: int) -> None:
    """A resume path must be a readable checkpoint of a run with the same ``optim.epochs``
    (the T_max of eq. 13) that has epochs left to train."""
    _require(Path(resume).exists(), f"resume={resume!r} is not allowed: no such checkpoint file")
    from .checkpoint import read_checkpoint  # TorchRL: only once there is a file to read
    try:
        info = read_checkpoint(resume)
    except ValueError as err:
        raise ConfigError(f"resume={resume!r} is not allowed: {err}") from None
    done, planned = int(info["progress"]["epoch"]), int(info["config"]["optim"]["epochs"])
    _require(planned == epochs,
             f"optim.epochs={epochs} is not allowed with resume={resume!r}: the checkpoint's run "
             f"anneals over optim.epochs={planned}")
    _require(done < epochs,
             f"resume={resume!r} is not allowed: its run already finished all {epochs} epochs")
