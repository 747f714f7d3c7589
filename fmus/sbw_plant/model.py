"""Steer-by-wire plant: feedback (steering wheel) and drive (road wheel) assemblies.

Spec section 2 (thesis eqs. (4.1), (4.2), (5.1), table 5.1)::

    I1*ddtheta_1 + B1*dtheta_1 + K1*theta_1 + Tsc1*sgn(dtheta_1) = alpha1*tau_sw   + T_1
    I2*ddtheta_2 + B2*dtheta_2 + K2*theta_2 + Tsc2*sgn(dtheta_2) = alpha2*tau_road + T_2

The two assemblies are coupled only through the controller, so each is one
:class:`CoulombAxis` (a second-order axis with viscous, spring and Coulomb
friction).  The Coulomb term is either smoothed, ``Tsc*tanh(v/v_eps)``
(``friction="tanh"``, the default, v_eps = 1e-3 rad/s), or the set-valued
sign with true stiction (``friction="sign"``: at rest the friction holds any
drive up to ``Tsc``).

Numerics: near zero velocity the smoothed friction acts as a damper of
``Tsc/v_eps`` (100 N.m.s/rad on I1 = 1.16e-2 kg.m2: a time constant of
0.12 ms), so the axis is stiff there.  Each sub-step is one TR-BDF2 step
(gamma = 2 - sqrt 2: L-stable, second order).  By default (``tol_theta > 0``,
tanh friction, tau_road an input) the sub-step length is error-controlled per
axis (Hosea & Shampine's embedded estimate, the proposed length carried across
macro steps), and a macro step over which the tanh is saturated (|omega| >= 20
v_eps throughout: the friction is a constant to the last bit) is the exact
solution of the then linear axis.  ``tol_theta = 0`` (and the sign friction, and
tau_road from the drive angle) keeps the fixed grid of ``ceil(dt/max_substep)``
equal sub-steps.  Both implicit stages have the form
``y = c + d*h*f(y)`` with the same ``d``; eliminating the angle leaves one
scalar, strictly monotone equation in the velocity, solved exactly for the
sign friction and by safeguarded Newton (bracketed, so it always converges)
for tanh.  The inputs are held constant over the macro step (zero-order hold,
as a sampled controller applies them).

Run-time deps: stdlib only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any

from ..shell import UnitStepError

_GAMMA = 2.0 - math.sqrt(2.0)
#: both TR-BDF2 stages solve y = c + D*h*f(y) with this D (gamma/2 == (1-gamma)/(2-gamma))
_D = _GAMMA / 2.0
_BDF_NEW = 1.0 / (_GAMMA * (2.0 - _GAMMA))
_BDF_OLD = (1.0 - _GAMMA) ** 2 / (_GAMMA * (2.0 - _GAMMA))

FRICTION_MODELS = ("tanh", "sign")
TAU_ROAD_SOURCES = ("input", "drive_angle")


@dataclass
class PlantParameters:
    """Parameters of the plant (table 5.1 defaults; SI units)."""

    I1: float = 1.16e-2  # kg.m2
    B1: float = 0.19  # N.m.s/rad
    K1: float = 0.0  # N.m/rad
    Tsc1: float = 0.1  # N.m
    alpha1: float = 0.1  # 1
    I2: float = 0.235  # kg.m2
    B2: float = 0.6  # N.m.s/rad
    K2: float = 1.0  # N.m/rad
    Tsc2: float = 0.5  # N.m
    alpha2: float = 1.0  # 1
    friction: str = "tanh"  # "tanh" | "sign"
    v_eps: float = 1e-3  # rad/s, tanh smoothing velocity
    max_substep: float = 1e-4  # s, sub-step of the fixed grid (tol_theta = 0)
    # error-controlled sub-steps (tol_theta > 0): local error per sub-step at most tol_theta [rad]
    # on the angles and tol_omega + rtol_omega*|omega| [rad/s] on the velocities; 0 -> fixed grid
    tol_theta: float = 3e-13  # rad
    tol_omega: float = 1e-8  # rad/s
    rtol_omega: float = 1e-6  # 1
    theta_1_0: float = 0.0
    dtheta_1_0: float = 0.0
    theta_2_0: float = 0.0
    dtheta_2_0: float = 0.0
    # tau_road from the plant's own drive angle instead of the input (spec section 1)
    tau_road_source: str = "input"  # "input" | "drive_angle"
    drive_to_road_wheel: float = 8.0e-3 / 0.11816  # road-wheel rad per drive rad (Rp/NL)
    Mz0: float = 7e-5
    Mz1: float = 62.467
    Mz2: float = 0.027
    Mz3: float = 0.3655
    mz_angle_unit: str = "deg"
    mz_sign: float = -1.0
    # the motors (tables 5.2, 5.3): torque limits (inf: off) and first-order current-loop lags (0: ideal)
    T_1_max: float = 5.0  # N.m, NSK Megatorque feedback motor
    T_2_max: float = 70.0  # N.m, EPS drive motor
    T_1_lag: float = 0.0  # s, time constant of the feedback motor's torque response
    T_2_lag: float = 0.0  # s

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> PlantParameters:
        known = {f.name for f in fields(cls)}
        params = cls(**{k: v for k, v in values.items() if k in known})
        params.validate()
        return params

    def validate(self) -> None:
        for name in ("I1", "I2", "v_eps", "max_substep"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"sbw_plant: {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("B1", "B2", "K1", "K2", "Tsc1", "Tsc2", "tol_theta", "tol_omega", "rtol_omega"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"sbw_plant: {name} must be >= 0, got {getattr(self, name)!r}")
        if self.friction not in FRICTION_MODELS:
            raise ValueError(f"sbw_plant: friction must be one of {FRICTION_MODELS}, got {self.friction!r}")
        if self.tau_road_source not in TAU_ROAD_SOURCES:
            raise ValueError(
                f"sbw_plant: tau_road_source must be one of {TAU_ROAD_SOURCES}, got {self.tau_road_source!r}"
            )
        for name in ("T_1_max", "T_2_max"):
            value = float(getattr(self, name))
            if not value > 0.0:  # also rejects NaN; inf turns the limit off
                raise ValueError(f"sbw_plant: {name} must be > 0 (inf: no limit), got {value!r}")
        for name in ("T_1_lag", "T_2_lag"):
            value = float(getattr(self, name))
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(f"sbw_plant: {name} must be >= 0 and finite, got {getattr(self, name)!r}")
        if self.mz_angle_unit not in ("deg", "rad"):
            raise ValueError(f"sbw_plant: mz_angle_unit must be 'deg' or 'rad', got {self.mz_angle_unit!r}")
        if self.tol_theta > 0.0 and not self.tol_omega + self.rtol_omega > 0.0:
            raise ValueError("sbw_plant: tol_theta > 0 (error-controlled sub-steps) needs tol_omega > 0 "
                             f"or rtol_omega > 0, got {self.tol_omega!r}, {self.rtol_omega!r}")

    @property
    def controlled(self) -> bool:
        """Error-controlled sub-steps (tanh friction, tau_road an input, tol_theta > 0)."""
        return self.tol_theta > 0.0 and self.friction == "tanh" and self.tau_road_source == "input"


#: Hosea & Shampine (1996) embedded estimate of TR-BDF2 (MATLAB ode23tb): the local error is
#: ``h*(E0*f0 + E1*f_gamma + E2*f1)`` (their third-order companion minus the TR-BDF2 result),
#: filtered by ``(I - D*h*J)^-1`` so that it stays bounded on stiff components.
_W = math.sqrt(2.0) / 4.0
_E0 = (1.0 - 4.0 * _W) / 3.0
_E1 = 1.0 / 3.0
_E2 = -2.0 * _D / 3.0
#: tanh(x) == 1.0 in double precision for x >= 19.1: beyond this many v_eps the friction is constant
_SATURATED = 20.0


def _expm_affine(a11: float, a12: float, a21: float, a22: float, h: float) -> tuple[float, ...]:
    """Exact step of ``x' = A x + (0, f)``: ``x(h) = Phi x(0) + g*f`` -> (phi11, phi12, phi21, phi22, g1, g2).

    The exponential of the 3x3 augmented matrix ``[[A, e2], [0, 0]]*h`` by its Taylor series
    after scaling (the norm taken below 1/2, then squared back): exact to rounding.
    """
    m = [[a11 * h, a12 * h, 0.0], [a21 * h, a22 * h, h], [0.0, 0.0, 0.0]]
    norm = max(sum(abs(v) for v in row) for row in m)
    squarings = 0
    while norm > 0.5:
        norm *= 0.5
        squarings += 1
    scale = 0.5 ** squarings
    m = [[v * scale for v in row] for row in m]

    def mul(x: list[list[float]], y: list[list[float]]) -> list[list[float]]:
        return [[sum(x[i][k] * y[k][j] for k in range(3)) for j in range(3)] for i in range(3)]

    result = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    term = [row[:] for row in result]
    for k in range(1, 30):
        term = [[v / k for v in row] for row in mul(term, m)]
        result = [[result[i][j] + term[i][j] for j in range(3)] for i in range(3)]
        if max(abs(v) for row in term for v in row) < 1e-18:
            break
    for _ in range(squarings):
        result = mul(result, result)
    return result[0][0], result[0][1], result[1][0], result[1][1], result[0][2], result[1][2]


def _tanh_velocity(rhs: float, a_lin: float, b: float, b_v: float, v_eps: float) -> float:
    """The stage velocity with tanh friction: the root w of a_lin*w + b*tanh(w/v_eps) = rhs
    (``b_v`` = b / v_eps).  Solved for |w| from |rhs| (the root has the sign of rhs): g is increasing
    and concave on w >= 0, so Newton started below the root climbs to it monotonically; both starts
    are lower bounds (tanh(x) <= x, tanh(x) <= 1)."""
    tanh = math.tanh
    target = abs(rhs)
    w = max(target / (a_lin + b_v), (target - b) / a_lin)
    for _ in range(50):
        th = tanh(w / v_eps)
        g = a_lin * w + b * th - target
        if g >= 0.0:
            break
        step = -g / (a_lin + b * (1.0 - th * th) / v_eps)
        w += step
        if step <= 1e-13 * (w + v_eps):
            break
    return math.copysign(w, rhs)


class CoulombAxis:
    """``I*dd(theta) + B*d(theta) + K*theta + Tsc*sgn(d theta) = u``, TR-BDF2 sub-steps.

    :meth:`advance` is one TR-BDF2 step (the fixed grid); :meth:`advance_controlled` covers a
    whole macro step with error-controlled TR-BDF2 steps, or with the exact solution of the
    linear axis where the tanh friction is saturated over the whole step.
    """

    __slots__ = ("I", "B", "K", "Tsc", "v_eps", "sign_friction", "theta", "omega", "_stage",
                 "tol_theta", "tol_omega", "rtol_omega", "h_next", "_exact", "tr_bdf2_steps",
                 "exact_steps", "rejected_steps")

    def __init__(self, I: float, B: float, K: float, Tsc: float, v_eps: float, sign_friction: bool,
                 theta: float = 0.0, omega: float = 0.0, tol_theta: float = 0.0, tol_omega: float = 0.0,
                 rtol_omega: float = 0.0) -> None:
        self.I, self.B, self.K, self.Tsc = I, B, K, Tsc
        self.v_eps = v_eps
        self.sign_friction = sign_friction
        self.theta = theta
        self.omega = omega
        self._stage: dict[float, tuple[float, float, float]] = {}  # h -> (dh, a_lin, b)
        self.tol_theta, self.tol_omega, self.rtol_omega = tol_theta, tol_omega, rtol_omega
        self.h_next = 0.0  # controlled mode: the sub-step the controller proposes next (0: none yet)
        self._exact: dict[float, tuple[float, ...]] = {}  # dt -> exact linear step coefficients
        self.tr_bdf2_steps = 0  # counters (both modes): TR-BDF2 steps, exact linear steps, rejections
        self.exact_steps = 0
        self.rejected_steps = 0

    def friction(self, omega: float, drive: float) -> float:
        """Coulomb friction torque at velocity ``omega`` (``drive``: the rest of the torque)."""
        if self.Tsc == 0.0:
            return 0.0
        if not self.sign_friction:
            return self.Tsc * math.tanh(omega / self.v_eps)
        if omega > 0.0:
            return self.Tsc
        if omega < 0.0:
            return -self.Tsc
        return max(-self.Tsc, min(self.Tsc, drive))  # stiction holds up to Tsc

    def acceleration(self, theta: float, omega: float, u: float) -> float:
        drive = u - self.B * omega - self.K * theta
        return (drive - self.friction(omega, drive)) / self.I

    def _solve_stage(self, c_theta: float, c_omega: float, dh: float, u: float) -> float:
        """Velocity of ``y = c + dh*f(y)``: A*w + b*s(w) = rhs, with theta = c_theta + dh*w."""
        I = self.I
        a_lin = 1.0 + dh * self.B / I + dh * dh * self.K / I
        rhs = c_omega + dh * (u - self.K * c_theta) / I
        b = dh * self.Tsc / I
        if b == 0.0:
            return rhs / a_lin
        if self.sign_friction:
            if abs(rhs) <= b:
                return 0.0
            return (rhs - math.copysign(b, rhs)) / a_lin
        return _tanh_velocity(rhs, a_lin, b, b / self.v_eps, self.v_eps)

    def advance(self, h: float, u: float) -> None:
        """One TR-BDF2 step of length ``h`` with the torque ``u`` held (:meth:`advance_repeated`, once)."""
        self.advance_repeated(h, u, 1)

    def advance_repeated(self, h: float, u: float, n: int) -> None:
        """``n`` TR-BDF2 steps of length ``h`` with the torque ``u`` held.

        The same arithmetic as :meth:`acceleration` and two :meth:`_solve_stage` calls per step,
        operation for operation (so the results are the same to the last bit), written out with the
        stage coefficients that depend on ``h`` only computed once and the ``n`` steps in one loop
        over local variables: this is the hot loop of the fixed grid (two axes x 10 sub-steps per
        1 ms step; the replays of ``cosim identify`` run it millions of times).
        """
        I, B, K, Tsc = self.I, self.B, self.K, self.Tsc
        stage = self._stage.get(h)
        if stage is None:
            if len(self._stage) > 32:
                self._stage.clear()
            dh = _D * h
            stage = self._stage[h] = (dh, 1.0 + dh * B / I + dh * dh * K / I, dh * Tsc / I)
        dh, a_lin, b = stage
        sign_friction = self.sign_friction
        v_eps = self.v_eps
        b_v = b / v_eps
        tanh, copysign = math.tanh, math.copysign
        gh = _GAMMA * h
        theta0, omega0 = self.theta, self.omega
        for _ in range(n):
            # acceleration(theta0, omega0, u)
            drive = u - B * omega0 - K * theta0
            if Tsc == 0.0:
                friction = 0.0
            elif not sign_friction:
                friction = Tsc * tanh(omega0 / v_eps)
            elif omega0 > 0.0:
                friction = Tsc
            elif omega0 < 0.0:
                friction = -Tsc
            else:
                friction = max(-Tsc, min(Tsc, drive))
            acc0 = (drive - friction) / I
            # stage 1: trapezoidal rule over gamma*h (the stage's velocity: _solve_stage)
            c_theta = theta0 + 0.5 * gh * omega0
            c_omega = omega0 + 0.5 * gh * acc0
            rhs = c_omega + dh * (u - K * c_theta) / I
            if b == 0.0:
                w = rhs / a_lin
            elif sign_friction:
                w = 0.0 if abs(rhs) <= b else (rhs - copysign(b, rhs)) / a_lin
            else:
                w = _tanh_velocity(rhs, a_lin, b, b_v, v_eps)
            omega_g = w
            theta_g = c_theta + dh * omega_g
            # stage 2: BDF2 through t0, t0 + gamma*h, t0 + h (the same solve)
            c_theta = _BDF_NEW * theta_g - _BDF_OLD * theta0
            c_omega = _BDF_NEW * omega_g - _BDF_OLD * omega0
            rhs = c_omega + dh * (u - K * c_theta) / I
            if b == 0.0:
                w = rhs / a_lin
            elif sign_friction:
                w = 0.0 if abs(rhs) <= b else (rhs - copysign(b, rhs)) / a_lin
            else:
                w = _tanh_velocity(rhs, a_lin, b, b_v, v_eps)
            omega0 = w
            theta0 = c_theta + dh * w
        self.theta, self.omega = theta0, omega0

    def advance_controlled(self, dt: float, u: float) -> None:
        """Advance a macro step ``dt`` with the torque ``u`` held, to the tolerances of the axis.

        Saturated friction (|omega| >= 20 v_eps, the same sign, over the whole step: checked at
        both ends with a bound on the curvature of omega in between) makes the axis linear with a
        constant torque: the step is the exact 2x2 solution (matrix exponential, computed once per
        ``dt``).  Otherwise TR-BDF2 steps of a length chosen by the Hosea & Shampine estimate
        (filtered by ``(I - D*h*J)^-1``; absolute ``tol_theta`` on the angle, ``tol_omega +
        rtol_omega*|omega|`` on the velocity), the proposed length carried to the next macro step.
        """
        I, B, K, Tsc, v_eps = self.I, self.B, self.K, self.Tsc, self.v_eps
        theta0, omega0 = self.theta, self.omega
        w_sat = _SATURATED * v_eps
        if abs(omega0) >= w_sat:
            exact = self._exact.get(dt)
            if exact is None:
                if len(self._exact) > 8:
                    self._exact.clear()
                exact = self._exact[dt] = _expm_affine(0.0, 1.0, -K / I, -B / I, dt)
            p11, p12, p21, p22, g1, g2 = exact
            f = (u - math.copysign(Tsc, omega0)) / I
            theta1 = p11 * theta0 + p12 * omega0 + g1 * f
            omega1 = p21 * theta0 + p22 * omega0 + g2 * f
            if omega1 * omega0 > 0.0:
                # |omega| between the ends >= min(ends) - dt^2/8*max|omega''|; omega'' = -(B*a + K*omega)/I
                # with a = f - (B*omega + K*theta)/I, bounded here by twice its larger end value
                acc0 = f - (B * omega0 + K * theta0) / I
                acc1 = f - (B * omega1 + K * theta1) / I
                curv = max(abs(B * acc0 + K * omega0), abs(B * acc1 + K * omega1)) / I
                if min(abs(omega0), abs(omega1)) - 0.25 * dt * dt * curv >= w_sat:
                    self.theta, self.omega = theta1, omega1
                    self.exact_steps += 1
                    return
        if Tsc == 0.0:
            # no friction: the axis is linear everywhere (and the step above is exact)
            exact = self._exact.get(dt)
            if exact is None:
                if len(self._exact) > 8:  # a master with varying step sizes: keep the cache small
                    self._exact.clear()
                exact = self._exact[dt] = _expm_affine(0.0, 1.0, -K / I, -B / I, dt)
            p11, p12, p21, p22, g1, g2 = exact
            f = u / I
            self.theta = p11 * theta0 + p12 * omega0 + g1 * f
            self.omega = p21 * theta0 + p22 * omega0 + g2 * f
            self.exact_steps += 1
            return
        tol_theta, tol_omega, rtol = self.tol_theta, self.tol_omega, self.rtol_omega
        tanh, copysign = math.tanh, math.copysign
        inv_i, inv_v = 1.0 / I, 1.0 / v_eps
        b_over_i, k_over_i, t_over_i = B * inv_i, K * inv_i, Tsc * inv_i
        h = self.h_next
        if not 0.0 < h <= dt:
            h = dt
        h_min = dt * 1e-6
        acc0 = (u - B * omega0 - K * theta0 - Tsc * tanh(omega0 * inv_v)) * inv_i
        t = 0.0
        while True:
            rest = dt - t
            h_proposed = h
            last = h >= rest * (1.0 - 1e-9)
            if last:
                h = rest
            elif h > 0.5 * rest:
                h = 0.5 * rest  # two halves rather than a long step and a sliver
            dh = _D * h
            a_lin = 1.0 + dh * b_over_i + dh * dh * k_over_i
            b = dh * t_over_i
            b_v = b * inv_v
            gh = _GAMMA * h
            # stage 1 (trapezoidal rule to gamma*h): a_lin*w + b*tanh(w/v_eps) = rhs, by the
            # monotone Newton iteration of _stage_velocity (written out: the hot loop)
            c_theta = theta0 + 0.5 * gh * omega0
            c_omega = omega0 + 0.5 * gh * acc0
            rhs = c_omega + dh * (u - K * c_theta) * inv_i
            target = abs(rhs)
            w = max(target / (a_lin + b_v), (target - b) / a_lin)
            for _ in range(50):
                th = tanh(w * inv_v)
                g = a_lin * w + b * th - target
                if g >= 0.0:
                    break
                step = -g / (a_lin + b_v * (1.0 - th * th))
                w += step
                if step <= 1e-13 * (w + v_eps):
                    break
            omega_g = copysign(w, rhs)
            theta_g = c_theta + dh * omega_g
            acc_g = (omega_g - c_omega) / dh  # the stage equation gives f at the stage
            # stage 2 (BDF2 through t0, t0 + gamma*h, t0 + h)
            c_theta = _BDF_NEW * theta_g - _BDF_OLD * theta0
            c_omega = _BDF_NEW * omega_g - _BDF_OLD * omega0
            rhs = c_omega + dh * (u - K * c_theta) * inv_i
            target = abs(rhs)
            w = max(target / (a_lin + b_v), (target - b) / a_lin)
            for _ in range(50):
                th = tanh(w * inv_v)
                g = a_lin * w + b * th - target
                if g >= 0.0:
                    break
                step = -g / (a_lin + b_v * (1.0 - th * th))
                w += step
                if step <= 1e-13 * (w + v_eps):
                    break
            omega1 = copysign(w, rhs)
            theta1 = c_theta + dh * omega1
            acc1 = (omega1 - c_omega) / dh
            self.tr_bdf2_steps += 1
            e_theta = h * (_E0 * omega0 + _E1 * omega_g + _E2 * omega1)
            e_omega = h * (_E0 * acc0 + _E1 * acc_g + _E2 * acc1)
            # filter: (I - dh*J)^-1 e, J = [[0, 1], [-K/I, -c]], c = (B + Tsc*tanh'(omega1))/I
            # (tanh' from the last Newton iterate: the filter needs J only roughly)
            c = b_over_i + t_over_i * inv_v * (1.0 - th * th)
            det = 1.0 + dh * c + dh * dh * k_over_i
            err = abs((1.0 + dh * c) * e_theta + dh * e_omega) / (det * tol_theta)
            err_omega = abs(e_omega - dh * k_over_i * e_theta) / (det * (tol_omega + rtol * abs(omega1)))
            if err_omega > err:
                err = err_omega
            if not err < math.inf:  # a non-finite torque or state: no step size can help
                self.theta = self.omega = math.nan  # SbwPlant.step reports it
                return
            if err <= 1.0 or h <= h_min:
                theta0, omega0, acc0 = theta1, omega1, acc1
                factor = 90.0 if err < 1e-6 else 0.9 * err ** (-1.0 / 3.0)
                if last:
                    # a step cut short by the end of the macro step keeps the larger proposal
                    self.h_next = h * min(factor, max(4.0, h_proposed / h))
                    break
                t += h
                h *= min(factor, 4.0)
            else:
                self.rejected_steps += 1
                h *= max(0.2, 0.9 * err ** (-1.0 / 3.0))
        self.theta, self.omega = theta0, omega0

    def _stage_velocity(self, c_theta: float, c_omega: float, dh: float, u: float, a_lin: float,
                        b: float) -> float:
        """:meth:`_solve_stage` with its ``h``-only coefficients ``a_lin`` and ``b`` given."""
        rhs = c_omega + dh * (u - self.K * c_theta) / self.I
        if b == 0.0:
            return rhs / a_lin
        if self.sign_friction:
            if abs(rhs) <= b:
                return 0.0
            return (rhs - math.copysign(b, rhs)) / a_lin
        v_eps = self.v_eps
        target = abs(rhs)
        w = max(target / (a_lin + b / v_eps), (target - b) / a_lin)
        tanh = math.tanh
        for _ in range(50):
            th = tanh(w / v_eps)
            g = a_lin * w + b * th - target
            if g >= 0.0:
                break
            step = -g / (a_lin + b * (1.0 - th * th) / v_eps)
            w += step
            if step <= 1e-13 * (w + v_eps):
                break
        return math.copysign(w, rhs)


class Motor:
    """What a motor makes of a torque command: clamped to +-``limit``, then a first-order lag ``tau``.

    ``tau = 0``: the clamped command acts at once (ideal current loop).  Otherwise the torque ``y``
    follows ``tau*dy/dt = u - y`` with the command ``u`` held over the macro step, integrated exactly
    (``y += (u - y)*(1 - exp(-h/tau))``); the axis then gets the mean torque over the step, so the
    axis integrator needs no change.  Kept apart from the integrator: the plant's inputs are
    conditioned here, before :class:`CoulombAxis` sees them.
    """

    __slots__ = ("limit", "tau", "torque")

    def __init__(self, limit: float, tau: float) -> None:
        self.limit = float(limit)
        self.tau = float(tau)
        self.torque = 0.0  # the torque acting now

    def clamp(self, command: float) -> float:
        limit = self.limit
        return limit if command > limit else (-limit if command < -limit else command)

    def advance(self, command: float, h: float) -> float:
        """The mean torque over a step of ``h`` with ``command`` held; the state moves to the step's end."""
        u = self.clamp(command)
        if self.tau == 0.0:
            self.torque = u
            return u
        y0 = self.torque
        decay = math.exp(-h / self.tau)
        self.torque = u + (y0 - u) * decay
        return u + (y0 - u) * (self.tau / h) * (1.0 - decay)


