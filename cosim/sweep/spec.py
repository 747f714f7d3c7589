"""What a varied parameter takes: the SPEC forms of ``--vary INSTANCE.VAR=SPEC``.

Deterministic (combined as a full-factorial grid):

* ``2.5``                  one value;
* ``1,2,3`` or ``[1,2,3]`` a list of values (strings allowed: ``deg,rad``);
* ``0.5:2.0:7``            a range: START:STOP:COUNT, COUNT evenly spaced values, both ends included;
* ``±30%:5`` / ``+-30%:5`` COUNT evenly spaced values over the relative band around the nominal value;
* ``±0.2:5``               the same with an absolute half-width.

Random (Monte Carlo, ``--samples N`` draws, reproducible from ``--seed``):

* ``±30%`` / ``+-30%``     uniform over the relative band around the nominal value;
* ``±0.2``                 uniform over an absolute band around the nominal value;
* ``uniform(A,B)``         uniform over [A, B];
* ``normal(MU,SIGMA)``     normal; ``MU`` may be ``nominal``, ``SIGMA`` may be ``P%`` (of ``|MU|``).

The nominal value is the parameter's value in the system (the SSP's parameter
set, else the FMU's start value).  In a sweep file the same strings are used,
or TOML values: a number, an array, or an inline table
``{range = [A, B], count = N}``, ``{uniform = [A, B]}``, ``{normal = [MU, SIGMA]}``,
``{band = "30%", count = N}`` (count optional: without it the band is random).
"""

from __future__ import annotations

import math
import re
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import InputError

#: the largest design accepted (runs); each run is a simulation, and the design is held in memory
#: (the design's bound; a COUNT of its own may not pass it either)
MAX_RUNS = 1_000_000

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_BAND = re.compile(rf"^(?:±|\+-|\+/-)\s*({_NUMBER})\s*(%?)\s*(?::\s*(\d+))?$")
_RANGE = re.compile(rf"^({_NUMBER})\s*:\s*({_NUMBER})\s*:\s*(\d+)$")
_CALL = re.compile(r"^(uniform|normal)\s*\((.*)\)$", re.IGNORECASE)

Nominal = Callable[[str], float]


@dataclass(frozen=True)
class Factor:
    """One varied parameter: either a fixed list of levels or a distribution."""

    name: str  # instance.variable
    kind: str  # "levels" | "uniform" | "normal"
    levels: tuple[Any, ...] = ()
    a: float = 0.0  # uniform: low; normal: mean
    b: float = 0.0  # uniform: high; normal: standard deviation
    text: str = ""

    @property
    def random(self) -> bool:
        return self.kind != "levels"

    def draw(self, samples: int, seed: int) -> list[float]:
        """``samples`` draws; the generator is seeded from the seed *and* the factor's name,
        so a factor's draws do not change when other factors are added or reordered."""
        rng = np.random.default_rng([seed, zlib.crc32(self.name.encode())])
        if self.kind == "uniform":
            values = rng.uniform(self.a, self.b, samples)
        elif self.kind == "normal":
            values = rng.normal(self.a, self.b, samples)
        else:
            raise ValueError(f"{self.name}: levels are not drawn")
        return [float(v) for v in values]


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: {text.strip()!r} is not a number") from None
    if not math.isfinite(value):
        raise InputError(f"{where}: {text.strip()!r} is not finite")
    return value


def _scalar(text: str) -> Any:
    text = text.strip()
    try:
        value = float(text)
    except ValueError:
        return text.strip("'\"")
    # the digits themselves: int(float(text)) rounds past 2^53 and overflows past 1e308
    return int(text) if re.fullmatch(r"[-+]?\d+", text) else value


def _linspace(a: float, b: float, count: int, where: str) -> tuple[float, ...]:
    if count < 1:
        raise InputError(f"{where}: COUNT must be at least 1")
    if count > MAX_RUNS:
        raise InputError(f"{where}: COUNT {count} is more than the bound of {MAX_RUNS} runs per sweep")
    if count == 1:
        return ((a + b) / 2.0,)
    return tuple(float(v) for v in np.linspace(a, b, count))


def _band(name: str, width: float, relative: bool, count: int | None, nominal: Nominal, where: str,
          text: str) -> Factor:
    centre = nominal(name)
    half = abs(centre) * width / 100.0 if relative else width
    if half < 0:
        raise InputError(f"{where}: a band needs a positive width")
    if relative and centre == 0:
        raise InputError(f"{where}: the nominal value of {name} is 0: a relative band is empty (use ±VALUE)")
    low, high = centre - half, centre + half
    if count is None:
        return Factor(name, "uniform", a=low, b=high, text=text)
    return Factor(name, "levels", _linspace(low, high, count, where), text=text)


