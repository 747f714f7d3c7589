"""Kinematics and dynamics of the two therapy-robot arms (spec rehab.md section 2).

Both arms carry point masses, and M, C, G come from one Lagrangian
``L = 1/2 dq^T M(q) dq - V(q)``:

* ``C`` is built from the Christoffel symbols of ``M``
  (``C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) dq_i``), so
  ``dM/dt - 2C`` is skew symmetric and, with ``tau_q = 0`` and ``F = 0``,
  ``energy(q, dq) = 1/2 dq^T M dq + V(q)`` is conserved;
* ``G = dV/dq``.

``PlanarArm2``: 2-link planar elbow arm in the horizontal plane (no gravity),
point mass ``m1`` at the elbow and ``m2`` at the tip.
``ElbowArm3``: 3-link revolute elbow arm, z up: base joint about z with inertia
``I1``, shoulder at height ``a1``, point masses ``m2`` at the elbow and ``m3``
at the tip.

The public methods return numpy arrays.  The hot loops (the plant's RK4, the
planner's filter) use the ``*_t`` methods, which take and return plain tuples
of floats: a 2x2 or 3x3 numpy operation costs more than the arithmetic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

Vec = tuple[float, ...]
Mat = tuple[tuple[float, ...], ...]


def _solve(A: Sequence[Sequence[float]], b: Sequence[float]) -> Vec:
    """Solve A x = b for a 2x2 or 3x3 system with Cramer's rule (plain floats)."""
    if len(b) == 2:
        (a, c), (d, e) = A
        det = a * e - c * d
        return ((e * b[0] - c * b[1]) / det, (a * b[1] - d * b[0]) / det)
    (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = A
    c11 = a22 * a33 - a23 * a32
    c12 = a23 * a31 - a21 * a33
    c13 = a21 * a32 - a22 * a31
    det = a11 * c11 + a12 * c12 + a13 * c13
    b1, b2, b3 = b
    x1 = (b1 * c11 + b2 * (a13 * a32 - a12 * a33) + b3 * (a12 * a23 - a13 * a22)) / det
    x2 = (b1 * c12 + b2 * (a11 * a33 - a13 * a31) + b3 * (a13 * a21 - a11 * a23)) / det
    x3 = (b1 * c13 + b2 * (a12 * a31 - a11 * a32) + b3 * (a11 * a22 - a12 * a21)) / det
    return (x1, x2, x3)


def _mat_t_vec(A: Mat, v: Sequence[float]) -> Vec:
    """A^T v for a tuple matrix."""
    n = len(A[0])
    return tuple(sum(A[i][j] * v[i] for i in range(len(A))) for j in range(n))


class _Arm:
    """What both arms share: the numpy API built on the tuple methods."""

    n: int
    dim: int
    name: str

    # -- tuple methods every arm implements ----------------------------------
    def fk_t(self, q: Sequence[float]) -> Vec:  # pragma: no cover - abstract
        raise NotImplementedError

    def jacobian_t(self, q: Sequence[float]) -> Mat:  # pragma: no cover - abstract
        raise NotImplementedError

    def jacobian_dot_t(self, q: Sequence[float], dq: Sequence[float]) -> Mat:  # pragma: no cover
        raise NotImplementedError

    def kinematics_t(self, q: Sequence[float]) -> tuple[Vec, Mat]:
        """``(fk_t(q), jacobian_t(q))`` (the arms write it out with shared sines and cosines)."""
        return self.fk_t(q), self.jacobian_t(q)

    def mass_t(self, q: Sequence[float]) -> Mat:  # pragma: no cover - abstract
        raise NotImplementedError

    def mass_partials_t(self, q: Sequence[float]) -> tuple[Mat, ...]:  # pragma: no cover
        """dM/dq_i for i = 1..n."""
        raise NotImplementedError

    def gravity_t(self, q: Sequence[float]) -> Vec:  # pragma: no cover - abstract
        raise NotImplementedError

    def potential(self, q: Sequence[float]) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    def ik_t(self, x: Sequence[float]) -> Vec:  # pragma: no cover - abstract
        raise NotImplementedError

    def link_points_t(self, q: Sequence[float]) -> list[Vec]:  # pragma: no cover - abstract
        raise NotImplementedError

    def link_point_jacobians_t(self, q: Sequence[float]) -> list[Mat]:  # pragma: no cover
        """d(link point j)/dq for every point of :meth:`link_points_t` (dim x n)."""
        raise NotImplementedError

    def manipulability_t(self, q: Sequence[float]) -> tuple[float, Vec]:  # pragma: no cover
        """psi1 = det(J J^T) and its gradient with respect to q."""
        raise NotImplementedError

    # -- Coriolis from the Christoffel symbols --------------------------------
    def coriolis_t(self, q: Sequence[float], dq: Sequence[float]) -> Mat:
        dM = self.mass_partials_t(q)
        n = self.n
        rows = []
        for k in range(n):
            row = []
            for j in range(n):
                c = 0.0
                for i in range(n):
                    c += 0.5 * (dM[i][k][j] + dM[j][k][i] - dM[k][i][j]) * dq[i]
                row.append(c)
            rows.append(tuple(row))
        return tuple(rows)

    def coriolis_dq_t(self, q: Sequence[float], dq: Sequence[float]) -> Vec:
        """C(q, dq) dq = dM/dt dq - 1/2 d/dq (dq^T M dq)."""
        dM = self.mass_partials_t(q)
        n = self.n
        # Mdot = sum_i dM_i dq_i
        out = []
        for k in range(n):
            c = 0.0
            for i in range(n):
                dMi = dM[i]
                dMk = dM[k]
                for j in range(n):
                    c += (dMi[k][j] - 0.5 * dMk[i][j]) * dq[i] * dq[j]
            out.append(c)
        return tuple(out)

    def tip_torques_t(self, q: Sequence[float], force: Sequence[float]) -> Vec:
        """J(q)^T F, the joint torques of the tip force, with :meth:`acceleration_t`'s operations."""
        return _mat_t_vec(self.jacobian_t(q), force)

    def acceleration_t(
        self, q: Sequence[float], dq: Sequence[float], tau: Sequence[float], force: Sequence[float]
    ) -> Vec:
        """ddq of eq. (2.3): M ddq = tau_q + J^T F - C dq - G."""
        J = self.jacobian_t(q)
        jtf = _mat_t_vec(J, force)
        cdq = self.coriolis_dq_t(q, dq)
        g = self.gravity_t(q)
        rhs = [tau[i] + jtf[i] - cdq[i] - g[i] for i in range(self.n)]
        return _solve(self.mass_t(q), rhs)

    # -- numpy API --------------------------------------------------------------
    def fk(self, q: Sequence[float]) -> np.ndarray:
        """Tip position x = f(q)."""
        return np.array(self.fk_t(q))

    def jacobian(self, q: Sequence[float]) -> np.ndarray:
        """J = df/dq (dim x n)."""
        return np.array(self.jacobian_t(q))

    def jacobian_dot(self, q: Sequence[float], dq: Sequence[float]) -> np.ndarray:
        """dJ/dt along dq."""
        return np.array(self.jacobian_dot_t(q, dq))

    def mass(self, q: Sequence[float]) -> np.ndarray:
        """Inertia matrix M(q) (n x n, symmetric positive definite)."""
        return np.array(self.mass_t(q))

    def coriolis(self, q: Sequence[float], dq: Sequence[float]) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, dq) (so the term is C dq)."""
        return np.array(self.coriolis_t(q, dq))

    def gravity(self, q: Sequence[float]) -> np.ndarray:
        """Gravity torques G(q) = dV/dq."""
        return np.array(self.gravity_t(q))

    def ik(self, x: Sequence[float]) -> np.ndarray:
        """Inverse kinematics, the spec's branch (elbow angle in [0, pi])."""
        return np.array(self.ik_t(x))

    def link_points(self, q: Sequence[float]) -> list[np.ndarray]:
        """End points of the links used for the obstacle measure psi3."""
        return [np.array(p) for p in self.link_points_t(q)]

    def energy(self, q: Sequence[float], dq: Sequence[float]) -> float:
        """Total energy 1/2 dq^T M dq + V(q)."""
        M = self.mass_t(q)
        kinetic = 0.0  # sum(dq_i M_ij dq_j over i, j) as sum() adds: 0.0 + ... in this order
        for dq_i, row in zip(dq, M):  # noqa: B905 - dq may be longer than n (padded)
            for m_ij, dq_j in zip(row, dq):  # noqa: B905
                kinetic += dq_i * m_ij * dq_j
        return 0.5 * kinetic + self.potential(q)

    def acceleration(
        self, q: Sequence[float], dq: Sequence[float], tau: Sequence[float], force: Sequence[float]
    ) -> np.ndarray:
        """ddq of eq. (2.3) for joint torques ``tau`` and tip force ``force``."""
        return np.array(self.acceleration_t(q, dq, tau, force))

    def reachable(self, x: Sequence[float]) -> bool:
        """Whether x is inside the workspace (the IK's D lies in [-1, 1])."""
        return abs(self._ik_cos(x)) <= 1.0

    def _ik_cos(self, x: Sequence[float]) -> float:  # pragma: no cover - abstract
        raise NotImplementedError


