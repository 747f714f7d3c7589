"""Arm plant: M(q) ddq + C(q, dq) dq + G(q) = tau_q + J(q)^T F (spec rehab.md eq. 2.3).

Inputs held constant over a macro step (zero-order hold): joint torques
``tau_q`` and the user's force ``F`` at the tip (inertial frame), so the right-hand
side is smooth within a step.  The state ``(q, dq)`` is integrated on sub-steps no
longer than ``max_substep`` by ``integrator``: ``"rk6"`` (default) is Butcher's
7-stage 6th-order Runge-Kutta (1964), one sub-step per 1 ms macro step;
``"rk4"`` is classical RK4 (with ``max_substep = 2.5e-4``, four per macro step,
the thesis systems' bits before issue 16).  The port work ``work_in`` is the
integral of the port power by the scheme's own quadrature: RK6 weights over its
stage values (6th order), RK4 the trapezoid rule at the sub-step ends (2nd order).
See docs/performance.md for the accuracy of both against DOP853.

The interface is always 3-vectors (one FMU for both arms): the 2-link arm uses
elements 1, 2, lies in the plane z = 0, ignores ``tau_q[3]`` and ``F[3]`` and
reports 0 in element 3 of every output.

Actuator saturation (safe systems, issue 14): ``tau_max[i] > 0`` clips joint i's torque to
``[-tau_max[i], tau_max[i]]`` before it acts (0 = no limit, the thesis); ``tau_applied``
reports the torque that acted over the last macro step (a state, not a feedthrough of
``tau_q``: a new direct dependency would change the master's evaluation order and with it
the thesis systems' trajectories).  ``F_meas`` is what the force sensor
at the tip reads: the force the user applies (its in-plane part for the
2-link arm).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from ..rehab_common.arms import ElbowArm3, PlanarArm2

SIZE = 3  # the FMU's vector size


class ArmPlantError(RuntimeError):
    """The arm's state went non-finite (torques far too large for the step)."""


#: zeros that pad a vector to SIZE (and the inputs' defaults)
_ZEROS = (0.0,) * SIZE


#: the integrators of (q, dq) over a sub-step, and what they are
INTEGRATORS = (
    ("rk4", "classical 4-stage 4th-order Runge-Kutta (thesis systems before issue 16, max_substep 2.5e-4)"),
    ("rk6", "Butcher's 7-stage 6th-order Runge-Kutta"),
)


class ArmPlant:
    """The plain model behind the ``arm_plant`` FMU."""

    def __init__(
        self,
        arm: PlanarArm2 | ElbowArm3,
        q0: Sequence[float],
        dq0: Sequence[float],
        max_substep: float = 1e-3,
        tau_max: Sequence[float] = (),
        integrator: str = "rk6",
    ) -> None:
        if not max_substep > 0:
            raise ValueError(f"max_substep must be > 0, got {max_substep}")
        if integrator not in _GENERIC:
            raise ValueError(f"integrator must be one of {list(_GENERIC)}, got {integrator!r}")
        self.integrator = integrator
        self.arm = arm
        n = arm.n
        self.q = [float(v) for v in q0[:n]]
        self.dq = [float(v) for v in dq0[:n]]
        if len(self.q) != n or len(self.dq) != n:
            raise ValueError(f"{arm.name} arm needs {n} initial joint angles and velocities")
        self.max_substep = float(max_substep)
        limits = [float(v) for v in tau_max[:n]] + [0.0] * (n - len(tau_max[:n]))
        if any(v < 0.0 or not math.isfinite(v) for v in limits):
            raise ValueError(f"tau_max must be finite and >= 0 (0 = no limit), got {limits}")
        #: actuator torque limits per joint (0: none)
        self.tau_max = limits
        self._limited = any(v > 0.0 for v in limits)
        #: the torque that acted over the last macro step
        self.tau_applied = [0.0] * n
        self.work_in = 0.0  # integral of dq.tau + dx.F: energy put in through the ports

    # -- the shell's model protocol -------------------------------------------
    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, list[float]]:
        arm = self.arm
        q, dq = self.q, self.dq
        n, dim = arm.n, arm.dim
        x, dx, energy = _KINEMATICS_ENERGY.get((n, dim), _kinematics_energy_any)(arm, q, dq)
        force = inputs.get("F", _ZEROS)
        tail = _ZEROS[dim:]
        return {
            "q": [*q, *_ZEROS[n:]],
            "dq": [*dq, *_ZEROS[n:]],
            "x": [*x, *tail],
            "dx": [*dx, *tail],
            "F_meas": [*map(float, force[:dim]), *tail],
            "tau_applied": [*self.tau_applied, *_ZEROS[n:]],
            "energy": energy,
            "work_in": self.work_in,
        }

    def saturate(self, tau: Sequence[float]) -> list[float]:
        """The torque the actuators apply for the commanded ``tau`` (clipped to +-tau_max)."""
        return [min(max(float(t), -m), m) if m > 0.0 else float(t)
                for t, m in zip(tau, self.tau_max, strict=True)]

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        arm = self.arm
        n = arm.n
        tau = list(map(float, inputs.get("tau_q", _ZEROS)[:n]))
        if not _all_finite(tau):
            raise ArmPlantError(f"non-finite input at t = {t:g}: tau_q = {tau}")
        tau = self.saturate(tau) if self._limited else tau
        self.tau_applied = tau
        force = list(map(float, inputs.get("F", _ZEROS)[: arm.dim]))
        if not _all_finite(force):
            raise ArmPlantError(f"non-finite input at t = {t:g}: tau_q = {tau}, F = {force}")
        substeps = max(1, math.ceil(dt / self.max_substep - 1e-9))
        h = dt / substeps
        q, dq = self.q, self.dq
        substep_fn = _SUBSTEPS.get((self.integrator, n, arm.dim)) or _GENERIC[self.integrator]
        try:
            q, dq, work = substep_fn(arm, q, dq, tau, force, h, substeps)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise ArmPlantError(f"arm state non-finite in the step from t = {t:g}: {exc}") from None
        if not (_all_finite(q) and _all_finite(dq)):
            raise ArmPlantError(f"arm state non-finite after t = {t + dt:g} (tau_q = {tau}, F = {force})")
        self.q, self.dq = q, dq
        self.work_in += work


