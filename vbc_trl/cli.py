"""Command-line plumbing shared by the recipes: bad input becomes one line on stderr and
exit code 2, before anything is written."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path

from omegaconf import DictConfig

EXIT_USAGE = 2


def fail(message: str) -> None:
    """Print ``error: message`` on one line and exit with code 2."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(EXIT_USAGE)


class ArgumentParser(argparse.ArgumentParser):
    """``argparse`` whose usage errors are one ``error: ...`` line and exit code 2 (``-h``
    still prints the full usage)."""

    def error(self, message: str) -> None:
        fail(f"{self.prog}: {message}")


def check_out_dir(path: str | Path, overwrite: bool, flag: str = "--out") -> Path:
    """The result folder ``path`` of ``flag``, checked before anything runs: exit 2 if it is a
    file, or a folder with files in it and not ``overwrite``. What a killed write left beside
    it is recovered first (``vbc_trl.files.recover_folder``), so the check sees the set that
    is really there."""
    from .files import recover_folder

    out = Path(path)
    recover_folder(out)
    if out.exists() and not out.is_dir():
        fail(f"{flag} {str(out)!r} is a file: give a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        fail(f"{flag} {str(out)!r} exists and is not empty: pass --overwrite to replace it")
    return out


def add_signature_flags(parser: argparse.ArgumentParser) -> None:
    """``--signing-key FILE`` and ``--require-signature``, of the commands that read checkpoints."""
    parser.add_argument("--signing-key", default="", metavar="FILE",
                        help="the key file (vbc-sign --new-key) checkpoints' signatures are checked with")
    parser.add_argument("--require-signature", action="store_true",
                        help="read only checkpoints signed with --signing-key (HMAC-SHA256; docs/security.md); "
                             "without it a checkpoint is still only data, its integrity checked")


def check_signatures(args, checkpoints) -> None:
    """With ``--require-signature``, each of ``checkpoints`` checked against ``--signing-key``
    before anything reads it; one line naming the file and exit 2 for the first refused."""
    from . import options
    from .checkpoint_archive import CheckpointDamaged, verify

    try:
        key = options.required_key(args.signing_key, args.require_signature,
                                   ("--signing-key", "--require-signature"))
        for path in checkpoints if key is not None else ():
            verify(path, (), key=key)
    except (options.OptionError, CheckpointDamaged) as err:
        fail(str(err))


def write_result_set(out: str | Path, write) -> None:
    """The result set ``write(folder)`` writes, written whole into ``out`` (checked before by
    ``check_out_dir``; ``vbc_trl.files.write_folder``), and a line naming its files."""
    from .files import write_folder

    written = write_folder(out, write)
    print(f"wrote {', '.join(str(p) for p in written)}")


def read_ladder(path: str, key: str, what: str, how: str) -> dict:
    """A ladder's ``results.json`` (``recipes/evaluate.py --tune-baselines ... --sweep --out``)
    that holds a non-empty ``key``; otherwise one line naming the file and ``what`` it lacks
    (``how`` makes one), and exit 2."""
    import json

    try:
        ladder = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        fail(f"--ladder {path}: unreadable ({err})")
    if not (isinstance(ladder, dict) and "config" in ladder and ladder.get(key)):
        fail(f"--ladder {path}: not a ladder's results.json with {what} ({how})")
    return ladder


def add_incomplete_flag(parser: argparse.ArgumentParser, use: str) -> None:
    """``--allow-incomplete``, of the commands that read training runs; ``use``: what it
    lets them do with a run that has not finished."""
    parser.add_argument("--allow-incomplete", action="store_true",
                        help=f"{use} a run that has not finished (running, died, interrupted or failed: "
                             "its state.json, vbc_trl.run_state) from its last checkpoint")


def open_run_state(run_dir: str | Path, label: str):
    """The state of the training run in ``run_dir`` (``vbc_trl.run_state.read_run_state``) as a
    command that opens the run finds it: once no process writes the run, the leftovers of its
    killed checkpoint writes are removed. An unreadable ``state.json`` is one line naming it
    (after ``label``) and exit 2."""
    from .checkpoint_archive import remove_leftovers
    from .run_state import read_run_state

    try:
        state = read_run_state(run_dir)
    except ValueError as err:
        fail(f"{label}: {err}")
    if state.writer_gone:
        remove_leftovers(Path(run_dir) / "checkpoints")
    return state


def check_run_finished(run_dir: str | Path, checkpoint: Path, allow_incomplete: bool, label: str) -> None:
    """A training run a command reads (``label`` names it in the lines), whose last
    checkpoint is ``checkpoint``, opened (``open_run_state``): one that has not finished is
    refused in one line (exit 2) unless ``allow_incomplete``, when one line says its last
    checkpoint is used."""
    state = open_run_state(run_dir, label)
    if state.finished:
        return
    if not allow_incomplete:
        fail(f"{label}: the run {state.describe()} and has not finished; pass --allow-incomplete to use its "
             f"last checkpoint, {checkpoint}")
    print(f"note: {label}: the run {state.describe()}; using its last checkpoint, {checkpoint}", file=sys.stderr)


def command_line(recipe: str, argv: Sequence[str]) -> str:
    """The command that ran the recipe ``recipe`` with ``argv``, as a report records it: the
    console script (``vbc-compare-learners ...``) or ``python -m vbc_trl.recipes.<recipe>``
    when started so, else the clone's ``python recipes/<recipe>.py ...``."""
    program = Path(sys.argv[0])
    if program.name == f"vbc-{recipe.replace('_', '-')}":
        head = program.name
    elif program.parts[-3:] == ("vbc_trl", "recipes", f"{recipe}.py"):
        head = f"python -m vbc_trl.recipes.{recipe}"
    else:
        head = f"python recipes/{recipe}.py"
    return shlex.join([*head.split(), *argv])


def names_arg(allowed: Sequence[str], kind: str, *, all_word: bool = False):
    """An argparse type: a comma- or space-separated list of names from ``allowed`` (``all``
    for every one, with ``all_word``)."""

    def parse(text: str) -> list[str]:
        names = [n for n in text.replace(",", " ").split() if n]
        if all_word and "all" in names:
            return list(allowed)
        bad = [n for n in names if n not in allowed]
        if bad or not names:
            extra = " or all" if all_word else ""
            raise argparse.ArgumentTypeError(
                f"unknown {kind} {', '.join(bad) or repr(text)}: choose from "
                f"{', '.join(allowed)}{extra}"
            )
        return names

    return parse


def int_at_least(minimum: int):
    """An argparse type: an integer ``>= minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = minimum - 1
        if value < minimum:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not allowed: must be an integer >= {minimum}"
            )
        return value

    return parse


def positive_float(text: str) -> float:
    """An argparse type: a finite number ``> 0``."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: must be a number > 0")
    return value


