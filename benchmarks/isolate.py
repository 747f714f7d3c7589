"""What ``cosim run --isolate`` costs, and that a crash in any unit is reported by name.

Cost.  Each bundled system runs in this process with ``simulate()`` in-process and with
``isolate="all"`` (every FMU in a worker process of its own), interleaved, ``--repeat`` times each
after one warm-up run of both:

* per run: the wall time of a whole ``simulate()`` call of ``--short`` simulated seconds (units
  made, workers started and the FMUs loaded in them, initialization, steps, close), isolated
  minus in-process;
* per macro step: the wall time of the stepping loop alone (``RunStats.wall_time``) of ``--long``
  simulated seconds divided by its steps, isolated minus in-process (one round trip per unit and
  step: the worker sets the unit's inputs, steps it and returns its outputs).

Medians are printed; the two runs' CSVs are compared byte for byte (they must be identical).

Crashes.  For every unit of every bundled system, a run with ``--isolate`` whose worker of that unit
fails at t = 0.005 s (``HAPTIC_COSIM_WORKER_FAULT``, the worker's test hook; the kinds cycle through
abort, segv, exit, memory) must exit 1 with one line naming the unit and how its worker ended.

    python benchmarks/isolate.py [--systems sbw_circle ...] [--short 0.01] [--long 0.5] [--repeat 3]
                                 [--no-crashes]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = ("sbw_circle", "sbw_slalom", "rehab_2link", "rehab_3link")
KINDS = ("abort", "segv", "exit", "memory")
SHOWN = {"abort": "SIGABRT", "segv": "SIGSEGV", "exit": "exited with status 3", "memory": "MemoryError"}


def timed_run(ssp: Path, stop: float, isolate: str, out: Path) -> tuple[float, float, int]:
    """(whole call [s], stepping loop [s], steps) of one ``simulate()``."""
    from cosim.simulation import simulate

    t0 = time.perf_counter()
    res = simulate(ssp, stop_time=stop, output=out, isolate=isolate, quiet=True)
    return time.perf_counter() - t0, res.stats.wall_time, res.stats.steps


def cost(system: str, short: float, long: float, repeat: int, folder: Path) -> dict[str, float]:
    from cosim.export.systems import resolve_system

    ssp = resolve_system(system + ".ssp")
    runs: dict[str, list[float]] = {"run_in": [], "run_iso": [], "step_in": [], "step_iso": []}
    identical = True
    for k in range(repeat + 1):
        for mode, isolate in (("in", "none"), ("iso", "all")):
            whole, _, _ = timed_run(ssp, short, isolate, folder / f"{system}_{mode}_short.csv")
            _, loop, steps = timed_run(ssp, long, isolate, folder / f"{system}_{mode}_long.csv")
            if k:  # the first round warms the caches (bytecode, model descriptions, extraction)
                runs[f"run_{mode}"].append(whole)
                runs[f"step_{mode}"].append(loop / steps)
        identical &= (folder / f"{system}_in_long.csv").read_bytes() == \
            (folder / f"{system}_iso_long.csv").read_bytes()
    med = {key: statistics.median(values) for key, values in runs.items()}
    med["identical"] = float(identical)
    med["steps"] = float(steps)
    return med


def units_of(system: str) -> list[str]:
    from cosim.export.systems import resolve_system
    from cosim.ssp import load_ssp

    with load_ssp(resolve_system(system + ".ssp")) as sys_obj:
        return list(sys_obj.components)


def crash(system: str, unit: str, kind: str, folder: Path) -> tuple[bool, int, str]:
    tmp = Path(tempfile.mkdtemp(prefix="tmp_", dir=folder))
    env = dict(os.environ, HAPTIC_COSIM_WORKER_FAULT=f"{unit}:{kind}:0.005", TMPDIR=str(tmp))
    cmd = [sys.executable, "-m", "cosim", "run", f"{system}.ssp", "--isolate", "--stop-time", "0.02", "-q",
           "--no-metrics", "--unit-memory-limit", "1024", "-o", str(folder / f"crash_{system}_{unit}.csv")]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env, timeout=600)
    err = proc.stderr.strip()
    ok = (proc.returncode == 1 and len(err.splitlines()) == 1 and f"unit {unit!r}" in err
          and SHOWN[kind] in err and not any(tmp.iterdir()))
    return ok, proc.returncode, err


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--systems", nargs="+", default=list(SYSTEMS))
    parser.add_argument("--short", type=float, default=0.01, help="simulated seconds of the per-run runs")
    parser.add_argument("--long", type=float, default=0.5, help="simulated seconds of the per-step runs")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--no-crashes", action="store_true", help="measure the cost only")
    args = parser.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    failed = 0
    with tempfile.TemporaryDirectory(prefix="cosim_isolate_bench_") as tmp:
        folder = Path(tmp)
        print(f"{'system':<12} {'units':>5} {'run in':>8} {'run iso':>8} {'+run':>8} "
              f"{'step in':>9} {'step iso':>9} {'+step':>9} {'+/unit':>8}  same CSV")
        for system in args.systems:
            n = len(units_of(system))
            m = cost(system, args.short, args.long, args.repeat, folder)
            extra = m["step_iso"] - m["step_in"]
            print(f"{system:<12} {n:>5} {m['run_in']:>7.2f}s {m['run_iso']:>7.2f}s "
                  f"{m['run_iso'] - m['run_in']:>7.2f}s {m['step_in'] * 1e6:>7.0f}us "
                  f"{m['step_iso'] * 1e6:>7.0f}us {extra * 1e6:>7.0f}us {extra / n * 1e6:>6.0f}us  "
                  f"{'yes' if m['identical'] else 'NO'}", flush=True)
            failed += not m["identical"]
        if not args.no_crashes:
            print("\ncrash injected at t=0.005 s in each unit's worker (cosim run --isolate):")
            k = 0
            for system in args.systems:
                for unit in units_of(system):
                    kind = KINDS[k % len(KINDS)]
                    k += 1
                    ok, code, err = crash(system, unit, kind, folder)
                    failed += not ok
                    print(f"  {'ok ' if ok else 'BAD'} {system}/{unit} ({kind}): exit {code}: {err[:160]}",
                          flush=True)
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
