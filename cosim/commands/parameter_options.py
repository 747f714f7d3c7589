"""The command-line options that choose an SSP's parameter values: set and bindings reading."""

from __future__ import annotations

import argparse
from typing import Any


def add_parameter_options(parser: argparse.ArgumentParser | Any, *, with_set: bool = True) -> None:
    if with_set:
        # an empty NAME is refused when the set is looked up (cosim.engine.system.System.parameter_values)
        parser.add_argument("--parameter-set", metavar="NAME", default=None,
                            help="named parameter set (an SSP variant NAME.ssd, see docs/parameter_sets.md)")
    parser.add_argument(
        "--parameter-bindings", choices=("ssp", "libcosim"), default="ssp",
        help="how the SSD's ParameterBindings read: ssp (default, SSP 1.0: every binding applies, in order, "
             "later and higher-level ones win) or libcosim (the bindings of an element are alternative "
             "sets named by their ssv:ParameterSet; the first is the default)")
