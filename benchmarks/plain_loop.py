"""The plain-model loop: a system's model objects stepped by hand, with no FMI and no master.

The floor for what a co-simulation of our own units can cost: the same units,
parameters and Gauss-Seidel order as ``cosim run``, but every unit's plain model
(``fmus/<unit>/model.py``, as the FMU's shell builds it) is called directly: its
inputs gathered from the other models' outputs through the system's connections,
``model.step(t, h, inputs)``, then ``model.outputs(t + h, inputs)``; one row of
every connected and recorded output copied per step.  The loop is checked
against the master's own trajectories (it must reproduce them), so it measures
the same computation.

    python benchmarks/plain_loop.py [SYSTEM ...] [--stop-time 10]
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
_ELEMENT = re.compile(r"^(.*)\[(\d+)\]$")


def _split(scalar: str) -> tuple[str, int | None]:
    """``q[2]`` -> ("q", 1); ``x`` -> ("x", None)."""
    m = _ELEMENT.match(scalar)
    return (m.group(1), int(m.group(2)) - 1) if m else (scalar, None)


#: a connection into a unit: (target base, index, source unit, source base, index, factor, offset)
Feed = tuple[str, int | None, str, str, int | None, float, float]


def plain_models(system: Any, units: dict[str, Any], start: float, stop: float
                 ) -> tuple[Any, dict[str, Any], dict[str, dict[str, Any]], dict[str, list[Feed]]]:
    """``units`` (direct-path units of ``system``) initialized by the master (start values, the
    system's parameters), then ``(master, plain model, its inputs mapping, the connections into it)``
    per unit, the models stepping: what a plain-model loop steps by hand."""
    from cosim.engine.master import Master
    from cosim.units.direct_unit import DirectFmuUnit

    master = Master(system, units, float(system.experiment.step_size), "gauss-seidel", None, {})
    master.initialize(start, stop, system.parameter_values(None))
    models: dict[str, Any] = {}
    inputs: dict[str, dict[str, Any]] = {}
    for name, unit in units.items():
        assert isinstance(unit, DirectFmuUnit)
        slave = unit._slave
        models[name] = slave._ensure_model()
        slave._stepping = True
        inputs[name] = slave.inputs()
    feeds: dict[str, list[Feed]] = {n: [] for n in units}
    for c in system.connections:
        tb, ti = _split(c.end[1])
        sb, si = _split(c.start[1])
        feeds[c.end[0]].append((tb, ti, c.start[0], sb, si, c.factor, c.offset))
    return master, models, inputs, feeds


def plain_loop(ssp: str | Path, stop: float) -> tuple[float, float, dict[str, np.ndarray]]:
    """(stepping seconds of the plain loop, of the master on the same system, the plain trajectories)."""
    from cosim.simulation import open_system, simulate

    system, _owned = open_system(ssp)
    step = float(system.experiment.step_size)
    start = float(system.experiment.start_time or 0.0)
    master_run = simulate(system, stop_time=stop, unit_loader="python")
    units = {name: comp.make_unit("python") for name, comp in system.components.items()}
    try:
        master, models, inputs, feeds = plain_models(system, units, start, stop)
        outputs = {name: models[name].outputs(units[name].time, inputs[name]) for name in units}
        order = master.order
        recorded = [(inst, *_split(var)) for inst, var in master.recorded]
        n = int(round((stop - start) / step))
        rows: list[list[float]] = []
        t0 = time.perf_counter()
        for k in range(n):
            t = start + k * step
            for name in order:
                ins = inputs[name]
                for tb, ti, src, sb, si, factor, offset in feeds[name]:
                    value = outputs[src][sb] if si is None else outputs[src][sb][si]
                    value = float(value) * factor + offset
                    if ti is None:
                        ins[tb] = value
                    else:
                        ins[tb][ti] = value
                model = models[name]
                model.step(t, step, ins)
                outputs[name] = model.outputs(t + step, ins)
            rows.append([outputs[i][b] if j is None else outputs[i][b][j] for i, b, j in recorded])
        plain = time.perf_counter() - t0
        trajectories = {f"{i}.{v}": np.asarray([r[c] for r in rows], dtype=float)
                        for c, (i, v) in enumerate(master.recorded)}
        return plain, master_run.stats.wall_time, _checked(trajectories, master_run)
    finally:
        for unit in units.values():
            unit.close()
        system.close()


def _checked(plain: dict[str, np.ndarray], master_run: Any) -> dict[str, np.ndarray]:
    worst = 0.0
    for name, values in plain.items():
        reference = master_run[name][1:]  # the master's first row is the initial state
        scale = max(1.0, float(np.max(np.abs(reference))))
        worst = max(worst, float(np.max(np.abs(values - reference))) / scale)
    if worst > 1e-9:
        raise AssertionError(f"the plain loop does not reproduce the master (worst relative {worst:.3g})")
    return plain


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("systems", nargs="*", default=["sbw_circle.ssp", "rehab_2link.ssp"])
    parser.add_argument("--stop-time", type=float, default=10.0)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from cosim.export.systems import resolve_system

    print(f"{'system':<16} {'plain [s]':>10} {'cosim inside [s]':>17} {'ratio':>6}")
    for name in args.systems:
        plain, inside, _ = plain_loop(resolve_system(name), args.stop_time)
        print(f"{Path(name).stem:<16} {plain:>10.3f} {inside:>17.3f} {inside / plain:>5.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
