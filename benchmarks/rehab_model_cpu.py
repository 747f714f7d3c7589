"""CPU time of the rehab systems' plain models (issue 16), A/B between source trees, interleaved.

The plain-model loop of :mod:`plain_loop` (the units' ``fmus/<unit>/model.py`` objects, built by
each FMU's shell from the system's parameters, stepped in the master's Gauss-Seidel order with no
FMI and no master), timed by ``time.process_time`` (CPU seconds: on a shared machine wall time
swings 2x, CPU time far less).  Every run is a fresh process; with several ``--tree`` folders
(e.g. this checkout and a worktree of the commit before a change) the runs of the trees
alternate, and the median and the minimum of ``--repeat`` runs per tree are printed, with the
ratio of the first tree's median to each other's.  ``--split`` adds the CPU per macro step of
each unit's ``step`` and ``outputs`` (timed per call: the timer adds about 1 us per call).

    python benchmarks/rehab_model_cpu.py [SYSTEM ...] [--tree DIR ...] [--repeat 5] [--split]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def measure(root: Path, ssp: str, stop: float, split: bool) -> dict[str, Any]:
    """CPU seconds of the plain loop over ``stop`` seconds, in this process, of the tree ``root``."""
    sys.path[:0] = [str(root), str(root / "benchmarks")]
    from plain_loop import _split

    from cosim.simulation import open_system

    try:
        from cosim.engine.master import Master
        from cosim.export.systems import resolve_system
    except ImportError:  # a tree from before cosim/ was grouped into engine/, units/, export/
        from cosim.master import Master  # type: ignore[no-redef]
        from cosim.systems import resolve_system  # type: ignore[no-redef]

    system, _owned = open_system(resolve_system(ssp))
    step = float(system.experiment.step_size)
    units = {name: comp.make_unit("python") for name, comp in system.components.items()}
    try:
        master = Master(system, units, step, "gauss-seidel", None, {})
        master.initialize(0.0, stop, system.parameter_values(None))
        models, inputs = {}, {}
        for name, unit in units.items():
            slave = unit._slave
            models[name] = slave._ensure_model()
            slave._stepping = True
            inputs[name] = slave.inputs()
        outputs = {name: models[name].outputs(0.0, inputs[name]) for name in units}
        feeds: dict[str, list[tuple[Any, ...]]] = {n: [] for n in units}
        for c in system.connections:
            tb, ti = _split(c.end[1])
            sb, si = _split(c.start[1])
            feeds[c.end[0]].append((tb, ti, c.start[0], sb, si, c.factor, c.offset))
        order = [(name, models[name], inputs[name], feeds[name]) for name in master.order]
        cost = {name: [0.0, 0.0] for name in units}
        clock = time.process_time
        n = int(round(stop / step))
        started = clock()
        for k in range(n):
            t = k * step
            for name, model, ins, feed in order:
                for tb, ti, src, sb, si, factor, offset in feed:
                    value = outputs[src][sb] if si is None else outputs[src][sb][si]
                    value = float(value) * factor + offset
                    if ti is None:
                        ins[tb] = value
                    else:
                        ins[tb][ti] = value
                if split:
                    a = clock()
                    model.step(t, step, ins)
                    b = clock()
                    outputs[name] = model.outputs(t + step, ins)
                    cost[name][0] += b - a
                    cost[name][1] += clock() - b
                else:
                    model.step(t, step, ins)
                    outputs[name] = model.outputs(t + step, ins)
        total = clock() - started
    finally:
        for unit in units.values():
            unit.close()
        system.close()
    return {"cpu": total, "steps": n,
            "units": {name: [c / n * 1e6 for c in pair] for name, pair in cost.items()} if split else {}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("systems", nargs="*", default=["rehab_2link.ssp", "rehab_3link.ssp"])
    parser.add_argument("--tree", action="append", type=Path, help="source tree to measure (repeatable)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--stop-time", type=float, default=10.0)
    parser.add_argument("--split", action="store_true", help="also the CPU per step of each unit")
    parser.add_argument("--worker", type=Path, help=argparse.SUPPRESS)  # the tree to measure, here
    args = parser.parse_args(argv)
    if args.worker:
        print(json.dumps(measure(args.worker, args.systems[0], args.stop_time, args.split)))
        return 0
    trees = [t.resolve() for t in (args.tree or [ROOT])]
    script = Path(__file__).resolve()
    for ssp in args.systems:
        runs: dict[Path, list[dict[str, Any]]] = {t: [] for t in trees}
        for _ in range(args.repeat):
            for tree in trees:  # interleaved: the trees see the same load
                cmd = [sys.executable, str(script), ssp, "--worker", str(tree),
                       "--stop-time", str(args.stop_time)]
                if args.split:
                    cmd.append("--split")
                proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tree,
                                      env={**os.environ, "PYTHONPATH": str(tree)})
                if proc.returncode != 0:
                    raise SystemExit(f"{tree}: {proc.stderr.strip()[-400:]}")
                runs[tree].append(json.loads(proc.stdout.strip().splitlines()[-1]))
        first = statistics.median(r["cpu"] for r in runs[trees[0]])
        print(f"{Path(ssp).stem}, {args.stop_time:g} s: plain-model loop CPU, {args.repeat} interleaved runs")
        for tree in trees:
            cpus = [r["cpu"] for r in runs[tree]]
            median = statistics.median(cpus)
            line = f"  {str(tree):<40} median {median:6.3f} s  min {min(cpus):6.3f} s"
            if tree != trees[0]:
                line += f"  (first / this: {first / median:.2f})"
            print(line)
            if args.split:
                for unit in runs[tree][0]["units"]:
                    step = statistics.median(r["units"][unit][0] for r in runs[tree])
                    out = statistics.median(r["units"][unit][1] for r in runs[tree])
                    print(f"      {unit:<18} step {step:6.1f} us  outputs {out:6.1f} us per macro step")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
