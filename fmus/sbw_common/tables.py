"""Lookup tables of the steer-by-wire models (spec section 3.1).

:class:`OddTable` is the form every SBW table takes: breakpoints ``x`` >= 0
starting at 0 with value 0, linear interpolation between them, odd symmetric
(``f(-x) = -f(x)``) and held constant beyond the last breakpoint.
:class:`TimeTable` is a plain (not odd) table over time, held beyond both
ends, used by the driver's ``table`` profile.  Both evaluate with scalar
Python floats and :func:`bisect.bisect_right` (no numpy in the hot loop) and
return the slope as well, which the implicit integrators need.

:func:`read_csv_table` reads two numeric columns from a CSV file (a header
line and ``#`` comments are skipped).
"""

from __future__ import annotations

import csv
import math
from bisect import bisect_right
from collections.abc import Sequence
from pathlib import Path


class TableError(ValueError):
    """A table whose breakpoints or values are not usable."""


def _floats(values: Sequence[float], what: str) -> list[float]:
    out = [float(v) for v in values]
    for v in out:
        if v != v or v in (float("inf"), float("-inf")):
            raise TableError(f"{what}: values must be finite, got {v}")
    return out


class OddTable:
    """Odd, piecewise-linear table through the origin, held beyond its last point."""

    __slots__ = ("x", "y", "slopes", "x_last", "y_last", "name", "kinks", "x1", "k1")

    def __init__(self, x: Sequence[float], y: Sequence[float], name: str = "table") -> None:
        xs = _floats(x, name)
        ys = _floats(y, name)
        if len(xs) != len(ys):
            raise TableError(f"{name}: {len(xs)} breakpoints but {len(ys)} values")
        if len(xs) < 2:
            raise TableError(f"{name}: needs at least 2 points")
        if xs[0] != 0.0 or ys[0] != 0.0:
            raise TableError(f"{name}: an odd table must start at (0, 0), got ({xs[0]}, {ys[0]})")
        for a, b in zip(xs, xs[1:], strict=False):
            if not b > a:
                raise TableError(f"{name}: breakpoints must be strictly increasing ({a} then {b})")
        self.name = name
        self.x = xs
        self.y = ys
        # slopes[i] is the slope on [x[i-1], x[i]]; slopes[0] unused, slopes[n] = 0 (held)
        self.slopes = [0.0] + [(ys[i] - ys[i - 1]) / (xs[i] - xs[i - 1]) for i in range(1, len(xs))] + [0.0]
        self.x_last = xs[-1]
        self.y_last = ys[-1]
        self.x1 = xs[1]
        self.k1 = self.slopes[1]
        #: every breakpoint but 0 (an odd table is one straight piece through 0), both signs, sorted
        self.kinks = [-v for v in reversed(xs[1:])] + xs[1:]

    def scaled(self, factor: float) -> OddTable:
        """The same table with every value multiplied by ``factor``."""
        return OddTable(self.x, [factor * v for v in self.y], self.name)

    def __call__(self, v: float) -> float:
        a = -v if v < 0.0 else v
        if a >= self.x_last:
            r = self.y_last
        else:
            i = bisect_right(self.x, a)
            r = self.y[i - 1] + self.slopes[i] * (a - self.x[i - 1])
        return -r if v < 0.0 else r

    def piece_bounds(self, v: float) -> tuple[float, float]:
        """``(lo, hi)``: the kinks around ``v`` (infinite beyond the outermost ones)."""
        k = self.kinks
        i = bisect_right(k, v)
        return (k[i - 1] if i > 0 else -math.inf), (k[i] if i < len(k) else math.inf)

    def piece_line(self, v: float) -> tuple[float, float]:
        """``(slope, offset)`` of the linear piece :meth:`piece_bounds` puts ``v`` in: on it
        ``f(v) = slope*v + offset`` (taken from the table's points, so the same for every ``v`` of
        the piece, to the bit)."""
        lo, hi = self.piece_bounds(v)
        inside = (0.5 * (lo + hi) if math.isfinite(lo + hi) else lo + 1.0 if math.isfinite(lo)
                  else hi - 1.0)
        a = -inside if inside < 0.0 else inside
        if a >= self.x_last:
            return 0.0, (-self.y_last if inside < 0.0 else self.y_last)
        i = bisect_right(self.x, a)
        k = self.slopes[i]
        offset = self.y[i - 1] - k * self.x[i - 1]
        return k, (-offset if inside < 0.0 else offset)

    def value_and_slope(self, v: float) -> tuple[float, float]:
        """``(f(v), f'(v))``; at a breakpoint the slope of the segment above |v|."""
        if -self.x1 < v < self.x1:  # the piece through 0: the common case, no search
            return self.k1 * v, self.k1
        a = -v if v < 0.0 else v
        if a >= self.x_last:
            r, k = self.y_last, 0.0
        else:
            i = bisect_right(self.x, a)
            k = self.slopes[i]
            r = self.y[i - 1] + k * (a - self.x[i - 1])
        return (-r, k) if v < 0.0 else (r, k)


class TimeTable:
    """Piecewise-linear table over time, held constant before the first and after the last point."""

    __slots__ = ("t", "y", "slopes")

    def __init__(self, t: Sequence[float], y: Sequence[float], name: str = "table") -> None:
        ts = _floats(t, name)
        ys = _floats(y, name)
        if len(ts) != len(ys):
            raise TableError(f"{name}: {len(ts)} times but {len(ys)} values")
        if not ts:
            raise TableError(f"{name}: the table is empty")
        for a, b in zip(ts, ts[1:], strict=False):
            if not b > a:
                raise TableError(f"{name}: times must be strictly increasing ({a} then {b})")
        self.t = ts
        self.y = ys
        self.slopes = [0.0] + [(ys[i] - ys[i - 1]) / (ts[i] - ts[i - 1]) for i in range(1, len(ts))] + [0.0]

    def value_and_slope(self, t: float) -> tuple[float, float]:
        i = bisect_right(self.t, t)
        if i == 0:
            return self.y[0], 0.0
        if i == len(self.t):
            return self.y[-1], 0.0
        k = self.slopes[i]
        return self.y[i - 1] + k * (t - self.t[i - 1]), k


def read_csv_table(path: str | Path) -> tuple[list[float], list[float]]:
    """The first two numeric columns of a CSV file (header lines and ``#`` comments skipped)."""
    file = Path(path)
    if not file.is_file():
        raise TableError(f"table file {str(file)!r} does not exist")
    xs: list[float] = []
    ys: list[float] = []
    with file.open(newline="") as handle:
        for lineno, row in enumerate(csv.reader(handle), start=1):
            cells = [c.strip() for c in row]
            if not cells or not cells[0] or cells[0].startswith("#"):
                continue
            if len(cells) < 2:
                raise TableError(f"{file}:{lineno}: expected two columns, got {row!r}")
            try:
                x, y = float(cells[0]), float(cells[1])
            except ValueError:
                if not xs:  # a header line
                    continue
                raise TableError(f"{file}:{lineno}: not a number in {row!r}") from None
            xs.append(x)
            ys.append(y)
    if not xs:
        raise TableError(f"table file {str(file)!r} holds no data rows")
    return xs, ys
