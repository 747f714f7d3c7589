"""``cosim run``'s options for changes during a run: ``--scenario FILE`` and the live ``--console``."""

from __future__ import annotations

import argparse
from typing import Any

from ..errors import InputError


def add_change_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", metavar="FILE",
                   help="OSP scenario (JSON/YAML, as libcosim reads it; or a bundled one by name, e.g. "
                        "gain_step.json): events overriding, biasing or resetting inputs and tunable "
                        "parameters; every change is in <results>.events.json")
    p.add_argument("--console", action="store_true",
                   help="a live console in the browser (127.0.0.1, the URL with its token printed at the "
                        "start): plots, run state, pause/resume/stop, tunable parameters")
    p.add_argument("--console-signals", action="extend", nargs="+", metavar="PATTERN",
                   help="signals the console plots (fnmatch on instance.variable, as cosim plot -y; "
                        "default: the first outputs of each unit)")
    p.add_argument("--console-port", type=int, default=0, metavar="PORT",
                   help="port of the console (default 0: a free one)")
    p.add_argument("--console-linger", type=float, default=0.0, metavar="SECONDS",
                   help="keep the console's page up this long after the run ends (its last state, a "
                        "failure's reason and latched faults stay visible; default 0)")
    p.add_argument("--console-window", type=float, default=5.0, metavar="SECONDS",
                   help="the console's rolling window (default 5 s of simulated time)")


def change_plan(args: argparse.Namespace) -> Any:
    """The run's :class:`~cosim.engine.changes.ChangePlan`, or None (no scenario, no console)."""
    if not args.scenario and not args.console:
        if args.console_signals:
            raise InputError("--console-signals needs --console")
        return None
    from ..engine.changes import ChangePlan

    scenario = None
    if args.scenario:
        from ..engine.scenario import load_scenario

        scenario = load_scenario(args.scenario)
    console = None
    if args.console:
        if not 0 <= args.console_port <= 65535:
            raise InputError(f"--console-port {args.console_port}: not a port number (0: a free one)")
        if not args.console_window > 0:
            raise InputError(f"--console-window {args.console_window}: must be a positive number of seconds")
        from ..console import Console

        console = Console(signals=args.console_signals, port=args.console_port, window=args.console_window,
                          announce=True)
        if not 0 <= args.console_linger <= 3600:
            raise InputError(f"--console-linger {args.console_linger}: 0 to 3600 seconds")
        console.linger = args.console_linger
    return ChangePlan(scenario, console)
