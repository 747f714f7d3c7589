"""Our master's run of a bundled system, the reference every cross-tool test compares with.

test_other_tools.py (libcosim, FMPy), test_ecos.py (Ecos) and test_master_crosstool.py (libcosim on the
Integer view) each compare another host's run of a bundled SSP with ``simulate(ssp,
algorithm="jacobi")``: the same run, so it is made once per process and system (every variable
recorded; the tests only read it).

:func:`cross_stop`: the simulated time each system is compared over, sample by sample at its 1 ms
step: the span in which every variable of the system has left its start value (by 1e-3 of its range
over 2 s, the span these tests had before), so the comparison sees all the system's behaviour there is
in 2 s.  Measured (``simulate(..., stop_time=2, record=["*"])``): sbw_circle, sbw_circle_rig,
sbw_slalom_rig and rehab_2link_safe within 1 s (the driver's torque rises as ``1 - exp(-3 t)``, the
slalom reverses at 0.63 s, the MRAC of the rig systems adapts within it; the safe 2-link contour
bends from 0.07 s); sbw_slalom's adaptation (``mrac.phi2_hat[4, 6..9]``) from 1.17 s and rehab_2link's contour
curvature from 1.34 s: 1.5 s; rehab_3link's and rehab_3link_safe's contour binormal and clearance from
1.53 to 1.74 s: 2 s.
"""

from __future__ import annotations

import functools

from cosim.export.systems import build_system, list_systems
from cosim.simulation import Results, simulate

#: simulated seconds per bundled system (see above); a system not named here: 2 s
CROSS_STOPS = {"sbw_circle": 1.0, "sbw_circle_rig": 1.0, "sbw_slalom": 1.5, "sbw_slalom_rig": 1.0,
               "rehab_2link": 1.5, "rehab_2link_safe": 1.0, "rehab_3link": 2.0, "rehab_3link_safe": 2.0}


def cross_stop(name: str) -> float:
    return CROSS_STOPS.get(name, 2.0)


@functools.cache
def jacobi_run(name: str) -> Results:
    """``simulate(build/ssp/<name>.ssp, algorithm="jacobi", stop_time=cross_stop(name), record=["*"])``,
    once per process."""
    ssp, _ = build_system(list_systems()[name])
    return simulate(ssp, algorithm="jacobi", stop_time=cross_stop(name), record=["*"])