# -- the outputs' kinematics and energy ------------------------------------------------
# The generic form: the arm's kinematics_t (fk, J), J dq and energy.  The 2- and 3-joint forms
# are the same operations written out, with the sines and cosines that kinematics_t, mass_t and
# potential all take (of q1, q2, q1 + q2 or q2 + q3, each computed directly) taken once; a test
# compares them bit for bit.

def _kinematics_energy_any(arm: Any, q: Sequence[float], dq: Sequence[float]
                           ) -> tuple[Sequence[float], list[float], float]:
    """(x, dx = J dq, energy 1/2 dq^T M dq + V)."""
    x, J = arm.kinematics_t(q)
    joints = range(arm.n)
    dx = [sum([J[i][j] * dq[j] for j in joints]) for i in range(arm.dim)]  # list sums: 0.0 + ...
    return x, dx, arm.energy(q, dq)


def _kinematics_energy_2(arm: Any, q: Sequence[float], dq: Sequence[float]
                         ) -> tuple[Sequence[float], list[float], float]:
    """:func:`_kinematics_energy_any` for the 2-link arm: PlanarArm2.kinematics_t, mass_t (its
    potential is 0) and _Arm.energy written out."""
    l1, l2, m2 = arm.l1, arm.l2, arm.m2
    q1, q2 = q
    v0, v1 = dq
    s1, c1 = math.sin(q1), math.cos(q1)
    s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
    j00, j01, j10, j11 = -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12
    c2 = math.cos(q2)
    m22 = m2 * l2 * l2
    m12 = m22 + m2 * l1 * l2 * c2
    m11 = (arm.m1 + m2) * l1 * l1 + m22 + 2.0 * m2 * l1 * l2 * c2
    kinetic = 0.0 + v0 * m11 * v0 + v0 * m12 * v1 + v1 * m12 * v0 + v1 * m22 * v1
    return ((l1 * c1 + l2 * c12, l1 * s1 + l2 * s12),
            [0.0 + j00 * v0 + j01 * v1, 0.0 + j10 * v0 + j11 * v1], 0.5 * kinetic + 0.0)


def _kinematics_energy_3(arm: Any, q: Sequence[float], dq: Sequence[float]
                         ) -> tuple[Sequence[float], list[float], float]:
    """:func:`_kinematics_energy_any` for the 3-link arm: ElbowArm3.kinematics_t, mass_t,
    potential and _Arm.energy written out (the zero entries of M kept: the same additions)."""
    a2, a3, m2, m3 = arm.a2, arm.a3, arm.m2, arm.m3
    q1, q2, q3 = q
    v0, v1, v2 = dq
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
    rho = a2 * c2 + a3 * c23
    drho2 = -(a2 * s2 + a3 * s23)
    drho3 = -a3 * s23
    z2 = arm.a1 + a2 * s2  # the potential's elbow height; the tip's is z2 + a3 s23
    z3 = z2 + a3 * s23
    dx = [0.0 + -s1 * rho * v0 + c1 * drho2 * v1 + c1 * drho3 * v2,
          0.0 + c1 * rho * v0 + s1 * drho2 * v1 + s1 * drho3 * v2,
          0.0 + 0.0 * v0 + rho * v1 + a3 * c23 * v2]
    c3 = math.cos(q3)
    m11 = arm.I1 + m2 * a2 * a2 * c2 * c2 + m3 * rho * rho
    m22 = m2 * a2 * a2 + m3 * (a2 * a2 + a3 * a3 + 2.0 * a2 * a3 * c3)
    m23 = m3 * (a3 * a3 + a2 * a3 * c3)
    m33 = m3 * a3 * a3
    kinetic = (0.0 + v0 * m11 * v0 + v0 * 0.0 * v1 + v0 * 0.0 * v2
               + v1 * 0.0 * v0 + v1 * m22 * v1 + v1 * m23 * v2
               + v2 * 0.0 * v0 + v2 * m23 * v1 + v2 * m33 * v2)
    return (c1 * rho, s1 * rho, z3), dx, 0.5 * kinetic + arm.g * (m2 * z2 + m3 * z3)


#: (joints, task dimensions) -> the written-out kinematics and energy of the outputs
_KINEMATICS_ENERGY = {(2, 2): _kinematics_energy_2, (3, 3): _kinematics_energy_3}


def _all_finite(values: list[float]) -> bool:
    """Whether every value is finite (their sum is, unless it overflows: then one by one)."""
    return math.isfinite(sum(values)) or all(map(math.isfinite, values))


# -- the RK4 sub-steps ------------------------------------------------------------
# One macro step is 4 RK4 sub-steps of 4 stages each: the plant's whole cost.  The generic
# version below works for any arm; the 2- and 3-joint versions are the same arithmetic written
# out with scalars (operation for operation, in the same order, so bit for bit the same
# results: ``sum(...)`` over floats is ``0.0 + a + b ...``), without the per-element list
# comprehensions and generator sums that cost as much as the arm's dynamics.

def _port_power_any(arm: Any, q: Sequence[float], w: Sequence[float], tau: Sequence[float],
                    force: Sequence[float]) -> float:
    """dq . tau + dx . F: the power flowing in through the joint torques and the tip force."""
    J = arm.jacobian_t(q)
    rng = range(arm.n)
    dx = [sum(J[i][j] * w[j] for j in rng) for i in range(arm.dim)]
    return sum(w[j] * tau[j] for j in rng) + sum(dx[i] * force[i] for i in range(arm.dim))


def _substeps_any(
    arm: Any, q: list[float], dq: list[float], tau: list[float], force: list[float], h: float,
    substeps: int,
) -> tuple[list[float], list[float], float]:
    """RK4 sub-steps of (q, dq) with the inputs held; the port work by the trapezoid rule."""
    accel = arm.acceleration_t
    rng = range(arm.n)
    power = _port_power_any(arm, q, dq, tau, force)
    work = 0.0
    for _ in range(substeps):
        a1 = accel(q, dq, tau, force)
        q2 = [q[i] + 0.5 * h * dq[i] for i in rng]
        w2 = [dq[i] + 0.5 * h * a1[i] for i in rng]
        a2 = accel(q2, w2, tau, force)
        q3 = [q[i] + 0.5 * h * w2[i] for i in rng]
        w3 = [dq[i] + 0.5 * h * a2[i] for i in rng]
        a3 = accel(q3, w3, tau, force)
        q4 = [q[i] + h * w3[i] for i in rng]
        w4 = [dq[i] + h * a3[i] for i in rng]
        a4 = accel(q4, w4, tau, force)
        q = [q[i] + h / 6.0 * (dq[i] + 2.0 * w2[i] + 2.0 * w3[i] + w4[i]) for i in rng]
        dq = [dq[i] + h / 6.0 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]) for i in rng]
        power_end = _port_power_any(arm, q, dq, tau, force)
        work += 0.5 * h * (power + power_end)  # trapezoid: a monitor, O(h^2)
        power = power_end
    return q, dq, work


