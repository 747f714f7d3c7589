"""FMI 3.0 units (``cosim build --fmi 3``): every unit, built from the same model as its FMI 2.0 FMU, run
alone in two independent FMI 3.0 hosts (FMPy and the Reference-FMUs' fmusim v0.0.39), agrees with the
FMI 2.0 FMU run alone in FMPy with the same inputs to 1e-12; FMPy's validator finds nothing; vectors
are FMI 3.0 arrays with their units.  And the thesis systems with FMI 3.0 components, run by our
master (in-process and in worker processes), give the FMI 2.0 systems' trajectories to 1e-12."""

from __future__ import annotations

import csv
import os
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim.export.fmu_build import build_unit, discover_units
from cosim.export.systems import BUILD_DIR

FMUSIM = Path(__file__).resolve().parents[1].parent.parent / "shared" / "tools" / "fmusim"
FMUSIM = Path(os.environ.get("HC_FMUSIM", FMUSIM if FMUSIM.is_file() else "/work/shared/tools/fmusim"))
UNITS = sorted(discover_units())
STOP, STEP = 0.05, 1e-3
TOL = 1e-12


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Path]]:
    """(FMI 2.0 FMU, FMI 3.0 FMU) of every unit: the FMI 2.0 FMU of build/fmus (where the bundled
    systems' builds put it; only read here), the FMI 3.0 FMU built once per session into a tmp folder."""
    try:
        import pythonfmu3  # noqa: F401
    except ImportError:
        pytest.fail("PythonFMU3 is missing: pip install pythonfmu3==0.3.4 (or pip install -e '.[test]')")
    from cosim.export.fmu3_build import build_all3

    three = build_all3(tmp_path_factory.mktemp("fmi3_units") / "fmus3")
    return {unit: (build_unit(folder, BUILD_DIR / "fmus"), three[unit])
            for unit, folder in sorted(discover_units().items())}


@pytest.fixture(scope="session")
def fmus3_dir(fmus: dict[str, tuple[Path, Path]]) -> Path:
    """The session's folder of FMI 3.0 FMUs."""
    return next(iter(fmus.values()))[1].parent


def _variables(fmu: Path) -> list[ET.Element]:
    with zipfile.ZipFile(fmu) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    return list(root.find("ModelVariables"))


def _inputs(fmu3: Path) -> tuple[dict[str, Any], dict[str, float]]:
    """A distinct, small, non-zero value for every Float64 input element: by FMI 3.0 variable (a list
    for an array) and by FMI 2.0 scalar name (``x[1]`` ..), the same values."""
    three: dict[str, Any] = {}
    two: dict[str, float] = {}
    k = 0
    for v in _variables(fmu3):
        if v.tag != "Float64" or v.get("causality") != "input":
            continue
        dim = v.find("Dimension")
        size = 0 if dim is None else int(dim.get("start"))
        values = [0.01 * (k + i + 1) for i in range(max(size, 1))]
        k += len(values)
        three[v.get("name")] = values if size else values[0]
        names = [f"{v.get('name')}[{i + 1}]" for i in range(size)] if size else [v.get("name")]
        two.update(zip(names, values, strict=True))
    return three, two


def _outputs3(fmu3: Path) -> dict[str, int]:
    """Float64 outputs of the FMI 3.0 FMU: name -> array size (0: scalar)."""
    out = {}
    for v in _variables(fmu3):
        if v.tag == "Float64" and v.get("causality") == "output":
            dim = v.find("Dimension")
            out[v.get("name")] = 0 if dim is None else int(dim.get("start"))
    return out


def _fmpy(fmu: Path, inputs: dict[str, Any]) -> np.ndarray:
    from fmpy import simulate_fmu

    return simulate_fmu(str(fmu), stop_time=STOP, step_size=STEP, output_interval=STEP, start_values=inputs)


def _as_fmi2(result3: dict[str, np.ndarray], outputs: dict[str, int]) -> dict[str, np.ndarray]:
    """An FMI 3.0 result by FMI 2.0 scalar names (array ``x`` of size n -> ``x[1]`` .. ``x[n]``)."""
    flat = {}
    for name, size in outputs.items():
        values = np.asarray(result3[name], dtype=float)
        if size == 0:
            flat[name] = values.reshape(-1)
        else:
            for i in range(size):
                flat[f"{name}[{i + 1}]"] = values.reshape(len(values), size)[:, i]
    return flat