def weights_arg(text: str) -> list[float]:
    """An argparse type: a comma- or space-separated list of finite numbers ``>= 0``, at least
    one, none repeated."""
    try:
        values = [float(w) for w in text.replace(",", " ").split()]
    except ValueError:
        values = []
    if not values or not all(math.isfinite(w) and w >= 0 for w in values) or len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed: must be distinct numbers >= 0, comma-separated"
        )
    return values


def _describe_hydra_error(err: Exception) -> str:
    """The first line of Hydra's message (its override grammar's, its composition's)."""
    message = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return message


def _refusal(err: Exception, learner: str) -> str:
    """One line for a config Hydra could not compose: ``key=value is not allowed: must be
    ...`` when OmegaConf refused a value against the schema (Hydra wraps its
    ``ValidationError``, whose ``full_key`` names the key), else Hydra's first line (which
    names an unknown key in full)."""
    from omegaconf.errors import ValidationError

    from .schema import allowed_type

    cause: BaseException | None = err
    while cause is not None and not (isinstance(cause, ValidationError) and cause.full_key):
        cause = cause.__cause__ or cause.__context__
    if cause is None:
        return f"bad override: {_describe_hydra_error(err)} (allowed keys: see vbc_trl/recipes/config/{learner}.yaml)"
    allowed = allowed_type(learner, cause.full_key)
    reason = f"must be {allowed}" if allowed else _describe_hydra_error(cause)
    if allowed == "an integer" and isinstance(cause.value, float) and cause.value.is_integer():
        reason += f" (write {int(cause.value):_})"
    return f"{cause.full_key}={cause.value!r} is not allowed: {reason}"


def load_recipe_config(config_dir: str, config_name: str, argv: Sequence[str]) -> DictConfig:
    """Compose the recipe's Hydra config with the command-line overrides and validate it
    (``vbc_trl.config.validate_config``, the learner being the config's name); an unknown
    key, a malformed override or a bad value exits with code 2. With ``-m``/``--multirun``
    every combination of the sweep's values is checked, and the first config returned."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from .config import validate_config

    overrides = [a for a in argv if not a.startswith(("hydra.", "--", "-"))]
    _check_one_seed_key(overrides)
    sweeps = _sweep_combinations(overrides) if {"-m", "--multirun"} & set(argv) else [overrides]
    configs = []
    try:
        with initialize_config_dir(config_dir=config_dir, version_base="1.3"):
            for combination in sweeps:
                configs.append(compose(config_name=config_name, overrides=combination))
    except (HydraException, OmegaConfBaseException) as err:
        fail(_refusal(err, config_name))
    for cfg in configs:
        try:
            validate_config(cfg, config_name)
        except (ValueError, TypeError) as err:  # OptionError is a ValueError
            fail(str(err))
    return configs[0]


def _check_one_seed_key(overrides: Sequence[str]) -> None:
    """``seed=`` and ``seeds=`` name a job's seeds two ways: one of them at most."""
    given = {o.split("=", 1)[0].lstrip("+~") for o in overrides if "=" in o}
    if {"seed", "seeds"} <= given:
        seeds = next(o.split("=", 1)[1] for o in overrides if o.split("=", 1)[0].lstrip("+~") == "seeds")
        fail(f"seeds={seeds} is not allowed with seed=: a batched job trains the seeds it lists "
             "(seed=N is the one-seed run); give one of them")


#: The most combinations a multirun's check composes.
MAX_SWEEP_JOBS = 1_000


def _sweep_combinations(overrides: Sequence[str]) -> list[list[str]]:
    """Every job of a Hydra multirun: the overrides with each sweep (``seed=0,1,2``,
    ``range(...)``, ``choice(...)``) replaced by one of its values, in Hydra's order."""
    import itertools

    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
        options = [
            [f"{o.get_key_element()}={v}" for v in o.sweep_string_iterator()] if o.is_sweep_override()
            else [o.input_line]
            for o in parsed
        ]
    except HydraException as err:
        fail(f"bad override: {_describe_hydra_error(err)}")
    jobs = math.prod(len(values) for values in options)
    if jobs > MAX_SWEEP_JOBS:
        fail(f"the sweep has {jobs} jobs: at most {MAX_SWEEP_JOBS} are allowed")
    return [list(combination) for combination in itertools.product(*options)]
