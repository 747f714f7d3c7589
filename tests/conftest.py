"""Shared pytest configuration: Hypothesis profiles.

``ci`` (loaded when the environment variable ``CI`` is set, as CI sets ``CI=true``): derandomized,
so a CI run tests the same examples every time and never fails on a fresh random example nobody
saw before; no deadline (shared CI machines stall); failing examples printed as a reproduction blob.
Locally the default (random) profile stays active, so developers keep finding new cases.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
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


@pytest.fixture()
def startup_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh start-up cache (``HAPTIC_COSIM_BYTECODE_CACHE``) for one test, with Python allowed to
    write bytecode (this machine's environment sets ``PYTHONDONTWRITEBYTECODE``, which turns it off)."""
    folder = tmp_path / "startup_cache"
    monkeypatch.setenv("HAPTIC_COSIM_BYTECODE_CACHE", str(folder))
    monkeypatch.setattr(sys, "dont_write_bytecode", False)
    return folder


@pytest.fixture(scope="session", autouse=True)
def standalone_runtime_cache_env(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """``$HAPTIC_COSIM_RUNTIME_CACHE`` for the whole run (tests/shared_builds.py): the first process that
    builds a standalone FMU (test_standalone_fmu, test_fmi3_units, a ``cosim build --standalone``) bundles
    the runtime, every other worker reads its archive back instead of building it again (about 9 CPU-s)."""
    from shared_builds import standalone_runtime_cache

    from cosim.export.standalone_runtime import CACHE_ENV

    folder = standalone_runtime_cache(tmp_path_factory)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(folder))
        yield folder
