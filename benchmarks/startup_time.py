"""Fixed cost of a ``cosim run`` process: start-up and shut-down around a 1-step run.

Runs ``python -m cosim run SYSTEM --stop-time <one step> -q --no-metrics -o <tmp>.csv`` for
every bundled system (or the ones named), in fresh processes, and prints the minimum and median
of the wall time and of the CPU time (user + system, from ``wait4``) over ``--repeat`` runs.
With ``--base FOLDER`` (another checkout of the repository, e.g. a ``git worktree`` of main)
the same runs of that checkout alternate with this one's (A/B interleaved, so both see the same
machine load) and the ratio of the minima is printed.  ``--no-bytecode`` runs with
``PYTHONDONTWRITEBYTECODE=1`` (no ``__pycache__`` and no cache entries written: a read-only
install); by default bytecode is written, as on a user's machine.  Every system is run once
before the timing (building it if needed, filling the caches).

    python benchmarks/startup_time.py [--repeat 7] [--base ../main] [--no-bytecode] [SYSTEM ...]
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


def one_run(checkout: Path, system: str, out: Path, env: dict[str, str]) -> tuple[float, float]:
    """(wall, CPU) seconds of one ``cosim run`` process of ``checkout``."""
    # cwd = the checkout: ``-m cosim`` imports that checkout's package (sys.path[0])
    argv = [sys.executable, "-m", "cosim", "run", f"{system}.ssp", "--stop-time", "0.001", "-q",
            "--no-metrics", "-o", str(out)]
    start = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=checkout, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace") if proc.stderr else ""
    if proc.returncode != 0:
        raise SystemExit(f"{checkout}: cosim run {system}.ssp failed ({proc.returncode}): {err.strip()}")
    return wall, usage.ru_utime + usage.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("systems", nargs="*", default=list(SYSTEMS))
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--base", type=Path, help="another checkout to compare with (A/B interleaved)")
    parser.add_argument("--no-bytecode", action="store_true", help="PYTHONDONTWRITEBYTECODE=1")
    args = parser.parse_args()
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    if args.no_bytecode:
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    checkouts = {"this": ROOT}
    if args.base is not None:
        checkouts["base"] = args.base.resolve()
    times: dict[tuple[str, str], list[tuple[float, float]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.csv"
        for system in args.systems:
            for checkout in checkouts.values():
                one_run(checkout, system, out, env)  # build if needed, fill the caches
            for _ in range(args.repeat):
                for label, checkout in checkouts.items():
                    times.setdefault((label, system), []).append(one_run(checkout, system, out, env))
    mode = "PYTHONDONTWRITEBYTECODE=1" if args.no_bytecode else "bytecode written"
    print(f"cosim run SYSTEM --stop-time 0.001 -q --no-metrics ({mode}; {args.repeat} runs each, "
          f"seconds)")
    print(f"{'system':<14} {'checkout':<8} {'wall min':>9} {'wall med':>9} {'CPU min':>8} {'CPU med':>8}")
    for system in args.systems:
        for label in checkouts:
            runs = times[(label, system)]
            walls, cpus = [w for w, _ in runs], [c for _, c in runs]
            print(f"{system:<14} {label:<8} {min(walls):9.3f} {statistics.median(walls):9.3f} "
                  f"{min(cpus):8.3f} {statistics.median(cpus):8.3f}")
        if "base" in checkouts:
            a, b = times[("this", system)], times[("base", system)]
            print(f"{'':<14} {'base/this':<8} {min(w for w, _ in b) / min(w for w, _ in a):9.2f} "
                  f"{'':>9} {min(c for _, c in b) / min(c for _, c in a):8.2f}")


if __name__ == "__main__":
    main()
