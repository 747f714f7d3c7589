"""The records of a parsed system source (``systems/<name>.toml``).

:func:`cosim.export.systems.load_system` fills them; :mod:`cosim.ssp.writer` turns them into an SSP.
They live in their own module so that the writer needs nothing from :mod:`cosim.export.systems`
(which calls the writer).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: the name of the default parameter set in the SSP (its .ssv files and ssv:ParameterSet name),
#: unless the source names it with ``default_parameter_set = "..."``
DEFAULT_SET = "default"


@dataclass
class ComponentSource:
    name: str
    unit: str
    unit_dir: Path
    step_multiple: int = 1
    parameters: dict[str, Any] = field(default_factory=dict)
    description: str = ""


@dataclass
class ConnectionSource:
    start: tuple[str, str]  # (instance, variable or vector base name)
    end: tuple[str, str]
    factor: float | None = None
    offset: float | None = None
    suppress_unit_conversion: bool = False
    where: str = ""


@dataclass
class SystemSource:
    """A parsed ``systems/<name>.toml``."""

    name: str
    path: Path
    description: str = ""
    start_time: float = 0.0
    stop_time: float = 10.0
    step_size: float = 1e-3
    components: dict[str, ComponentSource] = field(default_factory=dict)
    connections: list[ConnectionSource] = field(default_factory=list)
    parameter_sets: dict[str, dict[tuple[str, str], Any]] = field(default_factory=dict)
    default_set: str = DEFAULT_SET

    @property
    def units(self) -> dict[str, Path]:
        """unit name -> unit folder, for every unit the system uses."""
        return {c.unit: c.unit_dir for c in self.components.values()}