def _assert_agree(unit: str, got: dict[str, np.ndarray], ref: np.ndarray, host: str) -> None:
    assert got, f"{unit}: no outputs compared"
    moving = 0
    for name, values in got.items():
        expected = np.asarray(ref[name], dtype=float)
        assert values.shape == expected.shape, f"{unit}.{name} ({host}): {values.shape} vs {expected.shape}"
        err = np.max(np.abs(values - expected) / np.maximum(1.0, np.abs(expected)))
        assert err <= TOL, f"{unit}.{name} ({host}): differs from the FMI 2.0 FMU by {err:.3g}"
        moving += bool(np.ptp(expected) > 0 or np.any(expected != 0))
    assert moving, f"{unit}: every output is zero throughout: the comparison would prove nothing"


@pytest.mark.parametrize("unit", UNITS)
def test_fmpy_runs_the_fmi3_unit_as_the_fmi2_unit(fmus: dict[str, tuple[Path, Path]], unit: str) -> None:
    fmu2, fmu3 = fmus[unit]
    inputs3, inputs2 = _inputs(fmu3)
    ref = _fmpy(fmu2, inputs2)
    got = _fmpy(fmu3, inputs3)
    outputs = _outputs3(fmu3)
    assert np.array_equal(got["time"], ref["time"])
    _assert_agree(unit, _as_fmi2({n: got[n] for n in outputs}, outputs), ref, "FMPy")


def _fmusim(fmu3: Path, inputs: dict[str, Any], out: Path) -> dict[str, np.ndarray]:
    if not FMUSIM.is_file():
        pytest.fail(f"fmusim not found at {FMUSIM}: build it from modelica/Reference-FMUs v0.0.39 "
                    "(-DWITH_FMUSIM=ON, see ../shared/tools/README.md) or set HC_FMUSIM")
    cmd = [str(FMUSIM), "--interface-type", "cs", "--stop-time", str(STOP), "--output-interval", str(STEP),
           "--output-file", str(out)]
    for name, value in inputs.items():
        text = " ".join(map(repr, value)) if isinstance(value, list) else repr(value)
        cmd += ["--start-value", name, text]
    run = subprocess.run([*cmd, str(fmu3)], capture_output=True, text=True, timeout=120)
    assert out.is_file(), f"fmusim wrote no results for {fmu3.name}: {run.stdout[-500:]} {run.stderr[-500:]}"
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    columns: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        columns[name] = np.array([[float(x) for x in row[j].split()] for row in body])
    return columns


@pytest.mark.parametrize("unit", UNITS)
def test_fmusim_runs_the_fmi3_unit_as_the_fmi2_unit(fmus: dict[str, tuple[Path, Path]], unit: str,
                                                    tmp_path: Path) -> None:
    fmu2, fmu3 = fmus[unit]
    inputs3, inputs2 = _inputs(fmu3)
    ref = _fmpy(fmu2, inputs2)
    got = _fmusim(fmu3, inputs3, tmp_path / f"{unit}.csv")
    outputs = _outputs3(fmu3)
    assert np.allclose(got["time"].reshape(-1), ref["time"], rtol=0, atol=1e-12)
    _assert_agree(unit, _as_fmi2(got, outputs), ref, "fmusim")


@pytest.mark.parametrize("unit", UNITS)
def test_fmi3_unit_passes_fmpy_validation_with_arrays_and_units(fmus: dict[str, tuple[Path, Path]],
                                                                unit: str) -> None:
    from fmpy.validation import validate_fmu

    from fmus.shell import ShellSlave

    _fmu2, fmu3 = fmus[unit]
    assert validate_fmu(str(fmu3)) == []
    declared = {v.get("name"): v for v in _variables(fmu3)}
    cls = _unit_class(unit)
    assert issubclass(cls, ShellSlave)
    for var in cls.VARIABLES:
        node = declared[var.name]  # one FMI 3.0 variable per Var: a vector is one array
        dims = node.findall("Dimension")
        assert [int(d.get("start")) for d in dims] == ([var.size] if var.size else []), var.name
        if var.type == "Real":
            units = {var.unit_of(i) for i in range(max(var.size, 1))}
            assert node.get("unit") == (units.pop() if len(units) == 1 else None), var.name


def _unit_class(unit: str) -> type:
    import importlib

    return getattr(importlib.import_module(f"fmus.{unit}.fmu"), unit)


THESIS_SYSTEMS = ("sbw_circle", "sbw_slalom", "rehab_2link", "rehab_3link")


