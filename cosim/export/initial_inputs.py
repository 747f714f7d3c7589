"""The values a system's driven inputs have when its initialization ends.

A host's initialization decides what a unit's first step sees.  FMPy's ``simulate_ssp`` makes no
feedthrough pass (every input starts at its start value), libcosim makes N rounds, Ecos one less,
and our master passes until nothing changes.  A feedthrough chain longer than a host's passes
(rehab: ``rehab_controller.u -> patient.F -> arm_plant.F_meas -> rehab_controller.tau_q ->
arm_plant.tau_q``) then starts each host on another system.  So a bundled SSP's FMUs declare, as
the start value of every input a connection drives, the value that input has once our master's
initialization has converged (:func:`initial_inputs`).  From there, every host's initialization,
with any number of passes, computes the same outputs and transfers the same values again: a
fixed point, which ``tests/test_other_tools.py`` checks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def initial_inputs(ssp: Path | str) -> dict[str, dict[str, Any]]:
    """instance -> {driven input: its value when ``cosim run``'s initialization (Gauss-Seidel,
    until nothing changes) of the SSP's default system ends}."""
    from ..engine.master import Master
    from ..ssp import load_ssp

    with load_ssp(ssp) as system:
        exp = system.experiment
        start = float(exp.start_time or 0.0)
        values = system.parameter_values()
        units = {name: comp.make_unit("auto") for name, comp in system.components.items()}
        try:
            master = Master(system, units, float(exp.step_size), "gauss-seidel", None, {})
            master.initialize(start, exp.stop_time, values)
            found: dict[str, dict[str, Any]] = {}
            for connection in master.connections:
                instance, name = connection.end
                found.setdefault(instance, {})[name] = units[instance].reader([name])()[0]
            master.terminate()
        finally:
            for unit in units.values():
                unit.close()
    return found
