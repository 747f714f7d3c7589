"""Errors the CLI maps to exit codes.

``InputError`` (exit 2): a bad file, element, variable or usage; the message
names the file and the element.  ``SimulationError`` (exit 1): a unit failed
or a value went NaN/Inf; the message names unit, variable and time.
"""

from __future__ import annotations


class CosimError(Exception):
    """Base of every error the CLI reports without a traceback."""

    exit_code = 2


class InputError(CosimError):
    """Malformed or unsupported input: exit code 2."""

    exit_code = 2


class SimulationError(CosimError):
    """The simulation failed at run time: exit code 1."""

    exit_code = 1


class Interrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during the steps: how far the run got, and where its results so far are
    (the CLI prints them and exits 130)."""

    def __init__(self, signal_name: str, time: float, stop_time: float, results: object = None) -> None:
        super().__init__(signal_name)
        self.signal_name, self.time, self.stop_time, self.results = signal_name, time, stop_time, results

    def __str__(self) -> str:
        where = f"; the results so far are in {self.results}" if self.results else ""
        return f"({self.signal_name}) at t={self.time:.9g} s of {self.stop_time:.9g} s{where}"
