"""Wall time of our master vs libcosim on the same SSPs, and the master's own overhead.

For every bundled system (``systems/*.toml``, built on demand) or the SSPs
given on the command line, prints: wall time of a ``cosim run`` equivalent
(``simulate`` recording every output to a CSV, as ``cosim run`` does), wall
time of libcosim (``CosimExecution.from_ssp_file`` + a time-series observer on
every Real output) on the same SSP, stop time and step, their ratio, our
real-time factor, and the master overhead: stepping wall time minus the time
spent inside unit calls (FMI get/set/doStep), as a share of the stepping wall
time.  Each timing is the best of ``--repeat`` runs (the machine may be shared).

    python benchmarks/master_overhead.py [--stop-time 5] [--repeat 3] [SSP ...]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def libcosim_wall(ssp: Path, stop: float) -> float:
    """libcosim's load + run wall time, measured in a fresh process (see cosim.libcosim_run)."""
    from cosim.libcosim_run import run_libcosim

    return run_libcosim(ssp, stop)[2]


def ours(ssp: Path, stop: float, algorithm: str, csv: Path) -> tuple[float, object]:
    from cosim.simulation import simulate

    t0 = time.perf_counter()
    res = simulate(ssp, stop_time=stop, algorithm=algorithm, output=csv)
    return time.perf_counter() - t0, res.stats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("ssp", nargs="*", help="SSP files (default: every bundled system)")
    parser.add_argument("--stop-time", type=float, default=None, help="simulated time (default: the SSD's)")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--algorithm", default="jacobi", choices=("jacobi", "gauss-seidel"),
                        help="our algorithm (jacobi = libcosim's semantics, the fair comparison)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if args.ssp:
        ssps = [Path(p) for p in args.ssp]
    else:
        from cosim.systems import resolve_system

        ssps = [Path(resolve_system(p.stem + ".ssp")) for p in sorted((ROOT / "systems").glob("*.toml"))]
    from cosim.errors import CosimError
    from cosim.ssp import load_ssp

    header = (f"{'system':<16} {'stop':>6} {'step':>8} {'cosim [s]':>10} {'libcosim [s]':>12} "
              f"{'ratio':>6} {'RTF':>7} {'overhead':>9} {'w/o CSV':>8}")
    print(header)
    print("-" * len(header))
    with tempfile.TemporaryDirectory() as tmp:
        for ssp in ssps:
            with load_ssp(ssp) as system:
                exp = system.experiment
            stop = args.stop_time if args.stop_time is not None else float(exp.stop_time or 1.0)
            best_ours, best_stats = float("inf"), None
            best_lib = float("inf")
            failed = ""
            for _ in range(args.repeat):
                try:
                    wall, stats = ours(ssp, stop, args.algorithm, Path(tmp) / "out.csv")
                    if wall < best_ours:
                        best_ours, best_stats = wall, stats
                    best_lib = min(best_lib, libcosim_wall(ssp, stop))
                except CosimError as exc:
                    failed = str(exc)
                    break
            if failed:
                print(f"{ssp.stem:<16} {stop:>6g} failed: {failed[:200]}")
                continue
            print(f"{ssp.stem:<16} {stop:>6g} {exp.step_size:>8g} {best_ours:>10.3f} {best_lib:>12.3f} "
                  f"{best_lib / best_ours:>5.2f}x {best_stats.real_time_factor:>6.2f}x "
                  f"{best_stats.overhead_share * 100:>8.1f}% {best_stats.algorithm_share * 100:>7.1f}%")
    print("\nratio = libcosim wall / cosim wall (> 1: we are faster); RTF = simulated s per wall s;")
    print("overhead = stepping wall time outside unit calls (CSV writing included), share of stepping time;")
    print("w/o CSV = the same without the time spent recording results (the algorithm's own cost)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
