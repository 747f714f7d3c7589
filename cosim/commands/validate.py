"""``cosim validate CASE [--set INSTANCE.VAR=VALUE ...]``: a unit against a data set.

Exit code 0 when every signal meets its limits, 1 when one does not, 2 on bad
input (case file, data file, unit).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .output_paths import writable_folder


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "validate",
        help="compare a unit (FMU or SSP component) with a data set",
        description="Run a validation case (a case file, or the name of a bundled case such as "
        "carsim_aligning_torque): replay a time series or sweep an input quasi-statically, "
        "compare the outputs with the data, print the metrics and the verdict, write a PNG per signal.",
    )
    parser.add_argument("case", help="case file (TOML) or bundled case name")
    parser.add_argument("--set", dest="set_values", action="append", default=[], metavar="INSTANCE.VAR=VALUE",
                        help="override a parameter of the validated unit (repeatable)")
    parser.add_argument("-o", "--output-dir", default=None,
                        help="where the report goes (default: build/validate/<case>)")
    parser.add_argument("--no-plots", action="store_true", help="text summary only")
    parser.add_argument("--parameters", type=Path, metavar="FILE.ssv", default=None,
                        help="apply a parameter values file (e.g. cosim identify's identified.ssv); "
                        "--set wins over it")
    parser.add_argument("--data", default=None,
                        help="data file instead of the case's (CSV, BLF/ASC CAN log, MDF4)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..file_paths import make_output_folder, writing
    from ..validation.case import load_case, parse_set
    from ..validation.report import summary, write_plots
    from ..validation.runner import validate

    case = load_case(args.case)
    overrides = {}
    if args.parameters is not None:
        from ..identification.parameter_file import parameters_for_instance

        # ssv:Parameter records: converted from their unit to the variable's once the unit is open
        overrides.update(parameters_for_instance(args.parameters, case.unit.instance))
    overrides.update(parse_set(args.set_values, case.unit.instance))
    out_dir = writable_folder(make_output_folder(args.output_dir if args.output_dir is not None
                                                 else Path("build") / "validate" / case.name, "-o"),
                              "the validation results")
    data_path = args.data
    if data_path is None and case.rig_run is not None:
        # a bundled example whose data a bench run on the rig emulator makes (hil.bench)
        from ..identification.workflow import rig_run_log

        data_path, _ = rig_run_log(case, out_dir)
        print(f"bench run: {data_path}")
    result = validate(case, overrides, data_path=data_path)
    text = summary(result)
    print(text)
    with writing("the validation report"):
        (out_dir / "summary.txt").write_text(text + "\n")
        if not args.no_plots:
            for path in write_plots(result, out_dir):
                print(f"figure: {path}")
    return 0 if result.passed else 1
