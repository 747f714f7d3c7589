"""Wall time of our master vs libcosim on the same SSPs, the master's own overhead, and the floor.

For every bundled system (``systems/*.toml``, built on demand) or the SSPs
given on the command line, prints: wall time of a ``cosim run`` equivalent
(``simulate`` recording every output to a CSV, as ``cosim run`` does), wall
time of libcosim (``CosimExecution.from_ssp_file`` + a time-series observer on
every Real output) on the same SSP, stop time and step, their ratio, our
real-time factor, and the master overhead: stepping wall time minus the time
spent inside unit calls (FMI get/set/doStep), as a share of the stepping wall
time.  Each timing is the best of ``--repeat`` runs (the machine may be shared).

A second table compares whole processes, the median of ``--repeat`` runs each
(after one warm-up run of each command; the two commands alternate; in a user's
default environment, where Python writes bytecode: ``--env-as-is`` keeps this
one's, e.g. ``PYTHONDONTWRITEBYTECODE=1``):
``cosim run SSP`` (writing its CSV) against ``python -m cosim.libcosim_run``
(libcosim loading the SSP, running it and saving every Real output), with the
inside-run stepping time of ``cosim run`` against the plain-model loop
(:mod:`plain_loop`: the same models in the same order with no FMI and no
master), and the real-time factor.

    python benchmarks/master_overhead.py [--stop-time 5] [--repeat 3] [--whole-only] [--env-as-is] [SSP ...]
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


def libcosim_wall(ssp: Path, stop: float) -> float:
    """libcosim's load + run wall time, measured in a fresh process (see cosim.libcosim_run)."""
    from cosim.libcosim_run import run_libcosim

    return run_libcosim(ssp, stop)[2]


def process_env(as_is: bool) -> dict[str, str]:
    """The environment of the whole-process runs: a user's default (Python writes bytecode), unless
    ``as_is``.  This machine's environment sets ``PYTHONDONTWRITEBYTECODE=1``, under which every process
    compiles every module it imports again (cosim's, the FMUs', libcosimpy's wrappers): a cost of this
    environment, not of either host."""
    env = dict(os.environ)
    if not as_is:
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def process_wall(command: list[str], cwd: Path, env: dict[str, str] | None = None) -> float:
    """Wall time of one whole process (interpreter start, imports, load, run, results)."""
    t0 = time.perf_counter()
    proc = subprocess.run(command, capture_output=True, text=True, cwd=cwd, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{command[:4]} failed: {proc.stderr.strip()[-300:]}")
    return wall


def whole_process_table(ssps: list[Path], stop_time: float | None, repeat: int, tmp: Path,
                        env_as_is: bool = False) -> None:
    from plain_loop import plain_loop

    from cosim.ssp import load_ssp

    env = process_env(env_as_is)
    bytecode = ("PYTHONDONTWRITEBYTECODE=1" if env.get("PYTHONDONTWRITEBYTECODE")
                else "bytecode written (a user's default)")
    print(f"\nwhole process, median of {repeat} after one warm-up run each, {bytecode} "
          "(and the floor: the plain-model loop)")
    header = (f"{'system':<18} {'stop':>5} {'cosim [s]':>9} {'libcosim [s]':>12} {'speed-up':>8} "
              f"{'inside [s]':>10} {'plain [s]':>9} {'inside/plain':>12} {'RTF':>7}")
    print(header)
    print("-" * len(header))
    for ssp in ssps:
        with load_ssp(ssp) as system:
            exp = system.experiment
        stop = stop_time if stop_time is not None else float(exp.stop_time or 1.0)
        ours_cmd = [sys.executable, "-m", "cosim", "run", str(ssp.resolve()), "--stop-time", repr(stop), "-q",
                    "--no-metrics", "-o", str(tmp / "whole.csv")]
        lib_cmd = [sys.executable, "-m", "cosim.libcosim_run", str(ssp.resolve()), repr(stop),
                   str(tmp / "lib.npz")]
        try:
            # one warm-up run each (caches: the page cache, bytecode, a bundled system's build check),
            # then the two commands alternate, so a drift in the machine's load meets both alike
            process_wall(ours_cmd, ROOT, env)
            process_wall(lib_cmd, tmp, env)
            ours_runs, lib_runs = [], []
            for _ in range(repeat):
                ours_runs.append(process_wall(ours_cmd, ROOT, env))
                lib_runs.append(process_wall(lib_cmd, tmp, env))
            ours_wall, lib_wall = statistics.median(ours_runs), statistics.median(lib_runs)
            plains, insides = zip(*(plain_loop(ssp, stop)[:2] for _ in range(repeat)), strict=True)
        except (RuntimeError, AssertionError) as exc:
            print(f"{ssp.stem:<18} failed: {str(exc)[:200]}")
            continue
        inside, plain = min(insides), min(plains)
        print(f"{ssp.stem:<18} {stop:>5g} {ours_wall:>9.3f} {lib_wall:>12.3f} {lib_wall / ours_wall:>7.2f}x "
              f"{inside:>10.3f} {plain:>9.3f} {inside / plain:>11.2f}x {stop / inside:>6.2f}x")
    print("speed-up = libcosim process / cosim process (goal >= 2.5); inside = cosim's stepping wall time "
          "(best of the repeats); plain = the same models stepped by hand (benchmarks/plain_loop.py; goal "
          "inside/plain <= 1.3); RTF = simulated s per stepping wall s")


def ours(ssp: Path, stop: float, algorithm: str, csv: Path) -> tuple[float, object]:
    from cosim.simulation import simulate

    t0 = time.perf_counter()
    res = simulate(ssp, stop_time=stop, algorithm=algorithm, output=csv)
    return time.perf_counter() - t0, res.stats


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("ssp", nargs="*", help="SSP files (default: every bundled system)")
    parser.add_argument("--stop-time", type=float, default=None, help="simulated time (default: the SSD's)")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--env-as-is", action="store_true",
                        help="run the whole processes in this environment as it is (default: without "
                             "PYTHONDONTWRITEBYTECODE, as on a user's machine)")
    parser.add_argument("--whole-only", action="store_true", help="only the whole-process table")
    parser.add_argument("--algorithm", default="jacobi", choices=("jacobi", "gauss-seidel"),
                        help="our algorithm (jacobi = libcosim's semantics, the fair comparison)")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    if args.ssp:
        ssps = [Path(p) for p in args.ssp]
    else:
        from cosim.export.systems import resolve_system

        ssps = [Path(resolve_system(p.stem + ".ssp")) for p in sorted((ROOT / "systems").glob("*.toml"))]
    from cosim.errors import CosimError
    from cosim.ssp import load_ssp

    if not args.whole_only:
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
        print("overhead = stepping wall time outside unit calls (CSV writing included), "
              "share of stepping time;")
        print("w/o CSV = the same without the time spent recording results (the algorithm's own cost)")
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    with tempfile.TemporaryDirectory() as tmp:
        whole_process_table(ssps, args.stop_time, max(1, args.repeat), Path(tmp), args.env_as_is)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
