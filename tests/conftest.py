"""Shared pytest configuration: Hypothesis profiles.

``ci`` (loaded when the environment variable ``CI`` is set, as CI sets ``CI=true``): derandomized,
so a CI run tests the same examples every time and never fails on a fresh random example nobody
saw before; no deadline (shared CI machines stall); failing examples printed as a reproduction blob.
Locally the default (random) profile stays active, so developers keep finding new cases.
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    deadline=None,
    print_blob=True,
    # data generation timing depends on the machine's load, as in Hypothesis's own ci profile
    suppress_health_check=[HealthCheck.too_slow],
)
if "CI" in os.environ:
    settings.load_profile("ci")
