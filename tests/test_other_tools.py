"""Every bundled SSP is the same system in every SSP host (docs/other_tools.md).

* A bundled SSP's FMUs are the unit's FMUs byte for byte, but for the start values in their model
  descriptions (and the GUID that follows from them): the default set's parameters and the values
  the driven inputs have when initialization ends.
* That initialization is a fixed point: initializing the built SSP again gives the inputs' start
  values back, so a host with any number of feedthrough passes starts where ours does.
* libcosim runs the bundled SSP as it is (no Integer view: it cannot set an Enumeration, and need
  not) and agrees with ``cosim run --algorithm jacobi`` to 1e-9 relative, and so does FMPy's
  ``simulate_ssp``, over 1 to 2 s (the span in which every variable of the system moves,
  tests/crosstool_runs.py; our run of each system is made once for both, and for test_ecos.py and
  test_master_crosstool.py).
"""

from __future__ import annotations

import io
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from crosstool_runs import cross_stop, jacobi_run

from cosim.export.initial_inputs import initial_inputs
from cosim.export.system_fmu import declared_starts, start_differences, with_start_values
from cosim.export.systems import BUILD_DIR, build_system, list_systems
from cosim.ssp import load_ssp

SYSTEMS = sorted(list_systems())
ROUNDOFF = 1e-12
#: full-precision hosts agree to this, relative to a column's largest magnitude
RELATIVE = 1e-9
#: where last-bit differences of numpy kernels between libcosim's worker threads and our main thread
#: are amplified: sbw_reference's finite-difference derivatives (1/h^2 = 1e6 on a second difference;
#: measured up to 5.3e-8 over 2 s) and, in sbw_circle_rig, mrac's error and torque (2.6e-9).  The
#: same figures with the SSPs from before the system FMUs, on libcosim's Integer view
DIFFERENTIATED = {"sbw_reference.ddtheta_sw": 1e-7, "sbw_reference.ddtheta_sw_mean": 1e-7,
                  "sbw_reference.ddy_rack": 1e-7, "sbw_reference.ddtheta_rw": 1e-7,
                  "mrac.e_1": 1e-8, "mrac.r_1": 1e-8, "mrac.T_1": 1e-8,
                  # the law's torque before its clamp: T_1 itself wherever the clamp is idle
                  "mrac.T_1_demand": 1e-8, "mrac.T_2_demand": 1e-8}


