"""Median ``fmi2DoStep`` time of each steer-by-wire FMU, measured through the built FMUs (FMPy).

Runs the SBW chain driver -> sbw_reference -> mrac <-> sbw_plant by hand at a fixed macro step,
as ``cosim run``'s Gauss-Seidel master does (order driver, sbw_reference, sbw_plant, mrac; each
unit's inputs written from the freshest outputs right before it steps, its outputs read right
after; every input fed from the output of the same name, the plant's ``tau_road`` from
``sbw_reference.tau_road``; the reference with ``input_hold = interpolate`` as in the systems),
and times each unit's ``doStep`` call alone (``time.perf_counter_ns`` around it, and the CPU time
of the process, ``time.process_time_ns``, which a loaded machine inflates less; setting inputs
and reading outputs, where the shell evaluates the outputs, are not counted).

The plant's inputs are recorded and replayed afterwards through the plain model
(:class:`fmus.sbw_plant.model.SbwPlant`, the same parameters) to count its TR-BDF2 sub-steps
and exact linear steps per axis and macro step: a figure the machine's load does not change.

Every unit that exists in ``fmus/`` is (re)built first with
:func:`cosim.export.fmu_build.build_unit` (a no-op when its FMU is up to date); a unit without an FMU
is skipped.

Goals (issue 16): ``sbw_plant`` median at most 20 us, ``sbw_reference`` p90 at most 60 us.

A/B in one run (the machine may be shared, so two runs at different times compare badly):
``--shadow UNIT`` adds a second instance of UNIT, fed the same inputs as the first right before
it steps, whose outputs go nowhere; its doStep is timed the same way (the two alternate which
steps first) and the ratio shadow/unit of the median and p90 is printed.  The shadow is the same
FMU with other start values (``--shadow-set sbw_plant.tol_theta=0``: the fixed grid) or another
FMU file (``--shadow-fmu sbw_reference=old/sbw_reference.fmu``: an older build).

    python benchmarks/sbw_step_time.py [--case slalom|circle] [--stop 10] [--step 1e-3]
                                       [--fmus build/fmus] [--json out.json] [--plant NAME=VALUE]
                                       [--shadow UNIT [--shadow-set UNIT.NAME=VALUE]
                                                      [--shadow-fmu UNIT=PATH]]
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
UNITS = ("driver", "sbw_reference", "sbw_plant", "mrac")
#: issue 16: (statistic, at most [us])
GOALS = {"sbw_plant": ("median_us", 20.0), "sbw_reference": ("p90_us", 60.0)}


def _load(fmu: Path, instance: str, start_values: dict[str, object]):
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(fmu))
    unzip = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=instance)
    slave.instantiate()
    refs = {v.name: v.valueReference for v in md.modelVariables}
    inputs = [v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    declared = {v.name: v for v in md.modelVariables}
    for name, value in start_values.items():
        if declared[name].type == "Enumeration":  # an item name -> its FMI value, set as an Integer
            items = {i.name: int(i.value) for i in declared[name].declaredType.items}
            slave.setInteger([refs[name]], [items[str(value)]])
        elif declared[name].type == "Boolean":
            text = str(value).strip().lower()
            if text not in ("true", "false", "1", "0", "1.0", "0.0"):
                raise SystemExit(f"{instance}.{name}: a Boolean is true or false, got {value!r}")
            slave.setBoolean([refs[name]], [text in ("true", "1", "1.0")])
        elif declared[name].type == "Integer":
            slave.setInteger([refs[name]], [int(float(value))])
        elif isinstance(value, str):
            slave.setString([refs[name]], [value])
        else:
            slave.setReal([refs[name]], [float(value)])
    slave.exitInitializationMode()
    return slave, refs, inputs, outputs, unzip


def _summary(times: list[int], cpu: list[int]) -> dict[str, float]:
    samples = sorted(times)
    cpu_sorted = sorted(cpu)
    return {
        "median_us": statistics.median(samples) / 1e3,
        "p90_us": samples[int(0.9 * (len(samples) - 1))] / 1e3,
        "max_us": samples[-1] / 1e3,
        "cpu_median_us": statistics.median(cpu_sorted) / 1e3,
        "cpu_p90_us": cpu_sorted[int(0.9 * (len(cpu_sorted) - 1))] / 1e3,
        "steps": len(samples),
    }


def measure(fmu_dir: Path, case: str = "slalom", stop: float = 10.0, step: float = 1e-3,
            build: bool = True, plant_start: dict[str, object] | None = None,
            shadow: str | None = None, shadow_start: dict[str, object] | None = None,
            shadow_fmu: Path | None = None) -> dict[str, dict[str, float]]:
    """Per unit: median, 90th percentile and max doStep time [us], median and p90 CPU time [us]
    and the number of steps; for ``sbw_plant`` also its sub-steps per axis and macro step (a
    replay).  With ``shadow``, also ``"<unit> (shadow)"``: the second instance (see the module
    docstring) with ``shadow_start`` over the unit's start values, or the FMU ``shadow_fmu``."""
    fmus: dict[str, Path] = {}
    for unit in UNITS:
        path = fmu_dir / f"{unit}.fmu"
        if build and (ROOT / "fmus" / unit / "fmu.py").exists():
            from cosim.export.fmu_build import build_unit

            path = build_unit(ROOT / "fmus" / unit, fmu_dir)  # a no-op when up to date
        if path.exists():
            fmus[unit] = path
    if "sbw_reference" not in fmus:
        raise SystemExit(f"no sbw_reference.fmu in {fmu_dir} and it could not be built")

    loaded = {}
    for unit, path in fmus.items():
        start: dict[str, object] = {}
        if unit == "driver":
            start = {"profile": case}
        elif unit == "sbw_reference":
            start = {"input_hold": "interpolate"}  # Gauss-Seidel: end-of-step samples, as the systems
        elif unit == "sbw_plant":
            start = dict(plant_start or {})
        loaded[unit] = _load(path, unit, start)
        if unit == shadow:
            shadow_loaded = _load(shadow_fmu or path, f"{unit}_shadow", {**start, **(shadow_start or {})})
    if shadow is not None and shadow not in loaded:
        raise SystemExit(f"--shadow {shadow}: no such unit (one of {', '.join(loaded)})")
    latest: dict[str, float] = {}
    source_of = {("sbw_plant", "tau_road"): "sbw_reference.tau_road"}

    def read(unit: str) -> None:
        slave, refs, _, outputs, _ = loaded[unit]
        for name, value in zip(outputs, slave.getReal([refs[o] for o in outputs]), strict=True):
            latest[name] = value
            latest[f"{unit}.{name}"] = value

    for unit in loaded:
        read(unit)
    times: dict[str, list[int]] = {unit: [] for unit in loaded}
    cpu: dict[str, list[int]] = {unit: [] for unit in loaded}
    shadow_times: list[int] = []
    shadow_cpu: list[int] = []

    def timed_step(slave, t: float, unit: str) -> tuple[int, int]:
        cpu_ns = time.process_time_ns()
        start_ns = time.perf_counter_ns()
        try:
            slave.doStep(currentCommunicationPoint=t, communicationStepSize=step)
        except Exception as exc:
            raise SystemExit(f"{unit}: doStep at t={t:g} s failed: {exc}") from exc
        return time.perf_counter_ns() - start_ns, time.process_time_ns() - cpu_ns

    plant_inputs: list[dict[str, float]] = []
    n = int(round(stop / step))
    for k in range(n):
        t = k * step
        for unit, (slave, refs, inputs, _, _) in loaded.items():
            values, vrs = [], []
            for name in inputs:
                key = source_of.get((unit, name), name)
                if key in latest:
                    vrs.append(refs[name])
                    values.append(latest[key])
            if vrs:
                slave.setReal(vrs, values)
            if unit == "sbw_plant":
                plant_inputs.append({name: latest[source_of.get((unit, name), name)] for name in inputs
                                     if source_of.get((unit, name), name) in latest})
            if unit == shadow:
                other = shadow_loaded[0]
                if vrs:
                    other.setReal([shadow_loaded[1][name] for name in inputs
                                   if source_of.get((unit, name), name) in latest], values)
                if k % 2:  # alternate which of the two steps first
                    wall, used = timed_step(other, t, unit)
                    shadow_times.append(wall)
                    shadow_cpu.append(used)
                    wall, used = timed_step(slave, t, unit)
                else:
                    wall, used = timed_step(slave, t, unit)
                    wall_s, used_s = timed_step(other, t, unit)
                    shadow_times.append(wall_s)
                    shadow_cpu.append(used_s)
            else:
                wall, used = timed_step(slave, t, unit)
            times[unit].append(wall)
            cpu[unit].append(used)
            read(unit)
    result = {}
    for unit, (slave, _, _, _, unzip) in loaded.items():
        slave.terminate()
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
        result[unit] = _summary(times[unit], cpu[unit])
    if shadow is not None:
        slave, _, _, _, unzip = shadow_loaded
        slave.terminate()
        slave.freeInstance()
        shutil.rmtree(unzip, ignore_errors=True)
        result[f"{shadow} (shadow)"] = _summary(shadow_times, shadow_cpu)
    if "sbw_plant" in result:
        result["sbw_plant"].update(_count_substeps(plant_inputs, step, plant_start or {}))
    return result


