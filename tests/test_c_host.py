"""Our FMUs run in a non-Python FMI host: a small C program (tests/c_host/fmi2_host.c).

The host is compiled with the system C compiler, run as a separate process with a bare
environment (no PYTHONPATH, no virtual environment on PATH, no LD_PRELOAD), and its
outputs are compared with the same call sequence run through fmpy in this process.
(Standalone FMUs, with every Python hidden: test_standalone_fmu.py.)
"""

from __future__ import annotations

from pathlib import Path

import pytest
from c_host_runner import COMPILER, compile_host, held_inputs, run_fmpy, run_host
from shared_builds import built_unit

from cosim.export.fmu_build import discover_units

UNITS = Path(__file__).parent / "units"

pytestmark = pytest.mark.skipif(COMPILER is None, reason="no C compiler to build the FMI host")


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return compile_host(tmp_path_factory.mktemp("c_host") / "fmi2_host")


def test_integrator_in_c_host_matches_closed_form(host: Path, tmp_path: Path) -> None:
    fmu = built_unit(UNITS / "build_integrator")
    rows = run_host(host, fmu, tmp_path, 0.1, 5, {"k": 2.0, "y0": 0.5, "u": 1.0}, ["y", "n_steps"])
    assert len(rows) == 6
    for i, (t, y, n) in enumerate(rows):
        assert t == pytest.approx(0.1 * i)
        assert y == pytest.approx(0.5 + 2.0 * 0.1 * i, abs=1e-12)
        assert n == i


def test_numpy_unit_in_c_host_equals_fmpy(host: Path, tmp_path: Path) -> None:
    fmu = built_unit(UNITS / "build_gain")
    sets = {"k": -0.75, "u[1]": 2.0, "u[2]": 4.0}
    rows = run_host(host, fmu, tmp_path, 0.01, 3, sets, ["y[1]", "y[2]"])
    assert rows == run_fmpy(fmu, 0.01, 3, sets, ["y[1]", "y[2]"])
    assert rows[-1][1:] == [-1.5, -3.0]


@pytest.mark.parametrize("unit", sorted(discover_units()))
def test_every_unit_runs_in_c_host_like_in_fmpy(unit: str, host: Path, tmp_path: Path) -> None:
    fmu = built_unit(discover_units()[unit])
    sets, gets, step = held_inputs(fmu)
    rows = run_host(host, fmu, tmp_path, step, 20, sets, gets)
    expected = run_fmpy(fmu, step, 20, sets, gets)
    assert len(rows) == len(expected) == 21
    for got, want in zip(rows, expected, strict=True):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
