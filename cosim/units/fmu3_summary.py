"""An FMI 3.0 model description as the master's FMI 2.0 scalars: the variables and the element map.

:func:`summary3` gives :class:`cosim.units.fmu_unit.FmuFile` the variables of an FMI 3.0 FMU (an
array ``phi1_hat`` of 5 elements as ``phi1_hat[1]`` .. ``phi1_hat[5]``) and where each scalar lives;
:class:`cosim.units.fmu3_unit.Fmu3Unit` steps the FMU.  Its own module, so that the FMU file reads
the summary without importing the unit that is built on the file.
"""

from __future__ import annotations

from typing import Any

from ..engine.component import Variable, enumeration_items
from ..errors import InputError
from .start_values import typed_start

#: FMI 3.0 type -> the master's (FMI 2.0) type name
_TYPES = {"Float64": "Real", "Float32": "Real", "Int32": "Integer", "Int64": "Integer", "Int16": "Integer",
          "Int8": "Integer", "UInt32": "Integer", "UInt16": "Integer", "UInt8": "Integer",
          "Boolean": "Boolean", "String": "String", "Enumeration": "Enumeration"}

class Element:
    """Where one master scalar lives: the FMI 3.0 variable's value reference, its type, its size (0: a
    scalar) and the element's index (-1: a scalar)."""

    __slots__ = ("vr", "fmi3_type", "size", "index")

    def __init__(self, vr: int, fmi3_type: str, size: int, index: int) -> None:
        self.vr, self.fmi3_type, self.size, self.index = vr, fmi3_type, size, index


def _start_values(text: Any, vtype: str, count: int) -> list[Any]:
    if text is None:
        return [None] * count
    if count == 1:
        return [typed_start(vtype, text)]
    parts = str(text).split()
    if not parts:
        return [None] * count
    if len(parts) != count:  # one start value for every element
        parts = (parts * count)[:count]
    return [typed_start(vtype, p) for p in parts]


def summary3(md: Any, path: Any) -> tuple[dict[str, Any], dict[str, Element]]:
    """The summary :class:`FmuFile` keeps (as :func:`cosim.units.fmu_unit._summary`) for an FMI 3.0
    model description, with array elements as FMI 2.0 scalars, and the element map."""
    from .. import si_units as unitlib

    variables: list[Variable] = []
    elements: dict[str, Element] = {}
    names_of: dict[str, list[str]] = {}
    for sv in md.modelVariables:
        if sv.type not in _TYPES:
            raise InputError(f"{path}: variable {sv.name!r} of FMI 3.0 type {sv.type} is not supported")
        vtype = _TYPES[sv.type]
        dims = list(getattr(sv, "dimensions", None) or [])
        if len(dims) > 1 or any(d.start is None for d in dims):
            raise InputError(f"{path}: variable {sv.name!r}: only one-dimensional arrays of fixed size "
                             "are supported")
        size = int(dims[0].start) if dims else 0
        unit = sv.unit
        if unit is None and sv.declaredType is not None:
            unit = getattr(sv.declaredType, "unit", None)
        starts = _start_values(sv.start, vtype, max(size, 1))
        scalars = [f"{sv.name}[{i + 1}]" for i in range(size)] if size else [sv.name]
        names_of[sv.name] = scalars
        for i, scalar in enumerate(scalars):
            # a unique reference per element (nothing calls the FMU with it: Fmu3Unit uses the map)
            vr = int(sv.valueReference) if not size else (int(sv.valueReference) + 1) * 100_000 + i
            elements[scalar] = Element(int(sv.valueReference), sv.type, size, i if size else -1)
            variables.append(Variable(
                name=scalar, value_reference=vr, type=vtype,
                causality=sv.causality or "local",
                variability=sv.variability or ("continuous" if vtype == "Real" else "discrete"),
                unit=unit, start=starts[i], description=sv.description or "", initial=sv.initial,
                items=enumeration_items(sv.declaredType) if vtype == "Enumeration" else (),
            ))
    dependencies: dict[str, list[str]] | None = None
    declared = {}
    for u in md.outputs or []:
        if u.dependencies is None:
            continue
        inputs = [s for d in u.dependencies if d.causality == "input" for s in names_of[d.name]]
        for scalar in names_of[u.variable.name]:
            declared[scalar] = inputs
    dependencies = declared or None
    unit_definitions: dict[str, tuple[tuple[int, ...], float, float] | None] = {}
    for ud in md.unitDefinitions or []:
        if unit_definitions.get(ud.name) is not None:
            continue
        b = ud.baseUnit
        unit_definitions[ud.name] = None if b is None else (
            tuple(int(getattr(b, k, 0) or 0) for k in unitlib.BASE), float(b.factor or 1.0),
            float(b.offset or 0.0))
    summary = {"fmiVersion": md.fmiVersion,
               "modelIdentifier": None if md.coSimulation is None else md.coSimulation.modelIdentifier,
               "variables": variables, "output_dependencies": dependencies,
               "unit_definitions": unit_definitions}
    return summary, elements
