"""Hypothesis settings profiles, chosen with ``HYPOTHESIS_PROFILE``: ``ci`` (the default, a
few hundred examples over the property tests, seconds) and ``long`` (10,000 examples per
property test), e.g. ``HYPOTHESIS_PROFILE=long python -m pytest tests/sim/test_extraction_properties.py``."""

import os

# MKL's reproducible mode, as the training commands set it before torch loads (vbc_trl.recipes):
# the in-process tests compare a seed's numbers in a batched job with its one-seed run's.
os.environ.setdefault("MKL_CBWR", "AUTO,STRICT")

from hypothesis import HealthCheck, settings  # noqa: E402

_COMMON = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow], "derandomize": True}
settings.register_profile("ci", max_examples=100, **_COMMON)
settings.register_profile("long", max_examples=10_000, **_COMMON)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
