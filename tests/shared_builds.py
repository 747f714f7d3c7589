"""Build folders that the tests share: build/ (as ``cosim run`` uses it) and one per test run.

:func:`built_unit`: a unit's tool-coupling FMU in build/ (``build/fmus`` for a unit of ``fmus/``,
``build/test_units`` for a test unit), where ``cosim run``, the bundled systems' builds and the other
tests build it (once: the build is skipped while the FMU carries its sources' hash); tests only read it.

:func:`run_folder`, for what build/ does not hold (standalone FMUs):

A module- or session-scoped fixture runs once per worker process; a build it makes in
``tmp_path_factory.mktemp`` is then made once per worker.  :func:`run_folder` is one folder per test
run instead (under the run's base temporary folder, beside the workers' own, so a second copy of the
suite running at the same time has its own): :func:`cosim.export.fmu_build.build_unit` takes a lock per
unit in the folder it builds into, so the second worker waits for the first and finds the FMU up to date.
Tests only read what is built there (what they write goes into their own ``tmp_path``).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def built_unit(unit_dir: Path, *, validate: bool = True) -> Path:
    """The FMU of ``unit_dir`` (``fmus/<unit>`` or ``tests/units/<unit>``) in build/, built if stale."""
    from cosim.export.fmu_build import FMUS_DIR, build_unit

    folder = "fmus" if Path(unit_dir).resolve().parent == FMUS_DIR else "test_units"
    return build_unit(unit_dir, ROOT / "build" / folder, validate=validate)


def run_folder(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    """``name`` under this test run's base temporary folder, shared by its xdist workers."""
    base = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):  # a worker's base is <run>/popen-gwN
        base = base.parent
    folder = base / name
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def standalone_runtime_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The standalone runtime's archive cache of this test run (``$HAPTIC_COSIM_RUNTIME_CACHE``): every
    worker that builds a standalone FMU reads the runtime the first one built (keyed on its inputs)
    instead of building and compressing its 66 MB again."""
    return run_folder(tmp_path_factory, "standalone_runtime")
