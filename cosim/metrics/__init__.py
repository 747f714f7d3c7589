"""Metrics printed at the end of ``cosim run``: one module per system kind.

Each module ``cosim/metrics/<kind>.py`` (``sbw.py``, ``rehab.py``, ...) has
``applies(system) -> bool`` (decided by instance names) and
``compute(results, system) -> Metrics``.  :func:`evaluate` runs every module
that applies and merges what they report; a module that is not installed is
skipped, one that raises is reported as a line (a metric bug must not lose a
finished run).
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass, field
from typing import Any


@dataclass
class Metrics:
    values: dict[str, float] = field(default_factory=dict)
    lines: list[str] = field(default_factory=list)
    violations: list[str] = field(default_factory=list)


def kinds() -> list[str]:
    """Names of the metric modules installed next to this file."""
    return sorted(m.name for m in pkgutil.iter_modules(__path__) if not m.name.startswith("_"))


def evaluate(system: Any, results: Any) -> Metrics:
    """Merge the metrics of every module whose ``applies(system)`` is true."""
    merged = Metrics()
    for kind in kinds():
        try:
            module = importlib.import_module(f"{__name__}.{kind}")
        except ImportError:
            continue
        applies = getattr(module, "applies", None)
        compute = getattr(module, "compute", None)
        if applies is None or compute is None:
            continue
        try:
            if not applies(system):
                continue
            m = compute(results, system)
        except Exception as exc:  # noqa: BLE001 - report, do not lose the run
            merged.lines.append(f"metrics {kind}: could not be computed ({type(exc).__name__}: {exc})")
            continue
        merged.values.update({f"{kind}.{k}" if f"{kind}." not in k else k: v for k, v in m.values.items()})
        merged.lines.extend(m.lines)
        merged.violations.extend(m.violations)
    return merged