def _substeps_2(
    arm: Any, q: list[float], dq: list[float], tau: list[float], force: list[float], h: float,
    substeps: int,
) -> tuple[list[float], list[float], float]:
    """:func:`_substeps_any` for the 2-link arm, with :meth:`PlanarArm2.acceleration_t` inlined
    into each stage (the same operations in the same order, so the same bits; the products of
    parameters only are taken once: ``m2 * l1 * l2 * s2`` is ``((m2 * l1) * l2) * s2``), and the
    sine and cosine of q1 shared by the Jacobian of the work monitor and the next stage."""
    m1, m2, l1, l2 = arm.m1, arm.m2, arm.l1, arm.l2
    nl1, nl2 = -l1, -l2
    k = m2 * l1 * l2  # h = k sin q2, M12 = M22 + k cos q2
    m22 = m2 * l2 * l2
    m11_0 = (m1 + m2) * l1 * l1 + m22  # M11 = m11_0 + m11_c cos q2
    m11_c = 2.0 * m2 * l1 * l2
    t0, t1 = tau
    fx, fy = force
    half = 0.5 * h
    sixth = h / 6.0
    sin, cos = math.sin, math.cos
    p0, p1 = q
    v0, v1 = dq
    s1, c1 = sin(p0), cos(p0)
    s12j, c12j = sin(p0 + p1), cos(p0 + p1)  # the Jacobian's sin(q1 + q2), cos(q1 + q2)
    j00, j01, j10, j11 = nl1 * s1 - l2 * s12j, nl2 * s12j, l1 * c1 + l2 * c12j, l2 * c12j
    power = (0.0 + v0 * t0 + v1 * t1) + (0.0 + (0.0 + j00 * v0 + j01 * v1) * fx
                                         + (0.0 + j10 * v0 + j11 * v1) * fy)
    work = 0.0
    for _ in range(substeps):
        # stage 1 at (p, v): PlanarArm2.acceleration_t written out
        s2, c2 = sin(p1), cos(p1)
        s12, c12 = s1 * c2 + c1 * s2, c1 * c2 - s1 * s2
        hh = k * s2
        jt1 = (nl1 * s1 - l2 * s12) * fx + (l1 * c1 + l2 * c12) * fy
        jt2 = nl2 * s12 * fx + l2 * c12 * fy
        b1 = t0 + jt1 + hh * (2.0 * v0 * v1 + v1 * v1)
        b2 = t1 + jt2 - hh * v0 * v0
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        a10, a11 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        # stage 2 at (p + h/2 v, v + h/2 a1)
        w20, w21 = v0 + half * a10, v1 + half * a11
        x0, x1 = p0 + half * v0, p1 + half * v1
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        jt1 = (nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy
        jt2 = nl2 * s12 * fx + l2 * c12 * fy
        b1 = t0 + jt1 + hh * (2.0 * w20 * w21 + w21 * w21)
        b2 = t1 + jt2 - hh * w20 * w20
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        a20, a21 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        # stage 3 at (p + h/2 w2, v + h/2 a2)
        w30, w31 = v0 + half * a20, v1 + half * a21
        x0, x1 = p0 + half * w20, p1 + half * w21
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        jt1 = (nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy
        jt2 = nl2 * s12 * fx + l2 * c12 * fy
        b1 = t0 + jt1 + hh * (2.0 * w30 * w31 + w31 * w31)
        b2 = t1 + jt2 - hh * w30 * w30
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        a30, a31 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        # stage 4 at (p + h w3, v + h a3)
        w40, w41 = v0 + h * a30, v1 + h * a31
        x0, x1 = p0 + h * w30, p1 + h * w31
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        jt1 = (nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy
        jt2 = nl2 * s12 * fx + l2 * c12 * fy
        b1 = t0 + jt1 + hh * (2.0 * w40 * w41 + w41 * w41)
        b2 = t1 + jt2 - hh * w40 * w40
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        a40, a41 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        p0 = p0 + sixth * (v0 + 2.0 * w20 + 2.0 * w30 + w40)
        p1 = p1 + sixth * (v1 + 2.0 * w21 + 2.0 * w31 + w41)
        v0 = v0 + sixth * (a10 + 2.0 * a20 + 2.0 * a30 + a40)
        v1 = v1 + sixth * (a11 + 2.0 * a21 + 2.0 * a31 + a41)
        # the work monitor's Jacobian at the new state (PlanarArm2.jacobian_t); s1, c1 serve the next stage 1
        s1, c1 = sin(p0), cos(p0)
        s12j, c12j = sin(p0 + p1), cos(p0 + p1)
        j00, j01, j10, j11 = nl1 * s1 - l2 * s12j, nl2 * s12j, l1 * c1 + l2 * c12j, l2 * c12j
        power_end = (0.0 + v0 * t0 + v1 * t1) + (0.0 + (0.0 + j00 * v0 + j01 * v1) * fx
                                                 + (0.0 + j10 * v0 + j11 * v1) * fy)
        work += half * (power + power_end)  # trapezoid: a monitor, O(h^2)
        power = power_end
    return [p0, p1], [v0, v1], work


def _substeps_3(
    arm: Any, q: list[float], dq: list[float], tau: list[float], force: list[float], h: float,
    substeps: int,
) -> tuple[list[float], list[float], float]:
    """:func:`_substeps_any` for the 3-link arm, with :meth:`ElbowArm3.acceleration_t` inlined
    into each stage (the same bits, see :func:`_substeps_2`); the Jacobian of the work monitor
    shares the sines and cosines of q1 and q2 with the next stage."""
    I1, m2, m3, a2, a3, g = arm.I1, arm.m2, arm.m3, arm.a2, arm.a3, arm.g
    na3 = -a3
    k_d11 = -2.0 * m2 * a2 * a2  # d11_2 = (k_d11 c2) s2 + (2 m3 rho) drho2
    two_m3 = 2.0 * m3
    k_h = m3 * a2 * a3  # h = k_h sin q3
    k_g3 = m3 * g * a3  # g3 = k_g3 cos(q2 + q3)
    k_g2 = (m2 + m3) * g * a2
    k_m11 = m2 * a2 * a2  # M11 = I1 + (k_m11 c2) c2 + (m3 rho) rho; also the first term of M22
    k_m22 = a2 * a2 + a3 * a3
    k_m22c = 2.0 * a2 * a3
    k_m23 = a3 * a3
    k_m23c = a2 * a3
    m33 = m3 * a3 * a3
    t0, t1, t2 = tau
    fx, fy, fz = force
    half = 0.5 * h
    sixth = h / 6.0
    sin, cos = math.sin, math.cos

    def power_at(s1: float, c1: float, s2: float, c2: float, q23: float, v0: float, v1: float,
                 v2: float) -> float:
        # ElbowArm3.jacobian_t (sin, cos of q2 + q3 themselves, not from the sum formulas)
        s23, c23 = sin(q23), cos(q23)
        rho = a2 * c2 + a3 * c23
        drho2 = -(a2 * s2 + a3 * s23)
        drho3 = na3 * s23
        j00, j01, j02 = -s1 * rho, c1 * drho2, c1 * drho3
        j10, j11, j12 = c1 * rho, s1 * drho2, s1 * drho3
        j21, j22 = rho, a3 * c23
        return (0.0 + v0 * t0 + v1 * t1 + v2 * t2) + (
            0.0 + (0.0 + j00 * v0 + j01 * v1 + j02 * v2) * fx
            + (0.0 + j10 * v0 + j11 * v1 + j12 * v2) * fy
            + (0.0 + 0.0 * v0 + j21 * v1 + j22 * v2) * fz)

    p0, p1, p2 = q
    v0, v1, v2 = dq
    s1, c1, s2, c2 = sin(p0), cos(p0), sin(p1), cos(p1)
    power = power_at(s1, c1, s2, c2, p1 + p2, v0, v1, v2)
    work = 0.0
    for _ in range(substeps):
        # stage 1 at (p, v): ElbowArm3.acceleration_t written out
        s3, c3 = sin(p2), cos(p2)
        s23, c23 = s2 * c3 + c2 * s3, c2 * c3 - s2 * s3
        rho = a2 * c2 + a3 * c23
        drho2 = -(a2 * s2 + a3 * s23)
        drho3 = na3 * s23
        radial = c1 * fx + s1 * fy
        jt1 = rho * (c1 * fy - s1 * fx)
        jt2 = drho2 * radial + rho * fz
        jt3 = drho3 * radial + a3 * c23 * fz
        d11_2 = k_d11 * c2 * s2 + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * v0 * v0 - 2.0 * hh * v2 * v1 - hh * v2 * v2
        cor3 = -0.5 * d11_3 * v0 * v0 + hh * v1 * v1
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = t1 + jt2 - cor2 - (k_g2 * c2 + g3)
        b3 = t2 + jt3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        a10 = (t0 + jt1 - v0 * (d11_2 * v1 + d11_3 * v2)) / (I1 + k_m11 * c2 * c2 + m3 * rho * rho)
        a11, a12 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        # stage 2 at (p + h/2 v, v + h/2 a1)
        w20, w21, w22 = v0 + half * a10, v1 + half * a11, v2 + half * a12
        x0, x1 = p0 + half * v0, p1 + half * v1
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(p2 + half * v2), cos(p2 + half * v2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        jt1 = rho * (ca * fy - sa * fx)
        jt2 = drho2 * radial + rho * fz
        jt3 = drho3 * radial + a3 * c23 * fz
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w20 * w20 - 2.0 * hh * w22 * w21 - hh * w22 * w22
        cor3 = -0.5 * d11_3 * w20 * w20 + hh * w21 * w21
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = t1 + jt2 - cor2 - (k_g2 * cb + g3)
        b3 = t2 + jt3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        a20 = (t0 + jt1 - w20 * (d11_2 * w21 + d11_3 * w22)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        a21, a22 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        # stage 3 at (p + h/2 w2, v + h/2 a2)
        w30, w31, w32 = v0 + half * a20, v1 + half * a21, v2 + half * a22
        x0, x1 = p0 + half * w20, p1 + half * w21
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(p2 + half * w22), cos(p2 + half * w22)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        jt1 = rho * (ca * fy - sa * fx)
        jt2 = drho2 * radial + rho * fz
        jt3 = drho3 * radial + a3 * c23 * fz
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w30 * w30 - 2.0 * hh * w32 * w31 - hh * w32 * w32
        cor3 = -0.5 * d11_3 * w30 * w30 + hh * w31 * w31
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = t1 + jt2 - cor2 - (k_g2 * cb + g3)
        b3 = t2 + jt3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        a30 = (t0 + jt1 - w30 * (d11_2 * w31 + d11_3 * w32)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        a31, a32 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        # stage 4 at (p + h w3, v + h a3)
        w40, w41, w42 = v0 + h * a30, v1 + h * a31, v2 + h * a32
        x0, x1 = p0 + h * w30, p1 + h * w31
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(p2 + h * w32), cos(p2 + h * w32)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        jt1 = rho * (ca * fy - sa * fx)
        jt2 = drho2 * radial + rho * fz
        jt3 = drho3 * radial + a3 * c23 * fz
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w40 * w40 - 2.0 * hh * w42 * w41 - hh * w42 * w42
        cor3 = -0.5 * d11_3 * w40 * w40 + hh * w41 * w41
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = t1 + jt2 - cor2 - (k_g2 * cb + g3)
        b3 = t2 + jt3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        a40 = (t0 + jt1 - w40 * (d11_2 * w41 + d11_3 * w42)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        a41, a42 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        p0 = p0 + sixth * (v0 + 2.0 * w20 + 2.0 * w30 + w40)
        p1 = p1 + sixth * (v1 + 2.0 * w21 + 2.0 * w31 + w41)
        p2 = p2 + sixth * (v2 + 2.0 * w22 + 2.0 * w32 + w42)
        v0 = v0 + sixth * (a10 + 2.0 * a20 + 2.0 * a30 + a40)
        v1 = v1 + sixth * (a11 + 2.0 * a21 + 2.0 * a31 + a41)
        v2 = v2 + sixth * (a12 + 2.0 * a22 + 2.0 * a32 + a42)
        s1, c1, s2, c2 = sin(p0), cos(p0), sin(p1), cos(p1)
        power_end = power_at(s1, c1, s2, c2, p1 + p2, v0, v1, v2)
        work += half * (power + power_end)  # trapezoid: a monitor, O(h^2)
        power = power_end
    return [p0, p1, p2], [v0, v1, v2], work


# -- the RK6 sub-steps ------------------------------------------------------------
# Butcher's 7-stage 6th-order Runge-Kutta (J. C. Butcher, "On Runge-Kutta processes of high order",
# J. Austral. Math. Soc. 4 (1964); Hairer, Norsett, Wanner, Solving ODEs I, sec. II.5): 7 evaluations
# of the arm's acceleration per sub-step, against RK4's 16 in four sub-steps, and closer to DOP853.
# The port power at each stage is V_i . (tau + J(Q_i)^T F), the J^T F the stage's acceleration uses.
# As with RK4, the 2- and 3-joint versions are the generic one written out with scalars (the same
# operations in the same order: the same bits).

#: per stage i, the pairs (stage j < i, a_ij) of its nonzero coefficients (c = 0, 1/3, 2/3, 1/3, 1/2, 1/2, 1)
_RK6_A: tuple[tuple[tuple[int, float], ...], ...] = (
    (),
    ((0, 1 / 3),),
    ((1, 2 / 3),),
    ((0, 1 / 12), (1, 1 / 3), (2, -1 / 12)),
    ((0, -1 / 16), (1, 9 / 8), (2, -3 / 16), (3, -3 / 8)),
    ((1, 9 / 8), (2, -3 / 8), (3, -3 / 4), (4, 1 / 2)),
    ((0, 9 / 44), (1, -9 / 11), (2, 63 / 44), (3, 18 / 11), (5, -16 / 11)),
)
#: the pairs (stage j, b_j) of the nonzero weights (b_2 = 0)
_RK6_B: tuple[tuple[int, float], ...] = ((0, 11 / 120), (2, 27 / 40), (3, 27 / 40), (4, -4 / 15),
                                         (5, -4 / 15), (6, 11 / 120))
#: the nonzero a_ij row by row (a21, a32, a41, ..., a76), and the nonzero b_j: the written-out names
_RK6_A_VALUES = tuple(a for row in _RK6_A for _, a in row)
_RK6_B_VALUES = tuple(b for _, b in _RK6_B)


def _combination(pairs: Sequence[tuple[int, float]], vectors: Sequence[Sequence[float]], c: int) -> float:
    """sum of a_j * vectors[j][c] over the (j, a_j) pairs, left to right from the first term."""
    (j, a), *rest = pairs
    total = a * vectors[j][c]
    for j, a in rest:
        total += a * vectors[j][c]
    return total


def _rk6_any(
    arm: Any, q: list[float], dq: list[float], tau: list[float], force: list[float], h: float,
    substeps: int,
) -> tuple[list[float], list[float], float]:
    """RK6 sub-steps of (q, dq) with the inputs held; the port work by the RK6 quadrature of the
    stage powers."""
    accel, tip_torques = arm.acceleration_t, arm.tip_torques_t
    rng = range(arm.n)
    work = 0.0
    for _ in range(substeps):
        vels: list[Sequence[float]] = []
        accs: list[Sequence[float]] = []
        powers: list[float] = []
        for row in _RK6_A:
            if row:
                qi = [q[c] + h * _combination(row, vels, c) for c in rng]
                vi = [dq[c] + h * _combination(row, accs, c) for c in rng]
            else:
                qi, vi = q, dq
            jtf = tip_torques(qi, force)
            vels.append(vi)
            accs.append(accel(qi, vi, tau, force))
            powers.append(sum([vi[c] * (tau[c] + jtf[c]) for c in rng]))
        q = [q[c] + h * _combination(_RK6_B, vels, c) for c in rng]
        dq = [dq[c] + h * _combination(_RK6_B, accs, c) for c in rng]
        work += h * _combination(_RK6_B, [(p,) for p in powers], 0)
    return q, dq, work


def _rk6_2(
    arm: Any, q: list[float], dq: list[float], tau: list[float], force: list[float], h: float,
    substeps: int,
) -> tuple[list[float], list[float], float]:
    """:func:`_rk6_any` for the 2-link arm, each stage's :meth:`PlanarArm2.acceleration_t` and
    :meth:`PlanarArm2.tip_torques_t` written out as in :func:`_substeps_2` (the same bits)."""
    m1, m2, l1, l2 = arm.m1, arm.m2, arm.l1, arm.l2
    nl1, nl2 = -l1, -l2
    k = m2 * l1 * l2  # h = k sin q2, M12 = M22 + k cos q2
    m22 = m2 * l2 * l2
    m11_0 = (m1 + m2) * l1 * l1 + m22  # M11 = m11_0 + m11_c cos q2
    m11_c = 2.0 * m2 * l1 * l2
    a21, a32, a41, a42, a43, a51, a52, a53, a54, a62, a63, a64, a65, a71, a72, a73, a74, a76 = _RK6_A_VALUES
    wt1, wt3, wt4, wt5, wt6, wt7 = _RK6_B_VALUES
    t0, t1 = tau
    fx, fy = force
    sin, cos = math.sin, math.cos
    p0, p1 = q
    v0, v1 = dq
    work = 0.0
    for _ in range(substeps):
        # stage 1 at (p, v): PlanarArm2.acceleration_t written out
        s2, c2 = sin(p1), cos(p1)
        sa, ca = sin(p0), cos(p0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        u1 = t0 + ((nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy)
        u2 = t1 + (nl2 * s12 * fx + l2 * c12 * fy)
        b1 = u1 + hh * (2.0 * v0 * v1 + v1 * v1)
        b2 = u2 - hh * v0 * v0
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        ac10, ac11 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        e1 = v0 * u1 + v1 * u2  # port power
        # stage 2
        w20 = v0 + h * (a21 * ac10)
        w21 = v1 + h * (a21 * ac11)
        x0 = p0 + h * (a21 * v0)
        x1 = p1 + h * (a21 * v1)
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        u1 = t0 + ((nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy)
        u2 = t1 + (nl2 * s12 * fx + l2 * c12 * fy)
        b1 = u1 + hh * (2.0 * w20 * w21 + w21 * w21)
        b2 = u2 - hh * w20 * w20
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        ac20, ac21 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        # stage 3
        w30 = v0 + h * (a32 * ac20)
        w31 = v1 + h * (a32 * ac21)
        x0 = p0 + h * (a32 * w20)
        x1 = p1 + h * (a32 * w21)
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        u1 = t0 + ((nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy)
        u2 = t1 + (nl2 * s12 * fx + l2 * c12 * fy)
        b1 = u1 + hh * (2.0 * w30 * w31 + w31 * w31)
        b2 = u2 - hh * w30 * w30
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        ac30, ac31 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        e3 = w30 * u1 + w31 * u2  # port power
        # stage 4
        w40 = v0 + h * (a41 * ac10 + a42 * ac20 + a43 * ac30)
        w41 = v1 + h * (a41 * ac11 + a42 * ac21 + a43 * ac31)
        x0 = p0 + h * (a41 * v0 + a42 * w20 + a43 * w30)
        x1 = p1 + h * (a41 * v1 + a42 * w21 + a43 * w31)
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        u1 = t0 + ((nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy)
        u2 = t1 + (nl2 * s12 * fx + l2 * c12 * fy)
        b1 = u1 + hh * (2.0 * w40 * w41 + w41 * w41)
        b2 = u2 - hh * w40 * w40
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        ac40, ac41 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        e4 = w40 * u1 + w41 * u2  # port power
        # stage 5
        w50 = v0 + h * (a51 * ac10 + a52 * ac20 + a53 * ac30 + a54 * ac40)
        w51 = v1 + h * (a51 * ac11 + a52 * ac21 + a53 * ac31 + a54 * ac41)
        x0 = p0 + h * (a51 * v0 + a52 * w20 + a53 * w30 + a54 * w40)
        x1 = p1 + h * (a51 * v1 + a52 * w21 + a53 * w31 + a54 * w41)
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        u1 = t0 + ((nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy)
        u2 = t1 + (nl2 * s12 * fx + l2 * c12 * fy)
        b1 = u1 + hh * (2.0 * w50 * w51 + w51 * w51)
        b2 = u2 - hh * w50 * w50
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        ac50, ac51 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        e5 = w50 * u1 + w51 * u2  # port power
        # stage 6
        w60 = v0 + h * (a62 * ac20 + a63 * ac30 + a64 * ac40 + a65 * ac50)
        w61 = v1 + h * (a62 * ac21 + a63 * ac31 + a64 * ac41 + a65 * ac51)
        x0 = p0 + h * (a62 * w20 + a63 * w30 + a64 * w40 + a65 * w50)
        x1 = p1 + h * (a62 * w21 + a63 * w31 + a64 * w41 + a65 * w51)
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        u1 = t0 + ((nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy)
        u2 = t1 + (nl2 * s12 * fx + l2 * c12 * fy)
        b1 = u1 + hh * (2.0 * w60 * w61 + w61 * w61)
        b2 = u2 - hh * w60 * w60
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        ac60, ac61 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        e6 = w60 * u1 + w61 * u2  # port power
        # stage 7
        w70 = v0 + h * (a71 * ac10 + a72 * ac20 + a73 * ac30 + a74 * ac40 + a76 * ac60)
        w71 = v1 + h * (a71 * ac11 + a72 * ac21 + a73 * ac31 + a74 * ac41 + a76 * ac61)
        x0 = p0 + h * (a71 * v0 + a72 * w20 + a73 * w30 + a74 * w40 + a76 * w60)
        x1 = p1 + h * (a71 * v1 + a72 * w21 + a73 * w31 + a74 * w41 + a76 * w61)
        s2, c2 = sin(x1), cos(x1)
        sa, ca = sin(x0), cos(x0)
        s12, c12 = sa * c2 + ca * s2, ca * c2 - sa * s2
        hh = k * s2
        u1 = t0 + ((nl1 * sa - l2 * s12) * fx + (l1 * ca + l2 * c12) * fy)
        u2 = t1 + (nl2 * s12 * fx + l2 * c12 * fy)
        b1 = u1 + hh * (2.0 * w70 * w71 + w71 * w71)
        b2 = u2 - hh * w70 * w70
        m12 = m22 + k * c2
        m11 = m11_0 + m11_c * c2
        det = m11 * m22 - m12 * m12
        ac70, ac71 = (m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det
        e7 = w70 * u1 + w71 * u2  # port power
        p0 = p0 + h * (wt1 * v0 + wt3 * w30 + wt4 * w40 + wt5 * w50 + wt6 * w60 + wt7 * w70)
        p1 = p1 + h * (wt1 * v1 + wt3 * w31 + wt4 * w41 + wt5 * w51 + wt6 * w61 + wt7 * w71)
        v0 = v0 + h * (wt1 * ac10 + wt3 * ac30 + wt4 * ac40 + wt5 * ac50 + wt6 * ac60 + wt7 * ac70)
        v1 = v1 + h * (wt1 * ac11 + wt3 * ac31 + wt4 * ac41 + wt5 * ac51 + wt6 * ac61 + wt7 * ac71)
        work += h * (wt1 * e1 + wt3 * e3 + wt4 * e4 + wt5 * e5 + wt6 * e6 + wt7 * e7)
    return [p0, p1], [v0, v1], work


def _rk6_3(
    arm: Any, q: list[float], dq: list[float], tau: list[float], force: list[float], h: float,
    substeps: int,
) -> tuple[list[float], list[float], float]:
    """:func:`_rk6_any` for the 3-link arm, each stage's :meth:`ElbowArm3.acceleration_t` and
    :meth:`ElbowArm3.tip_torques_t` written out as in :func:`_substeps_3` (the same bits)."""
    I1, m2, m3, a2, a3, g = arm.I1, arm.m2, arm.m3, arm.a2, arm.a3, arm.g
    na3 = -a3
    k_d11 = -2.0 * m2 * a2 * a2  # d11_2 = (k_d11 c2) s2 + (2 m3 rho) drho2
    two_m3 = 2.0 * m3
    k_h = m3 * a2 * a3  # h = k_h sin q3
    k_g3 = m3 * g * a3  # g3 = k_g3 cos(q2 + q3)
    k_g2 = (m2 + m3) * g * a2
    k_m11 = m2 * a2 * a2  # M11 = I1 + (k_m11 c2) c2 + (m3 rho) rho; also the first term of M22
    k_m22 = a2 * a2 + a3 * a3
    k_m22c = 2.0 * a2 * a3
    k_m23 = a3 * a3
    k_m23c = a2 * a3
    m33 = m3 * a3 * a3
    a21, a32, a41, a42, a43, a51, a52, a53, a54, a62, a63, a64, a65, a71, a72, a73, a74, a76 = _RK6_A_VALUES
    wt1, wt3, wt4, wt5, wt6, wt7 = _RK6_B_VALUES
    t0, t1, t2 = tau
    fx, fy, fz = force
    sin, cos = math.sin, math.cos
    p0, p1, p2 = q
    v0, v1, v2 = dq
    work = 0.0
    for _ in range(substeps):
        # stage 1 at (p, v): ElbowArm3.acceleration_t written out
        sa, ca, sb, cb = sin(p0), cos(p0), sin(p1), cos(p1)
        s3, c3 = sin(p2), cos(p2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        u1 = t0 + rho * (ca * fy - sa * fx)
        u2 = t1 + (drho2 * radial + rho * fz)
        u3 = t2 + (drho3 * radial + a3 * c23 * fz)
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * v0 * v0 - 2.0 * hh * v2 * v1 - hh * v2 * v2
        cor3 = -0.5 * d11_3 * v0 * v0 + hh * v1 * v1
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = u2 - cor2 - (k_g2 * cb + g3)
        b3 = u3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        ac10 = (u1 - v0 * (d11_2 * v1 + d11_3 * v2)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        ac11, ac12 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        e1 = v0 * u1 + v1 * u2 + v2 * u3  # port power
        # stage 2
        w20 = v0 + h * (a21 * ac10)
        w21 = v1 + h * (a21 * ac11)
        w22 = v2 + h * (a21 * ac12)
        x0 = p0 + h * (a21 * v0)
        x1 = p1 + h * (a21 * v1)
        x2 = p2 + h * (a21 * v2)
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(x2), cos(x2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        u1 = t0 + rho * (ca * fy - sa * fx)
        u2 = t1 + (drho2 * radial + rho * fz)
        u3 = t2 + (drho3 * radial + a3 * c23 * fz)
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w20 * w20 - 2.0 * hh * w22 * w21 - hh * w22 * w22
        cor3 = -0.5 * d11_3 * w20 * w20 + hh * w21 * w21
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = u2 - cor2 - (k_g2 * cb + g3)
        b3 = u3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        ac20 = (u1 - w20 * (d11_2 * w21 + d11_3 * w22)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        ac21, ac22 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        # stage 3
        w30 = v0 + h * (a32 * ac20)
        w31 = v1 + h * (a32 * ac21)
        w32 = v2 + h * (a32 * ac22)
        x0 = p0 + h * (a32 * w20)
        x1 = p1 + h * (a32 * w21)
        x2 = p2 + h * (a32 * w22)
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(x2), cos(x2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        u1 = t0 + rho * (ca * fy - sa * fx)
        u2 = t1 + (drho2 * radial + rho * fz)
        u3 = t2 + (drho3 * radial + a3 * c23 * fz)
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w30 * w30 - 2.0 * hh * w32 * w31 - hh * w32 * w32
        cor3 = -0.5 * d11_3 * w30 * w30 + hh * w31 * w31
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = u2 - cor2 - (k_g2 * cb + g3)
        b3 = u3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        ac30 = (u1 - w30 * (d11_2 * w31 + d11_3 * w32)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        ac31, ac32 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        e3 = w30 * u1 + w31 * u2 + w32 * u3  # port power
        # stage 4
        w40 = v0 + h * (a41 * ac10 + a42 * ac20 + a43 * ac30)
        w41 = v1 + h * (a41 * ac11 + a42 * ac21 + a43 * ac31)
        w42 = v2 + h * (a41 * ac12 + a42 * ac22 + a43 * ac32)
        x0 = p0 + h * (a41 * v0 + a42 * w20 + a43 * w30)
        x1 = p1 + h * (a41 * v1 + a42 * w21 + a43 * w31)
        x2 = p2 + h * (a41 * v2 + a42 * w22 + a43 * w32)
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(x2), cos(x2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        u1 = t0 + rho * (ca * fy - sa * fx)
        u2 = t1 + (drho2 * radial + rho * fz)
        u3 = t2 + (drho3 * radial + a3 * c23 * fz)
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w40 * w40 - 2.0 * hh * w42 * w41 - hh * w42 * w42
        cor3 = -0.5 * d11_3 * w40 * w40 + hh * w41 * w41
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = u2 - cor2 - (k_g2 * cb + g3)
        b3 = u3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        ac40 = (u1 - w40 * (d11_2 * w41 + d11_3 * w42)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        ac41, ac42 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        e4 = w40 * u1 + w41 * u2 + w42 * u3  # port power
        # stage 5
        w50 = v0 + h * (a51 * ac10 + a52 * ac20 + a53 * ac30 + a54 * ac40)
        w51 = v1 + h * (a51 * ac11 + a52 * ac21 + a53 * ac31 + a54 * ac41)
        w52 = v2 + h * (a51 * ac12 + a52 * ac22 + a53 * ac32 + a54 * ac42)
        x0 = p0 + h * (a51 * v0 + a52 * w20 + a53 * w30 + a54 * w40)
        x1 = p1 + h * (a51 * v1 + a52 * w21 + a53 * w31 + a54 * w41)
        x2 = p2 + h * (a51 * v2 + a52 * w22 + a53 * w32 + a54 * w42)
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(x2), cos(x2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        u1 = t0 + rho * (ca * fy - sa * fx)
        u2 = t1 + (drho2 * radial + rho * fz)
        u3 = t2 + (drho3 * radial + a3 * c23 * fz)
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w50 * w50 - 2.0 * hh * w52 * w51 - hh * w52 * w52
        cor3 = -0.5 * d11_3 * w50 * w50 + hh * w51 * w51
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = u2 - cor2 - (k_g2 * cb + g3)
        b3 = u3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        ac50 = (u1 - w50 * (d11_2 * w51 + d11_3 * w52)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        ac51, ac52 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        e5 = w50 * u1 + w51 * u2 + w52 * u3  # port power
        # stage 6
        w60 = v0 + h * (a62 * ac20 + a63 * ac30 + a64 * ac40 + a65 * ac50)
        w61 = v1 + h * (a62 * ac21 + a63 * ac31 + a64 * ac41 + a65 * ac51)
        w62 = v2 + h * (a62 * ac22 + a63 * ac32 + a64 * ac42 + a65 * ac52)
        x0 = p0 + h * (a62 * w20 + a63 * w30 + a64 * w40 + a65 * w50)
        x1 = p1 + h * (a62 * w21 + a63 * w31 + a64 * w41 + a65 * w51)
        x2 = p2 + h * (a62 * w22 + a63 * w32 + a64 * w42 + a65 * w52)
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(x2), cos(x2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        u1 = t0 + rho * (ca * fy - sa * fx)
        u2 = t1 + (drho2 * radial + rho * fz)
        u3 = t2 + (drho3 * radial + a3 * c23 * fz)
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w60 * w60 - 2.0 * hh * w62 * w61 - hh * w62 * w62
        cor3 = -0.5 * d11_3 * w60 * w60 + hh * w61 * w61
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = u2 - cor2 - (k_g2 * cb + g3)
        b3 = u3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        ac60 = (u1 - w60 * (d11_2 * w61 + d11_3 * w62)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        ac61, ac62 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        e6 = w60 * u1 + w61 * u2 + w62 * u3  # port power
        # stage 7
        w70 = v0 + h * (a71 * ac10 + a72 * ac20 + a73 * ac30 + a74 * ac40 + a76 * ac60)
        w71 = v1 + h * (a71 * ac11 + a72 * ac21 + a73 * ac31 + a74 * ac41 + a76 * ac61)
        w72 = v2 + h * (a71 * ac12 + a72 * ac22 + a73 * ac32 + a74 * ac42 + a76 * ac62)
        x0 = p0 + h * (a71 * v0 + a72 * w20 + a73 * w30 + a74 * w40 + a76 * w60)
        x1 = p1 + h * (a71 * v1 + a72 * w21 + a73 * w31 + a74 * w41 + a76 * w61)
        x2 = p2 + h * (a71 * v2 + a72 * w22 + a73 * w32 + a74 * w42 + a76 * w62)
        sa, ca, sb, cb = sin(x0), cos(x0), sin(x1), cos(x1)
        s3, c3 = sin(x2), cos(x2)
        s23, c23 = sb * c3 + cb * s3, cb * c3 - sb * s3
        rho = a2 * cb + a3 * c23
        drho2 = -(a2 * sb + a3 * s23)
        drho3 = na3 * s23
        radial = ca * fx + sa * fy
        u1 = t0 + rho * (ca * fy - sa * fx)
        u2 = t1 + (drho2 * radial + rho * fz)
        u3 = t2 + (drho3 * radial + a3 * c23 * fz)
        d11_2 = k_d11 * cb * sb + two_m3 * rho * drho2
        d11_3 = two_m3 * rho * drho3
        hh = k_h * s3
        cor2 = -0.5 * d11_2 * w70 * w70 - 2.0 * hh * w72 * w71 - hh * w72 * w72
        cor3 = -0.5 * d11_3 * w70 * w70 + hh * w71 * w71
        g3 = k_g3 * c23
        m22 = k_m11 + m3 * (k_m22 + k_m22c * c3)
        m23 = m3 * (k_m23 + k_m23c * c3)
        b2 = u2 - cor2 - (k_g2 * cb + g3)
        b3 = u3 - cor3 - g3
        det = m22 * m33 - m23 * m23
        ac70 = (u1 - w70 * (d11_2 * w71 + d11_3 * w72)) / (I1 + k_m11 * cb * cb + m3 * rho * rho)
        ac71, ac72 = (m33 * b2 - m23 * b3) / det, (m22 * b3 - m23 * b2) / det
        e7 = w70 * u1 + w71 * u2 + w72 * u3  # port power
        p0 = p0 + h * (wt1 * v0 + wt3 * w30 + wt4 * w40 + wt5 * w50 + wt6 * w60 + wt7 * w70)
        p1 = p1 + h * (wt1 * v1 + wt3 * w31 + wt4 * w41 + wt5 * w51 + wt6 * w61 + wt7 * w71)
        p2 = p2 + h * (wt1 * v2 + wt3 * w32 + wt4 * w42 + wt5 * w52 + wt6 * w62 + wt7 * w72)
        v0 = v0 + h * (wt1 * ac10 + wt3 * ac30 + wt4 * ac40 + wt5 * ac50 + wt6 * ac60 + wt7 * ac70)
        v1 = v1 + h * (wt1 * ac11 + wt3 * ac31 + wt4 * ac41 + wt5 * ac51 + wt6 * ac61 + wt7 * ac71)
        v2 = v2 + h * (wt1 * ac12 + wt3 * ac32 + wt4 * ac42 + wt5 * ac52 + wt6 * ac62 + wt7 * ac72)
        work += h * (wt1 * e1 + wt3 * e3 + wt4 * e4 + wt5 * e5 + wt6 * e6 + wt7 * e7)
    return [p0, p1, p2], [v0, v1, v2], work


#: (integrator, joints, task dimensions) -> the written-out sub-steps
_SUBSTEPS = {("rk4", 2, 2): _substeps_2, ("rk4", 3, 3): _substeps_3,
             ("rk6", 2, 2): _rk6_2, ("rk6", 3, 3): _rk6_3}
#: integrator -> the generic sub-steps (any arm)
_GENERIC = {"rk4": _substeps_any, "rk6": _rk6_any}
