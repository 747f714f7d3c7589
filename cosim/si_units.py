"""Unit strings, their SI base-unit exponents and conversions between them.

One table serves both ends: the FMU builder writes ``UnitDefinitions`` with
``BaseUnit`` exponents from it, and the master converts a connection whose two
ends have different units (``deg`` to ``rad``, ``km/h`` to ``m/s``).

Syntax (the Modelica/FMI convention): factors joined by ``.``, at most one
``/`` (everything after it is in the denominator, also joined by ``.``), an
integer exponent written straight after a symbol (``m2``, ``s-1``).
``"1"`` and ``""`` are dimensionless.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

#: the FMI 2.0 BaseUnit exponents, in the order FMI lists them
BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class UnitError(ValueError):
    """A unit string that cannot be parsed, or two units that do not convert."""


@dataclass(frozen=True)
class Unit:
    """A parsed unit: value_SI = factor * value + offset, with SI exponents."""

    exponents: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0

    def same_dimension(self, other: Unit) -> bool:
        return self.exponents == other.exponents

    def base_unit_attributes(self) -> dict[str, str]:
        """Attributes of the FMI ``BaseUnit`` element (non-zero ones only)."""
        attrs = {name: str(e) for name, e in zip(BASE, self.exponents, strict=True) if e}
        if self.factor != 1.0:
            attrs["factor"] = repr(self.factor)
        if self.offset != 0.0:
            attrs["offset"] = repr(self.offset)
        return attrs


def _e(**kw: int) -> tuple[int, ...]:
    return tuple(kw.get(b, 0) for b in BASE)


_PI = 3.141592653589793

#: symbol -> (exponents, factor, offset)
_SYMBOLS: dict[str, tuple[tuple[int, ...], float, float]] = {
    "kg": (_e(kg=1), 1.0, 0.0),
    "g": (_e(kg=1), 1e-3, 0.0),
    "m": (_e(m=1), 1.0, 0.0),
    "mm": (_e(m=1), 1e-3, 0.0),
    "cm": (_e(m=1), 1e-2, 0.0),
    "km": (_e(m=1), 1e3, 0.0),
    "s": (_e(s=1), 1.0, 0.0),
    "ms": (_e(s=1), 1e-3, 0.0),
    "min": (_e(s=1), 60.0, 0.0),
    "h": (_e(s=1), 3600.0, 0.0),
    "A": (_e(A=1), 1.0, 0.0),
    "K": (_e(K=1), 1.0, 0.0),
    "degC": (_e(K=1), 1.0, 273.15),
    "mol": (_e(mol=1), 1.0, 0.0),
    "cd": (_e(cd=1), 1.0, 0.0),
    "rad": (_e(rad=1), 1.0, 0.0),
    "deg": (_e(rad=1), _PI / 180.0, 0.0),
    "rev": (_e(rad=1), 2.0 * _PI, 0.0),
    "rpm": (_e(rad=1, s=-1), 2.0 * _PI / 60.0, 0.0),
    "Hz": (_e(s=-1), 1.0, 0.0),
    "N": (_e(kg=1, m=1, s=-2), 1.0, 0.0),
    "kN": (_e(kg=1, m=1, s=-2), 1e3, 0.0),
    "J": (_e(kg=1, m=2, s=-2), 1.0, 0.0),
    "W": (_e(kg=1, m=2, s=-3), 1.0, 0.0),
    "Pa": (_e(kg=1, m=-1, s=-2), 1.0, 0.0),
    "bar": (_e(kg=1, m=-1, s=-2), 1e5, 0.0),
    "V": (_e(kg=1, m=2, s=-3, A=-1), 1.0, 0.0),
    "Ohm": (_e(kg=1, m=2, s=-3, A=-2), 1.0, 0.0),
    "1": (_e(), 1.0, 0.0),
    "%": (_e(), 1e-2, 0.0),
}

_FACTOR = re.compile(r"^([A-Za-z%]+|1)(-?\d+)?$")


def _parse_factor(token: str, unit: str) -> tuple[tuple[int, ...], float]:
    match = _FACTOR.match(token)
    if not match or match.group(1) not in _SYMBOLS:
        raise UnitError(f"unknown unit symbol {token!r} in unit {unit!r}")
    exps, factor, offset = _SYMBOLS[match.group(1)]
    power = int(match.group(2)) if match.group(2) else 1
    if offset and (power != 1):
        raise UnitError(f"unit {unit!r}: an offset unit cannot take a power")
    return tuple(e * power for e in exps), factor**power


def parse(unit: str | None) -> Unit:
    """Parse a unit string; ``None``, ``""`` and ``"1"`` are dimensionless."""
    text = (unit or "1").strip()
    if text in _SYMBOLS:
        exps, factor, offset = _SYMBOLS[text]
        return Unit(exps, factor, offset)
    if text.count("/") > 1:
        raise UnitError(f"unit {unit!r}: at most one '/' is allowed")
    num, _, den = text.partition("/")
    exponents = [0] * len(BASE)
    factor = 1.0
    for sign, part in ((1, num), (-1, den)):
        if sign == -1 and not den:
            continue
        for token in part.split("."):
            if not token:
                raise UnitError(f"unit {unit!r}: empty factor")
            exps, f = _parse_factor(token, text)
            exponents = [a + sign * b for a, b in zip(exponents, exps, strict=True)]
            factor *= f if sign == 1 else 1.0 / f
    if _SYMBOLS.get(num, (None, 0, 0.0))[2]:
        raise UnitError(f"unit {unit!r}: an offset unit cannot be combined")
    return Unit(tuple(exponents), factor)


def conversion(from_unit: str | None, to_unit: str | None) -> tuple[float, float]:
    """(factor, offset) so that ``value_to = factor * value_from + offset``.

    Raises :class:`UnitError` when the two units have different dimensions.
    """
    a, b = parse(from_unit), parse(to_unit)
    if not a.same_dimension(b):
        raise UnitError(f"unit {from_unit!r} does not convert to {to_unit!r} (different dimensions)")
    factor = a.factor / b.factor
    offset = (a.offset - b.offset) / b.factor
    return factor, offset


#: a table of unit definitions: name -> Unit, or an FMU UnitDefinitions entry (exponents, factor,
#: offset), or None (declared without a BaseUnit: the name is then parsed)
UnitTable = Mapping[str, "Unit | tuple[tuple[int, ...], float, float] | None"]


def lookup(name: str, tables: Iterable[UnitTable] = ()) -> Unit | None:
    """The definition of ``name``: the first table that defines it, else the unit string parsed;
    None when neither knows it."""
    for table in tables:
        definition = table.get(name)
        if definition is not None:
            return definition if isinstance(definition, Unit) else Unit(*definition)
    try:
        return parse(name)
    except UnitError:
        return None


def value_conversion(from_name: str | None, to_name: str | None, where: str,
                     from_tables: Iterable[UnitTable] = (),
                     to_tables: Iterable[UnitTable] = ()) -> tuple[float, float]:
    """``(factor, offset)`` taking a value in ``from_name`` to ``to_name``: the one conversion every
    value that comes with a unit goes through (an SSD connection, an SSD parameter binding, an SSV
    file given to ``--parameters``).  No unit on either side, or the same unit: no conversion.
    An unknown unit, other dimensions or a conversion that is not finite is an
    :class:`~cosim.errors.InputError` naming ``where`` and both units."""
    from .errors import InputError

    if not from_name or not to_name or from_name == to_name:
        return 1.0, 0.0
    a, b = lookup(from_name, from_tables), lookup(to_name, to_tables)
    if a is None or b is None:
        unknown = from_name if a is None else to_name
        raise InputError(f"{where}: unit {unknown!r} is not defined, cannot convert {from_name!r} "
                         f"to {to_name!r}")
    if not a.same_dimension(b):
        raise InputError(f"{where}: unit {from_name!r} does not convert to {to_name!r} "
                         "(different dimensions)")
    if not (b.factor != 0 and math.isfinite(a.factor / b.factor)
            and math.isfinite((a.offset - b.offset) / b.factor)):
        raise InputError(f"{where}: converting {from_name!r} to {to_name!r} is not finite "
                         "(a unit factor is 0 or extreme)")
    return a.factor / b.factor, (a.offset - b.offset) / b.factor
