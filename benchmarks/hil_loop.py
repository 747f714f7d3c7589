"""Loop statistics of the HIL adapter at 1 kHz on this machine.

Three measurements, each printing period median, p99, max |error| and
overruns (hil.realtime.PeriodStats):

1. the bare loop clock (absolute deadlines, sleep + spin), no work;
2. the rig session alone: the safety layer, E2E encode/decode, the in-process
   emulator (plant model + driver) answering every cycle on python-can's
   virtual bus, constant torque requests;
3. the whole closed loop (``--system``, default sbw_circle): reference and MRAC
   FMUs in the master, rig in place of sbw_plant and driver, through
   ``cosim.simulation.simulate``; ``--config crossprocess`` runs the emulator in
   its own process over the loopback hub.

    python benchmarks/hil_loop.py [--seconds 2] [--system sbw_circle] [--config emulated]

The machine is shared (2 cores, other jobs): the numbers say what this
machine gave at that moment; ``uptime``'s load average is printed with them.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from hil.matrix import CanMatrix
from hil.realtime import RealTimeClock
from hil.rig import load_config, units_for


def bare_clock(seconds: float) -> list[str]:
    clock = RealTimeClock(1e-3)
    clock.start()
    for _ in range(int(seconds * 1000)):
        clock.wait()
    return ["1. bare loop clock:"] + ["   " + line for line in clock.stats().lines()]


def session_only(seconds: float) -> list[str]:
    cfg = load_config("emulated")
    cfg.on_fault = "continue"
    units = units_for(cfg, None, verbose=False)
    plant, driver = units["sbw_plant"], units["driver"]
    for unit in (plant, driver):
        unit.setup(0.0, None)
    for unit in (plant, driver):
        unit.enter_initialization()
    for unit in (plant, driver):
        unit.exit_initialization()
    work = []
    try:
        t = 0.0
        for _ in range(int(seconds * 1000)):
            plant.set({"T_1": 0.2, "T_2": 5.0, "tau_road": 1.0})
            t0 = time.perf_counter()
            plant.step(t, 1e-3)
            work.append(time.perf_counter() - t0)
            t += 1e-3
        session = plant.session
        lines = ["2. rig session + in-process emulator (no FMUs):"]
        lines += ["   " + line for line in session.clock.stats().lines()]
        lines.append(f"   safety: {session.monitor.fault.name}; frames received {session.frames_received}")
    finally:
        plant.close()
    return lines


def closed_loop(seconds: float, system_name: str, config: str) -> list[str]:
    from cosim.simulation import open_system, simulate

    system, owned = open_system(f"{system_name}.ssp")
    units = units_for(config, system, verbose=False)
    try:
        # the rig configuration's [controller.set] applies (units_for), nothing else overridden
        res = simulate(system, stop_time=seconds, replace_units=units)
    finally:
        for unit in units.values():
            unit.close()
        if owned:
            system.close()
    session = units["sbw_plant"].session
    late = res.time > min(1.0, seconds / 2)
    e1 = float(np.max(np.abs(res["mrac.e_1"][late])))
    e2 = float(np.max(np.abs(res["mrac.e_2"][late])))
    lines = [f"3. closed loop {system_name} through the rig ({config}):"]
    lines += ["   " + line for line in session.report_lines()]
    lines.append(f"   real-time factor {res.stats.real_time_factor:.2f}; max |e_1| {e1:.3g} rad, "
                 f"max |e_2| {e2:.3g} rad after {late.argmax() * 1e-3:g} s")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--system", default="sbw_circle")
    parser.add_argument("--config", default="emulated")
    parser.add_argument("--skip-closed-loop", action="store_true")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} on {os.cpu_count()} CPUs")
    print("\n".join(CanMatrix().bus_load(1e6, 1e-3).lines()))
    for lines in (bare_clock(args.seconds), session_only(args.seconds)):
        print("\n".join(lines), flush=True)
    if not args.skip_closed_loop:
        print("\n".join(closed_loop(args.seconds, args.system, args.config)))


if __name__ == "__main__":
    main()