def _count_substeps(inputs: list[dict[str, float]], step: float,
                    start: dict[str, object]) -> dict[str, float]:
    """Replay the recorded plant inputs through the plain model: sub-steps per axis and macro step."""
    from fmus.sbw_plant.model import PlantParameters, SbwPlant

    plant = SbwPlant(PlantParameters.from_mapping(dict(start)))
    for k, values in enumerate(inputs):
        plant.step(k * step, step, values)
    n = max(1, len(inputs))
    return {f"{axis}_{kind}": getattr(getattr(plant, axis), f"{kind}_steps") / n
            for axis in ("feedback", "drive") for kind in ("tr_bdf2", "exact")}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--case", choices=("slalom", "circle"), default="slalom")
    parser.add_argument("--stop", type=float, default=10.0, help="simulated time [s]")
    parser.add_argument("--step", type=float, default=1e-3, help="macro step [s]")
    parser.add_argument("--fmus", type=Path, default=None,
                        help="folder with the built FMUs (default: build/fmus; a temporary one with --fresh)")
    parser.add_argument("--fresh", action="store_true", help="build every unit into a temporary folder")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    parser.add_argument("--plant", action="append", default=[], metavar="NAME=VALUE",
                        help="sbw_plant start value, e.g. --plant tol_theta=0 (the fixed sub-step grid)")
    parser.add_argument("--shadow", choices=UNITS, default=None,
                        help="time a second instance of this unit beside it (A/B in one run)")
    parser.add_argument("--shadow-set", action="append", default=[], metavar="UNIT.NAME=VALUE",
                        help="start value of the shadow instance, e.g. sbw_plant.tol_theta=0")
    parser.add_argument("--shadow-fmu", default=None, metavar="UNIT=PATH",
                        help="the shadow instance from another FMU file (e.g. an older build)")
    args = parser.parse_args(argv)

    def value_of(text: str) -> object:
        try:
            return float(text)
        except ValueError:
            return text

    plant_start: dict[str, object] = {}
    for item in args.plant:
        name, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--plant {item!r}: expected NAME=VALUE")
        plant_start[name] = value_of(value)
    shadow_start: dict[str, object] = {}
    for item in args.shadow_set:
        name, sep, value = item.partition("=")
        unit, dot, var = name.partition(".")
        if not sep or not dot or unit != args.shadow:
            parser.error(f"--shadow-set {item!r}: expected {args.shadow or 'UNIT'}.NAME=VALUE "
                         "(UNIT: the --shadow unit)")
        shadow_start[var] = value_of(value)
    shadow_fmu = None
    if args.shadow_fmu is not None:
        unit, sep, path = args.shadow_fmu.partition("=")
        if not sep or unit != args.shadow or not Path(path).is_file():
            parser.error(f"--shadow-fmu {args.shadow_fmu!r}: expected {args.shadow or 'UNIT'}=PATH of an FMU")
        shadow_fmu = Path(path)
    tmp = None
    if args.fresh:
        tmp = tempfile.TemporaryDirectory(prefix="sbw_bench_")
        fmu_dir = Path(tmp.name)
    else:
        fmu_dir = args.fmus or ROOT / "build" / "fmus"
        fmu_dir.mkdir(parents=True, exist_ok=True)
    try:
        result = measure(fmu_dir, args.case, args.stop, args.step, plant_start=plant_start,
                         shadow=args.shadow, shadow_start=shadow_start, shadow_fmu=shadow_fmu)
    finally:
        if tmp is not None:
            tmp.cleanup()
    print(f"doStep time per {args.step * 1e3:g} ms macro step, case {args.case}, {args.stop:g} s simulated")
    print(f"{'unit':<24}{'median us':>11}{'p90 us':>9}{'max us':>10}{'cpu med us':>12}"
          f"{'cpu p90 us':>12}  goal")
    for unit, r in result.items():
        goal = GOALS.get(unit)
        verdict = ""
        if goal is not None:
            stat, limit = goal
            verdict = f"{stat[:-3]} <= {limit:g} us: " + ("met" if r[stat] <= limit else "MISSED")
        print(f"{unit:<24}{r['median_us']:>11.1f}{r['p90_us']:>9.1f}{r['max_us']:>10.1f}"
              f"{r['cpu_median_us']:>12.1f}{r['cpu_p90_us']:>12.1f}  {verdict}")
    if args.shadow is not None:
        a, b = result[args.shadow], result[f"{args.shadow} (shadow)"]
        what = str(shadow_fmu) if shadow_fmu else (shadow_start or "the same start values")
        ratios = ", ".join(f"{label} {b[key] / a[key]:.2f}" for label, key in (
            ("median", "median_us"), ("p90", "p90_us"), ("cpu median", "cpu_median_us"),
            ("cpu p90", "cpu_p90_us")))
        print(f"{args.shadow}: shadow ({what}) / unit, same run: {ratios}")
    plant = result.get("sbw_plant")
    if plant and "feedback_tr_bdf2" in plant:
        print(f"sbw_plant {plant_start or 'defaults'}: per macro step, TR-BDF2 sub-steps feedback "
              f"{plant['feedback_tr_bdf2']:.2f}, drive {plant['drive_tr_bdf2']:.2f}; exact linear steps "
              f"feedback {plant['feedback_exact']:.2f}, drive {plant['drive_exact']:.2f}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
