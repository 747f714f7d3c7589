"""``cosim sweep``: parameter sweeps / Monte Carlo on dask.distributed, and ``cosim sweep plot``.

::

    cosim sweep SYSTEM|SWEEP.toml --vary INSTANCE.VAR=SPEC ... [--samples N] [--seed S]
                [--workers N | --scheduler tcp://HOST:PORT | --serial] [-o results.csv] ...
    cosim sweep plot RESULTS.csv --x PARAM [--y PARAM2] --metric NAME [-o figure.png]

Exit code 0 when the sweep completed (failed runs are rows with their error in
the status column), 1 when every run failed, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="parameter sweep / Monte Carlo of a system on dask.distributed (and 'sweep plot')",
        description="Run a system once per design point (grids of lists and ranges, Monte Carlo draws) "
        "on local worker processes or a Dask cluster, one results row per run, resumable. "
        "'cosim sweep plot RESULTS.csv --x P --metric M' draws a metric.",
        epilog="SPEC: 1,2,3 | START:STOP:COUNT | ±30% (uniform band; needs --samples) | ±30%:COUNT "
        "(grid over the band) | uniform(A,B) | normal(MU,SIGMA) (MU may be 'nominal', SIGMA 'P%')",
    )
    parser.add_argument("system", help="SSP file, bundled system name, or sweep file (.toml); or 'plot'")
    parser.add_argument("results", nargs="?", help=argparse.SUPPRESS)  # for 'sweep plot RESULTS.csv'
    parser.add_argument("--vary", action="append", default=[], metavar="INSTANCE.VAR=SPEC",
                        help="a varied parameter (repeatable)")
    parser.add_argument("--samples", type=int, default=None, help="Monte Carlo draws of the random SPECs")
    parser.add_argument("--seed", type=int, default=None, help="seed of the draws (default 0)")
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, default=None, help="local worker processes (default 2)")
    engine.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help="use an existing Dask cluster")
    engine.add_argument("--serial", action="store_true", help="run in this process, one run after another")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="results CSV (sweep; default results/<system>_sweep.csv) or figure PNG (plot)")
    parser.add_argument("--stop-time", type=float, default=None, metavar="T",
                        help="stop time of every run [s] (default the SSD's)")
    parser.add_argument("--start-time", type=float, default=None, metavar="T",
                        help="start time of every run [s] (default the SSD's)")
    parser.add_argument("--step-size", type=float, default=None, metavar="H",
                        help="macro step of every run [s] (default the SSD's)")
    parser.add_argument("--algorithm", choices=("gauss-seidel", "jacobi"), default=None,
                        help="master algorithm of every run (default gauss-seidel)")
    parser.add_argument("--parameter-set", default=None, metavar="NAME",
                        help="named parameter set (an SSP variant NAME.ssd, see docs/parameter_sets.md)")
    parser.add_argument("--parameter-bindings", choices=("ssp", "libcosim"), default=None,
                        help="how the SSD's ParameterBindings read: ssp (default, SSP 1.0) or libcosim "
                             "(alternative sets; see cosim run --help)")
    parser.add_argument("--set", dest="set_values", action="append", default=[], metavar="INSTANCE.VAR=VALUE",
                        help="a fixed value for every run (repeatable)")
    parser.add_argument("--metric", action="append", default=[], metavar="NAME=EXPR",
                        help="an extra metric over result columns, e.g. 'pk=max(abs(mrac.e_1[time > 1]))'")
    parser.add_argument("--no-system-metrics", action="store_true",
                        help="skip the system's own end-of-run figures")
    parser.add_argument("--trajectories", type=Path, default=None, metavar="DIR",
                        help="also write every run's results CSV into DIR")
    parser.add_argument("--record", action="append", default=None, metavar="PATTERN",
                        help="columns recorded per run (fnmatch; default all)")
    parser.add_argument("--max-wall-time", type=float, default=None, metavar="SECONDS",
                        help="wall-clock limit of one run (default 3600; the run fails, the sweep goes on)")
    parser.add_argument("--max-step-wall-time", type=float, default=None, metavar="SECONDS",
                        help="wall-clock limit of one macro step of a run (default 60: a hung unit)")
    parser.add_argument("--unit-loader", choices=("auto", "binary", "python"), default=None,
                        help="how FMUs are run, as in cosim run (default auto: our own Python FMUs directly)")
    parser.add_argument("--no-reuse", action="store_true",
                        help="make every run's units anew instead of keeping them per worker and resetting "
                             "them (fmi2Reset) between runs: for a third-party FMU whose reset is unreliable")
    parser.add_argument("--fresh", action="store_true", help="overwrite the results file instead of resuming")
    parser.add_argument("--retry-failed", action="store_true", help="on resume, run failed runs again")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    # plot options
    parser.add_argument("--x", default=None, help="plot: parameter on the x axis")
    parser.add_argument("--y", default=None, help="plot: second parameter (heat map for a grid)")
    parser.add_argument("--title", default=None, help=argparse.SUPPRESS)
    parser.set_defaults(func=run)


def _plot(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..sweep.plot import plot_sweep
    from .output_paths import writable_file, writable_folder

    if not args.results or not args.x or not args.metric:
        raise InputError("usage: cosim sweep plot RESULTS.csv --x PARAM [--y PARAM2] --metric NAME "
                         "[-o FILE.png]")
    if len(args.metric) != 1 or "=" in args.metric[0]:
        raise InputError("sweep plot: --metric takes one metric column name")
    if args.output is not None:
        writable_file(args.output, "the figure")
    else:  # the figure goes beside the results
        writable_folder(Path(args.results).parent, "the figure")
    path = plot_sweep(args.results, args.x, args.metric[0], args.y, args.output, args.title)
    print(f"figure: {path}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.system == "plot":
        return _plot(args)
    from ..errors import InputError
    from ..sweep import prepare
    from ..sweep.expressions import parse_metric
    from ..sweep.runner import run_sweep
    from ..sweep.spec import split_vary
    from ..sweep.sweep_file import is_sweep_file, load_sweep_file
    from ..validation.case import parse_value

    if args.results:
        raise InputError(f"unexpected argument {args.results!r} (only 'sweep plot' takes a results file)")
    options: dict = {}
    vary: dict = {}
    fixed: dict = {}
    metrics: dict = {}
    system = args.system
    if is_sweep_file(system):
        spec = load_sweep_file(system)
        system, vary, fixed, metrics, options = spec.system, spec.vary, spec.fixed, spec.metrics, spec.options
    for item in args.vary:
        name, text = split_vary(item)
        vary[name] = text
    for item in args.set_values:
        name, sep, text = item.partition("=")
        if not sep or "." not in name:
            raise InputError(f"--set {item!r}: expected INSTANCE.VAR=VALUE")
        fixed[name.strip()] = parse_value(text.strip())
    for item in args.metric:
        expression = parse_metric(item)
        metrics[expression.name] = expression.text
    if not vary:
        raise InputError("nothing to sweep: give --vary INSTANCE.VAR=SPEC (or a sweep file with [vary])")

    def pick(name: str, default=None):
        value = getattr(args, name)
        return value if value is not None else options.get(name, default)

    import math

    from ..sweep.execute import SAMPLE_MAX_STEP_WALL_TIME, SAMPLE_MAX_WALL_TIME

    for option in ("stop_time", "start_time", "step_size", "max_wall_time", "max_step_wall_time"):
        value = pick(option)
        if value is not None and (not isinstance(value, int | float) or isinstance(value, bool)
                                  or not math.isfinite(value)):
            raise InputError(f"--{option.replace('_', '-')} {value!r}: must be a finite number")
    for option in ("step_size", "max_wall_time", "max_step_wall_time"):
        value = pick(option)
        if value is not None and not value > 0:
            raise InputError(f"--{option.replace('_', '-')} {value!r}: must be positive")
    if pick("parameter_set") is not None and not str(pick("parameter_set")).strip():
        raise InputError("--parameter-set '': name a parameter set (or leave the option out)")
    if args.samples is not None and args.samples < 1:
        raise InputError(f"--samples {args.samples}: must be at least 1")
    # default into results/ (ignored by git), never the working folder itself
    default_output = Path("results") / f"{Path(str(system)).stem}_sweep.csv"
    output = args.output or (Path(options["output"]) if "output" in options else default_output)
    if output.suffix.lower() != ".csv":
        raise InputError(f"-o {output}: the sweep results file must end in .csv")
    trajectories = args.trajectories or options.get("trajectories")
    design, settings = prepare(
        system, vary, samples=pick("samples"), seed=pick("seed", 0), stop_time=pick("stop_time"),
        step_size=pick("step_size"), start_time=pick("start_time"),
        algorithm=pick("algorithm", "gauss-seidel"), parameter_set=pick("parameter_set"),
        parameter_bindings=pick("parameter_bindings", "ssp"), fixed=fixed,
        metrics=metrics, system_metrics=not args.no_system_metrics and options.get("system_metrics", True),
        trajectories=trajectories, record=args.record or options.get("record"),
        max_wall_time=pick("max_wall_time", SAMPLE_MAX_WALL_TIME),
        max_step_wall_time=pick("max_step_wall_time", SAMPLE_MAX_STEP_WALL_TIME),
        unit_loader=pick("unit_loader", "auto"),
        reuse_units=not args.no_reuse and options.get("reuse_units", True) is not False,
    )
    scheduler = args.scheduler
    if scheduler is None and not args.serial and args.workers is None:
        scheduler = options.get("scheduler")
    workers = pick("workers", 2)
    if workers < 1:
        raise InputError("--workers must be at least 1")
    where = "this process" if args.serial else (scheduler or f"a local cluster of {workers} worker processes")
    print(f"sweep: {len(design.runs)} run(s) of {settings.system.name} over {', '.join(design.names)} "
          f"on {where} -> {output}", file=sys.stderr)
    summary = run_sweep(design, settings, output, workers=workers, scheduler=scheduler, serial=args.serial,
                        fresh=args.fresh, retry_failed=args.retry_failed, progress=not args.quiet)
    for line in summary.lines():
        print(line)
    if summary.ok == 0 and summary.failed:
        # every run failed: one error line, as every other failing command gives (the rows keep each reason)
        reason, count = max(summary.errors.items(), key=lambda kv: kv[1], default=("no reason recorded", 0))
        more = "" if count == summary.failed else f" ({count} with this reason; the others in {output})"
        print(f"cosim sweep: error: every run failed ({summary.failed}): {reason[:300]}{more}",
              file=sys.stderr)
        return 1
    return 0
