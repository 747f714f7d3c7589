"""The identified parameters as an SSP 1.0 parameter values file (``.ssv``).

One ``ssv:ParameterSet`` whose parameters are named ``INSTANCE.VARIABLE``
(``sbw_plant.I1``), typed ``ssv:Real`` with the unit: bound at the system
level of an SSD the names address the component's connectors directly; bound
at the component itself, ``ssd:ParameterBinding prefix="sbw_plant."`` strips
the instance name (SSP 1.0, 5.3.5).  ``cosim run --parameters FILE.ssv`` and
``cosim validate --parameters FILE.ssv`` apply it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lxml import etree

from ..errors import InputError

NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"


def write_ssv(path: Path, instance: str, values: dict[str, Any], units: dict[str, str | None],
              name: str = "identified", types: dict[str, str] | None = None) -> Path:
    """Real values with their unit; a value whose type is ``Enumeration`` (a structure's choice,
    e.g. ``friction = "sign"``) or ``String`` is written as such, by its item name."""
    root = etree.Element(f"{{{NS}}}ParameterSet", nsmap={"ssv": NS}, version="1.0", name=name)
    params = etree.SubElement(root, f"{{{NS}}}Parameters")
    for var, value in values.items():
        p = etree.SubElement(params, f"{{{NS}}}Parameter", name=f"{instance}.{var}")
        kind = (types or {}).get(var, "Real")
        if kind in ("Enumeration", "String"):
            etree.SubElement(p, f"{{{NS}}}{kind}", value=str(value))
            continue
        attrs = {"value": repr(float(value))}
        if units.get(var):
            attrs["unit"] = str(units[var])
        etree.SubElement(p, f"{{{NS}}}Real", **attrs)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True))
    return path


def read_ssv_parameters(path: str | Path) -> Any:
    """The :class:`cosim.ssp.ssv.ParameterSet` of a ``.ssv`` file (a regular file, checked first)."""
    from ..file_paths import input_file
    from ..ssp.ssv import read_ssv_file

    return read_ssv_file(input_file(path, "parameter values file", "parameter values file not found"))


def read_ssv_values(path: str | Path) -> dict[str, Any]:
    """``{"instance.variable": value}`` of a ``.ssv`` file, as written (no unit conversion)."""
    return {p.name: p.value for p in read_ssv_parameters(path).parameters}


def parameters_for_instance(path: str | Path, instance: str) -> dict[str, Any]:
    """The file's :class:`~cosim.ssp.ssv.Parameter` records for ``instance`` by variable name (names
    ``instance.var``; unqualified names too), with the file's ParameterSet itself under ``""``."""
    pset = read_ssv_parameters(path)
    found: dict[str, Any] = {}
    for p in pset.parameters:
        owner, dot, var = p.name.partition(".")
        if dot and owner == instance:
            found[var] = p
        elif not dot:
            found[p.name] = p
    if not found:
        raise InputError(f"{path}: no parameter for instance {instance!r} (names {instance}.VARIABLE)")
    return {"": pset, **found}


def values_for_instance(path: str | Path, instance: str) -> dict[str, Any]:
    """The file's values for ``instance`` (names ``instance.var``; unqualified names too)."""
    values: dict[str, Any] = {}
    for name, value in read_ssv_values(path).items():
        owner, dot, var = name.partition(".")
        if dot and owner == instance:
            values[var] = value
        elif not dot:
            values[name] = value
    if not values:
        raise InputError(f"{path}: no parameter for instance {instance!r} (names {instance}.VARIABLE)")
    return values
