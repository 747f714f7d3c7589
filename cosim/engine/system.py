"""The flattened system a master runs: components, connections, parameter sets.

A :class:`System` is what the SSP reader (:func:`cosim.ssp.load_ssp`) produces
and what :func:`cosim.simulation.simulate` runs.  Nested SSP systems are
flattened (instance names joined with ``.``), every connection runs from a
component's output to a component's input and carries one affine map
``target = factor * source + offset`` (the SSP LinearTransformation composed
with every unit conversion on its way), and parameter sets are plain
``{(instance, variable): value}`` dicts.

A system can also be assembled in Python (tests, programmatic use): give each
:class:`Component` a ``factory`` returning a :class:`~cosim.engine.component.Unit`
instead of an FMU ``source``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from .component import Unit


@dataclass
class Connector:
    name: str
    kind: str  # input | output | parameter | calculatedParameter | inout
    type: str = "Real"  # Real | Integer | Boolean | String | Enumeration
    unit: str | None = None


@dataclass
class Component:
    """One unit instance of the system."""

    name: str
    source: Path | None = None  # FMU on disk
    factory: Callable[[], Unit] | None = None  # alternative to an FMU
    connectors: dict[str, Connector] = field(default_factory=dict)
    step_multiple: int = 1
    description: str = ""
    fmu: Any = None  # cosim.units.fmu_unit.FmuFile once loaded

    def make_unit(self, loader: str = "auto") -> Unit:
        """The unit of this component; ``loader``: auto | binary | python (:mod:`cosim.units.provenance`)."""
        if self.factory is not None:
            return self.factory()
        from ..units.direct_unit import make_fmu_unit
        from ..units.fmu_unit import FmuFile

        if self.fmu is None:
            if self.source is None:
                raise InputError(f"component {self.name!r} has neither an FMU source nor a factory")
            self.fmu = FmuFile(self.source)
        return make_fmu_unit(self.name, self.fmu, loader)


@dataclass
class Connection:
    """``start`` output -> ``end`` input, ``end = factor * start + offset``."""

    start: tuple[str, str]  # (instance, variable)
    end: tuple[str, str]
    factor: float = 1.0
    offset: float = 0.0
    where: str = ""  # file and element, for messages

    @property
    def source(self) -> str:
        return f"{self.start[0]}.{self.start[1]}"

    @property
    def target(self) -> str:
        return f"{self.end[0]}.{self.end[1]}"

    @property
    def is_identity(self) -> bool:
        return self.factor == 1.0 and self.offset == 0.0

    def __str__(self) -> str:
        text = f"{self.source} -> {self.target}"
        if not self.is_identity:
            text += f" (x{self.factor:g} {self.offset:+g})"
        return text


@dataclass
class Experiment:
    start_time: float = 0.0
    stop_time: float | None = None
    step_size: float | None = None


@dataclass
class System:
    name: str
    components: dict[str, Component] = field(default_factory=dict)
    connections: list[Connection] = field(default_factory=list)
    #: "" is the default set; every other set already includes the default values
    parameter_sets: dict[str, dict[tuple[str, str], Any]] = field(default_factory=lambda: {"": {}})
    #: set name -> why the SSP's variant of that name is not a parameter set of this system
    unavailable_sets: dict[str, str] = field(default_factory=dict)
    experiment: Experiment = field(default_factory=Experiment)
    description: str = ""
    path: Path | None = None  # the SSP as named by the user
    resources: list[Any] = field(default_factory=list)  # things to close (extraction folders, FMU files)

    # -- names ------------------------------------------------------------------
    def split_name(self, qualified: str) -> tuple[str, str]:
        """``"a.b.var[2]"`` -> ``(instance, variable)`` by the longest instance-name prefix."""
        best = None
        for inst in self.components:
            if qualified.startswith(inst + ".") and (best is None or len(inst) > len(best)):
                best = inst
        if best is None:
            from ..spelling import did_you_mean

            head = qualified.split(".", 1)[0]
            known = ", ".join(sorted(self.components))
            raise InputError(f"{qualified!r}: no component {head!r} in system {self.name!r}"
                             f"{did_you_mean(head, self.components)} (components: {known})")
        return best, qualified[len(best) + 1:]

    # -- parameter sets ---------------------------------------------------------
    def parameter_values(self, set_name: str | None = None) -> dict[tuple[str, str], Any]:
        if set_name == "":
            raise InputError("parameter_set '': a parameter set needs a name (leave the option out for "
                             "the default set)")
        key = set_name or ""
        if key not in self.parameter_sets:
            names = ", ".join(sorted(n for n in self.parameter_sets if n)) or "none"
            why = f"; {set_name!r}: {self.unavailable_sets[key]}" if key in self.unavailable_sets else ""
            raise InputError(f"{self.path or self.name}: no parameter set {set_name!r} (available: {names})"
                             + why)
        return dict(self.parameter_sets[key])

    @property
    def parameter_set_names(self) -> list[str]:
        return [n for n in self.parameter_sets if n]

    # -- life cycle ---------------------------------------------------------------
    def close(self) -> None:
        for comp in self.components.values():
            if comp.fmu is not None and hasattr(comp.fmu, "cleanup"):
                comp.fmu.cleanup()
        for res in reversed(self.resources):
            res.close()
        self.resources.clear()

    def __enter__(self) -> System:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
