"""The training run an evaluation starts from (``vbc-evaluate --run``): its final checkpoint
and the env settings it was trained with, so that the evaluation runs the policy on the
scenario, features, gain and dynamics of its training unless told otherwise.

A run is a directory the training recipes wrote (``.hydra/config.yaml`` and
``checkpoints/epoch_*.ckpt``: the highest epoch is the final one) or one checkpoint of it (the
checkpoint holds the same resolved config). Reading a directory loads no torch.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from ..store import options
from ..store.checkpoint_archive import VerifiedArchive, read_verified

#: The evaluation settings a run gives, each the value of ``env.<name>`` in its config.
RUN_SETTINGS = ("scenario", "features", "gain", "dynamics")


@dataclass(frozen=True)
class TrainedRun:
    """A run's final checkpoint and its ``env.*`` values of ``RUN_SETTINGS``; ``archive``, the
    checkpoint as read and verified when the run was given as a checkpoint file (a run
    directory's settings come from its config, and its checkpoint is not read here)."""

    checkpoint: Path
    settings: dict
    archive: VerifiedArchive | None = None


def final_checkpoint(run_dir: Path) -> Path | None:
    """The highest epoch's ``checkpoints/epoch_*.ckpt`` of ``run_dir``, if it has one."""
    found = sorted((Path(run_dir) / "checkpoints").glob("epoch_*.ckpt"))
    return found[-1] if found else None


#: The largest ``.hydra/config.yaml`` read (a run's is some kilobytes).
MAX_CONFIG_BYTES = 1 << 20


def read_run_config(run: Path, config_file: Path) -> dict:
    """The run's resolved ``.hydra/config.yaml``, read as data: at most ``MAX_CONFIG_BYTES``,
    with no YAML alias (what Hydra writes has none; aliases nested in aliases would make the
    config grow exponentially as it is built) and no resolver (Hydra writes interpolations of
    the config's own keys only; a resolver such as ``oc.env`` or ``vbc_unique_dir`` would read
    or make things)."""
    import yaml
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    where = f"--run {run}: .hydra/config.yaml"
    text = config_file.read_bytes()[: MAX_CONFIG_BYTES + 1]
    if len(text) > MAX_CONFIG_BYTES:
        raise ValueError(f"{where} has more than {MAX_CONFIG_BYTES} bytes")
    try:
        if any(isinstance(event, yaml.AliasEvent) for event in yaml.parse(text, Loader=yaml.SafeLoader)):
            raise ValueError(f"{where} holds a YAML alias, which a run's config does not")
        if re.search(r"\$\{(?![\w.]+\})", text.decode("utf-8")):
            raise ValueError(f"{where} holds a resolver (${{name:...}}): a run's config refers only to its "
                             "own keys (${group.key})")
        return OmegaConf.to_container(OmegaConf.create(text.decode("utf-8")), resolve=True)
    except (OmegaConfBaseException, yaml.YAMLError, UnicodeDecodeError) as err:
        raise ValueError(f"{where} is unreadable ({' '.join(str(err).split())[:200]})") from None


def read_run(path: str | Path, key: bytes | None = None) -> TrainedRun:
    """The run at ``path`` (a run directory or a checkpoint file, read once and verified, with
    ``key`` its signature too). Raises ``ValueError`` naming ``path`` when it is neither, has
    no config or no checkpoint, or its config lacks one of the settings."""
    path = Path(path)
    if path.is_dir():
        config_file = path / ".hydra" / "config.yaml"
        if not config_file.is_file():
            raise ValueError(f"--run {path}: no .hydra/config.yaml, not a training run's directory")
        checkpoint = final_checkpoint(path)
        seeds = sorted(p.name for p in path.glob("seed*") if (p / ".hydra" / "config.yaml").is_file())
        if checkpoint is None and seeds:
            raise ValueError(f"--run {path}: a job of several seeds; give one of its seeds' run directories "
                             f"({', '.join(str(path / name) for name in seeds)})")
        if checkpoint is None:
            raise ValueError(f"--run {path}: no checkpoints/epoch_*.ckpt in the run")
        config = read_run_config(path, config_file)
        archive = None
    elif path.is_file():
        archive = read_verified(path, key=key)
        checkpoint, config = path, archive.json_part("config")
    else:
        raise ValueError(f"--run {path}: no such run directory or checkpoint")
    env = config.get("env") if isinstance(config, dict) else None
    missing = [k for k in RUN_SETTINGS if not isinstance(env, dict) or k not in env]
    if missing:
        raise ValueError(f"--run {path}: the run's config has no {', '.join(f'env.{k}' for k in missing)}")
    try:
        settings = {"scenario": str(env["scenario"]),
                    "features": options.choice("env.features", env["features"], options.FEATURE_MODES),
                    "gain": options.number("env.gain", env["gain"], low=0.0),
                    "dynamics": options.dynamics_switch(env["dynamics"])}
    except options.OptionError as err:
        raise ValueError(f"--run {path}: {err}") from None
    return TrainedRun(checkpoint, settings, archive)
