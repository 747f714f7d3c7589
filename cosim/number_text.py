"""One grammar for numbers written as text: SSV/SSD attributes, ``--set`` values, data CSV cells.

Python's ``int()`` and ``float()`` are lenient: ``int("1_0")`` is 10, ``int("٣")`` (an
Arabic-Indic digit) is 3, ``float("0_0_2")`` is 2.0, ``float(" infinity ")`` is inf.  A
number written by another tool must mean the same here as there, so every reader uses the
grammars below instead (ASCII digits only, no ``_``):

* :func:`xsd_double` / :func:`xsd_integer`: XML Schema's ``xs:double`` and ``xs:int``
  lexical spaces (what SSP 1.0 attributes are): ``-1.5E3``, ``.5``, ``INF``, ``-INF``, ``NaN``;
* :func:`real` / :func:`integer`: the same decimal grammar for text typed by a user or read
  from a CSV, with the spellings a user types for the specials (``inf``, ``-inf``,
  ``infinity``, ``nan``, any case); an integer may be written as a whole float (``1e3``).

TOML values (case and sweep files) are already typed by TOML's own grammar (``tomllib``):
TOML allows ``1_000`` between digits, and that is what such a file means.
"""

from __future__ import annotations

import math
import re

_DECIMAL = r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?"
_XSD_DOUBLE = re.compile(rf"(?:{_DECIMAL}|[+-]?INF|NaN)", re.ASCII)
_INTEGER = re.compile(r"[+-]?[0-9]+", re.ASCII)
_REAL = re.compile(rf"(?:{_DECIMAL}|[+-]?(?:inf|infinity)|[+-]?nan)", re.ASCII | re.IGNORECASE)
#: XML Schema collapses these (and only these) around a value
_XML_SPACE = " \t\r\n"
#: the most digits an integer may have (Python's own limit for int() of a str is 4300)
MAX_INTEGER_DIGITS = 4300


def xsd_double(text: str) -> float:
    """An ``xs:double`` (``ValueError`` for anything else, e.g. ``1_0``, ``٣``, ``inf``)."""
    raw = text.strip(_XML_SPACE)
    if not _XSD_DOUBLE.fullmatch(raw):
        raise ValueError(f"{text!r} is not an xs:double (digits 0-9, '.', an exponent, INF, -INF or NaN)")
    if raw.endswith("INF"):
        return -math.inf if raw.startswith("-") else math.inf
    if raw == "NaN":
        return math.nan
    return float(raw)


def xsd_integer(text: str) -> int:
    """An ``xs:int``/``xs:integer`` lexical value: optional sign and ASCII digits only."""
    raw = text.strip(_XML_SPACE)
    if not _INTEGER.fullmatch(raw) or len(raw) > MAX_INTEGER_DIGITS:
        raise ValueError(f"{text!r} is not an integer (an optional sign and digits 0-9)")
    return int(raw)


def real(text: str) -> float:
    """A real number typed by a user or read from a CSV (``ValueError`` otherwise)."""
    raw = text.strip()
    if not _REAL.fullmatch(raw):
        raise ValueError(f"{text!r} is not a number")
    return float(raw)


def integer(text: str) -> int:
    """An integer typed by a user: digits, or a real that is a whole number (``1e3``)."""
    raw = text.strip()
    if _INTEGER.fullmatch(raw) and len(raw) <= MAX_INTEGER_DIGITS:
        return int(raw)
    value = real(raw)
    if not (math.isfinite(value) and value.is_integer()):
        raise ValueError(f"{text!r} is not an integer")
    return int(value)


def is_number(text: str) -> bool:
    """Whether ``text`` is a :func:`real`."""
    return bool(_REAL.fullmatch(text.strip()))
