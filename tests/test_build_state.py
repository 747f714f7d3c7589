"""What a built FMU declares about its state holds: canGetAndSetFMUstate / canSerializeFMUstate.

For each unit of fmus/ (and the build test units): step a while with non-trivial inputs, save
the state (and a serialized copy where declared), step on, restore, step the same way again:
the outputs must be bit-identical, and so after restoring the deserialized copy.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from shared_builds import built_unit

from cosim.export.fmu_build import discover_units

TEST_UNITS = {p.name: p for p in sorted((Path(__file__).parent / "units").glob("build_*"))}
ALL_UNITS = {**discover_units(), **TEST_UNITS}


@pytest.mark.parametrize("unit", sorted(ALL_UNITS))
def test_get_set_and_serialized_state_restore_the_unit(unit: str) -> None:
    fmu = built_unit(ALL_UNITS[unit])
    md = read_model_description(str(fmu))
    if not md.coSimulation.canGetAndSetFMUstate:
        pytest.skip(f"{unit} does not declare canGetAndSetFMUstate")
    can_serialize = md.coSimulation.canSerializeFMUstate
    inputs = [v for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outputs = [v.valueReference for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    dt = float(md.defaultExperiment.stepSize) if md.defaultExperiment else 1e-3
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="state")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()

    def run(start_step: int, n: int) -> list[list[float]]:
        rows = []
        for k in range(start_step, start_step + n):
            t = k * dt
            # small smooth inputs, different per input, so states move
            slave.setReal([v.valueReference for v in inputs],
                          [0.1 * math.sin(3.0 * t + i) for i, _ in enumerate(inputs)])
            slave.doStep(t, dt)
            rows.append(slave.getReal(outputs))
        return rows

    run(0, 20)
    state = slave.getFMUstate()
    blob = slave.serializeFMUstate(state) if can_serialize else None
    first = run(20, 20)
    run(40, 7)  # wander off
    slave.setFMUstate(state)
    assert run(20, 20) == first
    if blob is not None:
        restored = slave.deSerializeFMUstate(blob)
        run(40, 3)
        slave.setFMUstate(restored)
        assert run(20, 20) == first
        slave.freeFMUstate(restored)
    slave.freeFMUstate(state)
    slave.terminate()
    slave.freeInstance()
