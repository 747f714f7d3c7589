"""Arm plant: M(q) ddq + C(q, dq) dq + G(q) = tau_q + J(q)^T F (spec rehab.md eq. 2.3).

Inputs held constant over a macro step (zero-order hold): joint torques
``tau_q`` and the user's force ``F`` at the tip (inertial frame).  The state
``(q, dq)`` is integrated with classical RK4 on sub-steps no longer than
``max_substep`` (the controller's torques spike at the planned contour's sharp
turns, so the joint velocities change fast there).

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


class ArmPlant:
    """The plain model behind the ``arm_plant`` FMU."""

    def __init__(
        self,
        arm: PlanarArm2 | ElbowArm3,
        q0: Sequence[float],
        dq0: Sequence[float],
        max_substep: float = 2.5e-4,
        tau_max: Sequence[float] = (),
    ) -> None:
        if not max_substep > 0:
            raise ValueError(f"max_substep must be > 0, got {max_substep}")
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
        x, J = arm.kinematics_t(q)
        n, dim = arm.n, arm.dim
        if n == 2 and dim == 2:
            (j00, j01), (j10, j11) = J
            v0, v1 = dq
            # sum([J[i][j] * dq[j] for j in joints]): 0.0 + ... in this order, the same bits
            dx = [0.0 + j00 * v0 + j01 * v1, 0.0 + j10 * v0 + j11 * v1]
        else:
            joints = range(n)
            dx = [sum([J[i][j] * dq[j] for j in joints]) for i in range(dim)]  # list sums: the same bits
        force = inputs.get("F", _ZEROS)
        tail = _ZEROS[dim:]
        return {
            "q": [*q, *_ZEROS[n:]],
            "dq": [*dq, *_ZEROS[n:]],
            "x": [*x, *tail],
            "dx": [*dx, *tail],
            "F_meas": [*map(float, force[:dim]), *tail],
            "tau_applied": [*self.tau_applied, *_ZEROS[n:]],
            "energy": arm.energy(q, dq),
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
        substep_fn = _SUBSTEPS.get((n, arm.dim), _substeps_any)
        try:
            q, dq, work = substep_fn(arm, q, dq, tau, force, h, substeps)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise ArmPlantError(f"arm state non-finite in the step from t = {t:g}: {exc}") from None
        if not (_all_finite(q) and _all_finite(dq)):
            raise ArmPlantError(f"arm state non-finite after t = {t + dt:g} (tau_q = {tau}, F = {force})")
        self.q, self.dq = q, dq
        self.work_in += work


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


#: (joints, task dimensions) -> the written-out sub-steps
_SUBSTEPS = {(2, 2): _substeps_2, (3, 3): _substeps_3}
