"""Contours given by closed-form derivatives, with their exact Frenet frames.

The generator normally rides on the planned path table; these stand in for it
where the exact answer is wanted (tests, a run on the nominal contour without
planning).  ``lookup(s)`` returns the same fields as the path table's points
(``r, dr, ddr, dddr, u, p, b, kappa, tau, speed``; ``b`` is ``None`` in the
plane, ``kappa`` is signed there, ``p`` is ``u`` rotated by +90 degrees).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

Vec = tuple[float, ...]


@dataclass(frozen=True)
class ContourPoint:
    r: Vec
    dr: Vec
    ddr: Vec
    dddr: Vec
    u: Vec
    p: Vec
    b: Vec | None
    kappa: float
    tau: float
    speed: float
    psi1: float = 1.0
    psi2: float = 1.0
    psi3: float = 1.0


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a: Sequence[float]) -> float:
    return math.sqrt(sum(x * x for x in a))


def frenet_point(r: Vec, dr: Vec, ddr: Vec, dddr: Vec) -> ContourPoint:
    """The Frenet frame, curvature and torsion from r and its first three derivatives (spec 4)."""
    speed = _norm(dr)
    u = tuple(x / speed for x in dr)
    if len(r) == 2:
        kappa = (dr[0] * ddr[1] - dr[1] * ddr[0]) / speed ** 3
        return ContourPoint(r, dr, ddr, dddr, u, (-u[1], u[0]), None, kappa, 0.0, speed)
    c = _cross(dr, ddr)
    nc = _norm(c)
    kappa = nc / speed ** 3
    tau = sum(a * b for a, b in zip(dr, _cross(ddr, dddr), strict=True)) / (nc * nc)
    # p is the unit normal of r'' minus its tangential part (= u'/|u'|)
    b = tuple(x / nc for x in c)
    p = _cross(b, u)
    return ContourPoint(r, dr, ddr, dddr, u, p, b, kappa, tau, speed)


class AnalyticContour:
    """A contour ``r(s)`` from a function returning ``(r, r', r'', r''')`` at ``s``."""

    def __init__(self, derivatives: Callable[[float], tuple[Vec, Vec, Vec, Vec]], dim: int) -> None:
        self.derivatives = derivatives
        self.dim = dim

    def lookup(self, s: float) -> ContourPoint:
        return frenet_point(*self.derivatives(s))


def circle(center: Sequence[float], radius: float) -> AnalyticContour:
    """Counter-clockwise circle in the plane, ``r(s) = c + R [cos s, sin s]``."""
    cx, cy = float(center[0]), float(center[1])

    def derivatives(s: float) -> tuple[Vec, Vec, Vec, Vec]:
        c, sn = math.cos(s), math.sin(s)
        return ((cx + radius * c, cy + radius * sn), (-radius * sn, radius * c),
                (-radius * c, -radius * sn), (radius * sn, -radius * c))

    return AnalyticContour(derivatives, 2)


def line(start: Sequence[float], direction: Sequence[float]) -> AnalyticContour:
    """Straight line ``r(s) = start + s * direction`` (2-D or 3-D); the normal is fixed."""
    a = tuple(float(x) for x in start)
    d = tuple(float(x) for x in direction)
    dim = len(a)
    zero = (0.0,) * dim
    speed = _norm(d)
    u = tuple(x / speed for x in d)
    if dim == 2:
        p: Vec = (-u[1], u[0])
        b: Vec | None = None
    else:
        helper = (0.0, 0.0, 1.0) if abs(u[2]) < 0.9 else (1.0, 0.0, 0.0)
        b0 = _cross(u, helper)
        b = tuple(x / _norm(b0) for x in b0)
        p = _cross(b, u)

    class _Line(AnalyticContour):
        def lookup(self, s: float) -> ContourPoint:
            r = tuple(x + s * y for x, y in zip(a, d, strict=True))
            return ContourPoint(r, d, zero, zero, u, p, b, 0.0, 0.0, speed)

    return _Line(lambda s: (zero, zero, zero, zero), dim)


def helix(radius: float, pitch: float, center: Sequence[float] = (0.0, 0.0, 0.0)) -> AnalyticContour:
    """``r(s) = c + [R cos s, R sin s, h s]``: constant curvature R/(R^2+h^2), torsion h/(R^2+h^2)."""
    cx, cy, cz = (float(x) for x in center)

    def derivatives(s: float) -> tuple[Vec, Vec, Vec, Vec]:
        c, sn = math.cos(s), math.sin(s)
        return ((cx + radius * c, cy + radius * sn, cz + pitch * s), (-radius * sn, radius * c, pitch),
                (-radius * c, -radius * sn, 0.0), (radius * sn, -radius * c, 0.0))

    return AnalyticContour(derivatives, 3)


def skewed_circle(center: Sequence[float] = (0.0, 0.0, 1.0), radius: float = 1.0,
                  tilt: float = 0.5) -> AnalyticContour:
    """The 3-link nominal contour ``c + [R cos s, R sin s, tilt sin s]`` (spec section 3)."""
    cx, cy, cz = (float(x) for x in center)

    def derivatives(s: float) -> tuple[Vec, Vec, Vec, Vec]:
        c, sn = math.cos(s), math.sin(s)
        return ((cx + radius * c, cy + radius * sn, cz + tilt * sn),
                (-radius * sn, radius * c, tilt * c),
                (-radius * c, -radius * sn, -tilt * sn),
                (radius * sn, -radius * c, -tilt * c))

    return AnalyticContour(derivatives, 3)
