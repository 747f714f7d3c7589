"""What each mechanism of the safe therapy robot costs and buys (issue 14, docs/rehab_safe.md).

Runs the thesis system and the safe system of one arm with the safe mechanisms switched on
one tier at a time, under the same patient push, and prints per configuration: lap time
(lap 2, the periodic one), the patient's work W per lap, the actuators' energy per lap
(int |tau_q . dq| dt), peak commanded |tau_q|, max |e_1| after the first lap, the time the
actual arm spends below a joint limit, and the smallest obstacle clearance.

    .venv/bin/python benchmarks/rehab_safe_costs.py [2link|3link]
"""

from __future__ import annotations

import math
import sys

import numpy as np

from cosim.simulation import simulate

C = "rehab_controller."
OFF_TIER1 = {C + "min_turn_radius": "0"}
OFF_TIER2 = {C + "a_max": "0", C + "a_tangential_max": "0"}
OFF_TIER3 = {C + "lambda": "1", C + "feedforward": "false", C + "wall_joint_zone": "0",
             C + "wall_obstacle_zone": "0", "arm_plant.tau_max[1]": "0", "arm_plant.tau_max[2]": "0",
             "arm_plant.tau_max[3]": "0"}


def configurations(kind: str) -> list[tuple[str, str, dict[str, str]]]:
    thesis, safe = f"rehab_{kind}.ssp", f"rehab_{kind}_safe.ssp"
    return [
        ("thesis", thesis, {}),
        ("tier 1 (path)", safe, {**OFF_TIER2, **OFF_TIER3}),
        ("tiers 1+2 (+ speed limit)", safe, OFF_TIER3),
        ("tiers 1+2+3 = safe", safe, {}),
        ("safe without the speed limit", safe, OFF_TIER2),
        ("safe without feedforward", safe, {C + "feedforward": "false"}),
    ]


def measure(res, n: int, limited: tuple[int, ...]) -> dict[str, float]:
    t = res.time
    lap = np.asarray(res[C + "lap"]).astype(int)
    starts = t[np.flatnonzero(np.diff(lap) > 0) + 1]
    a, b = (starts[0], starts[1]) if len(starts) >= 2 else (math.nan, math.nan)
    sel = (t >= a) & (t < b)
    work = res[C + "W"]
    tau = np.column_stack([res[f"{C}tau_q[{i}]"] for i in range(1, n + 1)])
    dq = np.column_stack([res[f"arm_plant.dq[{i}]"] for i in range(1, n + 1)])
    power = np.abs(np.sum(tau * dq, axis=1))
    e1 = np.linalg.norm(np.column_stack([res[f"{C}e_1[{i}]"] for i in range(1, n + 1)]), axis=1)
    below = 0.0
    for j in limited:
        q = np.mod(res[f"arm_plant.q[{j}]"], 2 * math.pi)
        below = max(below, float(np.sum(q < math.pi / 16)) * 1e-3)
    return {
        "lap time [s]": b - a,
        "W per lap [J]": float(work[sel][-1] - work[sel][0]) if sel.any() else math.nan,
        "actuator energy per lap [J]": float(np.sum(power[sel]) * 1e-3),
        "peak |tau_q| [N.m]": float(np.abs(tau).max()),
        "max |e_1| after lap 1 [m]": float(e1[lap >= 1].max()),
        "below a joint limit [s]": below,
        "min clearance [m]": float(np.min(res[C + "clearance"])),
    }


def main(kind: str = "2link") -> None:
    n = 2 if kind == "2link" else 3
    limited = (1, 2) if kind == "2link" else (2, 3)
    rows = []
    for label, system, values in configurations(kind):
        res = simulate(system, stop_time=8.5, quiet=True, set_values=values)
        rows.append((label, measure(res, n, limited)))
    names = list(rows[0][1])
    print(f"rehab {kind}: cost and effect of the safe mechanisms (same push, 8.5 s runs)")
    print("| configuration | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 1) + "|")
    for label, values in rows:
        print(f"| {label} | " + " | ".join(f"{values[k]:.4g}" for k in names) + " |")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "2link")
