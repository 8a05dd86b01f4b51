"""The command lines, shipped in the package so that an installed wheel runs them.

The training mains ``dspg``, ``reinforce`` and ``ppo`` are Hydra apps over the configs in
``config/`` (``common.yaml`` plus one file per learner); ``evaluate``, ``compare_learners``
and ``preference_front`` read argparse flags. Each runs as ``python -m vbc_trl.recipes.<name>``
and as the console script ``vbc-<name>`` (underscores as dashes); the clone's
``recipes/<name>.py`` are thin wrappers over the same functions. Every main checks its input
before torch loads: bad input is one line and exit code 2 (``vbc_trl.runs.cli``). Importing this
package registers the configs' typed schemas (``vbc_trl.runs.schema``) in Hydra's ``ConfigStore``,
where the YAML files' defaults lists find them.

A run directory's name gives its seeds through the resolver ``vbc_seed_tag``
(``seed_tag``). The configs' ``hydra.run.dir`` and ``hydra.sweep.dir`` go through the resolver
``vbc_unique_dir``, registered here before any config is composed: it creates the folder
exclusively (``vbc_trl.store.files.make_unique_dir``), so two runs started in the same second with the
same seed get two folders (the second named ``...-2``). It is cached per config, and Hydra
copies the cache into each job of a multirun, so a sweep's jobs share one sweep folder.

A training command sets MKL's reproducible mode (``MKL_CBWR``) and TorchRL's
``WEIGHT_SYNC_TIMEOUT`` (unless the environment sets them) before torch loads: a worker that
dies while the trainer waits for its acknowledgement of the weights would otherwise hold the
run for TorchRL's 60 s; with ``WEIGHT_SYNC_TIMEOUT_S``, the wait ends, the next batch names the
dead worker, and the run stops within 30 s. A live worker acknowledges within milliseconds of
its next batch.
"""

import os
import sys
from collections.abc import Callable
from pathlib import Path

from omegaconf import OmegaConf

from vbc_trl.runs import schema
from vbc_trl.runs.cli import fail
from vbc_trl.runs.sweep_check import register_launcher
from vbc_trl.store.files import WRITE_ERRNOS, make_unique_dir, refusal_line


def unique_run_dir(path: str) -> str:
    """The resolver ``vbc_unique_dir``: the folder ``path`` (or ``path-2``, ...) created
    exclusively; a place the machine refuses to write (read-only, full, forbidden) is one line
    and exit 2, before anything runs."""
    try:
        return str(make_unique_dir(path))
    except OSError as err:
        if err.errno not in WRITE_ERRNOS:
            raise
        fail(f"the run directory {path!r} (from checkpoint.dir or hydra.run.dir): {refusal_line(err)}")


OmegaConf.register_new_resolver("vbc_unique_dir", unique_run_dir, use_cache=True, replace=True)


def seed_tag(seed: int, seeds) -> str:
    """How a run directory's name gives its seeds: ``seed3`` for a one-seed run, ``seeds0-4``
    for the batched job of ``seeds=[0,1,2,3,4]`` (``seeds0-2-5`` when they are not a run of
    consecutive integers)."""
    if seeds is None:
        return f"seed{seed}"
    seeds = [int(s) for s in seeds]
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seeds{seeds[0]}-{seeds[-1]}"
    return "seeds" + "-".join(str(s) for s in seeds)


OmegaConf.register_new_resolver("vbc_seed_tag", seed_tag, replace=True)

#: Seconds the trainer waits for a worker to acknowledge new weights (TorchRL's
#: ``WEIGHT_SYNC_TIMEOUT``).
WEIGHT_SYNC_TIMEOUT_S = 10

#: MKL's conditional numerical reproducibility, set (unless the environment sets it) before
#: torch loads in a training command and its workers: without it MKL's results depend on
#: where in memory an operand starts, so a seed's slice of a batched product (at an offset
#: that depends on the seed's index) could round otherwise than the same product alone
#: (``vbc_trl.rl.ensemble``).
MKL_CBWR = "AUTO,STRICT"

#: The Hydra config directory of the training mains.
CONFIG_DIR = str(Path(__file__).resolve().parent / "config")
schema.register()
register_launcher()


def training_command(main: Callable[[], None], config_name: str) -> Callable[[], None]:
    """The command line of the Hydra main ``main`` over ``config/<config_name>.yaml`` (its
    console script, ``python -m`` and the clone's wrapper): the config and the overrides of
    ``sys.argv`` checked before torch loads (bad input: one line, exit 2), then the run. With
    ``resume=CKPT`` the config is the checkpoint's (``vbc_trl.runs.resume.continued_argv``); an
    output folder the command line names must not hold another run's files
    (``vbc_trl.runs.given_folders``); a sweep on a Ray cluster is checked too
    (``vbc_trl.runs.sweep_check``)."""
    from vbc_trl.runs.cli import load_recipe_configs
    from vbc_trl.runs.given_folders import check_given_folders
    from vbc_trl.runs.resume import continued_argv
    from vbc_trl.runs.sweep_check import check_cluster_sweep, wants_cluster

    def run() -> None:
        os.environ.setdefault("WEIGHT_SYNC_TIMEOUT", str(WEIGHT_SYNC_TIMEOUT_S))
        os.environ.setdefault("MKL_CBWR", MKL_CBWR)
        check_given_folders(CONFIG_DIR, config_name, sys.argv[1:], sweep_folder=not wants_cluster(sys.argv[1:]))
        sys.argv[1:] = continued_argv(CONFIG_DIR, config_name, sys.argv[1:])
        configs = load_recipe_configs(CONFIG_DIR, config_name, sys.argv[1:])
        check_cluster_sweep(CONFIG_DIR, config_name, sys.argv[1:], configs)
        main()

    return run