def _fmi3_system(ssp2: Path, fmus3: Path, dest: Path) -> Path:
    """``ssp2`` with every FMU in its resources replaced by the FMI 3.0 FMU of the same unit (the SSD,
    its parameter bindings and everything else as they are)."""
    with zipfile.ZipFile(ssp2) as src, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as out:
        replaced = 0
        for info in src.infolist():
            data = src.read(info)
            if info.filename.startswith("resources/") and info.filename.endswith(".fmu"):
                data = (fmus3 / Path(info.filename).name).read_bytes()
                replaced += 1
            out.writestr(info.filename, data)
    assert replaced, f"{ssp2}: no FMU in resources/"
    return dest


@pytest.mark.parametrize("system", THESIS_SYSTEMS)
def test_a_system_of_fmi3_units_runs_as_the_fmi2_system(fmus3_dir: Path, system: str,
                                                        tmp_path: Path) -> None:
    from cosim.export.systems import build_system, list_systems
    from cosim.simulation import simulate

    ssp2, _ = build_system(list_systems()[system])  # build/ssp/<system>.ssp, shared with other tests
    ssp3 = _fmi3_system(ssp2, fmus3_dir, tmp_path / f"{system}_fmi3.ssp")
    isolate = "all" if system == "sbw_circle" else "none"  # one through worker processes too
    ref = simulate(ssp2, stop_time=0.2, output=tmp_path / "fmi2.csv", isolate=isolate)
    got = simulate(ssp3, stop_time=0.2, output=tmp_path / "fmi3.csv", isolate=isolate)
    with zipfile.ZipFile(ssp3) as zf:
        versions = {ET.fromstring(zipfile.ZipFile(zf.open(n)).read("modelDescription.xml")).get("fmiVersion")
                    for n in zf.namelist() if n.endswith(".fmu")}
    assert versions == {"3.0"}
    assert got.names == ref.names
    compared = 0
    for name in ref.names:
        a, b = np.asarray(ref[name], dtype=float), np.asarray(got[name], dtype=float)
        assert a.shape == b.shape, name
        err = np.max(np.abs(b - a) / np.maximum(1.0, np.abs(a))) if a.size else 0.0
        assert err <= TOL, f"{system}: {name} differs by {err:.3g} with FMI 3.0 units"
        compared += bool(np.any(a != 0))
    assert compared > 5, f"{system}: too few non-zero columns to compare"


def test_a_standalone_fmi3_unit_runs_in_fmusim_with_every_python_hidden(
        fmus: dict[str, tuple[Path, Path]], tmp_path: Path) -> None:
    """``--standalone`` for FMI 3.0: the unit carries its runtime, says it needs no tool, and fmusim runs it
    where no Python is visible (the hiding of tests/test_standalone_fmu.py), as the FMI 2.0 unit runs."""
    from fmpy.validation import validate_fmu
    from test_standalone_fmu import _run_without_python

    from cosim.export.fmu3_build import build_unit3

    unit = "sbw_plant"
    fmu2, fmu3 = fmus[unit]
    standalone = build_unit3(discover_units()[unit], tmp_path / "standalone3", standalone=True)
    assert validate_fmu(str(standalone)) == []
    with zipfile.ZipFile(standalone) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
        names = set(zf.namelist())
    assert root.find("CoSimulation").get("needsExecutionTool") == "false"
    assert {"binaries/x86_64-linux/sbw_plant.so", "binaries/linux64/libhc_pyinit.so"} <= names
    inputs3, inputs2 = _inputs(fmu3)
    out = tmp_path / "hidden.csv"
    if not FMUSIM.is_file():
        pytest.fail(f"fmusim not found at {FMUSIM}: see ../shared/tools/README.md or set HC_FMUSIM")
    argv = [str(FMUSIM), "--interface-type", "cs", "--stop-time", str(STOP), "--output-interval", str(STEP),
            "--output-file", str(out)]
    for name, value in inputs3.items():
        text = " ".join(map(repr, value)) if isinstance(value, list) else repr(value)
        argv += ["--start-value", name, text]
    run = _run_without_python([*argv, str(standalone)])
    assert run.returncode == 0 and out.is_file(), \
        f"fmusim without Python: {run.stdout[-800:]} {run.stderr[-800:]}"
    with open(out, newline="") as f:
        rows = list(csv.reader(f))
    got = {name: np.array([[float(x) for x in row[j].split()] for row in rows[1:]])
           for j, name in enumerate(rows[0])}
    _assert_agree(unit, _as_fmi2(got, _outputs3(fmu3)), _fmpy(fmu2, inputs2),
                  "fmusim, standalone, no Python")