def parse_spec(name: str, spec: Any, nominal: Nominal) -> Factor:
    """A :class:`Factor` from a SPEC string or a sweep-file TOML value."""
    where = f"--vary {name}={spec}" if isinstance(spec, str) else f"vary {name!r}"
    if isinstance(spec, bool):
        return Factor(name, "levels", (spec,), text=str(spec))
    if isinstance(spec, (int, float)):
        return Factor(name, "levels", (spec,), text=repr(spec))
    if isinstance(spec, list):
        if not spec:
            raise InputError(f"{where}: empty list")
        return Factor(name, "levels", tuple(spec), text=repr(spec))
    if isinstance(spec, dict):
        return _table_spec(name, spec, nominal, where)
    if not isinstance(spec, str):
        raise InputError(f"{where}: unsupported value {spec!r}")
    text = spec.strip()
    if not text:
        raise InputError(f"{where}: empty SPEC")
    match = _BAND.match(text)
    if match:
        count = int(match.group(3)) if match.group(3) else None
        return _band(name, _number(match.group(1), where), bool(match.group(2)), count, nominal, where, text)
    match = _RANGE.match(text)
    if match:
        a, b = _number(match.group(1), where), _number(match.group(2), where)
        return Factor(name, "levels", _linspace(a, b, int(match.group(3)), where), text=text)
    match = _CALL.match(text)
    if match:
        kind = match.group(1).lower()
        args = [s.strip() for s in match.group(2).split(",")]
        if len(args) != 2:
            raise InputError(f"{where}: {kind}() takes two arguments")
        if kind == "uniform":
            a, b = _number(args[0], where), _number(args[1], where)
            if not a < b:
                raise InputError(f"{where}: uniform(A,B) needs A < B")
            return Factor(name, "uniform", a=a, b=b, text=text)
        mu = nominal(name) if args[0].lower() == "nominal" else _number(args[0], where)
        sigma = (abs(mu) * _number(args[1][:-1], where) / 100.0 if args[1].endswith("%")
                 else _number(args[1], where))
        if sigma <= 0:
            raise InputError(f"{where}: normal(MU,SIGMA) needs SIGMA > 0")
        return Factor(name, "normal", a=mu, b=sigma, text=text)
    if text.startswith("[") and text.endswith("]"):
        text = text[1:-1]
    if "," in text or text:
        items = [s for s in text.split(",")]
        if any(not s.strip() for s in items):
            raise InputError(f"{where}: empty item in the list")
        values = tuple(_scalar(s) for s in items)
        bad = [v for v in values if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            raise InputError(f"{where}: {bad[0]!r} is not a finite number")
        if len(values) == 1 and isinstance(values[0], str) and re.search(r"[%:()±]", values[0]):
            raise InputError(f"{where}: cannot read SPEC {spec!r} (forms: 1,2,3 | A:B:N | ±30% | ±30%:N | "
                             "uniform(A,B) | normal(MU,SIGMA))")
        return Factor(name, "levels", values, text=spec)
    raise InputError(f"{where}: cannot read SPEC {spec!r}")


def _table_spec(name: str, table: dict[str, Any], nominal: Nominal, where: str) -> Factor:
    keys = set(table)
    count = table.get("count")
    if count is not None and (not isinstance(count, int) or isinstance(count, bool)):
        raise InputError(f"{where}: count must be an integer")
    if keys in ({"range", "count"},):
        a, b = _pair(table["range"], where)
        return Factor(name, "levels", _linspace(a, b, count, where), text=repr(table))
    if keys == {"uniform"}:
        a, b = _pair(table["uniform"], where)
        return parse_spec(name, f"uniform({a!r},{b!r})", nominal)
    if keys == {"normal"}:
        pair = table["normal"]
        if not isinstance(pair, list) or len(pair) != 2:
            raise InputError(f"{where}: normal = [MU, SIGMA]")
        return parse_spec(name, f"normal({pair[0]},{pair[1]})", nominal)
    if keys in ({"band"}, {"band", "count"}):
        band = str(table["band"])
        return parse_spec(name, f"±{band}" + (f":{count}" if count is not None else ""), nominal)
    if keys == {"values"}:
        return parse_spec(name, list(table["values"]), nominal)
    raise InputError(f"{where}: a table takes {{range, count}}, {{uniform}}, {{normal}}, {{band[, count]}} "
                     f"or {{values}}, not {sorted(keys)}")


def _pair(value: Any, where: str) -> tuple[float, float]:
    if (not isinstance(value, list) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise InputError(f"{where}: expected a pair of numbers [A, B]")
    return float(value[0]), float(value[1])


def split_vary(item: str) -> tuple[str, str]:
    """``INSTANCE.VAR=SPEC`` -> (name, spec)."""
    name, sep, spec = item.partition("=")
    name = name.strip()
    if not sep or "." not in name or name.startswith(".") or name.endswith("."):
        raise InputError(f"--vary {item!r}: expected INSTANCE.VAR=SPEC")
    return name, spec.strip()
