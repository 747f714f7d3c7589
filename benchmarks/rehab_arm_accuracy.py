"""Closed-loop accuracy of the arm plant's integrators against scipy's DOP853 (issue 16).

The plain-model loop of a rehab system (the units' models in the master's Gauss-Seidel order,
as :mod:`plain_loop`) with ``arm_plant`` integrated by its default RK6 (Butcher's 7-stage
6th order, one sub-step per 1 ms macro step, 7 acceleration evaluations), by RK4 on sub-steps
of at most 0.25, 0.5 and 1 ms (4, 2 and 1 per macro step: 16, 8 and 4 evaluations; 4 sub-steps
were the default before issue 16), and by DOP853 at rtol 1e-12 (the reference, the same held
inputs per macro step, the port work W' = dq . tau + (J dq) . F an extra state).  Prints, for
each, the largest deviation from the reference over the run of the arm's q, dq, x, the
controller's tau_q and e_1 and the plant's port work ``work_in``: the closed-loop effect of the
plant's integration error, sharp turns and torque spikes included.  The row "DOP853 rtol 1e-13"
is a tighter reference's (atol 1e-15) deviation from this one: the floor below which deviations
are the rounding of either, not an integration error.

    python benchmarks/rehab_arm_accuracy.py [SYSTEM ...] [--stop-time 10]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: (integrator, max_substep [s], label)
SCHEMES = (("rk6", 1e-3, "RK6, 1 sub-step"), ("rk4", 2.5e-4, "RK4, 4 sub-steps"),
           ("rk4", 5e-4, "RK4, 2 sub-steps"), ("rk4", 1e-3, "RK4, 1 sub-step"))
COLUMNS = {"q [rad]": slice(0, 3), "dq [rad/s]": slice(3, 6), "x [m]": slice(6, 9),
           "tau_q [N.m]": slice(9, 12), "e_1 [m]": slice(12, 15), "work_in [J]": slice(15, 16)}
#: DOP853's (rtol, atol): the reference, and a tighter one whose deviation from it is the floor
REFERENCE = (1e-12, 1e-13)
TIGHTER = (1e-13, 1e-15)


def closed_loop(ssp: Path, stop: float, scheme: tuple[str, float] | tuple[float, float]) -> np.ndarray:
    """Per macro step: the arm's q, dq, x, the controller's tau_q, e_1 (3 each) and the plant's
    work_in; ``scheme`` is (integrator, max_substep), or DOP853's (rtol, atol)."""
    from plain_loop import plain_models
    from scipy.integrate import solve_ivp

    from cosim.simulation import open_system

    system, _owned = open_system(ssp)
    step = float(system.experiment.step_size)
    units = {name: comp.make_unit("python") for name, comp in system.components.items()}
    try:
        master, models, inputs, feeds = plain_models(system, units, 0.0, stop)
        plant = models["arm_plant"]
        if not isinstance(scheme[0], str):
            arm, n = plant.arm, plant.arm.n
            rtol, atol = scheme

            def reference_step(t: float, dt: float, ins: dict[str, Any]) -> None:
                tau = plant.saturate([float(v) for v in ins["tau_q"][:n]])
                force = [float(v) for v in ins["F"][: arm.dim]]
                plant.tau_applied = tau

                def rhs(_t: float, y: np.ndarray) -> list[float]:
                    q, dq = y[:n], y[n : 2 * n]
                    J = arm.jacobian_t(q)
                    power = sum(dq[j] * (tau[j] + sum(J[i][j] * force[i] for i in range(arm.dim)))
                                for j in range(n))
                    return [*dq, *arm.acceleration_t(q, dq, tau, force), power]

                sol = solve_ivp(rhs, (0.0, dt), [*plant.q, *plant.dq, 0.0], method="DOP853",
                                rtol=rtol, atol=atol)
                end = sol.y[:, -1]
                plant.q, plant.dq = [float(v) for v in end[:n]], [float(v) for v in end[n : 2 * n]]
                plant.work_in += float(end[-1])
            plant.step = reference_step
        else:
            plant.integrator, plant.max_substep = scheme
        outputs = {name: models[name].outputs(0.0, inputs[name]) for name in units}
        rows = []
        for k in range(int(round(stop / step))):
            t = k * step
            for name in master.order:
                ins = inputs[name]
                for tb, ti, src, sb, si, factor, offset in feeds[name]:
                    value = outputs[src][sb] if si is None else outputs[src][sb][si]
                    value = float(value) * factor + offset
                    if ti is None:
                        ins[tb] = value
                    else:
                        ins[tb][ti] = value
                models[name].step(t, step, ins)
                outputs[name] = models[name].outputs(t + step, ins)
            arm_out, ctl = outputs["arm_plant"], outputs["rehab_controller"]
            rows.append([*arm_out["q"], *arm_out["dq"], *arm_out["x"], *ctl["tau_q"], *ctl["e_1"],
                         arm_out["work_in"]])
        return np.array(rows)
    finally:
        for unit in units.values():
            unit.close()
        system.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("systems", nargs="*", default=["rehab_2link.ssp", "rehab_3link.ssp"])
    parser.add_argument("--stop-time", type=float, default=10.0)
    args = parser.parse_args(argv)
    sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
    from cosim.export.systems import resolve_system

    for name in args.systems:
        ssp = resolve_system(name)
        reference = closed_loop(ssp, args.stop_time, REFERENCE)
        print(f"{Path(name).stem}, {args.stop_time:g} s: largest |deviation| from DOP853 "
              f"(rtol {REFERENCE[0]:g}, atol {REFERENCE[1]:g})")
        print(f"  {'scheme':<20}" + "".join(f"{c:>13}" for c in COLUMNS))
        rows: list[tuple[str, Any]] = [(f"DOP853 rtol {TIGHTER[0]:g}", TIGHTER)]
        for integrator, max_substep, label in SCHEMES:
            rows.append((label, (integrator, max_substep)))
        for label, scheme in rows:
            traj = closed_loop(ssp, args.stop_time, scheme)
            print(f"  {label:<20}" + "".join(f"{np.abs(traj[:, c] - reference[:, c]).max():13.2e}"
                                             for c in COLUMNS.values()), flush=True)
        print(f"  {'(max |reference|)':<20}" + "".join(f"{np.abs(reference[:, c]).max():13.2e}"
                                                     for c in COLUMNS.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
