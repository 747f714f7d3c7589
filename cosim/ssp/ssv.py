"""SSP parameter values (``.ssv`` files and inline ``ssd:ParameterValues``).

A parameter set is read into :class:`ParameterSet`: its ``name`` (the
``ssv:ParameterSet name`` attribute: that is how ``--parameter-set NAME``
selects it, see :mod:`cosim.ssp.ssd`) and typed values.  A value that does
not parse as its declared type is an :class:`~cosim.errors.InputError`
naming the file and the parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lxml import etree

from .. import si_units as unitlib
from ..errors import InputError
from ..number_text import xsd_double, xsd_integer
from .safe_xml import describe, local, parse_xml, q

_VALUE_TAGS = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")


@dataclass
class Parameter:
    name: str
    type: str  # Real | Integer | Boolean | String | Enumeration
    value: Any
    unit: str | None = None


@dataclass
class ParameterSet:
    name: str
    parameters: list[Parameter] = field(default_factory=list)
    source: str = ""  # file (and element) it came from, for messages
    units: dict[str, Any] = field(default_factory=dict)  # ssv:Units, name -> cosim.si_units.Unit


def parse_real(text: str | None, where: str) -> float:
    """A Real attribute value: XML Schema's xs:double (``-1.5E3``, ``INF``, ``-INF``, ``NaN``; ASCII
    digits only: ``1_0`` or ``٣`` are not numbers, see :mod:`cosim.number_text`)."""
    if text is None:
        raise InputError(f"{where}: missing number")
    try:
        return xsd_double(text)
    except ValueError:
        hint = " (use INF, -INF or NaN)" if text.strip().lower().lstrip("+-") in (
            "inf", "infinity", "nan") else ""
        raise InputError(f"{where}: {text!r} is not a number{hint}") from None


def parse_typed(vtype: str, text: str | None, where: str) -> Any:
    """A value of FMI/SSP type ``vtype`` from its XML attribute text."""
    if text is None:
        raise InputError(f"{where}: missing value")
    if vtype == "Real":
        return parse_real(text, where)
    if vtype == "Integer":
        try:
            return xsd_integer(text)
        except ValueError:
            raise InputError(f"{where}: {text!r} is not an integer") from None
    if vtype == "Boolean":
        raw = text.strip()
        if raw in ("true", "1"):
            return True
        if raw in ("false", "0"):
            return False
        raise InputError(f"{where}: {text!r} is not a boolean (true/false)")
    return text


#: largest magnitude accepted for times, steps, factors and offsets in an SSD (beyond: refused)
MAX_MAGNITUDE = 1e15


def finite_real(text: str | None, where: str) -> float:
    """A Real attribute that must be a finite number of sane magnitude (times, steps, transformations)."""
    value = parse_real(text, where)
    if not math.isfinite(value) or abs(value) > MAX_MAGNITUDE:
        raise InputError(f"{where}: {text!r} must be a finite number of magnitude at most {MAX_MAGNITUDE:g}")
    return value


def read_units(element: etree._Element, source: str) -> dict[str, unitlib.Unit]:
    """``ssd:Units``/``ssv:Units`` -> name -> :class:`cosim.si_units.Unit`."""
    result: dict[str, unitlib.Unit] = {}
    for unit_el in element:
        if local(unit_el.tag) != "Unit":
            continue
        name = unit_el.get("name")
        base = unit_el.find(q("ssc", "BaseUnit"))
        where = f"{source}: {describe(unit_el)}"
        if name is None:
            raise InputError(f"{where}: unit without a name")
        if base is None:
            result[name] = unitlib.Unit((0,) * len(unitlib.BASE))
            continue
        try:
            exps = tuple(int(base.get(b, "0")) for b in unitlib.BASE)
        except ValueError:
            raise InputError(f"{where}: BaseUnit exponents must be integers") from None
        factor = finite_real(base.get("factor", "1"), f"{where} factor")
        offset = finite_real(base.get("offset", "0"), f"{where} offset")
        if factor == 0:
            raise InputError(f"{where}: BaseUnit factor must not be 0")
        result[name] = unitlib.Unit(exps, factor, offset)
    return result


def read_parameter_set(element: etree._Element, source: str) -> ParameterSet:
    """Parse an ``ssv:ParameterSet`` element (``source`` names the file)."""
    if element.tag != q("ssv", "ParameterSet"):
        raise InputError(f"{source}: expected <ssv:ParameterSet>, found {describe(element)}")
    name = element.get("name")
    if name is None:
        raise InputError(f"{source}: {describe(element)} has no name attribute")
    pset = ParameterSet(name=name, source=source)
    units_el = element.find(q("ssv", "Units"))
    if units_el is not None:
        pset.units = read_units(units_el, source)
    params = element.find(q("ssv", "Parameters"))
    if params is None:
        return pset
    for p in params:
        if p.tag != q("ssv", "Parameter"):
            continue
        pname = p.get("name")
        where = f"{source}: {describe(p)}"
        if not pname:
            raise InputError(f"{where}: parameter without a name")
        typed = [c for c in p if local(c.tag) in _VALUE_TAGS]
        if not typed:
            raise InputError(f"{where}: no value element (ssv:Real, ssv:Integer, ...)")
        value_el = typed[0]
        vtype = local(value_el.tag)
        if vtype == "Binary":
            raise InputError(f"{where}: Binary parameter values are not supported")
        value = parse_typed(vtype, value_el.get("value"), f"{where} <ssv:{vtype}>")
        pset.parameters.append(Parameter(pname, vtype, value, value_el.get("unit")))
    return pset


def read_ssv_file(path: Path, label: str | None = None) -> ParameterSet:
    """Read a ``.ssv`` file (``label`` names it in messages)."""
    name = label or str(path)
    if not path.is_file():
        raise InputError(f"{name}: parameter values file not found")
    return read_parameter_set(parse_xml(path, label=name), name)


def converted_value(value: float, from_unit: str | None, to_unit: str | None, where: str,
                    from_tables: tuple = (), to_tables: tuple = ()) -> float:
    """A Real parameter value given in ``from_unit`` (an ``ssv:Real unit``) in the variable's unit
    ``to_unit``, by :func:`cosim.si_units.value_conversion`: the one path an SSD binding and
    ``--parameters FILE.ssv`` share.  A value without a unit, or for a variable without one, is
    taken as it is (SSP 1.0: the unit is the variable's)."""
    f, o = unitlib.value_conversion(from_unit, to_unit, where, from_tables, to_tables)
    return value if (f, o) == (1.0, 0.0) else f * value + o
