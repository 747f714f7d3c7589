"""How closely libcosim, Ecos and FMPy run each bundled SSP as ``cosim run --algorithm jacobi`` does.

Prints one row per system: the largest difference over ``--stop`` seconds, and the number of
columns compared, measured as the tests measure it (tests/test_other_tools.py, tests/test_ecos.py):
libcosim and FMPy relative to each column's largest magnitude, Ecos absolute (its CSV has 6 decimals).

    python benchmarks/other_tools_agreement.py [--stop 2] [SYSTEM ...]
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def libcosim_error(ssp: Path, ours, stop: float) -> tuple[float, int]:
    from cosim.libcosim_run import run_libcosim

    times, values, _ = run_libcosim(ssp, stop, view=False)
    worst = 0.0
    for key, x in values.items():
        index = np.searchsorted(ours.time, times[key] - 1e-12)
        mine = np.asarray(ours[key], dtype=float)[index]
        worst = max(worst, float(np.max(np.abs(mine - x))) / max(float(np.max(np.abs(x))), 1e-12))
    return worst, len(values)


def fmpy_error(ssp: Path, ours, stop: float, system) -> tuple[float, int, str]:
    import pytest
    from test_other_tools import _fmpy_simulate_ssp

    step = float(system.experiment.step_size)
    kinds = {f"{i}.{v}": var for i, c in system.components.items() for v, var in c.fmu.variables.items()}
    with pytest.MonkeyPatch.context() as monkeypatch:
        theirs = _fmpy_simulate_ssp(ssp, stop, step, monkeypatch)
    worst, where, compared = 0.0, "", 0
    for key in theirs.dtype.names[1:]:
        var = kinds.get(key)
        if var is None or var.type != "Real" or var.causality not in ("output", "input"):
            continue
        lead = 2 if var.causality == "input" else 1
        x, c = np.asarray(theirs[key], dtype=float), np.asarray(ours[key], dtype=float)
        n = min(len(x), len(c) - lead)
        error = float(np.max(np.abs(x[:n] - c[lead:n + lead]))) / max(float(np.max(np.abs(c))), 1e-12)
        compared += 1
        if error > worst:
            worst, where = error, key
    return worst, compared, where


def ecos_error(ssp: Path, ours, stop: float, system, workdir: Path) -> tuple[float, int]:
    from test_ecos import feedthrough_outputs, run_ecos

    spec = importlib.util.find_spec("ecospy")
    exe = workdir / "ecos"
    shutil.copy2(Path(spec.origin).parent / "binaries" / "ecos", exe)
    exe.chmod(0o755)
    result, _ = run_ecos(exe, ssp, stop, float(system.experiment.step_size), workdir / ssp.stem)
    shifted = feedthrough_outputs(system)
    worst, compared = 0.0, 0
    for key, e in result.items():
        if key not in ours or key in shifted:
            continue
        inst, var = key.split(".", 1)
        lead = 1 if system.components[inst].fmu.variables[var].causality == "input" else 0
        c = np.asarray(ours[key], dtype=float)
        n = min(len(e), len(c) - 1)
        worst = max(worst, float(np.max(np.abs(e[:n] - c[lead:n + lead]))))
        compared += 1
    return worst, compared


def main() -> int:
    from cosim.export.systems import build_system, list_systems
    from cosim.simulation import simulate
    from cosim.ssp import load_ssp

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("systems", nargs="*")
    parser.add_argument("--stop", type=float, default=2.0)
    args = parser.parse_args()
    names = args.systems or sorted(list_systems())
    print(f"over {args.stop} s; libcosim and FMPy: largest |difference| / column's largest |value|; "
          "Ecos: largest |difference| (6-decimal CSV)")
    print("| system | libcosim (columns) | Ecos, no --parameterSet (columns) "
          "| FMPy simulate_ssp (columns, worst) |")
    print("| --- | ---: | ---: | ---: |")
    with tempfile.TemporaryDirectory(prefix="other_tools_") as tmp:
        for name in names:
            ssp, _ = build_system(list_systems()[name])
            with load_ssp(ssp) as system:
                ours = simulate(system, algorithm="jacobi", stop_time=args.stop, record=["*"])
                lc, lc_n = libcosim_error(ssp, ours, args.stop)
                ec, ec_n = ecos_error(ssp, ours, args.stop, system, Path(tmp))
                fp, fp_n, where = fmpy_error(ssp, ours, args.stop, system)
            print(f"| {name} | {lc:.1e} ({lc_n}) | {ec:.1e} ({ec_n}) | {fp:.1e} ({fp_n}, {where}) |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
