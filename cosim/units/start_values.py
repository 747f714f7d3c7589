"""A model description's start text as the value of the master's type (FMI 2.0 and 3.0 alike)."""

from __future__ import annotations

from typing import Any


def typed_start(vtype: str, start: Any) -> Any:
    """``start`` as a Real (float), Integer/Enumeration (int) or Boolean; unchanged when it does not
    parse (the unit's own check names it) or is None."""
    if start is None:
        return None
    try:
        if vtype == "Real":
            return float(start)
        if vtype in ("Integer", "Enumeration"):
            return int(start)
        if vtype == "Boolean":
            return start in (True, "true", "1", 1)
    except (TypeError, ValueError):
        return start
    return start
