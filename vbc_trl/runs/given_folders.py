"""The output folder a training command line names itself (``hydra.run.dir=``; with ``-m``,
``hydra.sweep.dir=``), checked before Hydra starts and before torch loads: a folder that
already holds something is refused in one line, exit 2, with nothing written, so that a run
never writes its files among another run's (its checkpoints, logs and ``state.json`` would
be mixed with theirs, and its checkpoint names could replace theirs).

Allowed: no such flag (the configs' folders are made fresh by the resolver
``vbc_unique_dir``, as is a flag's value that uses it); a folder that is missing or empty; a
resumed run that continues in its own run directory (``resume=`` a checkpoint of that run,
or a batched job's folder: ``vbc_trl.runs.rewind`` rewinds it first). A sweep on the Ray
cluster launcher has its own check of its sweep folder, which can also replace what the
folder holds (``hydra.launcher.overwrite``, ``vbc_trl.runs.sweep_check``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from .cli import fail

#: The resolver of the configs' default folders: a fresh folder each time.
FRESH_FOLDER = "${vbc_unique_dir:"
MULTIRUN_FLAGS = ("-m", "--multirun")


def check_given_folders(config_dir: str, config_name: str, argv: Sequence[str], *, sweep_folder: bool = True) -> None:
    """Refuse a ``hydra.run.dir`` (or, with ``-m``, ``hydra.sweep.dir``, unless not
    ``sweep_folder``: the launcher checks its own) of ``argv`` that already holds something
    (module docstring)."""
    multirun = bool(set(MULTIRUN_FLAGS) & set(argv))
    if multirun and not sweep_folder:
        return
    key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    raw = flag_value(argv, key)
    if raw is None or FRESH_FOLDER in raw:
        return
    value = raw if "${" not in raw else _resolved(config_dir, config_name, argv, key)
    if value is None:
        return
    folder = Path(value)
    held = held_entries(folder)
    if not held:
        return
    if multirun:
        refuse_held(key, folder, held, "a sweep writes a folder of its own; give a new or empty folder")
    resume = flag_value(argv, "resume")
    if resume and resumed_dir(resume) == folder.resolve():
        return
    refuse_held(key, folder, held, "a run writes a folder of its own; give a new or empty folder, or resume= a "
                                   "checkpoint of the run it holds to continue that run there")


def flag_value(argv: Sequence[str], key: str) -> str | None:
    """The value of the last ``key=`` override of ``argv``, read as Hydra reads it (a quoted
    value unquoted); ``None`` without one, or when it is a sweep (``a,b``)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    flags = [flag for flag in argv if flag.split("=", 1)[0].lstrip("+~") == key and "=" in flag]
    if not flags:
        return None
    try:
        (override,) = OverridesParser.create().parse_overrides(flags[-1:])
    except HydraException:
        return None  # Hydra names a malformed override itself
    return None if override.is_sweep_override() else str(override.value())


def resumed_dir(resume: str | Path) -> Path | None:
    """The directory ``resume=`` continues: a batched job's folder itself, or the run
    directory of a checkpoint in a run's ``checkpoints/`` folder (``None`` for a checkpoint
    elsewhere)."""
    path = Path(resume)
    if path.is_dir():
        return path.resolve()
    return path.resolve().parent.parent if path.parent.name == "checkpoints" else None


def held_entries(folder: Path) -> list[Path]:
    """What ``folder`` holds, sorted (nothing for a missing folder or a file)."""
    return sorted(folder.iterdir()) if folder.is_dir() else []


def refuse_held(key: str, folder: Path, held: Sequence[Path], remedy: str) -> None:
    """One line, exit 2: ``key`` names ``folder``, which already holds ``held``."""
    count = f"{len(held)} {'entry' if len(held) == 1 else 'entries'}"
    fail(f"{key}={str(folder)!r} already holds results ({count}, e.g. {held[0].name}): {remedy}")


def _resolved(config_dir: str, config_name: str, argv: Sequence[str], key: str) -> str | None:
    """``key`` of the Hydra config the command line composes (without its sweeps), its
    interpolations resolved (``${checkpoint.dir}``, ``${now:...}``); ``None`` when Hydra
    cannot compose it (the recipe's own checks then name what is wrong)."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    parser = OverridesParser.create()
    overrides = []
    for arg in (a for a in argv if a not in MULTIRUN_FLAGS):
        try:
            if not parser.parse_overrides([arg])[0].is_sweep_override():
                overrides.append(arg)
        except HydraException:
            return None
    try:
        with initialize_config_dir(config_dir=config_dir, version_base="1.3"):
            cfg = compose(config_name=config_name, overrides=overrides, return_hydra_config=True)
        return str(OmegaConf.select(cfg, key))
    except (HydraException, OmegaConfBaseException):
        return None
