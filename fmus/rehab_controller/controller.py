"""Tier 3: the robust controller (spec section 5, thesis eqs. 2.23-2.36).

    e_1 = x_d - x,   e_2 = de_1 + lambda e_1     (x = f(q), dx = J(q) dq: measured; thesis lambda = 1)
    tau_bar = -F_meas + tau_a
    tau_a(t) = (k_s+1) (e_2(t) - e_2(t0))
               + int_t0^t [ (k_s+1) e_2 + (beta1+beta2) sgn(e_2) ] dt
    tau_q = J(q)^T tau_bar

``lambda`` (1/s) sets how fast e_1 follows e_2 (the thesis's 1 s time constant is
lambda = 1; the safe systems use a larger one, see docs/rehab_safe.md).

``sgn`` is replaced by ``tanh(e_2/eps)`` (``eps`` a parameter, 1e-4 m/s by
default; ``eps = 0`` gives the discontinuous ``sign`` with ``sign(0) = 0``).

The controller is sampled at the macro step: the proportional part uses the
current measurement (direct feedthrough from ``q``, ``dq``, ``F_meas``), the
integral is advanced by the rectangle rule with the sample taken at the start
of each step.  ``e_2(t0)`` is latched at the first step, so ``tau_a(t0) = 0``.

Work observer (2.26): ``W(t) = int F_bar^T dx dt`` with ``dx`` the measured
end-effector velocity.  The force is held over each macro step, so the
integral over a step is exactly ``F_bar(t_k) . (x(t_k+1) - x(t_k))`` with ``x``
from the measured joint angles; that is how it is accumulated (no quadrature
error from the velocity samples).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from operator import mul
from typing import Any


def smooth_sign(value: float, eps: float) -> float:
    """tanh(value/eps); the exact sign (sign(0) = 0) when eps <= 0."""
    if eps <= 0.0:
        return (value > 0.0) - (value < 0.0)
    return math.tanh(value / eps)


def tracking_errors(
    x_d: Sequence[float], dx_d: Sequence[float], x: Sequence[float], dx: Sequence[float],
    lam: float = 1.0,
) -> tuple[list[float], list[float]]:
    """e_1 = x_d - x and e_2 = de_1 + lambda e_1 (eqs. 2.23, 2.24 with lambda = 1)."""
    e1 = [a - b for a, b in zip(x_d, x, strict=False)]
    if lam == 1.0:
        e2 = [(a - b) + e for a, b, e in zip(dx_d, dx, e1, strict=False)]
    else:
        e2 = [(a - b) + lam * e for a, b, e in zip(dx_d, dx, e1, strict=False)]
    return e1, e2


def transpose_times(jac: Any, vec: Sequence[float]) -> list[float]:
    """J^T vec for a dim x n Jacobian given as nested sequences or a numpy array."""
    if type(jac) is tuple and len(jac) == 2 and len(jac[0]) == 2:  # an arm's tuple Jacobian (floats)
        (a, b), (c, d) = jac
        v0, v1 = vec
        return [0.0 + a * v0 + c * v1, 0.0 + b * v0 + d * v1]  # the sums below, the same bits
    rows = range(len(jac))
    cols = len(jac[0])
    # sums of lists, not of generators: the same additions in the same order, faster
    return [sum([float(jac[i][j]) * vec[i] for i in rows]) for j in range(cols)]


def times(jac: Any, vec: Sequence[float]) -> list[float]:
    """J vec."""
    return [sum(map(mul, map(float, row), vec)) for row in jac]


class RobustController:
    """The continuous robust control law (2.36), sampled at the macro step."""

    def __init__(self, dim: int, k_s: float, beta: float, eps: float = 1e-4) -> None:
        if k_s < 0.0 or beta < 0.0:
            raise ValueError(f"control gains must be >= 0 (k_s={k_s}, beta1+beta2={beta})")
        self.dim = dim
        self.gain = float(k_s) + 1.0
        self.beta = float(beta)
        self.eps = float(eps)
        self.integral = [0.0] * dim
        self.e2_start: list[float] | None = None

    def integrand(self, e2: Sequence[float]) -> list[float]:
        """(k_s+1) e_2 + (beta1+beta2) sgn(e_2)."""
        return [self.gain * e + self.beta * smooth_sign(e, self.eps) for e in e2]

    def auxiliary(self, e2: Sequence[float]) -> list[float]:
        """tau_a at the current sample (e_2(t0) is the current e_2 until latched)."""
        start = self.e2_start if self.e2_start is not None else e2
        return [self.gain * (e - e0) + i for e, e0, i in zip(e2, start, self.integral, strict=False)]

    def task_torque(self, e2: Sequence[float], force: Sequence[float]) -> list[float]:
        """tau_bar = -F_meas + tau_a (eq. 2.27)."""
        start = self.e2_start if self.e2_start is not None else e2
        gain = self.gain
        return [gain * (e - e0) + i - f
                for e, e0, i, f in zip(e2, start, self.integral, force, strict=False)]

    def advance(self, dt: float, e2: Sequence[float]) -> None:
        """Latch e_2(t0) on the first call; integrate over one macro step (rectangle rule)."""
        if self.e2_start is None:
            self.e2_start = list(e2)
        for i, g in enumerate(self.integrand(e2)):
            self.integral[i] += dt * g


class WorkObserver:
    """W(t) = int F_bar^T dx dt from the measured end-effector positions (force held per step)."""

    def __init__(self) -> None:
        self.work = 0.0
        self.force: list[float] | None = None
        self.x: list[float] | None = None

    def value(self, x: Sequence[float]) -> float:
        """W at the sample whose measured position is ``x``."""
        if self.force is None or self.x is None:
            return self.work
        return self.work + sum(f * (a - b) for f, a, b in zip(self.force, x, self.x, strict=False))

    def advance(self, x: Sequence[float], force: Sequence[float]) -> None:
        """Commit W up to this sample; hold ``force`` from here to the next sample."""
        self.work = self.value(x)
        self.force = list(force)
        self.x = list(x)
