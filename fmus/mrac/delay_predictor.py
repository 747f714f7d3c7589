"""State predictor over the CAN delay: observers on the nominal plant, rolled forward through the
commands in flight (the MRAC's ``predictor = "model"``; docs/sbw_rig.md, "Delay margin and the host's
stepping", has the measurements behind every choice here).

A loop whose commands reach the motors ``c`` cycles late and whose readings are ``m`` cycles old acts
best on the state the plant will have when its command arrives: ``m + c`` cycles after the reading,
moved by the ``m + c`` commands already sent (a Smith predictor; the model-based predictor of "finite
spectrum assignment", Manitius & Olbrot, IEEE TAC 1979; Lavretsky & Wise, Robust and Adaptive Control,
ch. 12).  With an exact model that loop is the undelayed loop shifted by ``c`` cycles, but for the
reference's own next ``c`` cycles.  What limits it on the rig, measured: the velocity from differenced
counts (one count per cycle is 0.087 rad/s, against slalom speeds of 0.05-0.2 rad/s) multiplied by the
horizon, the assemblies' Coulomb friction, whose reversal the low-pass predictor (``predictor =
"lowpass"``) cannot see, and loads that move with the motion (the road torque).  So, per assembly,
with the nominal model

    I*domega/dt = u + delta(t) - B*omega - K*theta - Tsc*sgn(omega)

(``delta``: every torque the model does not name, the driver's or the road's and the model's error,
a ramp ``delta_0 + delta_1*t``; a constant left a lag proportional to the speed, as the road torque
grows with the steering angle):

* **observer** (``observer_hz``, one per assembly): the state (theta, omega, delta_0, delta_1) at the
  reading's time, from the encoder angle alone (not the differenced velocity), a current estimator
  ``x = x- + L*(theta_meas - theta-)`` whose error poles all sit at ``exp(-2*pi*observer_hz*h)`` (pole
  placement on ``(1 - L c) A``, A: :func:`transition`);
* **rollout**: that state stepped through the commands in flight, oldest first, one cycle each with the
  command held: semi-implicit, Coulomb friction as an impulse that can stop the axis but not reverse it
  (Moreau's time stepping: an axis at rest stays there while the drive is within Tsc).

The same step moves the observer from one reading to the next (with the command that acted over that
cycle).  :meth:`StatePredictor.predict` is a pure function of the committed state (the MRAC evaluates
more than once per cycle); :meth:`StatePredictor.advance` and :meth:`StatePredictor.commit` move it.

What the MRAC reports as ``e_1``, ``e_2`` and adapts on with this predictor is the *measured* error at
the readings' time, like with like: the readings against the reference of ``m`` cycles before
(:meth:`StatePredictor.measured_errors`), the quantity the undelayed loop reports and adapts on, paired
with the regressors of that time (:meth:`StatePredictor.aligned_regressors`, ``m + c`` cycles back).
The predicted error is what the feedback acts on, not a measurement: it carries the prediction's error,
and it is smooth (the observer's velocity), so the noise-aware dead zones, which measure the noise of
the adaptation's error, would close on it and the estimates would learn the prediction's error.

Run-time deps: stdlib only.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, replace

#: (theta [rad], omega [rad/s], delta [N.m], and with a ramp load d delta/dt [N.m/s]) of one assembly
AxisState = tuple[float, ...]


@dataclass(frozen=True)
class NominalAxis:
    """One assembly of the nominal plant (spec sbw.md table 5.1)."""

    inertia: float  # kg.m2
    damping: float  # N.m.s/rad
    stiffness: float  # N.m/rad
    coulomb: float  # N.m

    def step(self, theta: float, omega: float, torque: float, h: float) -> tuple[float, float]:
        """One cycle of length ``h`` with ``torque`` (command and load) held: (theta, omega) after it."""
        free = omega + h * (torque - self.damping * omega - self.stiffness * theta) / self.inertia
        impulse = h * self.coulomb / self.inertia
        if free > impulse:
            new = free - impulse
        elif free < -impulse:
            new = free + impulse
        else:
            new = 0.0  # the friction holds the axis (or stops it within the cycle)
        return theta + 0.5 * h * (omega + new), new


def _char_poly(m: Sequence[Sequence[float]]) -> list[float]:
    """[c_{n-1}, ..., c_0] of det(z I - m) = z^n + c_{n-1} z^(n-1) + ... + c_0 (Faddeev-LeVerrier)."""
    n = len(m)
    coefficients = []
    power = [[1.0 if i == j else 0.0 for j in range(n)] for i in range(n)]  # M_0 = I
    c = 1.0
    for k in range(1, n + 1):
        am = [[sum(m[i][r] * power[r][j] for r in range(n)) for j in range(n)] for i in range(n)]
        c = -sum(am[i][i] for i in range(n)) / k
        coefficients.append(c)
        power = [[am[i][j] + (c if i == j else 0.0) for j in range(n)] for i in range(n)]
    return coefficients


def _solve(a: Sequence[Sequence[float]], b: Sequence[float]) -> list[float]:
    """x with a x = b (Gaussian elimination with partial pivoting; a square, non-singular)."""
    n = len(b)
    rows = [list(a[i]) + [b[i]] for i in range(n)]
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(rows[r][col]))
        rows[col], rows[pivot] = rows[pivot], rows[col]
        for r in range(col + 1, n):
            f = rows[r][col] / rows[col][col]
            rows[r] = [x - f * y for x, y in zip(rows[r], rows[col], strict=True)]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        x[i] = (rows[i][n] - sum(rows[i][j] * x[j] for j in range(i + 1, n))) / rows[i][i]
    return x


def transition(inertia: float, h: float, order: int) -> list[list[float]]:
    """One cycle of the linear part of the observer's model, states (theta, omega, delta_0 ..
    delta_{order-1}): the double integrator driven by a load that is a polynomial of degree order - 1."""
    n = 2 + order
    a = [[0.0] * n for _ in range(n)]
    a[0][0] = a[1][1] = 1.0
    a[0][1] = h
    for j in range(order):  # delta_j * t^j / j! on the axis: theta gets h^(j+2)/(j+2)!, omega h^(j+1)/(j+1)!
        a[0][2 + j] = h ** (j + 2) / math.factorial(j + 2) / inertia
        a[1][2 + j] = h ** (j + 1) / math.factorial(j + 1) / inertia
        for k in range(j, order):  # the load's Taylor coefficients move on
            a[2 + j][2 + k] = h ** (k - j) / math.factorial(k - j)
    return a


def observer_gain(inertia: float, h: float, pole: float, order: int = 1) -> tuple[float, ...]:
    """L of the current estimator on (theta, omega, delta_0 ..) with every error pole of ``(1 - L c) A`` at
    ``pole`` (A: :func:`transition`; c = [1, 0, ..]: the encoder angle is measured)."""
    a = transition(inertia, h, order)
    n = len(a)
    ca = a[0]

    def coefficients(gain: Sequence[float]) -> list[float]:
        return _char_poly([[a[i][k] - gain[i] * ca[k] for k in range(n)] for i in range(n)])

    base = coefficients([0.0] * n)
    # the coefficients are affine in L (a rank-one change of A): the columns of that linear map
    columns = []
    for j in range(n):
        cj = coefficients([1.0 if k == j else 0.0 for k in range(n)])
        columns.append([cj[i] - base[i] for i in range(n)])
    want = [math.comb(n, k) * (-pole) ** k for k in range(1, n + 1)]  # (z - pole)^n
    matrix = [[columns[j][i] for j in range(n)] for i in range(n)]
    return tuple(_solve(matrix, [want[i] - base[i] for i in range(n)]))


class StatePredictor:
    """The two assemblies' observers and their rollout over the commands in flight."""

    def __init__(self, axes: tuple[NominalAxis, NominalAxis], observer_hz: Sequence[float],
                 measurement_delay: int = 0, horizon: int = 1, load_order: int = 2) -> None:
        observer_hz = tuple(float(x) for x in observer_hz)
        if len(observer_hz) != len(axes) or not all(x > 0.0 for x in observer_hz):
            raise ValueError(f"mrac: observer_hz needs one value > 0 per assembly, got {observer_hz!r}")
        if load_order not in (1, 2):
            raise ValueError(f"mrac: the load model's order must be 1 (constant) or 2 (ramp), "
                             f"got {load_order!r}")
        self.axes = axes
        #: the inertias the observer gains are placed for (set_inertia rescales the gains from them)
        self._base_inertia = tuple(axis.inertia for axis in axes)
        self.observer_hz = observer_hz
        self.load_order = load_order
        self._gains: tuple[float | None, tuple[tuple[float, ...], ...]] = (None, ())
        #: the observers' state at the reading's time before its correction (None: no reading yet)
        self.prior: list[AxisState] | None = None
        #: corrected with the last step's reading, waiting for the command that acted after it
        self.posterior: list[AxisState] | None = None
        #: the reference's (theta_sw, dtheta_sw) of the last measurement_delay cycles (oldest first)
        self.measurement_delay = measurement_delay
        self.reference: deque[tuple[float, float]] = deque(maxlen=max(measurement_delay, 1))
        #: the regressors of the last horizon cycles (the update pairs the oldest with the reading)
        self.regressors: deque[tuple[tuple[float, ...], tuple[float, ...]]] = deque(maxlen=horizon)

    def gains(self, h: float) -> tuple[tuple[float, ...], ...]:
        if self._gains[0] != h:
            poles = [math.exp(-2.0 * math.pi * f * h) for f in self.observer_hz]
            self._base_gains = tuple(observer_gain(inertia, h, pole, self.load_order)
                                     for inertia, pole in zip(self._base_inertia, poles, strict=True))
            self._gains = (h, self._scaled_gains())
        return self._gains[1]

    def _scaled_gains(self) -> tuple[tuple[float, ...], ...]:
        """The base gains at the axes' inertias now: with the load in acceleration units (delta / I) the
        transition does not depend on I, so the angle's and speed's gains do not either and the load's scale
        with I (exact; ``observer_gain`` at the new inertia gives the same to rounding)."""
        out = []
        for gain, axis, base in zip(self._base_gains, self.axes, self._base_inertia, strict=True):
            ratio = axis.inertia / base
            out.append(gain if ratio == 1.0 else gain[:2] + tuple(ratio * g for g in gain[2:]))
        return tuple(out)

    def set_inertia(self, index: int, inertia: float) -> None:
        """The model's inertia of assembly ``index`` (0: feedback, 1: drive) from now on, for the rollout and
        the observer (its error poles stay where they were placed): the MRAC schedules the drive's on an
        on-line estimate (:mod:`.inertia_estimator`)."""
        axis = self.axes[index]
        if not inertia > 0.0:
            raise ValueError(f"mrac: the predictor's inertia must be > 0, got {inertia!r}")
        if inertia == axis.inertia:
            return
        axes = list(self.axes)
        axes[index] = replace(axis, inertia=inertia)
        self.axes = tuple(axes)
        if self._gains[0] is not None:
            self._gains = (self._gains[0], self._scaled_gains())

    def correct(self, readings: Sequence[tuple[float, float]], h: float) -> list[AxisState]:
        """The observers' states at the readings' time: the prior corrected by the measured angles
        (``readings``: (theta, omega) per assembly; omega only starts an observer)."""
        if self.prior is None:
            return [(theta, omega) + (0.0,) * self.load_order for theta, omega in readings]
        out = []
        for state, (measured, _), gain in zip(self.prior, readings, self.gains(h), strict=True):
            innovation = measured - state[0]
            out.append(tuple(x + g * innovation for x, g in zip(state, gain, strict=True)))
        return out

    def _cycle(self, axis: NominalAxis, state: AxisState, command: float, h: float) -> AxisState:
        """One cycle of one assembly with ``command`` held and the load moving on."""
        if self.load_order == 1:
            theta, omega = axis.step(state[0], state[1], command + state[2], h)
            return theta, omega, state[2]
        delta, slope = state[2], state[3]
        theta, omega = axis.step(state[0], state[1], command + delta + 0.5 * h * slope, h)  # the load's mean
        return theta, omega, delta + h * slope, slope

    def rollout(self, states: Sequence[AxisState], commands: Iterable[tuple[float, float]],
                h: float) -> list[AxisState]:
        """Each assembly's state after the ``commands`` (oldest first), from ``states``."""
        current = list(states)
        for command in commands:
            current = [self._cycle(axis, x, u, h)
                       for axis, x, u in zip(self.axes, current, command, strict=True)]
        return current

    def predict(self, readings: Sequence[tuple[float, float]], in_flight: Iterable[tuple[float, float]],
                h: float) -> list[tuple[float, float]]:
        """The assemblies' (theta, omega) when the next command arrives (no state changes)."""
        return [(x[0], x[1]) for x in self.rollout(self.correct(readings, h), in_flight, h)]

    def commit(self, readings: Sequence[tuple[float, float]], h: float,
               reference: tuple[float, float] = (0.0, 0.0)) -> None:
        """End of a cycle: this reading corrects the observers; ``reference`` (theta_sw, dtheta_sw) of
        this cycle joins the history the readings of later cycles are compared with."""
        self.posterior = self.correct(readings, h)
        if self.measurement_delay:
            self.reference.append(reference)

    def advance(self, applied: tuple[float, float], h: float) -> None:
        """Start of a cycle: the observers move to the next reading's time with the command that acted
        over the cycle since the last one."""
        if self.posterior is not None:
            self.prior = self.rollout(self.posterior, (applied,), h)

    def aligned_regressors(self, y_1: tuple[float, ...],
                           y_2: tuple[float, ...]) -> dict[str, tuple[float, ...]]:
        """The regressors of the readings' time: those of ``len(in flight)`` cycles ago (zero until
        there are that many), and this cycle's joins the line."""
        line = self.regressors
        if not line.maxlen:  # no delay: the regressors of this reading
            return {"Y_1": y_1, "Y_2": y_2}
        oldest = line[0] if len(line) == line.maxlen else ((0.0,) * len(y_1), (0.0,) * len(y_2))
        line.append((y_1, y_2))
        return {"Y_1": oldest[0], "Y_2": oldest[1]}

    def measured_errors(self, inputs: Mapping[str, float], mu_1: float, mu_2: float) -> dict[str, float]:
        """e_1, e_2 and the filtered errors r_i = de_i + mu_i*e_i of the readings (``inputs``: the MRAC's,
        not predicted) against the reference of their time (``measurement_delay`` cycles before; at the
        start, the oldest reference there is)."""
        get = inputs.get
        if self.measurement_delay and self.reference:
            theta_sw, dtheta_sw = self.reference[0]
        else:
            theta_sw, dtheta_sw = float(get("theta_sw", 0.0)), float(get("dtheta_sw", 0.0))
        theta_1, dtheta_1 = float(get("theta_1", 0.0)), float(get("dtheta_1", 0.0))
        theta_2, dtheta_2 = float(get("theta_2", 0.0)), float(get("dtheta_2", 0.0))
        e_1, e_2 = theta_sw - theta_1, theta_1 - theta_2
        return {"e_1": e_1, "e_2": e_2, "r_1_measured": dtheta_sw - dtheta_1 + mu_1 * e_1,
                "r_2_measured": dtheta_1 - dtheta_2 + mu_2 * e_2}