class PlanarArm2(_Arm):
    """2-link planar arm: point masses m1 (elbow) and m2 (tip), lengths l1, l2."""

    n = 2
    dim = 2
    name = "2link"

    def __init__(self, m1: float = 2.08, m2: float = 0.168, l1: float = 1.5, l2: float = 1.2) -> None:
        if min(m1, m2) < 0 or min(l1, l2) <= 0:
            raise ValueError(f"2-link arm needs m >= 0 and l > 0, got m=({m1}, {m2}), l=({l1}, {l2})")
        self.m1, self.m2, self.l1, self.l2 = float(m1), float(m2), float(l1), float(l2)

    def __repr__(self) -> str:
        return f"PlanarArm2(m1={self.m1}, m2={self.m2}, l1={self.l1}, l2={self.l2})"

    def fk_t(self, q: Sequence[float]) -> Vec:
        q1, q2 = q[0], q[1]
        return (
            self.l1 * math.cos(q1) + self.l2 * math.cos(q1 + q2),
            self.l1 * math.sin(q1) + self.l2 * math.sin(q1 + q2),
        )

    def jacobian_t(self, q: Sequence[float]) -> Mat:
        return self.kinematics_t(q)[1]

    def kinematics_t(self, q: Sequence[float]) -> tuple[Vec, Mat]:
        """``(fk_t(q), jacobian_t(q))`` with the sines and cosines taken once (fk_t alone the same
        bits; jacobian_t is this Jacobian)."""
        q1, q2 = q[0], q[1]
        l1, l2 = self.l1, self.l2
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        return ((l1 * c1 + l2 * c12, l1 * s1 + l2 * s12),
                ((-l1 * s1 - l2 * s12, -l2 * s12), (l1 * c1 + l2 * c12, l2 * c12)))

    def jacobian_dot_t(self, q: Sequence[float], dq: Sequence[float]) -> Mat:
        q1, q2 = q[0], q[1]
        w1, w12 = dq[0], dq[0] + dq[1]
        l1, l2 = self.l1, self.l2
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        return (
            (-l1 * c1 * w1 - l2 * c12 * w12, -l2 * c12 * w12),
            (-l1 * s1 * w1 - l2 * s12 * w12, -l2 * s12 * w12),
        )

    def mass_t(self, q: Sequence[float]) -> Mat:
        c2 = math.cos(q[1])
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2
        m22 = m2 * l2 * l2
        m12 = m22 + m2 * l1 * l2 * c2
        m11 = (m1 + m2) * l1 * l1 + m22 + 2.0 * m2 * l1 * l2 * c2
        return ((m11, m12), (m12, m22))

    def mass_partials_t(self, q: Sequence[float]) -> tuple[Mat, ...]:
        h = self.m2 * self.l1 * self.l2 * math.sin(q[1])
        zero = ((0.0, 0.0), (0.0, 0.0))
        return (zero, ((-2.0 * h, -h), (-h, 0.0)))

    def coriolis_dq_t(self, q: Sequence[float], dq: Sequence[float]) -> Vec:
        h = self.m2 * self.l1 * self.l2 * math.sin(q[1])
        w1, w2 = dq[0], dq[1]
        return (-h * (2.0 * w1 * w2 + w2 * w2), h * w1 * w1)

    def gravity_t(self, q: Sequence[float]) -> Vec:
        return (0.0, 0.0)

    def tip_torques_t(self, q: Sequence[float], force: Sequence[float]) -> Vec:
        """J(q)^T F as :meth:`acceleration_t` computes it (sin, cos of q1 + q2 by the sum formulas)."""
        l1, l2 = self.l1, self.l2
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s12, c12 = s1 * c2 + c1 * s2, c1 * c2 - s1 * s2
        fx, fy = force[0], force[1]
        return ((-l1 * s1 - l2 * s12) * fx + (l1 * c1 + l2 * c12) * fy, -l2 * s12 * fx + l2 * c12 * fy)

    def acceleration_t(
        self, q: Sequence[float], dq: Sequence[float], tau: Sequence[float], force: Sequence[float]
    ) -> Vec:
        """ddq of eq. (2.3), written out (the generic version is :meth:`_Arm.acceleration_t`)."""
        m1, m2, l1, l2 = self.m1, self.m2, self.l1, self.l2
        q1 = q[0]
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = s1 * c2 + c1 * s2, c1 * c2 - s1 * s2
        w1, w2 = dq[0], dq[1]
        fx, fy = force[0], force[1]
        # J^T F
        jt1 = (-l1 * s1 - l2 * s12) * fx + (l1 * c1 + l2 * c12) * fy
        jt2 = -l2 * s12 * fx + l2 * c12 * fy
        h = m2 * l1 * l2 * s2
        b1 = tau[0] + jt1 + h * (2.0 * w1 * w2 + w2 * w2)
        b2 = tau[1] + jt2 - h * w1 * w1
        m22 = m2 * l2 * l2
        m12 = m22 + m2 * l1 * l2 * c2
        m11 = (m1 + m2) * l1 * l1 + m22 + 2.0 * m2 * l1 * l2 * c2
        det = m11 * m22 - m12 * m12
        return ((m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det)

    def potential(self, q: Sequence[float]) -> float:
        return 0.0

    def _ik_cos(self, x: Sequence[float]) -> float:
        l1, l2 = self.l1, self.l2
        return (x[0] * x[0] + x[1] * x[1] - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)

    def ik_t(self, x: Sequence[float]) -> Vec:
        D = self._ik_cos(x)
        sq = math.sqrt(max(0.0, 1.0 - D * D))
        q2 = math.atan2(sq, D)
        q1 = math.atan2(x[1], x[0]) - math.atan2(self.l2 * sq, self.l1 + self.l2 * D)
        return (q1, q2)

    def link_points_t(self, q: Sequence[float]) -> list[Vec]:
        elbow = (self.l1 * math.cos(q[0]), self.l1 * math.sin(q[0]))
        return [elbow, self.fk_t(q)]

    def link_point_jacobians_t(self, q: Sequence[float]) -> list[Mat]:
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        elbow = ((-self.l1 * s1, 0.0), (self.l1 * c1, 0.0))
        return [elbow, self.jacobian_t(q)]

    def manipulability_t(self, q: Sequence[float]) -> tuple[float, Vec]:
        k = self.l1 * self.l2
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        return (k * k * s2 * s2, (0.0, 2.0 * k * k * s2 * c2))


class ElbowArm3(_Arm):
    """3-link revolute elbow arm (z up): base inertia I1, point masses m2 (elbow), m3 (tip)."""

    n = 3
    dim = 3
    name = "3link"

    def __init__(
        self,
        I1: float = 2.08,
        m2: float = 2.08,
        m3: float = 0.168,
        a1: float = 1.5,
        a2: float = 1.2,
        a3: float = 0.5,
        g: float = 9.8,
    ) -> None:
        if min(I1, m2, m3) < 0 or min(a2, a3) <= 0:
            raise ValueError(
                f"3-link arm needs I1, m >= 0 and a2, a3 > 0, got I1={I1}, m=({m2}, {m3}), a=({a2}, {a3})"
            )
        self.I1, self.m2, self.m3 = float(I1), float(m2), float(m3)
        self.a1, self.a2, self.a3, self.g = float(a1), float(a2), float(a3), float(g)

    def __repr__(self) -> str:
        return (
            f"ElbowArm3(I1={self.I1}, m2={self.m2}, m3={self.m3}, a1={self.a1}, a2={self.a2}, "
            f"a3={self.a3}, g={self.g})"
        )

    def fk_t(self, q: Sequence[float]) -> Vec:
        q1, q2, q3 = q[0], q[1], q[2]
        rho = self.a2 * math.cos(q2) + self.a3 * math.cos(q2 + q3)
        z = self.a1 + self.a2 * math.sin(q2) + self.a3 * math.sin(q2 + q3)
        return (math.cos(q1) * rho, math.sin(q1) * rho, z)

    def jacobian_t(self, q: Sequence[float]) -> Mat:
        return self.kinematics_t(q)[1]

    def kinematics_t(self, q: Sequence[float]) -> tuple[Vec, Mat]:
        """``(fk_t(q), jacobian_t(q))`` with the sines and cosines taken once (fk_t alone the same
        bits; jacobian_t is this Jacobian)."""
        q1, q2, q3 = q[0], q[1], q[2]
        a2, a3 = self.a2, self.a3
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
        rho = a2 * c2 + a3 * c23
        drho2 = -(a2 * s2 + a3 * s23)
        drho3 = -a3 * s23
        return ((c1 * rho, s1 * rho, self.a1 + a2 * s2 + a3 * s23),
                ((-s1 * rho, c1 * drho2, c1 * drho3), (c1 * rho, s1 * drho2, s1 * drho3),
                 (0.0, rho, a3 * c23)))

    def jacobian_dot_t(self, q: Sequence[float], dq: Sequence[float]) -> Mat:
        q1, q2, q3 = q[0], q[1], q[2]
        w1, w2, w23 = dq[0], dq[1], dq[1] + dq[2]
        a2, a3 = self.a2, self.a3
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
        rho = a2 * c2 + a3 * c23
        drho2 = -(a2 * s2 + a3 * s23)
        drho3 = -a3 * s23
        rho_dot = drho2 * w2 + drho3 * dq[2]
        drho2_dot = -(a2 * c2 * w2 + a3 * c23 * w23)
        drho3_dot = -a3 * c23 * w23
        return (
            (
                -c1 * w1 * rho - s1 * rho_dot,
                -s1 * w1 * drho2 + c1 * drho2_dot,
                -s1 * w1 * drho3 + c1 * drho3_dot,
            ),
            (
                -s1 * w1 * rho + c1 * rho_dot,
                c1 * w1 * drho2 + s1 * drho2_dot,
                c1 * w1 * drho3 + s1 * drho3_dot,
            ),
            (0.0, rho_dot, -a3 * s23 * w23),
        )

    def mass_t(self, q: Sequence[float]) -> Mat:
        q2, q3 = q[1], q[2]
        a2, a3, m2, m3 = self.a2, self.a3, self.m2, self.m3
        c2, c3 = math.cos(q2), math.cos(q3)
        rho = a2 * c2 + a3 * math.cos(q2 + q3)
        m11 = self.I1 + m2 * a2 * a2 * c2 * c2 + m3 * rho * rho
        m22 = m2 * a2 * a2 + m3 * (a2 * a2 + a3 * a3 + 2.0 * a2 * a3 * c3)
        m23 = m3 * (a3 * a3 + a2 * a3 * c3)
        m33 = m3 * a3 * a3
        return ((m11, 0.0, 0.0), (0.0, m22, m23), (0.0, m23, m33))

    def _m_partials(self, q: Sequence[float]) -> tuple[float, float, float]:
        """dM11/dq2, dM11/dq3 and h = m3*a2*a3*sin(q3) (dM22/dq3 = -2h, dM23/dq3 = -h)."""
        q2, q3 = q[1], q[2]
        a2, a3, m2, m3 = self.a2, self.a3, self.m2, self.m3
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
        s3 = math.sin(q3)
        rho = a2 * c2 + a3 * c23
        d11_2 = -2.0 * m2 * a2 * a2 * c2 * s2 - 2.0 * m3 * rho * (a2 * s2 + a3 * s23)
        d11_3 = -2.0 * m3 * rho * a3 * s23
        return d11_2, d11_3, m3 * a2 * a3 * s3

    def mass_partials_t(self, q: Sequence[float]) -> tuple[Mat, ...]:
        d11_2, d11_3, h = self._m_partials(q)
        d22_3 = -2.0 * h
        d23_3 = -h
        zero = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        dq2 = ((d11_2, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        dq3 = ((d11_3, 0.0, 0.0), (0.0, d22_3, d23_3), (0.0, d23_3, 0.0))
        return (zero, dq2, dq3)

    def coriolis_dq_t(self, q: Sequence[float], dq: Sequence[float]) -> Vec:
        # C dq_k = sum_ij (dM_kj/dq_i - 1/2 dM_ij/dq_k) dq_i dq_j, written out for this M
        d11_2, d11_3, h = self._m_partials(q)  # d22_3 = -2h, d23_3 = -h
        w1, w2, w3 = dq[0], dq[1], dq[2]
        c1 = w1 * (d11_2 * w2 + d11_3 * w3)
        c2_ = -0.5 * d11_2 * w1 * w1 - 2.0 * h * w3 * w2 - h * w3 * w3
        c3_ = -0.5 * d11_3 * w1 * w1 + h * w2 * w2
        return (c1, c2_, c3_)

    def gravity_t(self, q: Sequence[float]) -> Vec:
        q2, q3 = q[1], q[2]
        g3 = self.m3 * self.g * self.a3 * math.cos(q2 + q3)
        return (0.0, (self.m2 + self.m3) * self.g * self.a2 * math.cos(q2) + g3, g3)

    def tip_torques_t(self, q: Sequence[float], force: Sequence[float]) -> Vec:
        """J(q)^T F as :meth:`acceleration_t` computes it (sin, cos of q2 + q3 by the sum formulas)."""
        a2, a3 = self.a2, self.a3
        s1, c1 = math.sin(q[0]), math.cos(q[0])
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s3, c3 = math.sin(q[2]), math.cos(q[2])
        s23, c23 = s2 * c3 + c2 * s3, c2 * c3 - s2 * s3
        rho = a2 * c2 + a3 * c23
        drho2 = -(a2 * s2 + a3 * s23)
        drho3 = -a3 * s23
        fx, fy, fz = force[0], force[1], force[2]
        radial = c1 * fx + s1 * fy
        return (rho * (c1 * fy - s1 * fx), drho2 * radial + rho * fz, drho3 * radial + a3 * c23 * fz)

    def acceleration_t(
        self, q: Sequence[float], dq: Sequence[float], tau: Sequence[float], force: Sequence[float]
    ) -> Vec:
        """ddq of eq. (2.3), written out: M is block diagonal (base joint | shoulder, elbow)."""
        a2, a3, m2, m3, g = self.a2, self.a3, self.m2, self.m3, self.g
        q1, q2, q3 = q[0], q[1], q[2]
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        s3, c3 = math.sin(q3), math.cos(q3)
        s23, c23 = s2 * c3 + c2 * s3, c2 * c3 - s2 * s3
        rho = a2 * c2 + a3 * c23
        drho2 = -(a2 * s2 + a3 * s23)
        drho3 = -a3 * s23
        fx, fy, fz = force[0], force[1], force[2]
        radial = c1 * fx + s1 * fy  # force along the arm's vertical plane
        jt1 = rho * (c1 * fy - s1 * fx)
        jt2 = drho2 * radial + rho * fz
        jt3 = drho3 * radial + a3 * c23 * fz
        w1, w2, w3 = dq[0], dq[1], dq[2]
        d11_2 = -2.0 * m2 * a2 * a2 * c2 * s2 + 2.0 * m3 * rho * drho2
        d11_3 = 2.0 * m3 * rho * drho3
        h = m3 * a2 * a3 * s3
        cor1 = w1 * (d11_2 * w2 + d11_3 * w3)
        cor2 = -0.5 * d11_2 * w1 * w1 - 2.0 * h * w3 * w2 - h * w3 * w3
        cor3 = -0.5 * d11_3 * w1 * w1 + h * w2 * w2
        g3 = m3 * g * a3 * c23
        g2 = (m2 + m3) * g * a2 * c2 + g3
        m11 = self.I1 + m2 * a2 * a2 * c2 * c2 + m3 * rho * rho
        m22 = m2 * a2 * a2 + m3 * (a2 * a2 + a3 * a3 + 2.0 * a2 * a3 * c3)
        m23 = m3 * (a3 * a3 + a2 * a3 * c3)
        m33 = m3 * a3 * a3
        b2 = tau[1] + jt2 - cor2 - g2
        b3 = tau[2] + jt3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        return (
            (tau[0] + jt1 - cor1) / m11,
            (m33 * b2 - m23 * b3) / det,
            (m22 * b3 - m23 * b2) / det,
        )

    def potential(self, q: Sequence[float]) -> float:
        q2, q3 = q[1], q[2]
        z2 = self.a1 + self.a2 * math.sin(q2)
        z3 = z2 + self.a3 * math.sin(q2 + q3)
        return self.g * (self.m2 * z2 + self.m3 * z3)

    def _ik_cos(self, x: Sequence[float]) -> float:
        a2, a3 = self.a2, self.a3
        dz = x[2] - self.a1
        return (x[0] * x[0] + x[1] * x[1] + dz * dz - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)

    def ik_t(self, x: Sequence[float]) -> Vec:
        a2, a3 = self.a2, self.a3
        q1 = math.atan2(x[1], x[0])
        D = self._ik_cos(x)
        sq = math.sqrt(max(0.0, 1.0 - D * D))
        q3 = math.atan2(sq, D)
        q2 = math.atan2(x[2] - self.a1, math.hypot(x[0], x[1])) - math.atan2(a3 * sq, a2 + a3 * D)
        return (q1, q2, q3)

    def link_points_t(self, q: Sequence[float]) -> list[Vec]:
        q1, q2 = q[0], q[1]
        r2 = self.a2 * math.cos(q2)
        elbow = (math.cos(q1) * r2, math.sin(q1) * r2, self.a1 + self.a2 * math.sin(q2))
        return [(0.0, 0.0, self.a1), elbow, self.fk_t(q)]

    def link_point_jacobians_t(self, q: Sequence[float]) -> list[Mat]:
        q1, q2 = q[0], q[1]
        s1, c1 = math.sin(q1), math.cos(q1)
        s2, c2 = math.sin(q2), math.cos(q2)
        a2 = self.a2
        shoulder = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        elbow = (
            (-s1 * a2 * c2, -c1 * a2 * s2, 0.0),
            (c1 * a2 * c2, -s1 * a2 * s2, 0.0),
            (0.0, a2 * c2, 0.0),
        )
        return [shoulder, elbow, self.jacobian_t(q)]

    def manipulability_t(self, q: Sequence[float]) -> tuple[float, Vec]:
        # det J = -rho a2 a3 sin(q3)  =>  psi1 = (rho a2 a3 sin q3)^2
        q2, q3 = q[1], q[2]
        a2, a3 = self.a2, self.a3
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
        s3, c3 = math.sin(q3), math.cos(q3)
        rho = a2 * c2 + a3 * c23
        k = a2 * a3
        d = rho * k * s3
        dd2 = -(a2 * s2 + a3 * s23) * k * s3
        dd3 = -a3 * s23 * k * s3 + rho * k * c3
        return (d * d, (0.0, 2.0 * d * dd2, 2.0 * d * dd3))


def make_arm(kind: str, **overrides: float) -> PlanarArm2 | ElbowArm3:
    """The spec's arm ``"2link"`` or ``"3link"`` with parameter overrides (spec names)."""
    if kind in ("2link", "2", "planar"):
        return PlanarArm2(**overrides)
    if kind in ("3link", "3", "elbow"):
        return ElbowArm3(**overrides)
    raise ValueError(f"unknown arm {kind!r}: expected '2link' or '3link'")