def _fmus(ssp: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(ssp) as zf:
        return {name: zf.read(name) for name in zf.namelist() if name.endswith(".fmu")}


def _unit_of(member: str) -> str:
    return member.removeprefix("resources/").removesuffix(".fmu").split(".")[0]


def _fmpy_problems(fmu: bytes) -> list[str]:
    """What FMPy's validator (``fmpy.validation.validate_fmu``) finds in the FMU but for its variable
    names: the schema, the model structure, the start values, causality and variability, the units.
    (The names check is 0.2 s an FMU; a system's FMU has the names of the unit's FMU, which
    test_fmpy_validate.py validates in full.)"""
    from fmpy import read_model_description
    from fmpy.model_description import ValidationError

    try:
        read_model_description(io.BytesIO(fmu), validate=True, validate_variable_names=False,
                               validate_model_structure=True)
    except ValidationError as exc:
        return list(exc.problems)
    return []


@pytest.mark.parametrize("name", SYSTEMS)
def test_a_systems_fmus_differ_from_the_units_only_in_start_values(name: str) -> None:
    ssp, _ = build_system(list_systems()[name])
    # each valid for FMPy's validator; its variable names are the unit FMU's (the attributes compared below)
    for member, data in _fmus(ssp).items():
        assert not _fmpy_problems(data), member
    with load_ssp(ssp) as system:
        bound = system.parameter_values()
        components = {inst: comp.source for inst, comp in system.components.items()}
    for member, data in _fmus(ssp).items():
        unit_fmu = (BUILD_DIR / "fmus" / f"{_unit_of(member)}.fmu").read_bytes()
        with zipfile.ZipFile(io.BytesIO(unit_fmu)) as a, zipfile.ZipFile(io.BytesIO(data)) as b:
            assert a.namelist() == b.namelist() and a.comment == b.comment
            for info in a.infolist():
                if info.filename != "modelDescription.xml":
                    assert a.read(info) == b.read(info.filename), (member, info.filename)
            old, new = a.read("modelDescription.xml"), b.read("modelDescription.xml")
        # the start values and the GUID are all that differ
        starts = declared_starts(new)
        assert with_start_values(old, starts) == new
        if old != new:
            strip = re.compile(rb'\s(?:guid|start)="[^"]*"')
            assert strip.sub(b"", old) == strip.sub(b"", new)
    # every bound value is its FMU's start value
    fmus = _fmus(ssp)
    for (inst, var), value in bound.items():
        source = Path(str(components[inst])).name
        member = next(m for m in fmus if m.endswith("/" + source))
        with zipfile.ZipFile(io.BytesIO(fmus[member])) as zf:
            text = declared_starts(zf.read("modelDescription.xml"))[var]
        expected = value if isinstance(value, str) else value
        if isinstance(value, bool):
            assert text == ("true" if value else "false"), (inst, var)
        elif isinstance(value, float):
            assert float(text) == value, (inst, var, text, value)
        elif isinstance(value, int):
            assert int(text) == value, (inst, var)
        else:
            assert text == expected or text == str(expected), (inst, var)


def test_the_slalom_fmu_runs_the_slalom_profile() -> None:
    """The difference the enumeration makes: sbw_slalom's driver declares slalom (1), the unit circle (2)."""
    ssp, _ = build_system(list_systems()["sbw_slalom"])
    unit = (BUILD_DIR / "fmus" / "driver.fmu").read_bytes()
    differences = start_differences(unit, _fmus(ssp)["resources/driver.fmu"])
    assert differences["profile"] == ("2", "1")


@pytest.mark.parametrize("name", SYSTEMS)
def test_initialization_is_a_fixed_point_of_the_declared_inputs(name: str) -> None:
    ssp, _ = build_system(list_systems()[name])
    found = initial_inputs(ssp)
    assert found
    fmus = _fmus(ssp)
    with load_ssp(ssp) as system:
        sources = {inst: Path(str(comp.source)).name for inst, comp in system.components.items()}
    for inst, inputs in found.items():
        member = next(m for m in fmus if m.endswith("/" + sources[inst]))
        with zipfile.ZipFile(io.BytesIO(fmus[member])) as zf:
            declared = declared_starts(zf.read("modelDescription.xml"))
        for var, value in inputs.items():
            assert float(declared[var]) == float(value), (inst, var, declared[var], value)


libcosim_available = pytest.mark.skipif(
    __import__("importlib.util").util.find_spec("libcosimpy") is None, reason="libcosimpy missing")


@libcosim_available
@pytest.mark.parametrize("name", SYSTEMS)
def test_libcosim_runs_the_bundled_ssp_as_it_is(name: str) -> None:
    from cosim.libcosim_run import run_libcosim

    ssp, _ = build_system(list_systems()[name])
    ours, stop = jacobi_run(name), cross_stop(name)
    times, values, _ = run_libcosim(ssp, stop, view=False)
    compared, failures = 0, []
    for key, x in values.items():
        index = np.searchsorted(ours.time, times[key] - 1e-12)
        assert len(index) >= round(stop / ours.time[1]) - 1, key
        mine = np.asarray(ours[key], dtype=float)[index]
        scale = max(float(np.max(np.abs(x))), ROUNDOFF)
        error = float(np.max(np.abs(mine - x))) / scale
        compared += 1
        if not error <= DIFFERENTIATED.get(key, RELATIVE):
            failures.append(f"{key}: {error:.3g}")
    assert compared > 20 and not failures, failures


def _fmpy_simulate_ssp(ssp: Path, stop: float, step: float, monkeypatch: pytest.MonkeyPatch) -> np.ndarray:
    """FMPy's ``simulate_ssp``, its connectors starting at the FMUs' start values.

    FMPy 0.3 (``fmpy/ssp/simulation.py``) sets every connector to 0.0 before the loop and its first
    ``do_step`` writes those into the inputs, over the start values: the one change here reads each
    input's start value into its connector after ``instantiate_fmu``.  It reads no step size from the
    SSP (neither ``DefaultExperiment`` nor the OSP annotation: stop / 100 unless given)."""
    import fmpy.ssp.simulation as fmpy_ssp

    original = fmpy_ssp.instantiate_fmu

    def instantiate_fmu(component, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202 - FMPy's
        original(component, *args, **kwargs)
        for connector in component.connectors:
            if connector.kind == "input":
                connector.value = fmpy_ssp.get_value(component, connector.name)

    monkeypatch.setattr(fmpy_ssp, "instantiate_fmu", instantiate_fmu)
    return fmpy_ssp.simulate_ssp(str(ssp), stop_time=stop, step_size=step)


@pytest.mark.parametrize("name", SYSTEMS)
def test_fmpy_simulate_ssp_runs_the_bundled_ssp(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """FMPy applies no binding and makes no feedthrough pass at initialization: the system FMUs carry
    both.  (The rig systems' bus has inputs nothing drives: the SSD leaves them out, or FMPy would wire
    them to another input's source, cosim/ssp/writer.py ``connectors``.)  FMPy logs after the
    transfer: an output of its row k is ours of row k + 1, an input (the value for the next step) ours
    of row k + 2."""
    ssp, _ = build_system(list_systems()[name])
    with load_ssp(ssp) as system:
        step = float(system.experiment.step_size)
        kinds = {f"{i}.{v}": var for i, c in system.components.items() for v, var in c.fmu.variables.items()}
    ours, stop = jacobi_run(name), cross_stop(name)
    theirs = _fmpy_simulate_ssp(ssp, stop, step, monkeypatch)
    compared, failures = 0, []
    for key in theirs.dtype.names[1:]:
        var = kinds.get(key)
        if var is None or var.type != "Real" or var.causality not in ("output", "input"):
            continue
        lead = 2 if var.causality == "input" else 1
        x = np.asarray(theirs[key], dtype=float)
        c = np.asarray(ours[key], dtype=float)
        n = min(len(x), len(c) - lead)
        assert n >= round(stop / step) - 2, key
        scale = max(float(np.max(np.abs(c))), ROUNDOFF)
        error = float(np.max(np.abs(x[:n] - c[lead:n + lead]))) / scale
        compared += 1
        if not error <= RELATIVE:
            failures.append(f"{key}: {error:.3g}")
    assert compared > 20 and not failures, failures


def test_inspect_shows_where_a_systems_fmu_differs_from_the_unit() -> None:
    from cosim.commands.inspect import inspect_system

    build_system(list_systems()["sbw_slalom"])
    lines = inspect_system("sbw_slalom.ssp", show_all=False)
    at = next(i for i, line in enumerate(lines)
              if "differ from the unit's FMU" in line and "driver.fmu" in line)
    assert lines[at + 1].strip() == "profile: 2 -> 1"
    assert any("start values: those of the unit's FMU" in line and "sbw_reference.fmu" in line
               for line in lines)
