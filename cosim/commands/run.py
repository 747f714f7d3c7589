"""``cosim run SYSTEM``: simulate an SSP system and write the results CSV."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..errors import InputError
from .parameter_options import add_parameter_options


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "run",
        help="simulate an SSP system",
        description="Simulate an SSP 1.0 system (archive, folder, or the file name of a bundled system "
                    "such as sbw_circle.ssp). Defaults come from the SSD's DefaultExperiment.",
    )
    # nargs="?": written after --set/--record (which take several values) argparse hands SYSTEM to the
    # option; system_argument() takes it back
    p.add_argument("system", nargs="?",
                   help="SSP archive or folder, or a bundled system name (sbw_circle.ssp)")
    p.add_argument("--start-time", type=float, metavar="T", help="start time [s]")
    p.add_argument("--stop-time", type=float, metavar="T", help="stop time [s]")
    p.add_argument("--step-size", type=float, metavar="H", help="macro step [s]")
    p.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default="gauss-seidel",
                   help="gauss-seidel (default: ordered, fresh outputs) or jacobi (libcosim semantics)")
    add_parameter_options(p)
    p.add_argument("--parameters", metavar="FILE.ssv", action="append", default=[],
                   help="apply an SSP parameter values file, names INSTANCE.VARIABLE (e.g. cosim identify's "
                   "identified.ssv); --set wins over it")
    p.add_argument("--set", action="extend", nargs="+", default=[], metavar="INSTANCE.VAR=VALUE",
                   help="set parameters or start values (several after one --set, or repeat --set)")
    p.add_argument("-o", "--output", metavar="FILE.csv", help="results CSV (default: results/<system>.csv)")
    p.add_argument("--record", action="extend", nargs="+", metavar="PATTERN",
                   help="record only the variables matching a PATTERN (fnmatch on instance.variable), of "
                   "every causality: outputs, inputs and parameters, so 'mrac.*' is all of mrac's variables "
                   "and 'mrac.e_*' its errors (without --record a run records every output)")
    p.add_argument("--output-interval", type=float, metavar="DT", help="record every DT seconds")
    p.add_argument("--real-time", nargs="?", const=1.0, type=float, metavar="FACTOR",
                   help="pace against the wall clock (FACTOR x real time, default 1)")
    p.add_argument("--rt-priority", type=int, default=80, metavar="N",
                   help="with --real-time: run the loop's thread at SCHED_FIFO priority N (1-99, default "
                        "80, as a rig config's sched_fifo) where permitted (root or CAP_SYS_NICE; the "
                        "summary says what it got, never fatal); 0: normal priority")
    p.add_argument("--rig", metavar="CONFIG", help="HIL rig configuration (TOML): units replaced by the rig")
    p.add_argument("--unit-loader", choices=("auto", "binary", "python"), default="auto",
                   help="how pythonfmu FMUs are called: auto (default: directly in this interpreter for "
                        "FMUs cosim built, the FMU binary for all others), binary (always through the "
                        "FMU's binary), python (directly for every pythonfmu FMU)")
    p.add_argument("--isolate", nargs="?", const="all", default="auto", metavar="UNIT[,UNIT]",
                   help="run FMUs each in a worker process of its own, so that a crash, _exit, hang or "
                        "runaway memory of one is a failed run naming it: every FMU (--isolate), the "
                        "instances named, none, or auto (default: the FMUs this checkout did not build)")
    p.add_argument("--unit-memory-limit", type=int, metavar="MIB",
                   help="address-space limit of each worker process of --isolate [MiB] (default 4096; "
                        "0: none)")
    p.add_argument("--max-wall-time", type=float, metavar="SECONDS",
                   help="fail the run (exit 1, whole rows kept) after this much wall time "
                        "(default: no limit)")
    p.add_argument("--max-step-wall-time", type=float, metavar="SECONDS",
                   help="fail the run when one macro step takes longer than this wall time "
                        "(a hung unit; default: no limit)")
    from .run_changes import add_change_options

    add_change_options(p)
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar and no summary")
    p.add_argument("--metrics", action=argparse.BooleanOptionalAction, default=True,
                   help="print the system's metrics at the end (default on)")
    p.set_defaults(func=run)


def system_argument(args: argparse.Namespace) -> str:
    """SYSTEM, also from ``cosim run --set mrac.k_1=2 sbw_circle.ssp`` (argparse gave it to --set)."""
    if args.system is not None:
        return str(args.system)
    if args.set and "=" not in args.set[-1]:
        return str(args.set.pop())
    if args.record and (args.record[-1].lower().endswith((".ssp", ".ssd")) or Path(args.record[-1]).exists()):
        return str(args.record.pop())
    isolate = getattr(args, "isolate", None)
    if isolate and (isolate.lower().endswith((".ssp", ".ssd")) or Path(isolate).exists()):
        args.isolate = "all"  # cosim run --isolate sbw_circle.ssp
        return str(isolate)
    raise InputError("the following arguments are required: system")


def parse_assignments(items: list[str]) -> dict[str, str]:
    values: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name.strip() or "." not in name:
            raise InputError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE")
        values[name.strip()] = value.strip()
    return values


def parameter_file_values(paths: list[str], system: Any = None) -> dict[str, str]:
    """``--parameters FILE.ssv``: ``{"instance.variable": value text}`` like ``--set``, each Real value
    converted from its ``unit`` to the variable's (:func:`cosim.ssp.ssv.converted_value`, the path an
    SSD binding takes)."""
    values: dict[str, str] = {}
    if not paths:
        return values
    from ..identification.parameter_file import read_ssv_parameters
    from ..ssp.ssv import converted_value

    for path in paths:
        pset = read_ssv_parameters(path)
        for p in pset.parameters:
            if "." not in p.name:
                raise InputError(f"{path}: parameter {p.name!r}: expected INSTANCE.VARIABLE names")
            value = p.value
            inst, _, vname = p.name.partition(".")
            comp = system.components.get(inst) if system is not None else None
            var = comp.fmu.variables.get(vname) if comp is not None and comp.fmu is not None else None
            if isinstance(value, float) and var is not None and var.type == "Real":
                tables = (pset.units, comp.fmu.unit_definitions)
                value = converted_value(value, p.unit, var.unit, f"{path}: parameter {p.name!r}", tables,
                                        tables)
            values[p.name] = repr(value) if isinstance(value, float) else str(value)
    return values


def rig_units(config: str, system: Any, results_path: Path | None = None) -> dict[str, Any]:
    try:
        from hil.rig import units_for
    except ImportError as exc:
        raise InputError(f"--rig needs the hil package (hil.rig.units_for), which is not available: "
                         f"{exc}") from None
    # the rig writes its CAN log beside the results file, same stem (.blf/.asc)
    return dict(units_for(config, system, results_path=results_path))


def default_output(system_arg: str) -> Path:
    stem = Path(system_arg).stem or "results"
    return Path("results") / f"{stem}.csv"


#: above this many recorded values the end-of-run metrics are not computed (they would hold their
#: columns in memory: the run itself stays flat in memory however long it is)
MAX_METRIC_VALUES = 2_000_000


def check_options(args: argparse.Namespace) -> None:
    """Numbers and names the run options must satisfy (each refused with exit 2)."""
    import math

    for option in ("start_time", "stop_time", "step_size", "output_interval", "real_time",
                   "max_wall_time", "max_step_wall_time"):
        value = getattr(args, option, None)
        if value is not None and not math.isfinite(value):
            raise InputError(f"--{option.replace('_', '-')} {value!r}: the {option.replace('_', ' ')} "
                             "must be a finite number")
    for option in ("step_size", "output_interval", "max_wall_time", "max_step_wall_time"):
        value = getattr(args, option, None)
        if value is not None and not value > 0:
            raise InputError(f"--{option.replace('_', '-')} {value!r}: the {option.replace('_', ' ')} "
                             "must be positive")
    if args.parameter_set is not None and not args.parameter_set.strip():
        raise InputError("--parameter-set '': name a parameter set (or leave the option out)")
    limit = getattr(args, "unit_memory_limit", None)
    if limit is not None and limit < 0:
        raise InputError(f"--unit-memory-limit {limit}: a number of MiB (0: no limit)")
    if args.real_time is not None and not args.real_time > 0:
        raise InputError(f"--real-time {args.real_time}: the factor must be positive")
    from ..engine.loop_priority import PRIORITY_RANGE, check_priority

    priority = getattr(args, "rt_priority", 0)
    try:
        check_priority(priority)
    except ValueError:
        raise InputError(f"--rt-priority {priority}: {PRIORITY_RANGE}") from None


def check_output(output: Path, inputs: list[str | None]) -> None:
    """The results file (and its sidecar) must not be one of the run's inputs."""
    from ..engine.observers import units_path
    from ..engine.results_csv import same_file

    for given in inputs:
        if not given:
            continue
        source = Path(given)
        if not source.exists():
            continue
        for target in (output, units_path(output)):
            inside = source.is_dir() and source.resolve() in target.resolve().parents
            if same_file(target, source) or (inside and target.name == "SystemStructure.ssd"):
                raise InputError(f"-o {output}: the results would overwrite the input {source} (refused)")


