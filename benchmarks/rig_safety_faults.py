"""The rig safety layer over the envelope of issue 22: which cases latch which fault, and how soon.

For every case, on the simulated rig (``sbw_circle_rig`` / ``sbw_slalom_rig``, the safety layer in
``sbw_bus``): once with the loss-of-control checks off (does the road wheel fall behind beyond the
tracking bound, and when: the loss of control), once with the defaults (the fault, when it
latched, and the latency from the crossing).  ``--emulated`` runs the injected cases through the
emulated rig too (``--rig emulated``, real time) and prints the rig's fault and its time.

    python benchmarks/rig_safety_faults.py                 # ~90 runs of 3 s, a few minutes
    python benchmarks/rig_safety_faults.py --injected      # only the injected losses of control
    python benchmarks/rig_safety_faults.py --emulated      # ... and the same through the emulated rig

Columns: ``lag`` the peak true |theta_1 - theta_2| with the checks off (counts), ``crossed`` when it
first exceeded the bound (s), ``fault`` / ``at`` what latched with the checks on and when,
``latency`` at - crossed (ms; negative: the fault came first, e.g. a demand beyond the motor).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from cosim.errors import SimulationError
from cosim.simulation import open_system, simulate
from hil.safety import Fault, SafetyLimits

Q = 2 * math.pi / 72_000
BOUND = SafetyLimits().max_tracking_error
OFF = {"sbw_bus.max_tracking_error": math.inf, "sbw_bus.speed_range_1": math.inf,
       "sbw_bus.speed_range_2": math.inf, "sbw_bus.max_demand_time": math.inf}


def step(amplitude: float) -> dict:
    return {"driver.profile": "step", "driver.step_amplitude": amplitude}


def let_go(torque: float) -> dict:
    return {"driver.profile": "table", "driver.table_points": 4, "driver.table_time[1]": 0.0,
            "driver.table_torque[1]": 0.0, "driver.table_time[2]": 0.2, "driver.table_torque[2]": torque,
            "driver.table_time[3]": 1.0, "driver.table_torque[3]": torque, "driver.table_time[4]": 1.001,
            "driver.table_torque[4]": 0.0}


def chirp(amplitude: float) -> dict:
    return {"driver.profile": "chirp", "driver.chirp_amplitude": amplitude}


#: name -> (sbw_bus / mrac settings, the emulator's options for --emulated: None = not injected)
INJECTED = {
    "step 1.5 N.m, drive cut to 20 N.m": ({**step(1.5), "sbw_bus.drive_limit": 20.0},
                                          {"drive_limit": 20.0}),
    "drive stops responding at 0.3 s": ({"sbw_bus.drive_stop_time": 0.3}, {"drive_stop_time": 0.3}),
    "10 cycles of command delay, not told": ({"sbw_bus.command_delay": 10}, {"command_delay": 10}),
}
ENVELOPE = {
    "nominal": {},
    **{f"step {a:+g} N.m": step(a)
       for a in (0.5, -0.5, 1.0, -1.0, 1.5, -1.5, 1.7375, 1.75, 2.0, 3.0, 4.5, -4.5)},
    "ramp 1 N.m/s to 1.5 N.m": {"driver.profile": "ramp", "driver.ramp_rate": 1.0, "driver.ramp_limit": 1.5},
    "ramp 3 N.m/s to 4.5 N.m": {"driver.profile": "ramp", "driver.ramp_rate": 3.0, "driver.ramp_limit": 4.5},
    **{f"chirp {a:g} N.m": chirp(a) for a in (0.3, 0.8, 1.5)},
    **{f"let go from {a:g} N.m": let_go(a) for a in (0.9, 1.4, 2.0)},
    **{f"delay {d}, told": {"sbw_bus.command_delay": d, "mrac.command_delay": d} for d in (1, 2, 3)},
    **{f"delay {d + 1}, told {d}": {"sbw_bus.command_delay": d + 1, "mrac.command_delay": d}
       for d in (0, 1, 2)},
}


def one(system, sets: dict, stop: float) -> tuple[float, float, Fault, float]:
    loose = simulate(system, stop_time=stop, set_values={**sets, **OFF}, quiet=True)
    time = np.asarray(loose.time)
    lag = np.abs(np.asarray(loose["sbw_plant.theta_1"]) - np.asarray(loose["sbw_plant.theta_2"]))
    crossed = float(time[np.argmax(lag > BOUND)]) if np.any(lag > BOUND) else math.inf
    res = simulate(system, stop_time=stop, set_values=sets, quiet=True)
    fault = np.asarray(res["sbw_bus.fault"])
    if np.any(fault):
        first = int(np.argmax(fault != 0))
        return float(np.max(lag)), crossed, Fault(int(fault[first])), float(np.asarray(res.time)[first])
    return float(np.max(lag)), crossed, Fault.NONE, math.inf


def emulated(system_name: str, sets: dict, options: dict, stop: float) -> tuple[Fault, float]:
    from hil.rig import load_config, units_for

    cfg = load_config("emulated")
    cfg.answer_timeout = 1.0
    cfg.emulator = {**cfg.emulator, "watchdog_timeout": 5.0, **options}
    system, _ = open_system(f"sbw_{system_name}.ssp")
    driver_sets = {k: v for k, v in sets.items() if k.startswith("driver.")}
    units = units_for(cfg, system, verbose=False)
    try:
        simulate(system, stop_time=stop, set_values=driver_sets, replace_units=units, quiet=True)
    except SimulationError:
        pass
    finally:
        for unit in units.values():
            unit.close()
        system.close()
    session = units["sbw_plant"].session
    if session.fault_times:
        when, record = session.fault_times[0]
        return record.fault, when
    return Fault.NONE, math.inf


def row(name: str, lag: float, crossed: float, fault: Fault, at: float) -> str:
    latency = f"{(at - crossed) * 1e3:+.0f}" if math.isfinite(at) and math.isfinite(crossed) else "-"
    when = at if math.isfinite(at) else "-"
    return (f"| {name} | {lag / Q:,.0f} | {crossed if math.isfinite(crossed) else '-'} | "
            f"{fault.name if fault != Fault.NONE else 'none'} | {when} | {latency} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--injected", action="store_true", help="only the injected losses of control")
    parser.add_argument("--emulated", action="store_true",
                        help="the injected cases through the emulated rig too")
    parser.add_argument("--stop-time", type=float, default=3.0)
    args = parser.parse_args()
    limits = SafetyLimits()
    print(f"tracking bound {BOUND} rad ({BOUND / Q:.0f} counts) for {limits.max_tracking_time * 1e3:g} ms, "
          f"demand {limits.max_demand_time * 1e3:g} ms, encoder range {limits.speed_range_1} rad/s")
    cases = dict(INJECTED) if args.injected else {**INJECTED, **{k: (v, None) for k, v in ENVELOPE.items()}}
    for system_name in ("circle", "slalom"):
        system = open_system(f"sbw_{system_name}_rig.ssp")[0]
        print(f"\nsbw_{system_name}_rig, {args.stop_time:g} s\n")
        print("| case | lag (counts) | crossed (s) | fault | at (s) | latency (ms) |")
        print("|---|---|---|---|---|---|")
        for name, (sets, options) in cases.items():
            if system_name == "slalom" and "driver.profile" in sets:
                continue  # the two systems differ only in the driver's profile: the circle's row
            lag, crossed, fault, at = one(system, sets, args.stop_time)
            label = ("injected: " if options is not None else "") + name
            print(row(label, lag, crossed, fault, at), flush=True)
            if args.emulated and options is not None:
                rig_fault, rig_at = emulated(system_name, sets, options, min(args.stop_time, at + 0.1))
                same = "same" if (rig_fault, rig_at) == (fault, at) else "DIFFERENT"
                print(f"|   through --rig emulated | | | {rig_fault.name} | {rig_at} | ({same}) |",
                      flush=True)
        system.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