class SbwPlant:
    """The two-assembly plant with the unit contract ``outputs(t, inputs)`` / ``step(t, dt, inputs)``.

    Inputs (base names): ``T_1``, ``T_2``, ``tau_sw``, ``tau_road`` [N.m].
    Outputs: ``theta_1``, ``dtheta_1``, ``theta_2``, ``dtheta_2`` (states),
    ``tau_sw_meas`` (= tau_sw), ``tau_road_meas`` (the tau_road acting on the drive),
    ``T_1_motor``, ``T_2_motor`` (the motors' mean torques over the last step: clamped to
    ``T_i_max``, lagged by ``T_i_lag``).
    """

    def __init__(self, params: PlantParameters | dict[str, Any] | None = None) -> None:
        if params is None:
            params = PlantParameters()
        elif isinstance(params, dict):
            params = PlantParameters.from_mapping(params)
        else:
            params.validate()
        self.params = params
        sign = params.friction == "sign"
        tols = (params.tol_theta, params.tol_omega, params.rtol_omega)
        self.feedback = CoulombAxis(params.I1, params.B1, params.K1, params.Tsc1, params.v_eps, sign,
                                    params.theta_1_0, params.dtheta_1_0, *tols)
        self.drive = CoulombAxis(params.I2, params.B2, params.K2, params.Tsc2, params.v_eps, sign,
                                 params.theta_2_0, params.dtheta_2_0, *tols)
        self._controlled = params.controlled
        self.motor_1 = Motor(params.T_1_max, params.T_1_lag)
        self.motor_2 = Motor(params.T_2_max, params.T_2_lag)
        self.applied = (0.0, 0.0)  # mean motor torques over the last step
        self._road_from_angle = params.tau_road_source == "drive_angle"
        unit_scale = 180.0 / math.pi if params.mz_angle_unit == "deg" else 1.0
        self._angle_scale = unit_scale * params.drive_to_road_wheel

    def aligning_torque(self, theta_2: float) -> float:
        """tau_road from the drive angle: -mz_sign * Mz(road-wheel angle) (the reference's -tau_fb)."""
        p = self.params
        x = theta_2 * self._angle_scale
        mz = ((p.Mz3 * x - p.Mz2) * x - p.Mz1) * x + p.Mz0
        return -p.mz_sign * mz

    def tau_road(self, inputs: dict[str, Any]) -> float:
        if self._road_from_angle:
            return self.aligning_torque(self.drive.theta)
        return float(inputs.get("tau_road", 0.0))

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, float]:
        return {
            "theta_1": self.feedback.theta,
            "dtheta_1": self.feedback.omega,
            "theta_2": self.drive.theta,
            "dtheta_2": self.drive.omega,
            "tau_sw_meas": float(inputs.get("tau_sw", 0.0)),
            "tau_road_meas": self.tau_road(inputs),
            "T_1_motor": self.applied[0],
            "T_2_motor": self.applied[1],
        }

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        if not dt > 0.0:
            raise UnitStepError(f"step size must be > 0, got {dt!r}")
        p = self.params
        T_1 = float(inputs.get("T_1", 0.0))
        T_2 = float(inputs.get("T_2", 0.0))
        tau_sw = float(inputs.get("tau_sw", 0.0))
        # the motors: clamp (and lag) the commands before the integrator sees them
        T_1 = self.motor_1.advance(T_1, dt)
        T_2 = self.motor_2.advance(T_2, dt)
        self.applied = (T_1, T_2)
        u1 = p.alpha1 * tau_sw + T_1
        feedback, drive = self.feedback, self.drive
        road_input = 0.0 if self._road_from_angle else float(inputs.get("tau_road", 0.0))
        if self._controlled:
            feedback.advance_controlled(dt, u1)
            drive.advance_controlled(dt, p.alpha2 * road_input + T_2)
        else:
            n = max(1, math.ceil(dt / p.max_substep - 1e-9))
            h = dt / n
            if self._road_from_angle:
                for _ in range(n):
                    feedback.advance(h, u1)
                    drive.advance(h, p.alpha2 * self.aligning_torque(drive.theta) + T_2)
            else:  # the axes are independent over the step: each its n sub-steps in one loop
                feedback.advance_repeated(h, u1, n)
                drive.advance_repeated(h, p.alpha2 * road_input + T_2, n)
            feedback.tr_bdf2_steps += n
            drive.tr_bdf2_steps += n
        for value in (feedback.theta, feedback.omega, drive.theta, drive.omega):
            if not math.isfinite(value):
                raise UnitStepError(f"state not finite at t={t + dt}: inputs T_1={T_1}, T_2={T_2}")
