"""Every bundled SSP means the system its name says, however a tool reads SSP 1.0 ParameterBindings.

docs/parameter_sets.md.  Two readings: the standard's (all bindings of an element apply, in order,
later wins: ``cosim run``'s default) and libcosim's (the first binding is the default, further ones
are alternatives: ``--parameter-bindings libcosim``).  The reference is independent of the SSD's
bindings: the system source's default set (``systems/<name>.toml``, as the writer expands it) set
explicitly on FMUs that get no binding at all.  FMPy's own SSP reader validates every SSD (the
default and each variant) and every SSV against the SSP 1.0 schemas.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd, read_ssv

from cosim.export.systems import BUILD_DIR, build_system, list_systems, load_system
from cosim.simulation import simulate
from cosim.ssp import load_ssp
from cosim.ssp.writer import SSD_NAME, _Writer

SYSTEMS = sorted(list_systems())
READINGS = ("ssp", "libcosim")


def _stop(name: str) -> float:
    return 0.1 if name.startswith("rehab") else 0.5  # rehab plans its path at start: keep it short


def source_sets(name: str) -> dict[str, dict[tuple[str, str], Any]]:
    """set name -> (instance, scalar variable) -> value, from the TOML (not from the SSP's bindings)."""
    source = load_system(list_systems()[name])
    fmus = {unit: BUILD_DIR / "fmus" / f"{unit}.fmu" for unit in source.units}
    writer = _Writer(source, fmus)
    sets: dict[str, dict[tuple[str, str], Any]] = {}
    for comp in source.components.values():
        for set_name, values in writer.parameter_sets(comp).items():
            sets.setdefault(set_name, {}).update({(comp.name, k): v for k, v in values.items()})
    for set_name in [source.default_set, *source.parameter_sets]:
        sets.setdefault(set_name, {})
    return sets


@pytest.fixture(scope="module", params=SYSTEMS)
def bundled(request: pytest.FixtureRequest) -> tuple[str, Path]:
    ssp, _ = build_system(list_systems()[request.param])
    return request.param, ssp


def _items_as_values(system: Any, values: dict[tuple[str, str], Any]) -> dict[tuple[str, str], Any]:
    """Enumeration items by their FMI value: the TOML names them ('circle'), the SSV binds the value."""
    typed = {}
    for (inst, var), value in values.items():
        variable = system.components[inst].fmu.variables[var]
        typed[(inst, var)] = variable.item_value(value) if variable.type == "Enumeration" else value
    return typed


def test_both_readings_give_every_set_the_source_defines(bundled: tuple[str, Path]) -> None:
    name, ssp = bundled
    expected = source_sets(name)
    default_name = load_system(list_systems()[name]).default_set
    for reading in READINGS:
        with load_ssp(ssp, reading) as system:
            assert sorted(system.parameter_set_names) == sorted(expected), reading
            assert system.parameter_values() == _items_as_values(system, expected[default_name]), reading
            for set_name, values in expected.items():
                typed = _items_as_values(system, values)
                assert system.parameter_values(set_name) == typed, (reading, set_name)


def test_both_readings_run_the_default_system(bundled: tuple[str, Path]) -> None:
    name, ssp = bundled
    stop = _stop(name)
    defaults = source_sets(name)[load_system(list_systems()[name]).default_set]
    with load_ssp(ssp) as system:
        system.parameter_sets = {"": {}}  # no binding applies: only the source's values, set explicitly
        explicit = {f"{i}.{v}": x for (i, v), x in defaults.items()}
        reference = simulate(system, stop_time=stop, set_values=explicit)
    assert len(reference.time) > 50
    for reading in READINGS:
        with load_ssp(ssp, reading) as system:
            res = simulate(system, stop_time=stop)
        assert list(res._columns) == list(reference._columns)
        for column in reference._columns:
            ours, ref = np.asarray(res[column], dtype=float), np.asarray(reference[column], dtype=float)
            np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-12, err_msg=f"{reading}: {column}")


def test_fmpy_validates_every_ssd_and_ssv(bundled: tuple[str, Path], tmp_path: Path) -> None:
    name, ssp = bundled
    source = load_system(list_systems()[name])
    with zipfile.ZipFile(ssp) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    variants = {SSD_NAME: source.default_set, **{f"{s}.ssd": s for s in source.parameter_sets}}
    assert sorted(n for n in members if n.endswith(".ssd")) == sorted(variants)
    for ssd_name, set_name in variants.items():
        # FMPy reads SystemStructure.ssd only: hand it the variant under that name, as a user would
        archive = tmp_path / f"{set_name}.ssp"
        with zipfile.ZipFile(archive, "w") as out:
            for member, data in members.items():
                if member.endswith(".ssd"):
                    if member == ssd_name:
                        out.writestr(SSD_NAME, data)
                else:
                    out.writestr(member, data)
        ssd = read_ssd(str(archive), validate=True)  # the SSD and every bound SSV against the schemas
        for comp in ssd.system.elements:
            bindings = comp.parameterBindings
            assert len(bindings) <= 1, (ssd_name, comp.name)
            if bindings:
                assert [p.name for p in bindings[0].parameterValues] == [set_name]
    for member in (n for n in members if n.endswith(".ssv")):
        read_ssv(str(ssp), resource=member, validate=True)


def test_unit_defaults_equal_the_systems_wherever_no_system_needs_another_value() -> None:
    """A host that applies no SSP binding runs each unit with its start values: they are the bundled
    systems' values wherever the systems that use the unit agree (docs/parameter_sets.md)."""
    values: dict[tuple[str, str], set[str]] = {}
    starts: dict[tuple[str, str], str] = {}
    for toml in list_systems().values():
        ssp, _ = build_system(toml)
        with load_ssp(ssp) as system:
            bound = system.parameter_values()
            for inst, comp in system.components.items():
                unit = comp.source.stem
                for var in comp.fmu.variables.values():
                    if var.causality != "parameter":
                        continue
                    key = (unit, var.name)
                    starts[key] = repr(var.start)
                    values.setdefault(key, set()).add(repr(bound.get((inst, var.name), var.start)))
    agreed_elsewhere = {k: v.pop() for k, v in values.items() if len(v) == 1}
    differing = {f"{u}.{n}": (starts[(u, n)], v) for (u, n), v in agreed_elsewhere.items()
                 if v != starts[(u, n)]}
    assert not differing, f"make these FMU start values the systems' value (start, systems): {differing}"
