"""Our FMUs run in a non-Python FMI host: a small C program (tests/c_host/fmi2_host.c).

The host is compiled with the system C compiler, run as a separate process with a bare
environment (no PYTHONPATH, no virtual environment on PATH, no LD_PRELOAD), and its
outputs are compared with the same call sequence run through fmpy in this process.
"""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave

from cosim.fmu_build import build_unit, discover_units

HOST_SOURCE = Path(__file__).parent / "c_host" / "fmi2_host.c"
UNITS = Path(__file__).parent / "units"
COMPILER = shutil.which("cc") or shutil.which("gcc")
BARE_ENV = {"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8"}

pytestmark = pytest.mark.skipif(COMPILER is None, reason="no C compiler to build the FMI host")


@pytest.fixture(scope="module")
def host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    include = Path(fmpy.__file__).parent / "c-code"
    subprocess.run(
        [COMPILER, "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Werror", "-O1",
         f"-I{include}", "-o", str(out), str(HOST_SOURCE), "-ldl"],
        check=True,
    )
    return out


@pytest.fixture(scope="module")
def fmu_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("c_host_fmus")


def _run_host(host: Path, fmu: Path, tmp: Path, dt: float, steps: int, sets: dict[str, float],
              gets: list[str]) -> list[list[float]]:
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tmp / f"{fmu.stem}_host"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    binary = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    set_arg = ",".join(f"{vr[n]}={v!r}" for n, v in sets.items()) or "-"
    get_arg = ",".join(str(vr[n]) for n in gets)
    resources = (unzip / "resources").as_uri()
    argv = [str(host), str(binary), resources, md.guid, repr(dt), str(steps), set_arg, get_arg]
    proc = subprocess.run(argv, capture_output=True, text=True, env=BARE_ENV, timeout=120)
    assert proc.returncode == 0, f"C host failed:\n{proc.stderr}"
    return [[float(x) for x in line.split()] for line in proc.stdout.splitlines()]


def _run_fmpy(fmu: Path, dt: float, steps: int, sets: dict[str, float], gets: list[str]) -> list[list[float]]:
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    slave = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="fmpy")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    for name, value in sets.items():
        slave.setReal([vr[name]], [value])
    slave.exitInitializationMode()
    rows, t = [], 0.0
    for step in range(steps + 1):
        if step:
            slave.doStep(t, dt)
            t = step * dt
        rows.append([t, *slave.getReal([vr[n] for n in gets])])
    slave.terminate()
    slave.freeInstance()
    return rows


def test_integrator_in_c_host_matches_closed_form(host: Path, fmu_dir: Path, tmp_path: Path) -> None:
    fmu = build_unit(UNITS / "build_integrator", fmu_dir)
    rows = _run_host(host, fmu, tmp_path, 0.1, 5, {"k": 2.0, "y0": 0.5, "u": 1.0}, ["y", "n_steps"])
    assert len(rows) == 6
    for i, (t, y, n) in enumerate(rows):
        assert t == pytest.approx(0.1 * i)
        assert y == pytest.approx(0.5 + 2.0 * 0.1 * i, abs=1e-12)
        assert n == i


def test_numpy_unit_in_c_host_equals_fmpy(host: Path, fmu_dir: Path, tmp_path: Path) -> None:
    fmu = build_unit(UNITS / "build_gain", fmu_dir)
    sets = {"k": -0.75, "u[1]": 2.0, "u[2]": 4.0}
    rows = _run_host(host, fmu, tmp_path, 0.01, 3, sets, ["y[1]", "y[2]"])
    assert rows == _run_fmpy(fmu, 0.01, 3, sets, ["y[1]", "y[2]"])
    assert rows[-1][1:] == [-1.5, -3.0]


@pytest.mark.parametrize("unit", sorted(discover_units()))
def test_every_unit_runs_in_c_host_like_in_fmpy(unit: str, host: Path, fmu_dir: Path, tmp_path: Path) -> None:
    fmu = build_unit(discover_units()[unit], fmu_dir)
    md = read_model_description(str(fmu))
    gets = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    sets = {name: 0.05 * (i + 1) for i, name in enumerate(inputs)}  # held: states move
    step = float(md.defaultExperiment.stepSize) if md.defaultExperiment else 1e-3
    rows = _run_host(host, fmu, tmp_path, step, 20, sets, gets)
    expected = _run_fmpy(fmu, step, 20, sets, gets)
    assert len(rows) == len(expected) == 21
    for got, want in zip(rows, expected, strict=True):
        assert got == pytest.approx(want, rel=1e-12, abs=1e-15)
