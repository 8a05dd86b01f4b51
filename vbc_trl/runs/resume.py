"""A resumed run is the run it continues: its config is the one its checkpoint stored, but for
where it writes, what it connects to and what it trusts, which come from the user.

``resume=CKPT`` on a training recipe's command line means the checkpoint's config, with only
the overrides of ``RESUME_OVERRIDES`` taken from the command line: those that cannot change
the model, the optimiser or the data a run collects. Any other override is refused in one
line naming it and the allowed ones (exit code 2), and so is a checkpoint that fails its
checks (``checkpoint_archive.read_verified``, one read per checkpoint; with
``checkpoint.require_signature``, its signature) or lacks what resuming needs. The run length stays the checkpoint's too (``optim.epochs``,
``collector.total_frames``): it fixes the LR schedule.

The keys of ``USER_KEYS`` (``checkpoint.dir``, the signing settings, ``logger.*``,
``collector.ray_address``) never come from the checkpoint: a file from elsewhere does not
choose where the run folder goes, where logs are sent or which cluster is joined. They come
from the command line, else from the recipe's YAML defaults; what the checkpoint stored for
them is kept in the new run's config under ``resumed_from`` (for reference; never used). A
stored config is resolved, so a stored string holding an interpolation (``${...}``, which
Hydra would resolve, ``vbc_unique_dir`` making a folder) is refused, and so is a stored
``env.scenario`` with a ``..`` part (the run folder's name holds it).

A checkpoint in a run's ``checkpoints/`` folder names that run's state when it has not
finished (``note: ... the run <dir> died (its process 4321 is gone); continuing it from
<checkpoint>``; ``vbc_trl.runs.run_state``), and the leftovers of killed writes there are removed
once no process writes the run.

Hydra composes the recipe's config itself, so ``continued_argv`` rewrites the command line
into the overrides that turn the YAML defaults into the stored config (then the allowed
ones), and checks that Hydra composes exactly that config from them. The run directory, its
``.hydra/config.yaml`` and the logger's hyperparameters then all show the run as it is.
A resumed run writes a new run directory unless ``hydra.run.dir`` names the one it continues;
then it continues in place (``vbc_trl.runs.rewind``), with a logger whose files can be rewound. Reads
the checkpoint's archive directly (``vbc_trl.store.checkpoint_archive``), so torch is not imported.
"""

from __future__ import annotations

import json
import math
import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePath

from ..store import options
from ..store.checkpoint_archive import (
    REQUIRED_COMPONENTS,
    RESUME_COMPONENTS,
    CheckpointDamaged,
    check_parts,
    read_verified,
)
from .cli import fail, open_run_state
from .rewind import check_in_place
from .seed_runs import job_checkpoints

#: The keys a resumed run may take from its command line (``group.*``: every key of the
#: group): where checkpoints and logs go, how often checkpoints are written and kept, which
#: cluster runs the workers.
RESUME_OVERRIDES = ("resume", "checkpoint.*", "logger.*", "collector.ray_address")
#: The keys a resumed run takes from its command line or the local defaults, never from its
#: checkpoint: where it writes and connects, what it trusts.
USER_KEYS = ("checkpoint.dir", "checkpoint.signing_key", "checkpoint.require_signature", "logger.*",
             "collector.ray_address")
#: Where the stored values of ``USER_KEYS`` are kept in a resumed run's config.
RECORD_GROUP = "resumed_from"


def _matches(key: str, patterns: Sequence[str]) -> bool:
    return any(key == p or (p.endswith(".*") and key.startswith(p[:-1])) for p in patterns)


def resumable(key: str) -> bool:
    """Whether a resumed run may take ``key`` from the command line (``RESUME_OVERRIDES``)."""
    return _matches(key, RESUME_OVERRIDES)


def from_user(key: str) -> bool:
    """Whether a resumed run takes ``key`` from the user, never from the checkpoint
    (``USER_KEYS``, and the record of them, ``resumed_from``)."""
    return _matches(key, (*USER_KEYS, f"{RECORD_GROUP}.*")) or key == RECORD_GROUP


