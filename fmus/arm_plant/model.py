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


def _pad(values: Sequence[float]) -> list[float]:
    out = list(map(float, values))
    if len(out) < SIZE:
        out += [0.0] * (SIZE - len(out))
    return out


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
        #: the torque that acted over the last macro step
        self.tau_applied = [0.0] * n
        self.work_in = 0.0  # integral of dq.tau + dx.F: energy put in through the ports

    # -- the shell's model protocol -------------------------------------------
    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, list[float]]:
        arm = self.arm
        x = arm.fk_t(self.q)
        J = arm.jacobian_t(self.q)
        dq, joints = self.dq, range(arm.n)
        dx = [sum([J[i][j] * dq[j] for j in joints]) for i in range(arm.dim)]  # list sums: the same bits
        force = inputs.get("F", [0.0] * SIZE)
        return {
            "q": _pad(self.q),
            "dq": _pad(self.dq),
            "x": _pad(x),
            "dx": _pad(dx),
            "F_meas": _pad(force[: arm.dim]),
            "tau_applied": _pad(self.tau_applied),
            "energy": arm.energy(self.q, self.dq),
            "work_in": self.work_in,
        }

    def saturate(self, tau: Sequence[float]) -> list[float]:
        """The torque the actuators apply for the commanded ``tau`` (clipped to +-tau_max)."""
        return [min(max(float(t), -m), m) if m > 0.0 else float(t)
                for t, m in zip(tau, self.tau_max, strict=True)]

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        arm = self.arm
        n = arm.n
        tau = [float(v) for v in inputs.get("tau_q", [0.0] * SIZE)[:n]]
        if not all(math.isfinite(v) for v in tau):
            raise ArmPlantError(f"non-finite input at t = {t:g}: tau_q = {tau}")
        tau = self.saturate(tau)
        self.tau_applied = tau
        force = [float(v) for v in inputs.get("F", [0.0] * SIZE)[: arm.dim]]
        if not all(math.isfinite(v) for v in tau + force):
            raise ArmPlantError(f"non-finite input at t = {t:g}: tau_q = {tau}, F = {force}")
        substeps = max(1, math.ceil(dt / self.max_substep - 1e-9))
        h = dt / substeps
        q, dq = self.q, self.dq
        substep_fn = _SUBSTEPS.get((n, arm.dim), _substeps_any)
        try:
            q, dq, work = substep_fn(arm, q, dq, tau, force, h, substeps)
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            raise ArmPlantError(f"arm state non-finite in the step from t = {t:g}: {exc}") from None
        if not all(math.isfinite(v) for v in q + dq):
            raise ArmPlantError(f"arm state non-finite after t = {t + dt:g} (tau_q = {tau}, F = {force})")
        self.q, self.dq = q, dq
        self.work_in += work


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
    """:func:`_substeps_any` for 2 joints in the plane, written out (the same bits)."""
    accel = arm.acceleration_t
    jacobian = arm.jacobian_t
    t0, t1 = tau
    f0, f1 = force
    half = 0.5 * h
    sixth = h / 6.0
    p0, p1 = q
    v0, v1 = dq
    (j00, j01), (j10, j11) = jacobian((p0, p1))
    power = (0.0 + v0 * t0 + v1 * t1) + (0.0 + (0.0 + j00 * v0 + j01 * v1) * f0
                                         + (0.0 + j10 * v0 + j11 * v1) * f1)
    work = 0.0
    for _ in range(substeps):
        a10, a11 = accel((p0, p1), (v0, v1), tau, force)
        w20, w21 = v0 + half * a10, v1 + half * a11
        a20, a21 = accel((p0 + half * v0, p1 + half * v1), (w20, w21), tau, force)
        w30, w31 = v0 + half * a20, v1 + half * a21
        a30, a31 = accel((p0 + half * w20, p1 + half * w21), (w30, w31), tau, force)
        w40, w41 = v0 + h * a30, v1 + h * a31
        a40, a41 = accel((p0 + h * w30, p1 + h * w31), (w40, w41), tau, force)
        p0 = p0 + sixth * (v0 + 2.0 * w20 + 2.0 * w30 + w40)
        p1 = p1 + sixth * (v1 + 2.0 * w21 + 2.0 * w31 + w41)
        v0 = v0 + sixth * (a10 + 2.0 * a20 + 2.0 * a30 + a40)
        v1 = v1 + sixth * (a11 + 2.0 * a21 + 2.0 * a31 + a41)
        (j00, j01), (j10, j11) = jacobian((p0, p1))
        power_end = (0.0 + v0 * t0 + v1 * t1) + (0.0 + (0.0 + j00 * v0 + j01 * v1) * f0
                                                 + (0.0 + j10 * v0 + j11 * v1) * f1)
        work += half * (power + power_end)  # trapezoid: a monitor, O(h^2)
        power = power_end
    return [p0, p1], [v0, v1], work


