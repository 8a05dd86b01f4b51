"""The run directories of a job's seeds: where each seed writes, its config (its own seed, no
``seeds``), and the ``.hydra/config.yaml`` a run directory is read by."""

from factories import recipe_config, with_overrides

from vbc_trl.evaluation.trained_run import read_run
from vbc_trl.runs.seed_runs import seed_config, seed_run_dirs, write_run_config


def test_a_batched_job_writes_one_directory_per_seed(tmp_path):
    job = with_overrides(recipe_config("ppo"), seeds=[4, 2])
    assert seed_run_dirs(tmp_path, job) == [tmp_path / "seed4", tmp_path / "seed2"]
    assert seed_run_dirs(tmp_path, recipe_config("ppo")) == [tmp_path]


def test_a_seeds_config_is_a_one_seed_runs():
    job = with_overrides(recipe_config("ppo"), seeds=[4, 2])
    own = seed_config(job, 2)
    assert (own["seed"], own["seeds"]) == (2, None)
    assert job["seeds"] == [4, 2]  # the job's config is left as it is
    assert {k: v for k, v in own.items() if k not in ("seed", "seeds")} == \
        {k: v for k, v in job.items() if k not in ("seed", "seeds")}


def test_a_seeds_run_directory_reads_as_a_run(tmp_path):
    """``evaluate.py --run`` reads a seed's directory by its config and last checkpoint."""
    run_dir = tmp_path / "seed2"
    own = seed_config(with_overrides(recipe_config("ppo"), **{"seeds": [4, 2], "env.scenario": "visp_random"}), 2)
    write_run_config(run_dir, own)
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "epoch_000003.ckpt").write_bytes(b"")
    run = read_run(run_dir)
    assert run.checkpoint == run_dir / "checkpoints" / "epoch_000003.ckpt"
    assert run.settings["scenario"] == "visp_random"
    assert sorted(p.name for p in (run_dir / ".hydra").iterdir()) == ["config.yaml"]


def test_a_jobs_directory_is_not_a_run_and_says_where_its_seeds_are(tmp_path):
    import pytest

    job = with_overrides(recipe_config("ppo"), seeds=[4, 2])
    write_run_config(tmp_path, job)
    for seed in (4, 2):
        write_run_config(tmp_path / f"seed{seed}", seed_config(job, seed))
    with pytest.raises(ValueError, match="a job of several seeds") as err:
        read_run(tmp_path)
    assert str(tmp_path / "seed2") in str(err.value) and str(tmp_path / "seed4") in str(err.value)
