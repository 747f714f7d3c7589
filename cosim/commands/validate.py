"""``cosim validate CASE [--set INSTANCE.VAR=VALUE ...]``: a unit against a data set.

Exit code 0 when every signal meets its limits, 1 when one does not, 2 on bad
input (case file, data file, unit).
"""

from __future__ import annotations

import argparse
from pathlib import Path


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
    parser.add_argument("-o", "--output-dir", type=Path, default=None,
                        help="where the report goes (default: build/validate/<case>)")
    parser.add_argument("--no-plots", action="store_true", help="text summary only")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..validation.case import load_case, parse_set
    from ..validation.report import summary, write_plots
    from ..validation.runner import validate

    case = load_case(args.case)
    overrides = parse_set(args.set_values, case.unit.instance)
    result = validate(case, overrides)
    text = summary(result)
    print(text)
    out_dir = args.output_dir or Path("build") / "validate" / case.name
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "summary.txt").write_text(text + "\n")
    if not args.no_plots:
        for path in write_plots(result, out_dir):
            print(f"figure: {path}")
    return 0 if result.passed else 1