def _power_3(jacobian: Any, q: tuple[float, float, float], v0: float, v1: float, v2: float,
             tau: Sequence[float], force: Sequence[float]) -> float:
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = jacobian(q)
    return (0.0 + v0 * tau[0] + v1 * tau[1] + v2 * tau[2]) + (
        0.0 + (0.0 + j00 * v0 + j01 * v1 + j02 * v2) * force[0]
        + (0.0 + j10 * v0 + j11 * v1 + j12 * v2) * force[1]
        + (0.0 + j20 * v0 + j21 * v1 + j22 * v2) * force[2])


def _substeps_3(
    arm: Any, q: list[float], dq: list[float], tau: list[float], force: list[float], h: float,
    substeps: int,
) -> tuple[list[float], list[float], float]:
    """:func:`_substeps_any` for 3 joints in space, written out (the same bits)."""
    accel = arm.acceleration_t
    jacobian = arm.jacobian_t
    half = 0.5 * h
    sixth = h / 6.0
    p0, p1, p2 = q
    v0, v1, v2 = dq
    power = _power_3(jacobian, (p0, p1, p2), v0, v1, v2, tau, force)
    work = 0.0
    for _ in range(substeps):
        a10, a11, a12 = accel((p0, p1, p2), (v0, v1, v2), tau, force)
        w20, w21, w22 = v0 + half * a10, v1 + half * a11, v2 + half * a12
        a20, a21, a22 = accel((p0 + half * v0, p1 + half * v1, p2 + half * v2), (w20, w21, w22), tau, force)
        w30, w31, w32 = v0 + half * a20, v1 + half * a21, v2 + half * a22
        a30, a31, a32 = accel((p0 + half * w20, p1 + half * w21, p2 + half * w22), (w30, w31, w32), tau,
                              force)
        w40, w41, w42 = v0 + h * a30, v1 + h * a31, v2 + h * a32
        a40, a41, a42 = accel((p0 + h * w30, p1 + h * w31, p2 + h * w32), (w40, w41, w42), tau, force)
        p0 = p0 + sixth * (v0 + 2.0 * w20 + 2.0 * w30 + w40)
        p1 = p1 + sixth * (v1 + 2.0 * w21 + 2.0 * w31 + w41)
        p2 = p2 + sixth * (v2 + 2.0 * w22 + 2.0 * w32 + w42)
        v0 = v0 + sixth * (a10 + 2.0 * a20 + 2.0 * a30 + a40)
        v1 = v1 + sixth * (a11 + 2.0 * a21 + 2.0 * a31 + a41)
        v2 = v2 + sixth * (a12 + 2.0 * a22 + 2.0 * a32 + a42)
        power_end = _power_3(jacobian, (p0, p1, p2), v0, v1, v2, tau, force)
        work += half * (power + power_end)  # trapezoid: a monitor, O(h^2)
        power = power_end
    return [p0, p1, p2], [v0, v1, v2], work


#: (joints, task dimensions) -> the written-out sub-steps
_SUBSTEPS = {(2, 2): _substeps_2, (3, 3): _substeps_3}
