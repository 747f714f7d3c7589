"""``cosim identify CASE [-o DIR] [--data LOG]``: estimate a unit's parameters from a time-series case.

Writes ``DIR/identified.ssv`` (apply with ``cosim run --parameters`` or
``cosim validate --parameters``), ``DIR/estimates.csv``, ``DIR/residuals.png`` and
``DIR/identify.txt``.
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
        "95 % intervals (white-noise and robust) and correlations from the Jacobian, a residual analysis "
        "(model adequate: yes/no), an optional structure choice, fit before/after; writes identified.ssv, "
        "estimates.csv and residuals.png, then validates the unit with the identified values.",
    )
    parser.add_argument("case", help="case file (TOML) or bundled case name")
    parser.add_argument("-o", "--output-dir", default=None,
                        help="where the files go (default: results/identify/<case>)")
    parser.add_argument("--data", default=None,
                        help="data file instead of the case's (log or CSV)")
    parser.add_argument("--structure", default=None, metavar="NAME",
                        help="hold this one of the case's [[identify.structures]] (no structure choice; the "
                        "others only widen the robust intervals)")
    parser.add_argument("--no-validate", action="store_true",
                        help="skip the FMU validations before and after (the estimation only)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..errors import InputError
    from ..file_paths import input_file, make_output_folder, writing
    from ..identification.workflow import identify
    from ..validation.case import load_case

    case = load_case(args.case)
    if args.structure is not None:
        if case.identify is None:
            raise InputError(f"{case.path}: --structure {args.structure!r}: the case has no [identify] table")
        case.identify = {**case.identify, "keep_structure": args.structure}
    out_dir = make_output_folder(args.output_dir if args.output_dir is not None
                                 else Path("results") / "identify" / case.name, "-o")
    data = input_file(args.data, "--data", "data file not found") if args.data is not None else None
    with writing("the identification results"):
        result = identify(case, out_dir, data, validate_fmu=not args.no_validate)
    print("\n".join(result.lines))
    return 0 if result.passed else 1
