"""Hypothesis settings profiles, chosen with ``HYPOTHESIS_PROFILE``: ``ci`` (the default, a
few hundred examples over the property tests, seconds) and ``long`` (10,000 examples per
property test), e.g. ``HYPOTHESIS_PROFILE=long python -m pytest tests/sim/test_extraction_properties.py``; and
the one real training run the security tests craft their files from (``small_run``); real
tmpfs mounts for the tests of full, read-only and mounted folders (``tmpfs``)."""

import os
import subprocess
import sys
from pathlib import Path

# MKL's reproducible mode, as the training commands set it before torch loads (vbc_trl.recipes):
# the in-process tests compare a seed's numbers in a batched job with its one-seed run's.
os.environ.setdefault("MKL_CBWR", "AUTO,STRICT")

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

_COMMON = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow], "derandomize": True}
settings.register_profile("ci", max_examples=100, **_COMMON)
settings.register_profile("long", max_examples=10_000, **_COMMON)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture(scope="session")
def small_run(tmp_path_factory):
    """A tiny two-epoch DSPG run through its command line, made once per test session: its
    folder, whose epoch-1 checkpoint (``checkpoints/epoch_000001.ckpt``) has epochs left and
    holds every component a resumable checkpoint does (the collection state among them). The
    crafted files of the security tests are made from it."""
    root = tmp_path_factory.mktemp("small_run")
    tiny = ["optim.epochs=2", "collector.num_workers=1", "env.batch_size=4", "collector.episodes_per_epoch=4",
            "eval.every=0", "logger.backend=csv", "checkpoint.every=1", "checkpoint.keep_last=0"]
    subprocess.run([sys.executable, str(Path(__file__).parents[1] / "recipes" / "dspg.py"), *tiny,
                    f"checkpoint.dir={root}", f"hydra.run.dir={root}/run"], check=True, capture_output=True, cwd=root)
    return root / "run"


class Mounts:
    """Real tmpfs filesystems mounted by the tests of full, read-only and mounted folders:
    ``mount(path, size)`` mounts one at ``path`` (made if missing), ``read_only(path)``
    remounts it read-only. Every one is unmounted when the test ends, whatever it did; a
    test is skipped, with the reason, where this user may not mount (mounting needs root,
    which CI has)."""

    def __init__(self) -> None:
        self.mounted: list[Path] = []

    def mount(self, path: Path, size: str = "3m") -> Path:
        path.mkdir(parents=True, exist_ok=True)
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size},mode=0755", "tmpfs", str(path)],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount a tmpfs here (needs root): {done.stderr.strip()}")
        self.mounted.append(path)
        return path

    def read_only(self, path: Path) -> Path:
        subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True, capture_output=True)
        return path

    def unmount_all(self) -> None:
        for path in reversed(self.mounted):
            if subprocess.run(["umount", str(path)], capture_output=True).returncode != 0:
                subprocess.run(["umount", "-l", str(path)], capture_output=True)  # a process still in it
        self.mounted.clear()


@pytest.fixture
def tmpfs():
    """A ``Mounts`` whose tmpfs mounts are all unmounted at the end of the test."""
    if os.name != "posix" or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (CI has it)")
    mounts = Mounts()
    try:
        yield mounts
    finally:
        mounts.unmount_all()
