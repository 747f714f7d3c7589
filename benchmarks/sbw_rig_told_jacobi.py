"""The slalom rig under Jacobi with 2-3 told CAN delay cycles: the feedback assembly's settings scanned.

    python benchmarks/sbw_rig_told_jacobi.py            # 2 told cycles x 13 settings, 3 x 13 (~5 min)
    python benchmarks/sbw_rig_told_jacobi.py --delay 3

Issue 22: ``sbw_slalom_rig`` under ``--algorithm jacobi`` with d told cycles (``sbw_bus.command_delay``
= ``sbw_sensors.measurement_delay`` = d, the MRAC told d on top of the ``jacobi`` set's 2 / 1, as in
``benchmarks/sbw_rig_envelope.py``'s "delay d told" rows) misses the 4.7-count e_1 / e_2 claims. Each
row is one 10 s MRAC run with the setting on top. Columns: the MRAC's measured max |e_1| / |e_2| after
1 s in counts (what the claims judge; e_2 is a difference of two encoder readings: whole counts, 4
passes and 5 fails), the plant's true e_1 / e_2 (counts), and the claims passed / judged.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np
from sbw_rig_envelope import JACOBI_DELAY, Q, delay_sets, judged_claims, simulate_rig

#: (label, the settings on top of the told delay): the feedback / drive observer poles (mrac.observer_hz,
#: 11 / 12 Hz in the rig systems) and the loops' gains (mrac.k_1 = 3, mu_1 = 150, k_2 = 61)
SETTINGS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("as merged", {}),
    ("observer 12 / 12 Hz", {"mrac.observer_hz[1]": 12.0}),
    ("observer 13 / 12 Hz", {"mrac.observer_hz[1]": 13.0}),
    ("observer 14 / 12 Hz", {"mrac.observer_hz[1]": 14.0}),
    ("observer 11 / 14 Hz", {"mrac.observer_hz[2]": 14.0}),
    ("observer 12 / 14 Hz", {"mrac.observer_hz[1]": 12.0, "mrac.observer_hz[2]": 14.0}),
    ("observer 13 / 14 Hz", {"mrac.observer_hz[1]": 13.0, "mrac.observer_hz[2]": 14.0}),
    ("observer 14 / 16 Hz", {"mrac.observer_hz[1]": 14.0, "mrac.observer_hz[2]": 16.0}),
    ("k_1 4", {"mrac.k_1": 4.0}),
    ("k_1 5", {"mrac.k_1": 5.0}),
    ("mu_1 200", {"mrac.mu_1": 200.0}),
    ("k_2 80", {"mrac.k_2": 80.0}),
    ("k_1 3.5, observer 11 / 14 Hz", {"mrac.k_1": 3.5, "mrac.observer_hz[2]": 14.0}),
    ("k_1 4, observer 11 / 14 Hz", {"mrac.k_1": 4.0, "mrac.observer_hz[2]": 14.0}),
)


def told_jacobi_sets(d: int) -> dict[str, Any]:
    """d cycles of CAN delay each way, the MRAC told d on top of the cycles Jacobi adds."""
    sets = delay_sets(d, d)
    sets["mrac.command_delay"] += JACOBI_DELAY[0]
    sets["mrac.measurement_delay"] += JACOBI_DELAY[1]
    return sets


def row(d: int, label: str, extra: dict[str, Any], stop: float) -> str:
    res, m = simulate_rig("slalom", {**told_jacobi_sets(d), **extra}, stop, "jacobi", "jacobi")
    after = np.asarray(res.time) >= 1.0 - 1e-9
    th_sw, th_1, th_2 = (np.asarray(res[n]) for n in ("sbw_reference.theta_sw", "sbw_plant.theta_1",
                                                       "sbw_plant.theta_2"))
    measured = [float(np.max(np.abs(np.asarray(res[f"mrac.e_{i}"]))[after])) / Q for i in (1, 2)]
    true = [float(np.max(np.abs(a - b)[after])) / Q for a, b in ((th_sw, th_1), (th_1, th_2))]
    judged = judged_claims(m)
    passed = sum(line.startswith("[PASS]") for line in judged)
    return (f"| {d} | {label} | {measured[0]:.1f} / {measured[1]:.1f} | {true[0]:.1f} / {true[1]:.1f} "
            f"| {passed}/{len(judged)} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--delay", type=int, action="append", choices=(2, 3), help="(default: both)")
    parser.add_argument("--stop", type=float, default=10.0, help="run length [s]")
    args = parser.parse_args(argv)
    print("| d told | setting | measured e_1 / e_2 | true e_1 / e_2 | claims |")
    print("|---|---|---|---|---|")
    for d in args.delay or (2, 3):
        for label, extra in SETTINGS:
            print(row(d, label, extra, args.stop), flush=True)
    print(f"{len(SETTINGS) * len(args.delay or (2, 3))} runs of {args.stop:g} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
