"""The rehab controller unit as plain Python: tier 2 generator + tier 3 controller.

``RehabController(arm, table, ...)`` is what the FMU shell builds from its
parameters; it is importable and testable without an FMU.  ``arm`` is a
``rehab_common.arms`` arm (``n``, ``dim``, ``fk``, ``jacobian``); ``table`` a
planned path (``lookup(s)`` -> point with ``r``, ``speed``, ``u``, ``p``, ``b``,
``kappa`` and the measures ``psi1..3``), e.g. ``rehab_common.path_table.PathTable``.

The FMU interface has size-3 vectors for both arms (one interface, like
``arm_plant``): the 2-link arm uses elements 1 and 2, element 3 is 0, and its
binormal is ``e_z``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from operator import mul
from typing import Any

from ..rehab_common.arms import _solve
from .controller import RobustController, WorkObserver, times, tracking_errors, transpose_times
from .generator import ContourFrame, TrajectoryGenerator
from .speed_limit import CurvatureSpeedLimit
from .walls import ProtectiveWalls

#: every vector of the interface has this many elements
SIZE = 3


#: components of the unit vectors u, p, b below this are round-off of an exact zero (the 3-link
#: contour is planar: b[1] = 0), reported as 0 so that hosts agree on them bit for bit
UNIT_NOISE = 1e-10


#: the planar arm's binormal
_E_Z = (0.0, 0.0, 1.0)


def _unit(values: Sequence[float]) -> list[float]:
    """A unit vector padded to SIZE, round-off of an exact zero reported as 0."""
    out = [0.0 if abs(v) < UNIT_NOISE else float(v) for v in values[:SIZE]]
    if len(out) < SIZE:
        out += [0.0] * (SIZE - len(out))
    return out


class TableContour:
    """Adapter: the path table as the generator's ``Contour`` (Frenet frame per ``s``)."""

    def __init__(self, table: Any, dim: int, orthonormal: bool = False) -> None:
        self.table = table
        self.dim = dim
        self.orthonormal = orthonormal
        # the last look-up (outputs and step ask for the same s several times per macro step)
        self._frame_s: float | None = None
        self._frame: ContourFrame | None = None
        self._point_s: float | None = None
        self._point: Any = None
        # a PathTable's fused look-ups (frame_values, tangent, measures: lookup's values, in parts)
        self._fused = (not orthonormal and getattr(table, "dim", None) == dim
                       and callable(getattr(table, "frame_values", None)))

    def point(self, s: float) -> Any:
        if s == self._point_s:
            return self._point
        pt = self.table.lookup(s)
        self._point_s, self._point = s, pt
        return pt

    def frame(self, s: float) -> ContourFrame:
        if s == self._frame_s and self._frame is not None:
            return self._frame
        if self._fused:
            frame = ContourFrame(*self.table.frame_values(s))
        else:
            frame = self._make_frame(s)
        self._frame_s, self._frame = s, frame
        return frame

    def tangent(self, s: float) -> tuple[tuple[float, ...], float]:
        """``(u, |r_d'|)`` at s: ``frame(s).u, frame(s).speed``, without the rest of the frame."""
        if s == self._frame_s and self._frame is not None:
            return self._frame.u, self._frame.speed
        if self._fused:
            return self.table.tangent(s)
        frame = self.frame(s)
        return frame.u, frame.speed

    def measures(self, s: float) -> tuple[float, float, float]:
        """psi1, psi2, psi3 of the planned contour at s (0 where the table has none)."""
        if self._fused:
            return self.table.measures(s)[:3]
        point = self.point(s)
        return (float(getattr(point, "psi1", 0.0)), float(getattr(point, "psi2", 0.0)),
                float(getattr(point, "psi3", 0.0)))

    def _make_frame(self, s: float) -> ContourFrame:
        pt = self.point(s)
        u = tuple(map(float, pt.u))
        p = tuple(map(float, pt.p))
        if self.dim == 2:
            b: tuple[float, ...] = ()
        else:
            b = tuple(map(float, pt.b))
        if self.orthonormal:
            u, p, b = _orthonormal(u, p, b)
        speed = float(getattr(pt, "speed", 0.0)) or math.sqrt(sum(float(x) ** 2 for x in pt.dr))
        # sum(float(a) * float(c) for a, c in zip(u, ddr)) without the generator: the same bits
        dspeed = sum(map(mul, map(float, u), map(float, pt.ddr))) if speed > 0 else 0.0
        return ContourFrame(r=tuple(map(float, pt.r)), speed=speed, u=u, p=p, b=b,
                            kappa=float(pt.kappa), tau=float(getattr(pt, "tau", 0.0) or 0.0),
                            dspeed=dspeed)


