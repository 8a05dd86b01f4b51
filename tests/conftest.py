"""Hypothesis settings profiles, chosen with ``HYPOTHESIS_PROFILE``: ``ci`` (the default, a
few hundred examples over the property tests, seconds) and ``long`` (10,000 examples per
property test), e.g. ``HYPOTHESIS_PROFILE=long python -m pytest tests/sim/test_extraction_properties.py``; and
the one real training run the security tests craft their files from (``small_run``)."""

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
