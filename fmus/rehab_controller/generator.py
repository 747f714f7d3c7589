"""Tier 2: the desired trajectory generator (spec section 4, thesis eqs. 2.12-2.22).

A virtual mass ``m_d`` rides on the planned contour ``r_d(s)`` and is pushed by
the measured user force ``F_bar`` (inertial frame).  Damping is anisotropic in
the Frenet frame ``Gamma = [u p b]`` of the contour: ``B = diag(B_u, B_p, B_b)``.

Two modes (parameter ``mode``):

``constrained`` (default, thesis 2.17 with the constraint imposed exactly)
    Only ``v_d1`` is a state::

        m_d dv_d1/dt + B_u v_d1 = F_bar . u(s),   ds/dt = v_d1/|r_d'(s)|,
        x_d = r_d(s),   dx_d/dt = v_d1 u(s)

``full`` (the anisotropic mass-damper, spec section 4)
    Newton's law ``m_d d(Gamma v_d)/dt = F_bar - Gamma B v_d``; in Frenet
    components ``dv_d/dt = (F - B v_d)/m_d - v_d1 K v_d``.  There is no force
    back towards the path: a steady sideways push drifts ``x_d`` off the path
    at ``F_p/B_p`` (2 cm/s in the 3-link scenario).

Integration (both modes).  The macro step's force is held constant (the
co-simulation hands it over once per step).  The step is cut into sub-steps
whose length limits the turn of the Frenet frame (``max_turn`` rad per
sub-step: the 2-link contour turns 167 degrees within 3 mm), the advance in
``s`` (``max_ds``) and the relative change of ``|r_d'(s)|`` (``max_stretch``).
Within a sub-step the frame, the force's Frenet components and the rates are
frozen at the predicted midpoint and the linear equations are solved
*exactly*, so the stiff normal damping (``B_p/m_d = 1e4 1/s``) is stable and
accurate at any step: ``constrained`` by the scalar exponential,
``full`` by the matrix exponential of ``dv/dt = (F - B v)/m_d - v_d1 K v``
(damping and frame rotation together: freezing the frame alone would kill the
normal velocity the turn creates at every sub-step, a spurious loss of order
the sub-step).  ``full`` carries the inertial velocity ``Gamma v_d`` across
sub-steps.

Energy balance (2.21): ``W_d = V_d - V_d(t0) + D_d`` with
``W_d = int F_bar^T dx_d dt``, ``V_d = m_d/2 |v_d|^2``,
``D_d = int v_d^T B v_d dt``.  ``W_d`` is accumulated as
``F_bar . (x_d(t+dt) - x_d(t))``, exact for the held force; ``D_d`` in closed
form per sub-step.  In ``full`` mode each exact sub-step satisfies the balance
to round-off; in ``constrained`` mode the residual is the integration error of
``s`` (the frame is frozen per sub-step while ``x_d = r_d(s)`` is exact).
Passivity (2.22): ``W_d >= -V_d(t0)`` follows.

Speed limited by curvature (safe systems, issue 14; off by default): ``damping_u``, a
function ``(s, v_d1) -> B_u >= 0``, replaces the constant B_u (the safe systems use
:class:`~.speed_limit.CurvatureSpeedLimit`, a speed governor: B_u rises above its
nominal value as |v_d1| approaches ``v_lim(s) <= sqrt(a_max/|kappa|)``).  ``B_u >= 0``
everywhere, so (2.21) and (2.22) hold unchanged with ``D_d = int B_u v_d1^2 dt``: each
sub-step freezes ``B_u`` (at its predicted midpoint in s and its starting speed), like
the frame, and integrates the frozen linear equation exactly.

Before the start of the path (``s < s_min``, a backward push at the start): the
constrained mass stops there (its kinetic energy counts as dissipated); the
full mode moves on freely with the frame of ``s_min``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from operator import mul
from typing import NamedTuple, Protocol

import numpy as np

MODES = ("constrained", "full")
#: sub-step of a speed-dependent damping, as a fraction of m_d/B_u,max
GOVERNOR_STEP = 0.1
#: a sub-step at the acceleration limit that would end within this fraction of the sub-step is
#: taken as the exact unlimited one
EXIT_FLOOR = 0.01
#: a tangential push below this (relative, N) at rest at the start of the path is round-off of a
#: sideways push: the mass stays (it would move 1e-14 m in a 1 ms step)
HOLD_NOISE = 1e-9


class ContourFrame(NamedTuple):
    """The planned contour at one ``s``: point, speed in s, Frenet frame, curvature.

    (A named tuple, not a frozen dataclass: the generator builds 2-4 per macro step, and a
    frozen dataclass's ``__init__`` costs more than the look-up behind it.)"""

    r: tuple[float, ...]
    speed: float  # |r_d'(s)|
    u: tuple[float, ...]
    p: tuple[float, ...]
    b: tuple[float, ...]
    kappa: float  # signed curvature in the plane, 1/m
    tau: float = 0.0  # torsion, 1/m
    dspeed: float = 0.0  # d|r_d'|/ds = u . r_d''


class Contour(Protocol):
    """What the generator needs of the planned contour (adapter over the path table)."""

    dim: int

    def frame(self, s: float) -> ContourFrame: ...

    # optional: ``tangent(s) -> (u, |r_d'(s)|)``, the same values as ``frame(s)`` has, cheaper


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    # sum(x * y for x, y in zip(a, b)) without the generator: the same additions in the same order
    return sum(map(mul, a, b))


def _exp_travel(v0: float, force: float, damping: float, mass: float, h: float) -> float:
    """``int v dt`` of :func:`_exp_segment` alone (the same operations)."""
    if damping <= 0.0:
        acc = force / mass
        return v0 * h + 0.5 * acc * h * h
    lam = damping / mass
    steady = force / damping
    return steady * h + (v0 - steady) * -math.expm1(-(lam * h)) / lam


def _exp_segment(
    v0: float, force: float, damping: float, mass: float, h: float
) -> tuple[float, float, float]:
    """Exact solution of ``mass dv/dt = force - damping v`` over ``h``.

    Returns ``(v(h), int v dt, int v^2 dt)``; stable for any ``damping*h/mass``.
    """
    if damping <= 0.0:
        acc = force / mass
        v1 = v0 + acc * h
        integral = v0 * h + 0.5 * acc * h * h
        square = v0 * v0 * h + v0 * acc * h * h + acc * acc * h ** 3 / 3.0
        return v1, integral, square
    lam = damping / mass
    steady = force / damping
    c = v0 - steady
    x = lam * h
    decay = math.exp(-x)
    one_minus = -math.expm1(-x)  # 1 - e^{-x}, accurate for small x
    one_minus2 = -math.expm1(-2.0 * x)
    v1 = steady + c * decay
    integral = steady * h + c * one_minus / lam
    square = steady * steady * h + 2.0 * steady * c * one_minus / lam + c * c * one_minus2 / (2.0 * lam)
    return v1, integral, square


class TrajectoryGenerator:
    """The virtual mass on the planned contour; states ``s``, velocity, ``x_d`` and energy terms."""

    def __init__(
        self,
        contour: Contour,
        mass: float,
        damping: Sequence[float],
        mode: str = "constrained",
        s0: float = 0.0,
        v0: float = 0.0,
        max_turn: float = 0.02,
        max_ds: float = 0.01,
        max_stretch: float = 0.01,
        max_substeps: int = 100000,
        s_min: float = -math.inf,
        damping_u: Callable[[float, float], float] | None = None,
        max_acceleration: float = 0.0,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"generator mode must be one of {MODES}, got {mode!r}")
        if mass <= 0.0:
            raise ValueError(f"virtual mass m_d must be > 0, got {mass}")
        self.contour = contour
        #: the contour has the cheaper tangent(s) look-up
        self._has_tangent = callable(getattr(contour, "tangent", None))
        self.dim = contour.dim
        if len(damping) < self.dim:
            raise ValueError(f"damping needs {self.dim} components, got {len(damping)}")
        self.damping = tuple(float(b) for b in damping[: self.dim])
        if any(b < 0.0 for b in self.damping):
            raise ValueError(f"damping must be >= 0, got {self.damping}")
        self.mass = float(mass)
        #: (s, v_d1) -> B_u (the curvature speed limit); None: the constant B_u
        self.damping_u = damping_u
        if not max_acceleration >= 0.0:
            raise ValueError(f"largest tangential acceleration must be >= 0 (0 = off), got {max_acceleration}"
                             )
        if max_acceleration > 0.0 and mode != "constrained":
            raise ValueError("the tangential acceleration limit needs generator mode 'constrained'")
        #: |dv_d1/dt| at most this (constrained mode; 0 = off, the thesis), while the tank allows
        self.max_acceleration = float(max_acceleration)
        #: sub-steps at the acceleration limit, and those in which the limit was wanted but the tank
        #: (D_d) could not pay for it (diagnostics)
        self.limited_substeps = 0
        self.unlimited_substeps = 0
        self.mode = mode
        self.max_turn = float(max_turn)
        self.max_ds = float(max_ds)
        self.max_stretch = float(max_stretch)
        self.max_substeps = int(max_substeps)
        #: start of the path (the table has nothing before it): a backward push stops there
        self.s_min = float(s_min)
        self.s = float(s0)
        frame = contour.frame(self.s)
        self.x_d = tuple(frame.r)
        # v_d(0) = v0 along u (the spec: 0); the inertial velocity w = Gamma v_d is the full
        # mode's state, v_d1 the constrained mode's
        self.v_d1 = float(v0)
        self.w = tuple(self.v_d1 * ui for ui in frame.u)
        self.work = 0.0  # W_d = int F_bar^T dx_d dt
        self.dissipated = 0.0  # D_d = int v_d^T B v_d dt
        self.energy0 = self.kinetic_energy()
        self.substeps = 0  # total sub-steps taken (diagnostics)

    # -- observations ------------------------------------------------------------
    def kinetic_energy(self) -> float:
        if self.mode == "constrained":
            return 0.5 * self.mass * self.v_d1 * self.v_d1
        return 0.5 * self.mass * _dot(self.w, self.w)

    def frame(self) -> ContourFrame:
        return self.contour.frame(self.s)

    def velocity(self, frame: ContourFrame | None = None) -> tuple[float, ...]:
        """dx_d/dt in the inertial frame."""
        if self.mode == "full":
            return self.w
        frame = frame or self.frame()
        v = self.v_d1
        return tuple([v * ui for ui in frame.u])

    def frenet_velocity(self, frame: ContourFrame | None = None) -> tuple[float, ...]:
        """v_d: the velocity in Frenet components (u, p[, b])."""
        if self.mode == "constrained":
            return (self.v_d1,) + (0.0,) * (self.dim - 1)
        frame = frame or self.frame()
        axes = (frame.u, frame.p, frame.b)[: self.dim]
        return tuple(_dot(a, self.w) for a in axes)

    def energy_residual(self) -> float:
        """W_d - (V_d - V_d(t0)) - D_d: zero for exact integration (eq. 2.21)."""
        return self.work - (self.kinetic_energy() - self.energy0) - self.dissipated

    def tangential_damping(self, s: float, v: float = 0.0) -> float:
        """B_u at the path parameter s and speed v (the curvature speed limit, when on)."""
        if self.damping_u is None:
            return self.damping[0]
        b_u = float(self.damping_u(s, v))
        if not b_u >= 0.0:
            raise RuntimeError(f"tangential damping B_u({s:.6g}) = {b_u}: must be >= 0 (passivity)")
        return b_u

    def damping_at(self, s: float, v: float = 0.0) -> tuple[float, ...]:
        """B = diag(B_u(s, v), B_p, B_b)."""
        return (self.tangential_damping(s, v),) + self.damping[1:]

    # -- integration ---------------------------------------------------------------
    def _substep_length(self, frame: ContourFrame, speed_est: float, remaining: float) -> float:
        """Sub-step so that the frame turns at most ``max_turn``, s advances at most ``max_ds``
        and ``|r_d'(s)|`` changes by at most the fraction ``max_stretch`` (it falls to 0.006 at
        the 2-link contour's sharp turns, where ds/dt = v_d1/|r_d'| soars)."""
        h = remaining
        if speed_est > 0.0:
            turn_rate = abs(frame.kappa) * speed_est  # rad/s of u
            if turn_rate > 0.0:
                h = min(h, self.max_turn / turn_rate)
            if frame.speed > 0.0:
                ds = self.max_ds
                if frame.dspeed != 0.0:
                    ds = min(ds, self.max_stretch * frame.speed / abs(frame.dspeed))
                h = min(h, ds * frame.speed / speed_est)
        return h

    def step(self, dt: float, force: Sequence[float]) -> None:
        """Advance by ``dt`` with the inertial user force ``force`` held constant."""
        force = tuple(map(float, force[: self.dim]))
        t_left = dt
        count = 0
        x_start = self.x_d
        while t_left > 1e-15 * max(dt, 1.0):
            frame = self.contour.frame(self.s)
            if self.mode == "constrained":
                h = self._constrained_substep(frame, force, t_left)
            else:
                h = self._full_substep(frame, force, t_left)
            t_left -= h
            count += 1
            if count > self.max_substeps:
                raise RuntimeError(
                    f"generator needs more than {self.max_substeps} sub-steps in one step of {dt} s "
                    f"at s={self.s:.6g}"
                )
        self.substeps += count
        if self.mode == "constrained":
            self.x_d = tuple(self.contour.frame(self.s).r)
        # exact for the held force: int F^T dx_d dt = F . (x_d(t+dt) - x_d(t))
        self.work += _dot(force, [b - a for a, b in zip(x_start, self.x_d, strict=False)])

    def _governor_limit(self, h: float, b_u: float, s: float) -> float:
        """With a speed-dependent B_u (frozen per sub-step), sub-steps of at most GOVERNOR_STEP
        times m_d/B_u,max (``damping_u.upper(s)``, the largest damping the speed can meet here):
        the frozen damping then follows the speed without a limit cycle."""
        if self.damping_u is None:
            return h
        upper = getattr(self.damping_u, "upper", None)
        b_max = max(b_u, float(upper(s))) if upper is not None else b_u
        return min(h, GOVERNOR_STEP * self.mass / b_max) if b_max > 0.0 else h

    def _speed_bound(self, v0: float, force: float, damping: float) -> float:
        steady = abs(force / damping) if damping > 0.0 else abs(v0) + 1.0
        return max(abs(v0), steady, 1e-9)

    def _constrained_substep(self, frame: ContourFrame, force: tuple[float, ...], t_left: float) -> float:
        s, v0, mass = self.s, self.v_d1, self.mass
        f_u0 = _dot(force, frame.u)
        if s <= self.s_min and v0 <= 0.0 and f_u0 <= HOLD_NOISE * (1.0 + _dot(force, force)):
            # at rest at the start of the path, pushed backwards (or not at all): the inelastic stop
            # holds the mass there for the rest of the step (the force is held), exactly; x_d does
            # not move, so no work is done.  Without this the governor's limit below (its damping
            # F_ref/v_floor at s_min: 2 us sub-steps) spent 500 sub-steps per macro step on nothing.
            # (A sideways push has a round-off tangential part, either sign: HOLD_NOISE.)
            self.dissipated += 0.5 * mass * v0 * v0
            self.s, self.v_d1 = self.s_min, 0.0
            return t_left
        constant = self.damping_u is None  # B_u constant: no governor limit
        b_u = self.damping[0] if constant else self.tangential_damping(s, v0)
        h = self._substep_length(frame, self._speed_bound(v0, f_u0, b_u), t_left)
        if not constant:
            h = self._governor_limit(h, b_u, s)
        # predict the midpoint in s, freeze the frame (and B_u) there (second order)
        travel = _exp_travel(v0, f_u0, b_u, mass, 0.5 * h)
        s_mid = s + travel / max(frame.speed, 1e-12)
        u_mid, speed_mid = self._tangent_at(s_mid)
        f_u = _dot(force, u_mid)
        if not constant:
            b_u = self.tangential_damping(s_mid, v0)
        limited_step = None
        if self.max_acceleration > 0.0 and abs(f_u - b_u * v0) > mass * self.max_acceleration:
            limited_step = self._limited_segment(v0, f_u, b_u, h, s, frame.speed)
        if limited_step is None:
            v1, travel, square = _exp_segment(v0, f_u, b_u, mass, h)
        else:
            h, v1, travel, speed_mid = limited_step
            self.limited_substeps += 1
        s_new = s + travel / max(speed_mid, 1e-12)
        if s_new < self.s_min:
            # pushed backwards past the start of the path: a perfectly inelastic stop there; the
            # work done in this sub-step that is not kinetic energy is lost (damping and impact)
            v_end = max(v1, 0.0)
            work = _dot(force, [b - a for a, b in zip(frame.r, self.contour.frame(self.s_min).r,
                                                       strict=False)])
            self.dissipated += work - 0.5 * self.mass * (v_end * v_end - self.v_d1 * self.v_d1)
            self.s, self.v_d1 = self.s_min, v_end
            return h
        self.s = s_new
        if limited_step is None:
            self.dissipated += b_u * square
        else:
            # the damper and the limit together: the work of the held push that is not kinetic energy
            self.dissipated += f_u * travel - 0.5 * mass * (v1 * v1 - v0 * v0)
        self.v_d1 = v1
        return h

    def _tangent_at(self, s: float) -> tuple[tuple[float, ...], float]:
        """The unit tangent and |r_d'| of the contour at ``s`` (its cheap ``tangent`` where it has one)."""
        if self._has_tangent:
            return self.contour.tangent(s)
        mid = self.contour.frame(s)
        return mid.u, mid.speed

    def _limited_segment(self, v0: float, f_u: float, b_u: float, h: float, s: float,
                         speed: float) -> tuple[float, float, float, float] | None:
        """A sub-step at the acceleration limit: ``dv_d1/dt = +-max_acceleration`` while the net
        force ``f_u - b_u v`` asks for more (the sub-step ends where it stops asking).  Returns
        ``(h, v(h), int v dt, |r_d'| at the midpoint)``, or None when the energy it would take from
        the tank, the energy dissipated so far (D_d), is more than the tank holds: then the step
        is the unlimited one, so that D_d >= 0 and with it (2.22) W_d >= -V_d(t0) always hold.

        Limiting an acceleration dissipates; limiting a *deceleration* (a push against the motion,
        which the limit makes last longer) gives energy back to the user, which only energy
        dissipated earlier may pay for (an energy tank)."""
        acc = math.copysign(self.max_acceleration, f_u - b_u * v0)
        if b_u > 0.0:
            # the net force falls back to the limit at v*: f_u - b_u v* = mass * acc
            t_exit = ((f_u - self.mass * acc) / b_u - v0) / acc
            if t_exit < EXIT_FLOOR * h:
                # just above the limit: the exact sub-step's acceleration falls below it within 1 %
                # of the sub-step (it decays monotonically); no sliver sub-steps on the boundary
                return None
            h = min(h, t_exit)
        travel = v0 * h + 0.5 * acc * h * h
        v1 = v0 + acc * h
        _, speed_mid = self._tangent_at(s + (v0 * 0.5 * h + 0.125 * acc * h * h) / max(speed, 1e-12))
        loss = f_u * travel - 0.5 * self.mass * (v1 * v1 - v0 * v0)
        if self.dissipated + loss < 0.0:
            self.unlimited_substeps += 1
            return None
        return h, v1, travel, speed_mid

    def _full_substep(self, frame: ContourFrame, force: tuple[float, ...], t_left: float) -> float:
        dim = self.dim
        axes0 = (frame.u, frame.p, frame.b)[:dim]
        v0 = [_dot(a, self.w) for a in axes0]  # Frenet components at the sub-step's start
        f_u0 = _dot(force, frame.u)
        b_u0 = self.tangential_damping(self.s, v0[0])
        h = self._substep_length(frame, self._speed_bound(v0[0], f_u0, b_u0), t_left)
        h = self._governor_limit(h, b_u0, self.s)
        # predict the midpoint (s, v_d1) with the tangential motion; freeze frame and rates there
        v1_mid, travel, _ = _exp_segment(v0[0], f_u0, b_u0, self.mass, 0.5 * h)
        s_mid = self.s + travel / max(frame.speed, 1e-12)
        mid = self.contour.frame(s_mid)
        axes_mid = (mid.u, mid.p, mid.b)[:dim]
        f = [_dot(a, force) for a in axes_mid]
        v1, integral = coupled_segment(v0, f, self.damping_at(s_mid, v0[0]), self.mass, v1_mid * mid.kappa,
                                       v1_mid * mid.tau, h)
        self.s += integral[0] / max(mid.speed, 1e-12)
        end = self.contour.frame(self.s)
        axes1 = (end.u, end.p, end.b)[:dim]
        self.w = tuple(sum(v1[k] * axes1[k][i] for k in range(dim)) for i in range(dim))
        self.x_d = tuple(
            x + sum(integral[k] * axes_mid[k][i] for k in range(dim)) for i, x in enumerate(self.x_d)
        )
        # exact dissipation of the frozen sub-step ODE: the rotation term is skew, so
        # int v^T B v dt = F . int v dt - (V(h) - V(0))
        delta_v = 0.5 * self.mass * (_dot(v1, v1) - _dot(v0, v0))
        self.dissipated += _dot(f, integral) - delta_v
        return h


def _expm(a: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (small dense matrices)."""
    norm = float(np.abs(a).sum(axis=0).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    x = a / (2.0 ** squarings)
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 13):
        term = term @ x / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result


def coupled_segment(
    v0: Sequence[float], force: Sequence[float], damping: Sequence[float], mass: float,
    turn_rate: float, twist_rate: float, h: float,
) -> tuple[list[float], list[float]]:
    """Exact solution over ``h`` of ``dv/dt = (F - B v)/m - v_d1 K v`` with the rates frozen.

    ``turn_rate = v_d1 kappa``, ``twist_rate = v_d1 tau``; returns ``(v(h), int v dt)``.
    Solved as one linear system ``z = [v, int v, 1]`` through a matrix exponential, so the
    stiff damping and the fast frame rotation at a sharp turn are both exact.
    """
    dim = len(v0)
    n = 2 * dim + 1
    z = np.zeros((n, n))
    for i in range(dim):
        z[i, i] = -damping[i] / mass
        z[i, n - 1] = force[i] / mass
        z[dim + i, i] = 1.0
    # - v_d1 K v with K = [[0, -kappa, 0], [kappa, 0, -tau], [0, tau, 0]]
    z[0, 1] += turn_rate
    z[1, 0] -= turn_rate
    if dim == 3:
        z[1, 2] += twist_rate
        z[2, 1] -= twist_rate
    start = np.zeros(n)
    start[:dim] = v0
    start[n - 1] = 1.0
    end = _expm(z * h) @ start
    return [float(x) for x in end[:dim]], [float(x) for x in end[dim:2 * dim]]
