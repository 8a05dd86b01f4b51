"""Command-line plumbing shared by the recipes: bad input becomes one line on stderr and
exit code 2, before anything is written; a result folder or file that cannot be written is
refused the same way before any work; results are written whole, then printed (``show``)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import shlex
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the annotation only: the run browser reads runs without loading OmegaConf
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


#: The size assumed of a result set whose command gives no estimate: its tables and a figure.
SMALL_SET_BYTES = 2_000_000


def check_out_dir(path: str | Path, overwrite: bool, flag: str = "--out", size: int = SMALL_SET_BYTES) -> Path:
    """The result folder ``path`` of ``flag``, checked before anything runs: exit 2 if it is a
    file, a folder with files in it and not ``overwrite``, or a place a set of about ``size``
    bytes cannot be written (``vbc_trl.store.files.write_problem``: a read-only or forbidden
    folder, too little room). What a killed write left beside or inside it is recovered first
    (``vbc_trl.store.files.recover_folder``), so the check sees the set that is really there."""
    from ..store.files import recover_folder

    out = Path(path)
    recover_folder(out)
    if out.exists() and not out.is_dir():
        fail(f"{flag} {str(out)!r} is a file: give a folder")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        fail(f"{flag} {str(out)!r} exists and is not empty: pass --overwrite to replace it")
    check_writable(out, flag, size)
    return out


def check_writable(path: str | Path, flag: str, size: int = SMALL_SET_BYTES) -> None:
    """Exit 2 with one line naming ``flag`` and ``path`` if about ``size`` bytes cannot be
    written as ``path`` (a folder or a file; ``vbc_trl.store.files.write_problem``)."""
    from ..store.files import write_problem

    problem = write_problem(path, size)
    if problem:
        fail(f"{flag} {str(path)!r} {problem}")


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
    from ..store import options
    from ..store.checkpoint_archive import CheckpointDamaged, verify

    try:
        key = options.required_key(args.signing_key, args.require_signature,
                                   ("--signing-key", "--require-signature"))
        for path in checkpoints if key is not None else ():
            verify(path, (), key=key)
    except (options.OptionError, CheckpointDamaged) as err:
        fail(str(err))


@contextlib.contextmanager
def result_folder(out: str | Path | None) -> Iterator[Path | None]:
    """The folder to fill with the result set of ``out`` (``vbc_trl.store.files.atomic_folder``),
    or ``None`` without ``out``; a write the machine refuses inside (``WriteError``: a full
    disk, a quota) is one line naming the file and the error, ``out`` left as it was, and exit
    code 1."""
    from ..store.files import WriteError, atomic_folder, naming_writes

    try:
        with naming_writes(out or "a file the system did not name"):
            with atomic_folder(out) if out else contextlib.nullcontext() as staging:
                yield staging
    except WriteError as err:
        kept = f"; {out} is as it was" if out else ""
        print(f"error: {err}{kept}", file=sys.stderr)
        sys.exit(1)


def write_result_set(out: str | Path, write) -> str:
    """The result set ``write(folder)`` writes, written whole into ``out`` (checked before by
    ``check_out_dir``; ``result_folder``); the line naming its files, for the caller to
    ``show`` after its report."""
    with result_folder(out) as folder:
        written = write(folder)
    return f"wrote {', '.join(str(Path(out) / Path(p).relative_to(folder)) for p in written)}"


#: ASCII stand-ins of the marks the reports print, for a stream whose encoding cannot hold them.
ASCII_MARKS = str.maketrans({"\u2020": "*", "\u00b1": "+/-"})


def show(text: str) -> None:
    """Print ``text`` (a report, a ``wrote ...`` line) on stdout, as every command prints its
    results, after it has written them. A stream whose encoding cannot hold a character
    (``PYTHONIOENCODING=ascii``, a C locale) gets the report's marks as ``ASCII_MARKS`` and
    any other character as a backslash escape. A closed stdout (``| head``) ends the printing
    quietly, as Unix tools end: stdout is pointed at ``os.devnull`` (Python's "Note on
    SIGPIPE"), so no later print and no flush at exit fails, and the command goes on to its
    own exit code."""
    stream = sys.stdout
    if stream is None:
        return
    encoding = stream.encoding or "utf-8"
    try:
        text.encode(encoding)
    except UnicodeEncodeError:
        text = text.translate(ASCII_MARKS).encode(encoding, "backslashreplace").decode(encoding)
    try:
        stream.write(text + "\n")
        stream.flush()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, stream.fileno())
        os.close(devnull)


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
                             "its state.json, vbc_trl.runs.run_state) from its last checkpoint")


def open_run_state(run_dir: str | Path, label: str):
    """The state of the training run in ``run_dir`` (``vbc_trl.runs.run_state.read_run_state``) as a
    command that opens the run finds it: once no process writes the run, the leftovers of its
    killed checkpoint writes are removed. An unreadable ``state.json`` is one line naming it
    (after ``label``) and exit 2."""
    from ..store.checkpoint_archive import remove_leftovers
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


def load_recipe_configs(config_dir: str, config_name: str, argv: Sequence[str]) -> list[DictConfig]:
    """Compose the recipe's Hydra config with the command-line overrides and validate it
    (``vbc_trl.runs.config.validate_config``, the learner being the config's name); an unknown
    key, a malformed override or a bad value exits with code 2. With ``-m``/``--multirun``
    every combination of the sweep's values is checked; the configs of every job are returned."""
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
    return configs


def load_recipe_config(config_dir: str, config_name: str, argv: Sequence[str]) -> DictConfig:
    """The recipe's config checked as :func:`load_recipe_configs` checks it (the first job's
    for a multirun)."""
    return load_recipe_configs(config_dir, config_name, argv)[0]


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
