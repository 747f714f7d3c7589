"""Tier 1: offline path planning (spec rehab.md section 3, thesis eqs. 2.7-2.11).

Measures of a desired joint configuration ``q_d = IK(r_d)``:

    psi1 = det(J J^T)                                         singularities
    psi2 = prod_i alpha_i (1 - q_i/q_max_i)(q_i/q_min_i - 1)  joint limits (q_i wrapped to [0, 2 pi))
    psi3 = prod_obstacles prod_j (|f_j(q_d) - O|^2 - R^2)     obstacles (f_j: link end points)
    Psi  = gamma1 exp(-gamma2 psi1 psi2 psi3)

``grad Psi`` with respect to the Cartesian point ``r`` is exact: every measure
has an analytic gradient in q, and through the inverse kinematics
``dq/dr = J(q)^-1``, so ``grad_r Psi = J^-T grad_q Psi`` (the IK branch is
smooth wherever J is regular, i.e. wherever psi1 > 0).

Guard: where ``psi1 psi2 psi3`` is negative ``Psi`` grows like ``exp(+...)``
(the thesis's claim that it is bounded does not hold); the exponent is capped
at :data:`EXPONENT_CAP` so the value stays finite, and the gradient of the
capped function (zero) is returned there: no overflow, no NaN.

The planned contour solves the filter

    r_d'(s) = -gamma3 (r_d - rbar_d(s)) - gamma4 grad Psi(r_d) + rbar_d'(s),   r_d(0) = x_d(0)

with classical RK4 at a fixed ``ds`` (default 2.5e-4: along the joint-limit
boundary the filter has an eigenvalue near -2500, RK4 at 1e-3 is at its
stability edge).  ``plan`` returns a :class:`~.path_table.PathTable`;
:func:`planned_table` the same through the disk cache of :mod:`.path_table`
(this module imports ``path_table``, never the other way round).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from .arms import ElbowArm3, PlanarArm2, _solve
from .path_table import (
    PathTable,
    _source_fingerprint,
    cache_dir,
    load_cache_entry,
    planning_key,
    save_cache_entry,
)
from .scenarios import Scenario

Vec = tuple[float, ...]
Arm = PlanarArm2 | ElbowArm3
TWO_PI = 2.0 * math.pi
#: largest exponent -gamma2*psi1*psi2*psi3 evaluated (exp(50) ~ 5e21, far beyond any planned point)
EXPONENT_CAP = 50.0
#: the default planning step (spec: tangents to about 1e-5)
DEFAULT_DS = 2.5e-4


class PlanningError(RuntimeError):
    """The filter left the workspace or blew up (step too large for its stiffness)."""


def _product_with_gradient(
    terms: Sequence[tuple[float, Sequence[float]]], n: int
) -> tuple[float, list[float]]:
    """prod f_k and its gradient from (f_k, grad f_k) pairs (product rule, no division)."""
    value = 1.0
    grad = [0.0] * n
    for f, g in terms:
        grad = [gi * f + value * gk for gi, gk in zip(grad, g, strict=True)]
        value *= f
    return value, grad


class MeasureField:
    """psi1, psi2, psi3, Psi and grad Psi of one arm in one scenario."""

    def __init__(self, arm: Arm, scenario: Scenario) -> None:
        if arm.dim != scenario.dim:
            raise ValueError(f"arm {arm.name} works in {arm.dim}-D, the contour is {scenario.dim}-D")
        self.arm = arm
        self.scenario = scenario
        self.gamma1, self.gamma2 = scenario.gamma[0], scenario.gamma[1]
        self._limits = [
            (i, scenario.alpha[i], scenario.q_min[i], scenario.q_max[i]) for i in scenario.limit_joints
        ]
        self._obstacles = [(tuple(o.center), o.radius * o.radius) for o in scenario.obstacles]
        if isinstance(arm, PlanarArm2):
            self.evaluate = self._evaluate_planar
        elif isinstance(arm, ElbowArm3):
            self.evaluate = self._evaluate_elbow
        else:  # pragma: no cover - another arm: the generic path
            self.evaluate = self.evaluate_reference

    def _limit_factor(self, alpha: float, q_min: float, q_max: float, q: float) -> tuple[float, float]:
        qi = q % TWO_PI
        f = alpha * (1.0 - qi / q_max) * (qi / q_min - 1.0)
        df = alpha * ((1.0 - qi / q_max) / q_min - (qi / q_min - 1.0) / q_max)
        return f, df

    def _evaluate_planar(self, r: Sequence[float]) -> tuple[float, float, float, float, Vec]:
        arm = self.arm
        l1, l2 = arm.l1, arm.l2
        x, y = r[0], r[1]
        D = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        s2 = math.sqrt(1.0 - D * D) if D * D < 1.0 else 0.0
        c2 = D
        q2 = math.atan2(s2, D)
        q1 = math.atan2(y, x) - math.atan2(l2 * s2, l1 + l2 * D)
        c1, s1 = math.cos(q1), math.sin(q1)
        s12, c12 = s1 * c2 + c1 * s2, c1 * c2 - s1 * s2
        k2 = (l1 * l2) ** 2
        psi1 = k2 * s2 * s2
        g1_2 = 2.0 * k2 * s2 * c2
        psi2, g2_1, g2_2 = 1.0, 0.0, 0.0
        for i, alpha, q_min, q_max in self._limits:
            f, df = self._limit_factor(alpha, q_min, q_max, q1 if i == 0 else q2)
            if i == 0:
                g2_1, g2_2 = g2_1 * f + psi2 * df, g2_2 * f
            else:
                g2_1, g2_2 = g2_1 * f, g2_2 * f + psi2 * df
            psi2 *= f
        ex, ey = l1 * c1, l1 * s1
        J11, J12 = -ey - l2 * s12, -l2 * s12
        J21, J22 = ex + l2 * c12, l2 * c12
        tx, ty = J21, -J11  # tip = fk(q)
        psi3, g3_1, g3_2 = 1.0, 0.0, 0.0
        for (ox, oy), r2 in self._obstacles:
            dx, dy = ex - ox, ey - oy
            f = dx * dx + dy * dy - r2
            a1 = 2.0 * (dy * ex - dx * ey)
            g3_1, g3_2 = g3_1 * f + psi3 * a1, g3_2 * f
            psi3 *= f
            dx, dy = tx - ox, ty - oy
            f = dx * dx + dy * dy - r2
            a1, a2 = 2.0 * (dx * J11 + dy * J21), 2.0 * (dx * J12 + dy * J22)
            g3_1, g3_2 = g3_1 * f + psi3 * a1, g3_2 * f + psi3 * a2
            psi3 *= f
        gq1 = psi1 * (g2_1 * psi3 + psi2 * g3_1)
        gq2 = g1_2 * psi2 * psi3 + psi1 * (g2_2 * psi3 + psi2 * g3_2)
        value, capped = self.psi(psi1 * psi2 * psi3)
        if capped:
            return psi1, psi2, psi3, value, (0.0, 0.0)
        det = J11 * J22 - J21 * J12
        if det == 0.0:
            raise PlanningError(f"singular Jacobian at r = {tuple(r)}")
        scale = -self.gamma2 * value / det
        return psi1, psi2, psi3, value, (scale * (J22 * gq1 - J21 * gq2), scale * (J11 * gq2 - J12 * gq1))

    def _evaluate_elbow(self, r: Sequence[float]) -> tuple[float, float, float, float, Vec]:
        arm = self.arm
        a1, a2, a3 = arm.a1, arm.a2, arm.a3
        x, y, z = r[0], r[1], r[2]
        rxy = math.hypot(x, y)
        if rxy == 0.0:
            raise PlanningError(f"point {tuple(r)} on the base axis: the IK's q1 is undefined")
        c1, s1 = x / rxy, y / rxy
        q1 = math.atan2(y, x)
        dz = z - a1
        D = (rxy * rxy + dz * dz - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
        s3 = math.sqrt(1.0 - D * D) if D * D < 1.0 else 0.0
        c3 = D
        q3 = math.atan2(s3, D)
        q2 = math.atan2(dz, rxy) - math.atan2(a3 * s3, a2 + a3 * c3)
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = s2 * c3 + c2 * s3, c2 * c3 - s2 * s3
        rho = a2 * c2 + a3 * c23
        drho2 = -(a2 * s2 + a3 * s23)
        drho3 = -a3 * s23
        k = a2 * a3
        d = rho * k * s3
        psi1 = d * d
        g1 = (0.0, 2.0 * d * drho2 * k * s3, 2.0 * d * (drho3 * k * s3 + rho * k * c3))
        q = (q1, q2, q3)
        psi2 = 1.0
        g2 = [0.0, 0.0, 0.0]
        for i, alpha, q_min, q_max in self._limits:
            f, df = self._limit_factor(alpha, q_min, q_max, q[i])
            g2 = [g * f for g in g2]
            g2[i] += psi2 * df
            psi2 *= f
        a2c2, a2s2 = a2 * c2, a2 * s2
        ex, ey, ez = c1 * a2c2, s1 * a2c2, a1 + a2s2
        tx, ty, tz = c1 * rho, s1 * rho, ez + a3 * s23
        J11, J12, J13 = -s1 * rho, c1 * drho2, c1 * drho3
        J21, J22, J23 = c1 * rho, s1 * drho2, s1 * drho3
        J32, J33 = rho, a3 * c23
        psi3, h1, h2, h3 = 1.0, 0.0, 0.0, 0.0
        for (ox, oy, oz), r2 in self._obstacles:
            # shoulder [0, 0, a1]: a constant factor
            f = ox * ox + oy * oy + (a1 - oz) ** 2 - r2
            h1, h2, h3 = h1 * f, h2 * f, h3 * f
            psi3 *= f
            dx, dy, dzo = ex - ox, ey - oy, ez - oz
            f = dx * dx + dy * dy + dzo * dzo - r2
            e1 = 2.0 * a2c2 * (dy * c1 - dx * s1)
            e2 = 2.0 * (dzo * a2c2 - (dx * c1 + dy * s1) * a2s2)
            h1, h2, h3 = h1 * f + psi3 * e1, h2 * f + psi3 * e2, h3 * f
            psi3 *= f
            dx, dy, dzo = 2.0 * (tx - ox), 2.0 * (ty - oy), 2.0 * (tz - oz)
            f = 0.25 * (dx * dx + dy * dy + dzo * dzo) - r2
            h1 = h1 * f + psi3 * (dx * J11 + dy * J21)
            h2 = h2 * f + psi3 * (dx * J12 + dy * J22 + dzo * J32)
            h3 = h3 * f + psi3 * (dx * J13 + dy * J23 + dzo * J33)
            psi3 *= f
        p23 = psi2 * psi3
        gq = (
            psi1 * (g2[0] * psi3 + psi2 * h1),
            g1[1] * p23 + psi1 * (g2[1] * psi3 + psi2 * h2),
            g1[2] * p23 + psi1 * (g2[2] * psi3 + psi2 * h3),
        )
        value, capped = self.psi(psi1 * p23)
        if capped:
            return psi1, psi2, psi3, value, (0.0, 0.0, 0.0)
        try:
            y1, y2, y3 = _solve(((J11, J21, 0.0), (J12, J22, J32), (J13, J23, J33)), gq)
        except ZeroDivisionError:
            raise PlanningError(f"singular Jacobian at r = {tuple(r)}") from None
        scale = -self.gamma2 * value
        return psi1, psi2, psi3, value, (scale * y1, scale * y2, scale * y3)

    # -- measures in joint space (generic, through the arm's methods) -------------
    def joint_limit_terms(self, q: Sequence[float]) -> list[tuple[float, list[float]]]:
        n = self.arm.n
        terms = []
        for i, alpha, q_min, q_max in self._limits:
            f, df = self._limit_factor(alpha, q_min, q_max, q[i])
            g = [0.0] * n
            g[i] = df
            terms.append((f, g))
        return terms

    def obstacle_terms(self, q: Sequence[float]) -> list[tuple[float, list[float]]]:
        arm = self.arm
        points = arm.link_points_t(q)
        jacobians = arm.link_point_jacobians_t(q)
        terms = []
        for center, r2 in self._obstacles:
            for p, jac in zip(points, jacobians, strict=True):
                d = [pk - ck for pk, ck in zip(p, center, strict=True)]
                f = sum(dk * dk for dk in d) - r2
                g = [2.0 * sum(d[k] * jac[k][j] for k in range(len(d))) for j in range(arm.n)]
                terms.append((f, g))
        return terms

    def values_q(self, q: Sequence[float], points: Sequence[Vec] | None = None) -> tuple[float, float, float]:
        """psi1, psi2, psi3 of a joint configuration, without the gradients: the values
        :meth:`measures_q` returns, computed by the same operations in the same order
        (``points``: ``arm.link_points_t(q)`` if the caller has them)."""
        psi1 = self.arm.manipulability_t(q)[0]
        psi2 = 1.0
        for i, alpha, q_min, q_max in self._limits:  # _limit_factor's value, written out
            qi = q[i] % TWO_PI
            psi2 *= alpha * (1.0 - qi / q_max) * (qi / q_min - 1.0)
        psi3 = 1.0
        if self._obstacles:
            if points is None:
                points = self.arm.link_points_t(q)
            for center, r2 in self._obstacles:
                for p in points:
                    f = 0.0  # sum(d_k * d_k) as sum() adds: 0.0 + d_0 d_0 + d_1 d_1 ...
                    for pk, ck in zip(p, center, strict=True):
                        d = pk - ck
                        f += d * d
                    psi3 *= f - r2
        return psi1, psi2, psi3

    def measures_q(
        self, q: Sequence[float]
    ) -> tuple[float, float, float, list[float], list[float], list[float]]:
        """psi1, psi2, psi3 of a joint configuration and their gradients in q."""
        n = self.arm.n
        psi1, g1 = self.arm.manipulability_t(q)
        psi2, g2 = _product_with_gradient(self.joint_limit_terms(q), n)
        psi3, g3 = _product_with_gradient(self.obstacle_terms(q), n)
        return psi1, psi2, psi3, list(g1), g2, g3

    def psi(self, product: float) -> tuple[float, bool]:
        """Psi for psi1 psi2 psi3 = product, and whether the exponent cap was hit."""
        exponent = -self.gamma2 * product
        if exponent > EXPONENT_CAP:
            return self.gamma1 * math.exp(EXPONENT_CAP), True
        return self.gamma1 * math.exp(exponent), False

    # -- in task space ------------------------------------------------------------
    def evaluate_reference(self, r: Sequence[float]) -> tuple[float, float, float, float, Vec]:
        """(psi1, psi2, psi3, Psi, grad_r Psi) at r: the generic version, through the arm's methods.

        :meth:`evaluate` is the same computation written out per arm (about 4x faster);
        the tests check one against the other.
        """
        arm = self.arm
        q = arm.ik_t(r)
        psi1, psi2, psi3, g1, g2, g3 = self.measures_q(q)
        product = psi1 * psi2 * psi3
        value, capped = self.psi(product)
        if capped:
            return psi1, psi2, psi3, value, (0.0,) * arm.dim
        grad_q = [
            a * psi2 * psi3 + psi1 * b * psi3 + psi1 * psi2 * c for a, b, c in zip(g1, g2, g3, strict=True)
        ]
        J = arm.jacobian_t(q)
        JT = tuple(tuple(J[k][j] for k in range(arm.dim)) for j in range(arm.n))
        try:
            grad_r = _solve(JT, grad_q)
        except ZeroDivisionError:
            raise PlanningError(f"singular Jacobian at r = {tuple(r)} (q = {q})") from None
        scale = -self.gamma2 * value
        return psi1, psi2, psi3, value, tuple(scale * gk for gk in grad_r)

    def measures(self, r: Sequence[float]) -> tuple[float, float, float, float]:
        """(psi1, psi2, psi3, Psi) at r; finite for every reachable r."""
        q = self.arm.ik_t(r)
        psi1, psi2, psi3, *_ = self.measures_q(q)
        return psi1, psi2, psi3, self.psi(psi1 * psi2 * psi3)[0]

    def grad_Psi(self, r: Sequence[float]) -> np.ndarray:
        """grad_r Psi (exact, through the IK)."""
        return np.array(self.evaluate(r)[4])


def measures(arm: Arm, scenario: Scenario, r: Sequence[float]) -> tuple[float, float, float, float]:
    """psi1, psi2, psi3, Psi at the Cartesian point r."""
    return MeasureField(arm, scenario).measures(r)


def grad_Psi(arm: Arm, scenario: Scenario, r: Sequence[float]) -> np.ndarray:
    """grad Psi with respect to the Cartesian point r."""
    return MeasureField(arm, scenario).grad_Psi(r)


def nominal_measures(arm: Arm, scenario: Scenario, s: Sequence[float]) -> np.ndarray:
    """Rows (psi1, psi2, psi3, Psi) of the nominal contour rbar_d at the given s."""
    field = MeasureField(arm, scenario)
    return np.array([field.measures(scenario.contour.point(float(si))) for si in s])


def plan(
    arm: Arm,
    scenario: Scenario,
    s_end: float | None = None,
    ds: float = DEFAULT_DS,
) -> PathTable:
    """Integrate the filter from s = 0 to s_end (default: two laps of the nominal contour).

    RK4 at fixed ``ds``; the table stores every node.  Raises
    :class:`PlanningError` when the contour leaves the workspace or blows up.
    """
    started = time.perf_counter()
    contour = scenario.contour
    period = contour.period
    if s_end is None:
        s_end = 2.0 * period
    if not (ds > 0 and s_end > 0):
        raise ValueError(f"plan needs ds > 0 and s_end > 0, got ds={ds}, s_end={s_end}")
    steps = int(math.ceil(s_end / ds - 1e-9))
    field = MeasureField(arm, scenario)
    g3, g4 = scenario.gamma[2], scenario.gamma[3]
    dim = arm.dim
    point, tangent, evaluate = contour.point, contour.tangent, field.evaluate

    if dim == 2:
        def rhs(r: Vec, rb: Vec, drb: Vec) -> tuple[Vec, tuple[float, float, float, float]]:
            p1, p2, p3, value, grad = evaluate(r)
            return (
                (-g3 * (r[0] - rb[0]) - g4 * grad[0] + drb[0], -g3 * (r[1] - rb[1]) - g4 * grad[1] + drb[1]),
                (p1, p2, p3, value),
            )
    else:
        def rhs(r: Vec, rb: Vec, drb: Vec) -> tuple[Vec, tuple[float, float, float, float]]:
            p1, p2, p3, value, grad = evaluate(r)
            return (
                (
                    -g3 * (r[0] - rb[0]) - g4 * grad[0] + drb[0],
                    -g3 * (r[1] - rb[1]) - g4 * grad[1] + drb[1],
                    -g3 * (r[2] - rb[2]) - g4 * grad[2] + drb[2],
                ),
                (p1, p2, p3, value),
            )

    r = tuple(float(v) for v in scenario.x_d0)
    if len(r) != dim:
        raise ValueError(f"x_d0 has {len(r)} coordinates, the arm works in {dim}-D")
    rs: list[Vec] = []
    drs: list[Vec] = []
    psis: list[tuple[float, float, float, float]] = []
    h = ds
    half = 0.5 * h
    sixth = h / 6.0
    rng = range(dim)
    reachable = arm.reachable
    rb0, drb0 = point(0.0), tangent(0.0)
    for i in range(steps):
        s = i * h
        rb_half, drb_half = point(s + half), tangent(s + half)
        rb1, drb1 = point(s + h), tangent(s + h)
        k1, psi_node = rhs(r, rb0, drb0)
        rs.append(r)
        drs.append(k1)
        psis.append(psi_node)
        k2, _ = rhs(tuple([r[k] + half * k1[k] for k in rng]), rb_half, drb_half)
        k3, _ = rhs(tuple([r[k] + half * k2[k] for k in rng]), rb_half, drb_half)
        k4, _ = rhs(tuple([r[k] + h * k3[k] for k in rng]), rb1, drb1)
        r = tuple([r[k] + sixth * (k1[k] + 2.0 * (k2[k] + k3[k]) + k4[k]) for k in rng])
        rb0, drb0 = rb1, drb1
        if i % 64 == 0 or not reachable(r):
            if not all(math.isfinite(v) and abs(v) < 1e6 for v in r):
                raise PlanningError(
                    f"filter blew up near s = {s + h:.6g} (ds = {ds} too large for its stiffness?)"
                )
            if not reachable(r):
                raise PlanningError(f"planned contour left the workspace at s = {s + h:.6g}, r = {r}")
    k_end, psi_end = rhs(r, rb0, drb0)
    rs.append(r)
    drs.append(k_end)
    psis.append(psi_end)
    if not np.all(np.isfinite(np.array(rs[-1]))):
        raise PlanningError(f"filter blew up (ds = {ds} too large for its stiffness?)")
    elapsed = time.perf_counter() - started
    return PathTable.from_samples(
        ds=h,
        r=np.array(rs),
        dr=np.array(drs),
        psi=np.array(psis),
        period=period,
        meta={
            "arm": arm.name,
            "ds": h,
            "s_end": steps * h,
            "period": period,
            "planning_seconds": elapsed,
            "contour": contour.describe(),
        },
    )


def clearance(arm: Arm, scenario: Scenario, q: Sequence[float]) -> float:
    """Smallest distance of any link end point to any obstacle surface (negative: inside)."""
    return points_clearance(arm.link_points_t(q), scenario)


def points_clearance(points: Sequence[Sequence[float]], scenario: Scenario) -> float:
    """:func:`clearance` of the link end points ``points``."""
    best = math.inf
    for point in points:
        for obstacle in scenario.obstacles:
            d = math.dist(point, obstacle.center) - obstacle.radius
            best = min(best, d)
    return best


def planned_table(
    arm: Arm, scenario: Scenario, s_end: float | None = None, ds: float | None = None,
    use_cache: bool = True,
) -> PathTable:
    """The planned table for this arm and scenario: from the disk cache, or planned now."""
    ds = DEFAULT_DS if ds is None else float(ds)
    folder = cache_dir() if use_cache and _source_fingerprint() else None
    key = planning_key(arm, scenario, s_end, ds)
    path = folder / f"{arm.name}_{key}.npz" if folder else None
    if path is not None and path.is_file():
        cached = load_cache_entry(path, key)  # None (and a warning) for an entry that does not verify
        if cached is not None:
            return cached
    table = plan(arm, scenario, s_end=s_end, ds=ds)
    if path is not None:
        save_cache_entry(path, table, key)
    return table