def _orthonormal(
    u: tuple[float, ...], p: tuple[float, ...], b: tuple[float, ...]
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """Gram-Schmidt on interpolated frames (the full mode's energy balance needs Gamma^T Gamma = I)."""
    nu = math.sqrt(sum(x * x for x in u)) or 1.0
    u = tuple(x / nu for x in u)
    if len(u) == 2:
        return u, (-u[1], u[0]), ()
    d = sum(a * c for a, c in zip(u, p, strict=False))
    p = tuple(a - d * c for a, c in zip(p, u, strict=False))
    n_p = math.sqrt(sum(x * x for x in p)) or 1.0
    p = tuple(x / n_p for x in p)
    b = (u[1] * p[2] - u[2] * p[1], u[2] * p[0] - u[0] * p[2], u[0] * p[1] - u[1] * p[0])
    return u, p, b


def _table_start(table: Any) -> float:
    """First s of a path table (its look-up clamps before it); -inf for analytic contours."""
    grid = getattr(table, "s", None)
    try:
        return float(grid[0])
    except (TypeError, IndexError):
        return -math.inf


class GovernorDamping:
    """(s, v) -> B_u of the curvature speed limit; ``upper(s)``: the most it can be at s."""

    def __init__(self, table: Any, b_u: float, a_max: float, f_ref: float) -> None:
        if f_ref < 0.0:
            raise ValueError(f"F_ref must be >= 0, got {f_ref}")
        self.limit = CurvatureSpeedLimit(table, a_max)
        self.b_u = float(b_u)
        self.f_ref = float(f_ref)

    def __call__(self, s: float, v: float) -> float:
        return self.limit.damping(s, v, self.b_u, self.f_ref)

    def upper(self, s: float) -> float:
        return max(self.b_u, self.f_ref / self.limit(s))


def _speed_limited_damping(
    table: Any, damping: Sequence[float], a_max: float, f_ref: float
) -> GovernorDamping | None:
    """The curvature speed limit's damping (None when a_max <= 0: the constant B_u)."""
    if a_max <= 0.0:
        return None
    return GovernorDamping(table, float(damping[0]), a_max, f_ref)


class RehabController:
    """Generator + controller + passivity observer, sampled at the macro step."""

    def __init__(
        self,
        arm: Any,
        table: Any,
        mass: float,
        damping: Sequence[float],
        k_s: float,
        beta: float,
        eps: float = 1e-4,
        mode: str = "constrained",
        s0: float = 0.0,
        max_turn: float = 0.02,
        max_ds: float = 0.01,
        max_stretch: float = 0.01,
        arm_measures: Callable[[Sequence[float]], tuple[float, float, float, float]] | None = None,
        period: float = 2.0 * math.pi,
        lam: float = 1.0,
        walls: ProtectiveWalls | None = None,
        feedforward: bool = False,
        a_max: float = 0.0,
        F_ref: float = 5.0,
        a_tangential_max: float = 0.0,
    ) -> None:
        self.arm = arm
        #: q -> (psi1, psi2, psi3, obstacle clearance) of the ACTUAL arm (None: not evaluated)
        self.arm_measures = arm_measures
        self.period = float(period)
        self.n = int(arm.n)
        self.dim = int(arm.dim)
        self.contour = TableContour(table, self.dim, orthonormal=(mode == "full"))
        self._speed_limit = (table, a_max, F_ref)  # what B_u's speed limit is rebuilt from (retune)
        self.generator = TrajectoryGenerator(self.contour, mass, damping, mode=mode, s0=s0,
                                             max_turn=max_turn, max_ds=max_ds, max_stretch=max_stretch,
                                             s_min=_table_start(table),
                                             damping_u=_speed_limited_damping(table, damping, a_max, F_ref),
                                             max_acceleration=a_tangential_max)
        self.control = RobustController(self.dim, k_s, beta, eps)
        if not lam > 0.0:
            raise ValueError(f"lambda of e_2 = de_1 + lambda e_1 must be > 0, got {lam}")
        self.lam = float(lam)
        #: joint-limit and obstacle walls (None or inactive: the thesis controller)
        self.walls = walls if walls is not None and walls.active else None
        #: model-based feedforward M(q) J^-1 (a_d - dJ dq) + C(q, dq) dq + G(q) (thesis: off); a_d is
        #: the desired point's mean acceleration over the last macro step (the generator's exact
        #: dv/dt right after a push starts is F/m_d, gone within B_u/m_d: a one-sample spike)
        self.feedforward = bool(feedforward)
        self._desired_acceleration = [0.0] * self.dim
        self.observer = WorkObserver()
        # the arms' plain-tuple methods are much faster than their numpy API
        self._fk = getattr(arm, "fk_t", arm.fk)
        self._jacobian = getattr(arm, "jacobian_t", arm.jacobian)
        self._kinematics = getattr(arm, "kinematics_t", None)  # (fk, jacobian) in one
        #: zeros that pad a dim-vector to the interface's SIZE
        self._tail = [0.0] * (SIZE - self.dim)
        self._steps = 0
        # the measurement of the last inputs, and the errors at the last generator state
        self._arm_key: tuple[Any, ...] | None = None
        self._arm: tuple[Any, ...] = ()
        self._measured_steps = -1
        self._desired_steps = -1
        self._desired_now: tuple[Any, ...] = ()
        self._measured: dict[str, Any] = {}

    # -- measurement -------------------------------------------------------------------
    def _measure(self, inputs: dict[str, Any]) -> dict[str, Any]:
        """Measurement and errors for these inputs now.  Memoized in two parts: the arm's
        kinematics by the inputs (a macro step asks for them after the step too, with the same
        inputs and the generator moved on), the errors also by the generator's step count
        (outputs, then the step, ask for the same inputs at the same state)."""
        key = (tuple(inputs["q"]), tuple(inputs["dq"]), tuple(inputs["F_meas"]))
        if key == self._arm_key:
            if self._measured_steps == self._steps:
                return self._measured
        else:
            self._arm = self._measure_arm(inputs)
            self._arm_key = key
        measured = self._measure_errors(self._arm)
        self._measured_steps, self._measured = self._steps, measured
        return measured

    #: the impedance and gains :meth:`retune` changes during a run (declared ``tunable`` in the FMU)
    TUNABLE = ("B", "k_s", "beta", "lambda")

    def retune(self, params: dict[str, Any]) -> RehabController:
        """New damping B (the generator's impedance) and control gains k_s, beta, lambda from the next
        sample on; the generator's state, the control integral and the passivity observer kept (the
        energy the new damping dissipates is counted from now on).  ``ValueError`` for a refused value."""
        unknown = set(params) - set(self.TUNABLE)
        if unknown:
            raise ValueError(f"rehab_controller: not tunable during a run: {', '.join(sorted(unknown))}")
        gen = self.generator
        k_s = float(params.get("k_s", self.control.gain - 1.0))
        beta = float(params.get("beta", self.control.beta))
        lam = float(params.get("lambda", self.lam))
        damping = tuple(float(b) for b in params.get("B", gen.damping)[: self.dim])
        if not (k_s >= 0.0 and beta >= 0.0):
            raise ValueError(f"control gains must be >= 0 (k_s={k_s}, beta1+beta2={beta})")
        if not lam > 0.0:
            raise ValueError(f"lambda of e_2 = de_1 + lambda e_1 must be > 0, got {lam}")
        if not all(b >= 0.0 for b in damping):
            raise ValueError(f"damping must be >= 0, got {damping}")
        self.control.gain, self.control.beta, self.lam = k_s + 1.0, beta, lam
        if damping != gen.damping:
            table, a_max, f_ref = self._speed_limit
            gen.damping = damping
            gen.damping_u = _speed_limited_damping(table, damping, a_max, f_ref)
        self._measured_steps = -1  # the errors e_2 depend on lambda
        return self

    def _measure_arm(self, inputs: dict[str, Any]) -> tuple[Any, ...]:
        """(q, dq, force, x, dx, jac) of the inputs."""
        q = list(map(float, inputs["q"][: self.n]))
        dq = list(map(float, inputs["dq"][: self.n]))
        force = list(map(float, inputs["F_meas"][: self.dim]))
        if self._kinematics is not None:
            x, jac = self._kinematics(q)
            x = list(x)
        else:
            x = list(self._fk(q))
            jac = self._jacobian(q)
        return q, dq, force, x, times(jac, dq), jac

    def _desired(self) -> tuple[ContourFrame, list[float], list[float]]:
        """(frame, x_d, dx_d) at the generator's state (memoized by its step count: the step
        asks at the state the last outputs saw, with new inputs)."""
        if self._desired_steps != self._steps:
            gen = self.generator
            frame = gen.frame()
            self._desired_now = (frame, list(gen.x_d), list(gen.velocity(frame)))
            self._desired_steps = self._steps
        return self._desired_now

    def _measure_errors(self, measured_arm: tuple[Any, ...]) -> dict[str, Any]:
        q, dq, force, x, dx, jac = measured_arm
        frame, x_d, dx_d = self._desired()
        e1, e2 = tracking_errors(x_d, dx_d, x, dx, self.lam)
        return dict(q=q, dq=dq, force=force, x=x, dx=dx, jac=jac, frame=frame,
                    x_d=x_d, dx_d=dx_d, e1=e1, e2=e2)

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        m = self._measure(inputs)
        gen = self.generator
        frame: ContourFrame = m["frame"]
        tau_bar = self.control.task_torque(m["e2"], m["force"])
        tau_q = transpose_times(m["jac"], tau_bar)
        if self.walls is not None:
            tau_q = [a + w for a, w in zip(tau_q, self.walls.torque(m["q"], m["dq"]), strict=True)]
        if self.feedforward:
            tau_q = [a + f for a, f in zip(tau_q, self._feedforward(m), strict=True)]
        s = gen.s
        tail = self._tail
        if self.dim == 3:
            b = frame.b
        else:
            b = _E_Z
        psi1_d, psi2_d, psi3_d = self.contour.measures(s)
        kinetic = gen.kinetic_energy()
        if self.arm_measures is not None:
            psi1, psi2, psi3, clearance = self.arm_measures(m["q"])
        else:
            psi1 = psi2 = psi3 = clearance = 0.0
        # the vectors padded to SIZE (their elements are floats already)
        return {
            "s": s,
            "v_d": [*gen.frenet_velocity(frame), *tail],
            "x_d": m["x_d"] + tail,
            "dx_d": m["dx_d"] + tail,
            "u": _unit(frame.u),
            "p": _unit(frame.p),
            "b": _unit(b),
            "kappa": frame.kappa,
            "e_1": m["e1"] + tail,
            "e_2": m["e2"] + tail,
            "tau_bar": tau_bar + tail,
            "tau_q": tau_q + tail,
            "W": self.observer.value(m["x"]),
            "W_d": gen.work,
            "V_d": kinetic,
            "D_d": gen.dissipated,
            "energy_residual": gen.energy_residual(),
            "psi1_d": psi1_d,
            "psi2_d": psi2_d,
            "psi3_d": psi3_d,
            "psi1": psi1,
            "psi2": psi2,
            "psi3": psi3,
            "clearance": clearance,
            "lap": float(math.floor(s / self.period)) if self.period > 0 else 0.0,
        }

    def _feedforward(self, m: dict[str, Any]) -> list[float]:
        """M(q) J^-1 (a_d - dJ dq) + C(q, dq) dq + G(q): the torque the desired motion needs."""
        arm, q, dq = self.arm, m["q"], m["dq"]
        a_d = self._desired_acceleration
        jdot = arm.jacobian_dot_t(q, dq)
        rhs = [a - sum(jdot[i][j] * dq[j] for j in range(self.n)) for i, a in enumerate(a_d)]
        try:
            ddq = _solve(m["jac"], rhs)
        except ZeroDivisionError:  # singular: no feedforward at this sample
            return [0.0] * self.n
        mass = arm.mass_t(q)
        coriolis = arm.coriolis_dq_t(q, dq)
        gravity = arm.gravity_t(q)
        return [sum(mass[i][j] * ddq[j] for j in range(self.n)) + coriolis[i] + gravity[i]
                for i in range(self.n)]

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        m = self._measure(inputs)
        self.observer.advance(m["x"], m["force"])
        self.control.advance(dt, m["e2"])
        gen = self.generator
        gen.step(dt, m["force"])
        if self.feedforward and dt > 0.0:
            velocity = gen.velocity()
            self._desired_acceleration = [(b - a) / dt for a, b in zip(m["dx_d"], velocity, strict=True)]
        self._steps += 1
