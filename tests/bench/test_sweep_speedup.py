"""The sweep speed-up bench (``bench/sweep_speedup.py``) without its cluster: its refusals of
bad flags, the commands of its two sweeps, their alternating order and the ratios it reports."""

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
sys.path.insert(0, str(BENCH))
import sweep_speedup  # noqa: E402  (the bench's modules import each other as top-level modules)


@pytest.mark.parametrize("argv, named", [
    (["--repeats", "0"], "'0' is not allowed: must be an integer >= 1"),
    (["--frames", "100"], f"'100' is not allowed: must be an integer >= {sweep_speedup.FRAMES_PER_EPOCH}"),
    (["--learner", "dspg"], "invalid choice: 'dspg'"),
    (["--seconds", "3"], "unrecognized arguments: --seconds 3"),
])
def test_a_bad_flag_is_one_line_and_exit_2(argv, named):
    result = subprocess.run([sys.executable, str(BENCH / "sweep_speedup.py"), *argv], capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 2
    assert len(result.stderr.splitlines()) == 1, result.stderr
    assert result.stderr.startswith("error: ")
    assert named in result.stderr
    assert result.stdout == ""


def test_an_out_that_is_a_folder_is_refused_before_the_cluster_starts(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        sweep_speedup.main(["--repeats", "1", "--out", str(tmp_path)])
    assert stop.value.code == 2
    assert capsys.readouterr().err == f"error: --out {str(tmp_path)!r} is a folder: give a file to write the result to\n"


def test_the_two_sweeps_differ_only_in_the_launcher(tmp_path):
    cluster = sweep_speedup.sweep_command("ppo", 4096, tmp_path, "127.0.0.1:6379")
    local = sweep_speedup.sweep_command("ppo", 4096, tmp_path, None)
    launcher = ["hydra/launcher=ray_cluster", "hydra.launcher.address=127.0.0.1:6379"]
    assert [w for w in cluster if w not in launcher] == local
    assert cluster[1] == str(BENCH.parent / "recipes" / "ppo.py")
    assert local[2:4] == ["-m", "seed=0,1"]
    assert "collector.num_workers=1" in local
    assert "collector.total_frames=4096" in local
    assert local[-1] == f"checkpoint.dir={tmp_path}"


def test_the_order_alternates_over_the_repeats():
    assert sweep_speedup.orders(3) == [("cluster", "local"), ("local", "cluster"), ("cluster", "local")]


def test_the_ratio_is_local_over_cluster_and_the_median_is_over_the_repeats():
    walls = [{"cluster": 50.0, "local": 90.0}, {"cluster": 40.0, "local": 100.0}, {"cluster": 60.0, "local": 96.0}]
    result = sweep_speedup.summary(walls)
    # by hand: 90 / 50 = 1.8, 100 / 40 = 2.5, 96 / 60 = 1.6; the median of 1.6, 1.8, 2.5 is 1.8
    assert [row["ratio"] for row in result["repeats"]] == pytest.approx([1.8, 2.5, 1.6])
    assert result["median_ratio"] == pytest.approx(1.8)
    assert result["repeats"][1] == {"cluster": 40.0, "local": 100.0, "ratio": pytest.approx(2.5)}


def test_the_median_of_an_even_number_of_repeats_is_the_mean_of_the_middle_two():
    walls = [{"cluster": 10.0, "local": 20.0}, {"cluster": 10.0, "local": 15.0}]
    # by hand: ratios 2.0 and 1.5, their median (2.0 + 1.5) / 2 = 1.75
    assert sweep_speedup.summary(walls)["median_ratio"] == pytest.approx(1.75)
