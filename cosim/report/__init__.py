"""Report figures of a run, one module per system kind (``cosim report SYSTEM``).

A kind module ``cosim/report/<kind>.py`` (``sbw.py``, ``rehab.py`` ...) provides::

    def applies(system) -> bool
        # True when the module knows this system (decide by instance names, as cosim.metrics does)

    def make_figures(results, system, out_dir: pathlib.Path) -> list[pathlib.Path]
        # write the kind's figures as PNG files into out_dir (it exists) and return their paths;
        # results is a cosim.simulation.Results (time, results["inst.var"], results.units);
        # a column that was not recorded is skipped, not an error

:func:`make_report` calls every module that applies.  Use matplotlib with the
``Agg`` backend (no display) and close each figure after saving.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path
from types import ModuleType
from typing import Any

from ..errors import InputError


def kinds() -> list[str]:
    """Names of the report modules installed next to this file."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def modules_for(system: Any) -> list[ModuleType]:
    """The report modules whose ``applies(system)`` is true."""
    found = []
    for kind in kinds():
        module = importlib.import_module(f"{__name__}.{kind}")
        applies = getattr(module, "applies", None)
        if applies is not None and hasattr(module, "make_figures") and applies(system):
            found.append(module)
    return found


def make_report(results: Any, system: Any, out_dir: str | Path) -> list[Path]:
    """Write the figures of every kind that applies; InputError when none does."""
    modules = modules_for(system)
    if not modules:
        names = ", ".join(sorted(getattr(system, "components", {}))) or "none"
        raise InputError(f"no report knows this system (instances: {names}; "
                         f"report kinds: {', '.join(kinds())})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    for module in modules:
        written.extend(module.make_figures(results, system, out))
    return written
