"""`fmpy validate` reports nothing for any FMU we build: every unit of fmus/ and the test units."""

from __future__ import annotations

from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu
from shared_builds import built_unit

from cosim.export.fmu_build import discover_units

_TEST_UNIT_DIRS = sorted((Path(__file__).parent / "units").glob("build_*"))
TEST_UNITS = {p.name: p for p in _TEST_UNIT_DIRS if (p / "fmu.py").exists()}
ALL_UNITS = {**discover_units(), **TEST_UNITS}


@pytest.mark.parametrize("unit", sorted(ALL_UNITS))
def test_fmpy_validate_reports_no_problem(unit: str) -> None:
    fmu = built_unit(ALL_UNITS[unit], validate=False)  # the validation is this test's, not the builder's
    assert validate_fmu(str(fmu)) == []
    md = read_model_description(str(fmu))
    assert md.coSimulation.modelIdentifier == unit
    assert md.defaultExperiment is not None and md.defaultExperiment.stepSize
    reals = [v for v in md.modelVariables if v.type == "Real"]
    assert all(v.unit for v in reals), "a unit on every Real"
    assert all(v.description for v in md.modelVariables), "a description on every variable"
    assert all(v.variability in ("fixed", "tunable") for v in md.modelVariables if v.causality == "parameter")
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    assert {o.variable.name for o in md.outputs} == {v.name for v in outputs}
    assert all(o.dependencies is not None for o in md.outputs), "explicit output dependencies"
