"""``cosim identify CASE [-o DIR] [--data LOG]``: estimate a unit's parameters from a time-series case.

Writes ``DIR/identified.ssv`` (apply with ``cosim run --parameters`` or
``cosim validate --parameters``), ``DIR/estimates.csv`` and ``DIR/identify.txt``.
Exit code 0 when ``cosim validate`` of the case with the identified values
passes, 1 when it does not, 2 on bad input.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "identify",
        help="estimate unit parameters from measured data (CAN log, MDF4, CSV)",
        description="Identify the [identify] parameters of a time-series validation case (a case file or "
        "a bundled case such as rig_sbw_plant): least squares over the replay within the case's bounds, "
        "95 % intervals and correlations from the Jacobian, fit before/after; writes identified.ssv and "
        "estimates.csv, then validates the unit with the identified values.",
    )
    parser.add_argument("case", help="case file (TOML) or bundled case name")
    parser.add_argument("-o", "--output-dir", type=Path, default=None,
                        help="where the files go (default: results/identify/<case>)")
    parser.add_argument("--data", type=Path, default=None,
                        help="data file instead of the case's (log or CSV)")
    parser.add_argument("--no-validate", action="store_true",
                        help="skip the FMU validations before and after (the estimation only)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..identification.workflow import identify
    from ..validation.case import load_case

    case = load_case(args.case)
    out_dir = args.output_dir or Path("results") / "identify" / case.name
    result = identify(case, out_dir, args.data, validate_fmu=not args.no_validate)
    print("\n".join(result.lines))
    return 0 if result.passed else 1
