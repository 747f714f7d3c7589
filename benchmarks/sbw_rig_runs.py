"""The rig claims of issue 10 over 10 s and 60 s, both thesis cases, the MRAC's default gains.

    python benchmarks/sbw_rig_runs.py              # sbw_*_rig.ssp through plain cosim (fast)
    python benchmarks/sbw_rig_runs.py --emulated   # cosim run sbw_*.ssp --rig emulated (real time)
    python benchmarks/sbw_rig_runs.py --thesis-sets  # the ideal thesis systems, every parameter set
    python benchmarks/sbw_rig_runs.py --rate-and-delay   # the 0.9 N.m step and one cycle of CAN delay

Prints, per run: safety fault (emulated only), max |e_1|, |e_2| after 1 s in counts against
max(2 % of peak |theta_sw|, 3 counts), the worst estimate settling and the peak torques.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from cosim.metrics import sbw as metrics
from cosim.simulation import open_system, simulate

Q = 2.0 * math.pi / 72_000


#: --rate-and-delay: (label, rig system, --set values); docs/design/rig_mrac.md "Rate limits", "Delay"
STEP = {"driver.profile": "step", "driver.step_amplitude": 0.9}
DELAY = {"sbw_bus.command_delay": 1}
RATE_AND_DELAY = (
    ("circle, 0.9 N.m step", "circle", STEP),
    ("circle, 0.9 N.m step, plain rate clamp", "circle", {**STEP, "mrac.pd_rate_margin": 1e12}),
    ("circle, command delay 1, predictor", "circle", {**DELAY, "mrac.command_delay": 1}),
    ("circle, command delay 1, no predictor", "circle", DELAY),
    ("slalom, command delay 1, predictor", "slalom", {**DELAY, "mrac.command_delay": 1}),
    ("slalom, command delay 1, no predictor", "slalom", DELAY),
    ("slalom, command delay 1, no predictor, no bound", "slalom", {**DELAY, "mrac.pd_rate_margin": 1e12}),
)


def run(case: str, stop: float, emulated: bool, set_values: dict | None = None):
    if not emulated:
        system, owned = open_system(f"sbw_{case}_rig.ssp")
        try:
            return simulate(system, stop_time=stop, quiet=True, set_values=set_values or {}), system
        finally:
            if owned:
                system.close()
    from hil.rig import load_config, units_for

    system, owned = open_system(f"sbw_{case}.ssp")
    units = units_for(load_config("emulated"), system, verbose=False)
    try:
        return simulate(system, stop_time=stop, replace_units=units, quiet=True), system
    finally:
        for unit in units.values():
            unit.close()
        if owned:
            system.close()


def thesis_sets() -> int:
    """e_1 / e_2 / settling as fractions of their limits, peak torques, in every parameter set."""
    failed = 0
    for case in ("circle", "slalom"):
        for name in (None, "high_boost", "low_boost", "stiff_column", "stiction"):
            system, owned = open_system(f"sbw_{case}.ssp")
            try:
                res = simulate(system, stop_time=10.0, parameter_set=name, quiet=True)
                m = metrics.compute(res, system)
            finally:
                if owned:
                    system.close()
            v = m.values
            limit = 0.02 * v["theta_sw_peak"]
            failed += bool(m.violations)
            print(f"{case:6s} {name or 'default':12s}: e_1 {v['e1_max_after_1s'] / limit:.3f}, e_2 "
                  f"{v['e2_max_after_1s'] / limit:.3f}, settling {v['estimate_drift_max'] / 0.05:.3f} of the "
                  f"limits; peak T {v['T1_peak']:.3f} / {v['T2_peak']:.2f} N.m: "
                  f"{'PASS' if not m.violations else 'FAIL'}", flush=True)
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--emulated", action="store_true", help="through the emulated rig over CAN")
    parser.add_argument("--stop", type=float, nargs="*", default=[10.0, 60.0])
    parser.add_argument("--thesis-sets", action="store_true",
                        help="the ideal sbw_circle / sbw_slalom in every parameter set: claims as fractions")
    parser.add_argument("--rate-and-delay", action="store_true",
                        help="the 0.9 N.m step (rate limit) and one cycle of command delay, 10 s each")
    args = parser.parse_args(argv)
    if args.thesis_sets:
        return thesis_sets()
    if args.rate_and_delay:
        runs = [(label, case, 10.0, sets) for label, case, sets in RATE_AND_DELAY]
    else:
        runs = [(case, case, stop, None) for case in ("circle", "slalom") for stop in args.stop]
    for label, case, stop, sets in runs:
        res, system = run(case, stop, args.emulated and sets is None, sets)
        m = metrics.compute(res, system)
        v = m.values
        verdict = "PASS" if not m.violations else "FAIL: " + "; ".join(m.violations)
        if sets and "driver.profile" in sets:  # the claims count from 1 s after the step (at 0.1 s)
            after = res.time >= 1.1 - 1e-9
            v = {**v, "e1_max_after_1s": float(np.max(np.abs(res["mrac.e_1"][after]))),
                 "e2_max_after_1s": float(np.max(np.abs(res["mrac.e_2"][after])))}
            ok = (max(v["e1_max_after_1s"], v["e2_max_after_1s"]) <= v["e_limit"]
                  and v["estimate_drift_max"] < metrics.DRIFT_FRACTION
                  and v["T1_peak"] <= metrics.T1_LIMIT and v["T2_peak"] <= metrics.T2_LIMIT)
            verdict = "PASS" if ok else "FAIL"
        fault = (f"safety fault {int(np.max(res['sbw_plant.safety_fault']))}, "
                 if "sbw_plant.safety_fault" in res.names else "")
        limit = max(0.02 * v["theta_sw_peak"], 3 * Q)
        print(f"{label:6s} {stop:4.0f} s: {fault}e_1 {v['e1_max_after_1s'] / Q:.1f}, e_2 "
              f"{v['e2_max_after_1s'] / Q:.1f} counts (claim {limit / Q:.1f}), settling "
              f"{100 * v['estimate_drift_max']:.2f} %, peak T {v['T1_peak']:.2f} / {v['T2_peak']:.1f} "
              f"N.m, {verdict}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
