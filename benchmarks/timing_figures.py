"""The wall-clock figures the tests used to assert, printed instead.

A test that bounds a wall time fails on a loaded machine (two copies of the suite on two cores
give any gap); the tests now check properties that hold under load (a paced step is never early,
the cache is read rather than planned again) and this script prints the figures:

1. ``Pacer`` (``--real-time``): gaps between paced steps of 10 ms around a 60 ms overrun; the
   smallest gap after the overrun (a catch-up burst would give gaps near 0) and the drift of the
   20 steps after it;
2. ``simulate(real_time=1.0 | 3.0)`` of the mass-spring example, 0.3 s: wall time and real-time factor;
3. the therapy robot's planner: two laps of each spec scenario, and a cached table read back;
4. the rig loop clock at 1 kHz, 300 cycles: median period (``benchmarks/hil_loop.py`` has more).

    python benchmarks/timing_figures.py

The machine is shared (2 cores, other jobs): the numbers say what this machine gave at that
moment; ``uptime``'s load average is printed with them.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))


def pacer() -> list[str]:
    from cosim.engine.pacing import Pacer

    h = 0.01
    p = Pacer(1.0)
    p.start(0.0)
    stamps = []
    for k in range(1, 31):
        if k == 10:
            time.sleep(0.06)
        p.wait_until(k * h, h)
        stamps.append(time.perf_counter())
    gaps = np.diff(stamps)
    drift = stamps[-1] - stamps[9] - 20 * h
    return [f"1. pacer: overruns {p.overruns}; smallest gap after the overrun {gaps[9:].min() * 1e3:.3f} ms "
            f"(step 10 ms); drift over the 20 steps after it {drift * 1e3:+.3f} ms"]


def real_time_runs() -> list[str]:
    from test_master import msd_python  # the tests' mass-spring example, in Python units

    from cosim.simulation import simulate

    lines = []
    for factor in (1.0, 3.0):
        t0 = time.perf_counter()
        res = simulate(msd_python(0.01, stop=0.3), real_time=factor)
        wall = time.perf_counter() - t0
        lines.append(f"2. simulate(real_time={factor:g}), 0.3 s: wall {wall:.3f} s "
                     f"(ideal {0.3 / factor:.3f} s), real-time factor {res.stats.real_time_factor:.3f}x")
    return lines


def planner() -> list[str]:
    from fmus.rehab_common.arms import make_arm
    from fmus.rehab_common.planner import plan, planned_table
    from fmus.rehab_common.scenarios import scenario

    lines = []
    for kind in ("2link", "3link"):
        t0 = time.perf_counter()
        plan(make_arm(kind), scenario(kind))
        lines.append(f"3. planner, two laps of the {kind} scenario: {time.perf_counter() - t0:.2f} s")
    with tempfile.TemporaryDirectory() as folder:
        os.environ["HAPTIC_COSIM_CACHE"] = folder
        arm, sc = make_arm("2link"), scenario("2link")
        planned_table(arm, sc, s_end=2 * math.pi + 0.01, ds=1e-3)
        t0 = time.perf_counter()
        planned_table(arm, sc, s_end=2 * math.pi + 0.01, ds=1e-3)
        read = time.perf_counter() - t0
        lines.append(f"3. planner, one lap read back from the cache: {read * 1e3:.1f} ms")
    return lines


def loop_clock() -> list[str]:
    from hil.realtime import RealTimeClock

    clock = RealTimeClock(1e-3)
    clock.start()
    for _ in range(300):
        clock.wait()
    stats = clock.stats()
    return [f"4. rig loop clock, 300 cycles at 1 kHz: median period {stats.median * 1e3:.4f} ms, "
            f"p99 {stats.p99 * 1e3:.4f} ms, overruns {stats.overruns}"]


def main() -> None:
    print(f"load average: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}, "
          f"{os.cpu_count()} cores")
    for part in (pacer, real_time_runs, planner, loop_clock):
        for line in part():
            print(line, flush=True)


if __name__ == "__main__":
    main()
