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