def run(args: argparse.Namespace) -> int:
    from ..engine.observers import summary_lines
    from ..file_paths import check_spelling, output_file
    from ..simulation import open_system, simulate

    args.system = system_argument(args)
    for option, value in (("SYSTEM", args.system), ("--rig", args.rig),
                          *(("--parameters", v) for v in args.parameters)):
        if value is not None:
            check_spelling(value, option)  # a NUL byte or an over-long path: bad input, not an OSError
    assignments = parse_assignments(args.set)
    check_options(args)
    if args.output is not None and not args.output.strip():
        raise InputError("-o '': name the results file (or leave -o out for results/<system>.csv)")
    output = output_file(args.output, "-o") if args.output else default_output(args.system)
    if output.suffix.lower() != ".csv":
        raise InputError(f"-o {output}: the results file must end in .csv")
    check_output(output, [args.system, args.rig, *args.parameters])
    from .run_changes import change_plan

    plan = change_plan(args)  # the scenario read and checked before the system is opened
    system, owned = open_system(args.system, args.parameter_bindings)
    try:
        if (args.start_time, args.stop_time, args.step_size) != (None, None, None):
            from ..simulation import require_whole_steps, time_axis

            require_whole_steps(*time_axis(system, args.start_time, args.stop_time, args.step_size))
        set_values = parameter_file_values(args.parameters, system)
        set_values.update(assignments)
        replace = rig_units(args.rig, system, output) if args.rig else None
        try:
            results = simulate(
                system, stop_time=args.stop_time, step_size=args.step_size, start_time=args.start_time,
                algorithm=args.algorithm, parameter_set=args.parameter_set, set_values=set_values,
                output=output, record=args.record, quiet=args.quiet, real_time=args.real_time,
                replace_units=replace, output_interval=args.output_interval, in_memory=False,
                max_wall_time=args.max_wall_time, max_step_wall_time=args.max_step_wall_time,
                hard_stop="cosim run", unit_loader=args.unit_loader, changes=plan, isolate=args.isolate,
                unit_memory_limit=args.unit_memory_limit, rt_priority=args.rt_priority,
            )
        finally:
            if plan is not None and plan.console is not None:
                plan.console.close()
            for unit in (replace or {}).values():
                close = getattr(unit, "close", None)
                if close is not None:
                    close()
        if not args.quiet:
            for line in summary_lines(results.stats, results.csv_path):
                print(line)
        values = (results.stats.steps + 1) * (len(results.names) + 1) if args.metrics else 0
        if args.metrics and values > MAX_METRIC_VALUES:
            print(f"metrics: not computed ({values} recorded values, more than {MAX_METRIC_VALUES}; "
                  f"`cosim report {args.system} --results {results.csv_path}` works from the file)")
        elif args.metrics:
            from .. import metrics  # not imported by a run that computes none (--no-metrics)

            evaluation = metrics.evaluate(system, results)
            for line in evaluation.lines:
                print(line)
            if evaluation.violations:
                for v in evaluation.violations:
                    print(f"violation: {v}", file=sys.stderr)
    finally:
        if owned:
            system.close()
    return 0
