"""Size and C-host start-up of standalone FMUs (``cosim build --standalone``) vs tool-coupling FMUs.

For every unit of ``fmus/``: builds both kinds into a temporary folder (or ``--out``), prints the
FMU size, then runs the repository's C host (tests/c_host/fmi2_host.c) with ``--repeat`` fresh
processes per FMU and prints the median seconds of fmpy's unzipping, of ``dlopen`` and of
``fmi2Instantiate`` (for the
first FMU of a process that includes starting the interpreter, importing numpy and the unit, and
building the unit's model; rehab_controller's path table comes from the planner's disk cache when
it is warm).  The standalone FMUs run with every Python hidden (``unshare -m``, as
tests/test_standalone_fmu.py does) when that is permitted, else in a bare environment; the
tool-coupling FMUs in a bare environment (they need the build's Python).  Then the four SBW units
in one process (later FMUs share the interpreter the first started), and the size of
rehab_controller's serialized FMU state.

    python benchmarks/standalone_fmu.py [--repeat 5] [--out DIR] [--units mrac driver ...]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
SBW = ["driver", "sbw_reference", "mrac", "sbw_plant"]


def _timings(host: Path, fmus: list[Path], tmp: Path, repeat: int, hidden: bool) -> list[tuple[float, float]]:
    from c_host_runner import BARE_ENV, HostRun, held_inputs, host_argv, parse_timings

    runs = []
    for fmu in fmus:
        sets, gets, _ = held_inputs(fmu)
        runs.append(HostRun(fmu, sets, gets[:1]))
    argv = host_argv(host, runs, tmp, 1e-3, 0)
    samples = []
    for _ in range(repeat):
        if hidden:
            from test_standalone_fmu import _run_without_python

            proc = _run_without_python(argv)
        else:
            proc = subprocess.run(argv, capture_output=True, text=True, env=BARE_ENV, timeout=300)
        if proc.returncode != 0:
            raise SystemExit(f"C host failed on {[f.name for f in fmus]}:\n{proc.stderr}")
        samples.append(parse_timings(proc.stderr))
    return [(statistics.median(s[i][0] for s in samples), statistics.median(s[i][1] for s in samples))
            for i in range(len(fmus))]


def _extract_seconds(fmu: Path, repeat: int) -> float:
    """Median seconds fmpy takes to unzip the FMU (every Python host pays it per run)."""
    import shutil
    import time

    from fmpy import extract

    samples = []
    for _ in range(repeat):
        started = time.perf_counter()
        where = extract(str(fmu))
        samples.append(time.perf_counter() - started)
        shutil.rmtree(where, ignore_errors=True)
    return statistics.median(samples)


def _state_size(fmu: Path) -> int:
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="state")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    for k in range(100):
        slave.doStep(k * 1e-3, 1e-3)
    size = len(slave.serializeFMUstate(slave.getFMUstate()))
    slave.terminate()
    slave.freeInstance()
    return size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--units", nargs="*", default=None)
    args = parser.parse_args(argv)

    from c_host_runner import compile_host

    from cosim.export.fmu_build import build_unit, discover_units

    units = discover_units()
    names = args.units or sorted(units)
    with tempfile.TemporaryDirectory(prefix="hc_bench_standalone_") as tmp_name:
        tmp = Path(tmp_name)
        out = args.out or tmp
        host = compile_host(tmp / "fmi2_host")
        hidden = subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode == 0
        standalone = {u: build_unit(units[u], out / "standalone", standalone=True) for u in names}
        coupling = {u: build_unit(units[u], out / "fmus") for u in names}
        where = "every Python hidden (unshare -m)" if hidden else "bare environment (unshare not permitted)"
        print(f"C host, median of {args.repeat} processes; standalone: {where}; tool-coupling: bare env")
        print(f"{'unit':16s} {'standalone MB':>13s} {'unzip s':>8s} {'dlopen s':>9s} {'instantiate s':>13s}"
              f"   {'coupling MB':>11s} {'unzip s':>8s} {'dlopen s':>9s} {'instantiate s':>13s}")
        for u in names:
            (sl, si), = _timings(host, [standalone[u]], tmp, args.repeat, hidden)
            (cl, ci), = _timings(host, [coupling[u]], tmp, args.repeat, False)
            su, cu = _extract_seconds(standalone[u], args.repeat), _extract_seconds(coupling[u], args.repeat)
            print(f"{u:16s} {standalone[u].stat().st_size / 1e6:13.1f} {su:8.3f} {sl:9.3f} {si:13.3f}   "
                  f"{coupling[u].stat().st_size / 1e6:11.2f} {cu:8.3f} {cl:9.3f} {ci:13.3f}")
        if all(u in standalone for u in SBW):
            print("\nthe 4 SBW units in one C-host process (standalone), per FMU in load order:")
            for u, (load, inst) in zip(SBW, _timings(host, [standalone[u] for u in SBW], tmp, args.repeat,
                                                     hidden), strict=True):
                print(f"  {u:16s} dlopen {load:.3f} s  fmi2Instantiate {inst:.3f} s")
        if "rehab_controller" in standalone:
            print(f"\nrehab_controller serialized FMU state after 100 steps: "
                  f"{_state_size(coupling['rehab_controller'])} bytes (goal < 100000)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