def components_to_resume(learner: str, config: Mapping) -> tuple[str, ...]:
    """The checkpoint components resuming a run of ``learner`` with ``config`` loads: the
    critic's for a learner with one, the collection state for one local worker on analytic
    features (``vbc_trl.rl.continuation.captures_collection``)."""
    col = config["collector"]
    captured = (int(col["num_workers"]) == 1 and col["backend"] == "local"
                and config["env"]["features"] == "analytic")
    return (*REQUIRED_COMPONENTS, *RESUME_COMPONENTS, *(("value",) if learner != "dspg" else ()),
            *(("collection",) if captured else ()))


def continued_argv(config_dir: str, config_name: str, argv: Sequence[str]) -> list[str]:
    """``argv`` as it is without ``resume=``; with it, Hydra's flags, the overrides that give
    the checkpoint's config (``USER_KEYS`` aside), the record of the stored ``USER_KEYS``
    values, and the allowed overrides of ``argv``."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    flags = [a for a in argv if a.startswith(("hydra.", "--", "-"))]
    try:
        parsed = OverridesParser.create().parse_overrides([a for a in argv if a not in flags])
    except HydraException:
        return list(argv)  # the config check reports the malformed override
    resume = next((o.value() for o in parsed if o.key_or_group == "resume"), "")
    if not resume:
        return list(argv)
    if {"-m", "--multirun"} & set(flags):
        fail(f"resume={resume!r} is not allowed with -m/--multirun: a sweep does not continue one run")
    defaults = leaves(_compose(config_dir, config_name, []))
    own = {o.key_or_group: o.value() for o in parsed}
    try:
        key = options.required_key(*(own.get(k, defaults[k]) for k in ("checkpoint.signing_key",
                                                                       "checkpoint.require_signature")))
    except options.OptionError as err:
        fail(str(err))
    try:  # each checkpoint read once: every check below reads these verified bytes
        checkpoints = job_checkpoints(resume) if Path(resume).is_dir() else [resume]
        archives = [read_verified(path, (), key=key) for path in checkpoints]
        env = archives[0].json_part("env")
        stored = archives[0].json_part("config")
    except (CheckpointDamaged, ValueError) as err:
        fail(f"resume={resume!r} is not allowed: {err}")
    if not isinstance(env, Mapping) or not isinstance(stored, Mapping):
        fail(f"resume={resume!r} is not allowed: its env and config parts are not mappings")
    trained = env.get("learner", "dspg")
    if trained != config_name:
        fail(f"resume={resume!r} is not allowed: it is a {trained} checkpoint, and this is the {config_name} "
             f"recipe (recipes/{trained}.py resumes it)")
    refused = [o.input_line for o in parsed if not resumable(o.key_or_group)]
    if refused:
        fail(f"{refused[0]} is not allowed with resume={resume!r}: a resumed run keeps its checkpoint's "
             f"config; the command line may set only {', '.join(RESUME_OVERRIDES)}")
    _check_stored(resume, stored)
    try:
        for archive in archives:
            archive.holds(components_to_resume(trained, stored))
            parts = {"config": stored, "env": env, "progress": archive.json_part("progress")}
            check_parts(archive.path, parts, ("progress", "resume", "env"))
    except (CheckpointDamaged, KeyError, TypeError) as err:
        fail(f"resume={resume!r} is not allowed: {err}")
    check_in_place(resume, flags, own.get("logger.backend", defaults["logger.backend"]),
                   [Path(path).parent.parent for path in checkpoints])  # before anything is written
    _name_unfinished_runs(resume, checkpoints)
    if len(checkpoints) > 1 or Path(resume).is_dir():  # a batched job: its seeds, in its order
        seeds = [archive.json_part("config").get("seed") for archive in archives]
        stored = {**stored, "seed": defaults["seed"], "seeds": seeds}
    overrides = [*stored_overrides(defaults, config_name, stored, set(own)), _record(stored),
                 *(o.input_line for o in parsed)]
    _check_round_trip(config_dir, config_name, overrides, stored, resume)
    return [*flags, *overrides]


def _name_unfinished_runs(resume: str, checkpoints: Sequence[str | Path]) -> None:
    """The runs of ``checkpoints`` (those in a run's ``checkpoints/`` folder) opened
    (``vbc_trl.runs.cli.open_run_state``: the leftovers of killed writes of a run no process
    writes removed), and one line for each that has not finished (a run that died is what
    resuming is for)."""
    for path in map(Path, checkpoints):
        if path.parent.name != "checkpoints":
            continue
        state = open_run_state(path.parent.parent, f"resume={resume!r}")
        if not state.finished:
            print(f"note: resume={resume!r}: the run {path.parent.parent} {state.describe()}; continuing it from "
                  f"{path.name}", file=sys.stderr)


def _check_stored(resume: str, stored: Mapping) -> None:
    """Refuse a stored config that would make Hydra act: a string holding an interpolation,
    or an ``env.scenario`` that would take the run folder out of ``checkpoint.dir``."""
    for key, value in leaves(stored).items():
        if isinstance(value, str) and "${" in value:
            fail(f"resume={resume!r} is not allowed: the checkpoint's {key}={value!r} holds an interpolation "
                 "(a stored config is resolved, so it was edited)")
    scenario = stored.get("env", {}).get("scenario") if isinstance(stored.get("env"), Mapping) else None
    if isinstance(scenario, str) and ".." in PurePath(scenario).parts:
        fail(f"resume={resume!r} is not allowed: the checkpoint's env.scenario={scenario!r} has a '..' part, "
             "which would put the run folder outside checkpoint.dir")


def _record(stored: Mapping) -> str:
    """The override that keeps the stored values of ``USER_KEYS`` under ``resumed_from``."""
    record: dict = {"checkpoint": {}, "logger": {}, "collector": {}}
    for key, value in leaves(stored).items():
        group, _, rest = key.partition(".")
        if group in record and not key.startswith(f"{RECORD_GROUP}.") and from_user(key):
            record[group][rest] = value
    return f"++{RECORD_GROUP}={hydra_value(record)}"


def _compose(config_dir: str, config_name: str, overrides: Sequence[str]) -> dict:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    with initialize_config_dir(config_dir=config_dir, version_base="1.3"):
        cfg = compose(config_name=config_name, overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)


def leaves(config: Mapping, prefix: str = "") -> dict:
    """``{dotted.key: value}`` of every value of a nested config that is not a mapping."""
    out = {}
    for key, value in config.items():
        if isinstance(value, Mapping) and value:
            out.update(leaves(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def stored_overrides(defaults: Mapping, config_name: str, stored: Mapping, skip) -> list[str]:
    """The Hydra overrides that turn ``config_name``'s defaults (``defaults``, as ``leaves``)
    into the ``stored`` config, but for the keys in ``skip`` (set on the command line) and
    those the user gives (``from_user``)."""
    out = []
    for key, value in leaves(stored).items():
        if key in skip or key.startswith("hydra.") or from_user(key):
            continue
        if key not in defaults:
            fail(f"the checkpoint's config has {key}, which the {config_name} recipe does not know")
        if defaults[key] != value:
            out.append(f"{key}={hydra_value(value)}")
    return out


def hydra_value(value: object) -> str:
    """``value`` (a JSON value of a config) written in Hydra's override grammar."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, str):  # Hydra: backslashes are literal but before a quote, doubled there
        return "'" + re.sub(r"(\\*)('|$)", lambda m: m[1] * 2 + ("\\'" if m[2] else ""), value) + "'"
    if isinstance(value, list):
        return "[" + ",".join(hydra_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ",".join(f"{k}:{hydra_value(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"a config value of type {type(value).__name__} has no Hydra override")


def _check_round_trip(config_dir: str, config_name: str, overrides: Sequence[str], stored: Mapping,
                      resume: str) -> None:
    """Hydra must compose the stored config from ``overrides``, the resumable keys and those
    from the user aside."""
    composed = leaves(_compose(config_dir, config_name, overrides))
    for key, value in leaves(stored).items():
        if not (resumable(key) or from_user(key)) and json.dumps(composed.get(key)) != json.dumps(value):
            fail(f"resume={resume!r}: the checkpoint's {key}={value!r} cannot be given back to Hydra "
                 f"(it composes {composed.get(key)!r})")
