"""``cosim report SYSTEM [-o DIR] [--results CSV]``: the thesis's figures of a system as PNG files."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError
from .output_paths import writable_folder
from .parameter_options import add_parameter_options


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report",
        help="run a system (or read its results) and write its report figures as PNG",
        description="Run SYSTEM (an SSP file or a bundled system name) or read an earlier results CSV "
        "(--results), and write the figures of its kind (cosim/report/<kind>.py) into DIR.",
    )
    p.add_argument("system", help="SSP archive/folder or bundled system name, e.g. sbw_circle.ssp")
    p.add_argument("-o", "--output-dir", default=None,
                   help="folder for the PNG files (default results/<system>_report)")
    p.add_argument("--results", default=None, help="use this results CSV of SYSTEM instead of running it")
    add_parameter_options(p)
    p.add_argument("--set", action="append", default=[], metavar="INSTANCE.VAR=VALUE",
                   help="override a start value (repeatable)")
    p.add_argument("--stop-time", type=float, default=None, metavar="T",
                   help="stop time of the run [s] (default the SSD's; not with --results)")
    p.add_argument("--step-size", type=float, default=None, metavar="H",
                   help="macro step of the run [s] (default the SSD's; not with --results)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..report import make_report
    from ..simulation import Results, open_system, simulate
    from .run import parse_assignments

    default_dir = Path("results") / f"{Path(args.system).stem}_report"
    out_dir = writable_folder(Path(args.output_dir) if args.output_dir else default_dir, "the report figures")
    system, owned = open_system(args.system, args.parameter_bindings)
    try:
        if args.results:
            if args.set or args.parameter_set:
                raise InputError("--results reads a finished run: --set and --parameter-set do not apply")
            results = Results.from_csv(args.results)
            instances = sorted(system.components)
            if not any(name.split(".", 1)[0] in system.components for name in results.names):
                # e.g. a rehab run's CSV given to an SBW system: it used to write nothing and exit 0
                raise InputError(f"{args.results}: no column of {system.name}'s components "
                                 f"({', '.join(instances)}): the results of another system?")
        else:
            if (args.stop_time, args.step_size) != (None, None):
                from ..simulation import require_whole_steps, time_axis

                require_whole_steps(*time_axis(system, None, args.stop_time, args.step_size))
            results = simulate(system, stop_time=args.stop_time, step_size=args.step_size,
                               parameter_set=args.parameter_set, set_values=parse_assignments(args.set),
                               quiet=True)
        written = make_report(results, system, out_dir)
    finally:
        if owned:
            system.close()
    for path in written:
        print(path)
    if not written:
        print("cosim report: warning: no figure written: the results lack the columns the figures of "
              "this system need", file=sys.stderr)
    return 0
