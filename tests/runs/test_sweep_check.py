"""A sweep on a Ray cluster that could not run is refused before Hydra starts: one line naming
the setting, exit 2, torch never imported, nothing started and nothing written; a given sweep
folder that holds results is left as it was, or emptied with ``hydra.launcher.overwrite=true``.

The refusals run through the recipes' real command lines (``recipe_runs.run_in_turn``); the
unreachable address is a closed port of 127.0.0.1, so no cluster is needed."""

from __future__ import annotations

import os
import socket

import pytest
from recipe_runs import run_in_turn, snapshot

from vbc_trl.recipes import CONFIG_DIR
from vbc_trl.runs.cli import load_recipe_configs
from vbc_trl.runs.sweep_check import LAUNCHER, check_cluster_sweep, wants_cluster

SWEEP = ["-m", LAUNCHER, "seed=0,1"]
#: Collector workers (so CPUs) beyond this machine's, the node of a private cluster.
MORE_THAN_HERE = (os.cpu_count() or 1) + 1


def _closed_port() -> int:
    """A loopback port nothing listens on (bound, then released)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


#: ``(learner, overrides, what the line must hold)``
CASES = {
    "no_multirun": ("reinforce", [LAUNCHER], [LAUNCHER, "-m"]),
    "unreachable": ("ppo", [*SWEEP, f"hydra.launcher.address=127.0.0.1:{_closed_port()}"],
                    ["hydra.launcher.address", "unreachable"]),
    "address_no_port": ("ppo", [*SWEEP, "hydra.launcher.address=nohost"], ["hydra.launcher.address='nohost'",
                                                                            "host:port"]),
    "cpus_beyond_nodes": ("reinforce", [*SWEEP, "hydra.launcher.cpus_per_job=4096"],
                          ["job 0 declares 4096 CPUs, from hydra.launcher.cpus_per_job=4096", "any node"]),
    "workers_beyond_nodes": ("reinforce", [*SWEEP, f"collector.num_workers={MORE_THAN_HERE}"],
                             [f"from collector.num_workers={MORE_THAN_HERE}", "hydra.launcher.cpus_per_job"]),
    "cpus_zero": ("reinforce", [*SWEEP, "hydra.launcher.cpus_per_job=0"], ["hydra.launcher.cpus_per_job=0"]),
    "retries_negative": ("dspg", [*SWEEP, "hydra.launcher.max_retries=-1"], ["hydra.launcher.max_retries=-1"]),
    "retries_word": ("dspg", [*SWEEP, "hydra.launcher.max_retries=abc"], ["hydra.launcher.max_retries=abc",
                                                                          "Integer"]),
    "unknown_setting": ("ppo", [*SWEEP, "hydra.launcher.nodes=3"], ["hydra.launcher.nodes"]),
    "collection_on_ray": ("ppo", [*SWEEP, "collector.backend=ray"], ["collector.backend=ray"]),
}


@pytest.fixture(scope="module")
def refusals(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("sweep_check")
    return run_in_turn(root, {name: (learner, overrides) for name, (learner, overrides, _) in CASES.items()})


@pytest.mark.parametrize("case", list(CASES))
def test_a_cluster_sweep_that_cannot_run_is_refused_in_one_line(refusals, case):
    result = refusals[case]
    assert result["code"] == 2, result
    lines = result["stderr"].splitlines()
    assert len(lines) == 1, result["stderr"]
    assert lines[0].startswith("error: "), lines[0]
    for part in CASES[case][2]:
        assert part in lines[0], lines[0]
    assert not result["torch"], "torch was imported before the refusal"
    assert result["written"] == [], result["written"]


def _check(argv, learner="reinforce"):
    check_cluster_sweep(CONFIG_DIR, learner, argv, load_recipe_configs(CONFIG_DIR, learner, argv))


def test_a_given_sweep_folder_that_holds_results_is_refused_and_left_as_it_was(tmp_path, capsys):
    folder = tmp_path / "study"
    (folder / "seed0_0" / "checkpoints").mkdir(parents=True)
    (folder / "seed0_0" / "checkpoints" / "epoch_000004.ckpt").write_bytes(b"a result")
    (folder / "multirun.yaml").write_text("hydra: {}\n")
    before = snapshot(folder)
    with pytest.raises(SystemExit) as done:
        _check([*SWEEP, f"hydra.sweep.dir={folder}"])
    assert done.value.code == 2
    line = capsys.readouterr().err.strip()
    assert line.startswith(f"error: hydra.sweep.dir={str(folder)!r} already holds results (2 entries"), line
    assert "hydra.launcher.overwrite=true" in line
    assert snapshot(folder) == before


def test_overwrite_empties_a_given_sweep_folder_and_nothing_beside_it(tmp_path):
    folder = tmp_path / "study"
    (folder / "seed0_0").mkdir(parents=True)
    (folder / "seed0_0" / "state.json").write_text("{}")
    (tmp_path / "beside.txt").write_text("kept")
    _check([*SWEEP, f"hydra.sweep.dir={folder}", "hydra.launcher.overwrite=true"])
    assert list(folder.iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["beside.txt", "study"]


def test_overwrite_keeps_a_folder_whose_other_checks_fail(tmp_path):
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / "state.json").write_text("{}")
    with pytest.raises(SystemExit):
        _check([*SWEEP, f"hydra.sweep.dir={folder}", "hydra.launcher.overwrite=true",
                "hydra.launcher.cpus_per_job=4096"])
    assert [p.name for p in folder.iterdir()] == ["state.json"]


def test_the_default_sweep_folder_is_not_made_by_the_check(tmp_path):
    _check([*SWEEP, f"checkpoint.dir={tmp_path / 'runs'}"])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("argv", "expected"), [
    ([LAUNCHER], True), ([f"override {LAUNCHER}"], True), (["hydra/launcher=basic"], False),
    (["hydra.launcher.address=x:1"], False), ([], False),
])
def test_the_cluster_is_wanted_only_by_its_launcher(argv, expected):
    assert wants_cluster(argv) is expected
