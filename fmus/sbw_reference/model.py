"""Reference model of the steer-by-wire haptic interface (spec sbw.md section 3).

The target steering feel: a conventional hydraulic power steering (thesis
eqs. 4.5-4.9, appendix H).  Seven states, all starting at 0::

    theta_sw, dtheta_sw     steering wheel angle and speed
    theta_sp                spool valve angle (first-order state)
    y_rack, dy_rack         rack displacement and speed
    theta_rw, dtheta_rw     road-wheel angle and speed

Equations (``tau_fr_*`` friction tables, ``F_boost`` boost table, all odd)::

    theta_tbar = theta_sp - y_rack/Rp
    dtheta_sp  = dtheta_sw + (Ksc*(theta_sw - theta_sp) - KT*theta_tbar)/Bsc
    ddtheta_sw = (tau_sw - KT*theta_tbar - tau_fr_sc(dtheta_sp) + Tv*sgn(theta_sp)*theta_sp^2)/Isw
    ddy_rack   = (KT/Rp*theta_tbar - Brack*dy_rack - 2*KL/NL*(y_rack/NL - theta_rw)
                  - F_fr_rack(dy_rack) + F_boost(theta_tbar))/Mrack
    ddtheta_rw = (KL*(y_rack/NL - theta_rw) - Bw*dtheta_rw - tau_fr_kp(dtheta_rw) - tau_fb
                  - Iwy*tire_spin^2*theta_rw)/Iw
    tau_fb     = mz_sign*Mz(theta_rw in mz_angle_unit),  Mz(a) = Mz3*a^3 - Mz2*a^2 - Mz1*a + Mz0

(``ddtheta_sw`` is the spec's equation with ``dtheta_sp`` substituted: the
``Bsc`` and ``Ksc`` terms cancel.)

Numerics.  Inside the linear zone of the column friction the model has an
eigenvalue near -1.8e5 1/s, so the step uses an L-stable linearly implicit
scheme: the two-stage Rosenbrock method ROS2 of Verwer, Spee, Blom and
Hundsdorfer (SIAM J. Sci. Comput. 20, 1999; gamma = 1 + 1/sqrt(2); a
W-method, second order for any Jacobian approximation) with the analytic
Jacobian.  The Jacobian's sparsity (column -- rack -- wheel chain) reduces
the 7x7 linear solve to a hand-eliminated 2x2 system, so a sub-step costs two
right-hand-side evaluations and a few dozen float operations in plain Python
scalars.

Step size.  With ``tolerance`` > 0 (default 1e-6 rad) the sub-steps are chosen
by error control: the embedded first-order solution ``x + h*k1`` estimates the
local error, scaled per state (``tolerance`` on the angles; rack and road wheel
scaled by the kinematics, speeds by 1000 1/s; plus ``rtol`` = 1e-4 of the
state's size); a sub-step above the tolerance is redone smaller, and no
sub-step is longer than ``max_substep`` (default 1 ms) or shorter than
``min_substep`` (default 1/16 ms, which bounds the work per macro step).
In the smooth thesis cases that is one or two sub-steps per 1 ms; a
step input, which rings the ~1 kHz column mode, gets many for a few ms.  With
``tolerance = 0`` every macro step is split into ``ceil(dt/max_substep)``
equal sub-steps instead (fixed cost, e.g. for a hard real-time budget).

The tables are piecewise linear, and their kinks matter: a step that enters
the column friction's linear zone with the Jacobian of the saturated side
treats the -1.8e5 1/s eigenvalue explicitly, is pushed back out, and the
solution misses a stick phase (errors of several 1e-3 rad).  So a sub-step
whose stage-2 point or end lies on another linear piece of any table than
its start is redone: the crossing is found by bisection on the step length,
the step goes up to just before the kink and the rest of it is taken with
the slopes of the piece beyond (see :meth:`SbwReference._kinked_substep`).

Input hold.  A co-simulation unit sees ``tau_sw`` only at the macro-step
points.  Holding it constant (``input_hold = "zoh"``) delays the input by
half a step on average: for the slalom at a 1 ms step that costs about 0.8
encoder counts of theta_sw.  Which point a sample belongs to depends on the
master: FMI semantics (FMPy, libcosim, a Jacobi master) deliver the value at
the step's start; a Gauss-Seidel master that steps the driver first (``cosim
run``'s default) delivers the driver's value at the step's *end*.

* ``"extrapolate"`` (default, start-of-step samples): the line through the
  last two samples; error of order ``tau'' * dt^2``.  The first two steps, a
  step after a jump back in time and a step whose newest increment looks like
  a jump (slope more than ``JUMP_RATIO`` times the previous one: a step
  input, a table kink) hold the sample constant, so a step is not overshot.
* ``"interpolate"`` (end-of-step samples, Gauss-Seidel): the line from the
  previous sample to this one, a true first-order hold.
* ``"derivative"``: the sample with the input ``dtau_sw`` as its slope (the
  driver unit outputs its exact derivative); start-of-step samples.

Using ``extrapolate`` under a Gauss-Seidel master (or ``interpolate`` under a
Jacobi one) shifts the input by one macro step.

Accelerations.  ``ddtheta_sw`` is the acceleration at the current state and
input (direct feedthrough from ``tau_sw``; read right after a step, the held
input at the step's end is used).  Inside the stiff column-friction zone the
raw right-hand side is ill-conditioned: it multiplies the state's distance
from the slow manifold by ~1.8e5 1/s (rms error 28 rad/s^2 against a signal of
1.4 in the slalom).  There the output is the slow manifold's acceleration,
from differentiating the quasi-static balance (:meth:`SbwReference.acceleration`;
rms error 0.8, what is left being the physical ~1 kHz column ringing at slip
onsets).  ``ddtheta_sw_mean`` is the mean acceleration over the last macro
step, ``(dtheta_sw(t) - dtheta_sw(t - dt))/dt``: consistent with the sampled
``dtheta_sw``, what a sampled controller that differentiates it would see.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..sbw_common.tables import OddTable, read_csv_table
from .exponential import phi_matrices

_TABLE_DIR = Path(__file__).parent / "tables"
_DEG = math.pi / 180.0
#: gamma of ROS2 (L-stable choice)
ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)

STATE_NAMES = ("theta_sw", "dtheta_sw", "theta_sp", "y_rack", "dy_rack", "theta_rw", "dtheta_rw")
INPUT_HOLDS = ("extrapolate", "interpolate", "derivative", "zoh")
#: a column-friction piece with slope/Isw above this [1/s] is stiff (the linear zone: 1.8e5 1/s)
STIFF_RATE = 1e4
#: the first ROS2 sub-step after a failed exact step, as a fraction of the macro step
FALLBACK_SUBSTEP = 0.125
#: an input increment whose slope exceeds this many times the previous one is a jump, not a trend
JUMP_RATIO = 4.0


def _default_table(file: str) -> tuple[list[float], list[float]]:
    return read_csv_table(_TABLE_DIR / file)


_BOOST = _default_table("boost.csv")
_SC = _default_table("column_friction.csv")
_RACK = _default_table("rack_friction.csv")
_KP = _default_table("kingpin_friction.csv")

#: every parameter with its default (spec sbw.md section 3 table; vectors are lists)
DEFAULTS: dict[str, Any] = {
    "Isw": 6.78e-5,
    "Bsc": 0.356,
    "Ksc": 33.898,
    "KT": 75.797,
    "Rp": 8.0e-3,
    "Mrack": 29.412,
    "Brack": 1.0e4,
    "KL": 48.816e3,
    "NL": 0.11816,
    "Iw": 0.356,
    "Bw": 200.0,
    "Iwy": 0.005,
    "tire_spin": 0.0,
    "Tv": 0.0,
    "boost_twist": list(_BOOST[0]),
    "boost_force": list(_BOOST[1]),
    "boost_scale": 1.0,
    "sc_friction_speed": list(_SC[0]),
    "sc_friction_torque": list(_SC[1]),
    "rack_friction_speed": list(_RACK[0]),
    "rack_friction_force": list(_RACK[1]),
    "kp_friction_speed": list(_KP[0]),
    "kp_friction_torque": list(_KP[1]),
    "Mz0": 7e-5,
    "Mz1": 62.467,
    "Mz2": 0.027,
    "Mz3": 0.3655,
    "mz_angle_unit": "deg",
    "mz_sign": -1.0,
    "input_hold": "extrapolate",
    "max_substep": 1e-3,
    "kink_bisections": 12,
    "tolerance": 1e-6,
    "rtol": 1e-4,
    "min_substep": 1e-3 / 16,
    "exact_linear_steps": True,
    #: N.m, the reference governor (issue 22): the driver torque the model steers on is limited to the
    #: torque whose road wheel holds this at rest (quasi_static_wheel_torque), so the road load asked of
    #: a drive motor stays within its authority; 1e12: off (the FMI model description carries no inf)
    "wheel_torque_limit": 1e12,
    #: the authority-aware trajectory (issue 22, a command filter after Farrell et al., IEEE TAC 2009):
    #: the steering wheel the outputs theta_sw, dtheta_sw, ddtheta_sw(_mean) ask for is kept within this
    #: acceleration [rad/s2], speed [rad/s] and jerk [rad/s3] (what the motors and their rate-aware bounds
    #: can render), and returns to the model's own wheel at trajectory_return_hz; 1e12: off (the model's)
    "max_acceleration": 1e12,
    "max_speed": 1e12,
    "max_jerk": 1e12,
    "trajectory_return_hz": 5.0,
}

_POSITIVE = ("Isw", "Bsc", "Rp", "Mrack", "NL", "Iw", "max_substep", "min_substep", "max_acceleration",
             "max_speed", "max_jerk", "trajectory_return_hz")
_NON_NEGATIVE = ("wheel_torque_limit", "Ksc", "KT", "Brack", "KL", "Bw", "Iwy", "boost_scale", "tolerance",
                 "rtol")


class SbwReference:
    """The reference steering system as a plain stepped model (``outputs``/``step``)."""

    def __init__(self, params: dict[str, Any] | None = None) -> None:
        p = dict(DEFAULTS)
        if params:
            unknown = set(params) - set(DEFAULTS)
            if unknown:
                raise ValueError(f"sbw_reference: unknown parameters {sorted(unknown)}")
            p.update(params)
        for name in _POSITIVE:
            if not float(p[name]) > 0.0:
                raise ValueError(f"sbw_reference: parameter {name} must be > 0, got {p[name]}")
        for name in _NON_NEGATIVE:
            if not float(p[name]) >= 0.0:
                raise ValueError(f"sbw_reference: parameter {name} must be >= 0, got {p[name]}")
        unit = str(p["mz_angle_unit"]).strip()
        if unit not in ("deg", "rad"):
            raise ValueError(f"sbw_reference: mz_angle_unit must be 'deg' or 'rad', got {unit!r}")
        sign = float(p["mz_sign"])
        if sign not in (-1.0, 1.0):
            raise ValueError(f"sbw_reference: mz_sign must be -1 or +1, got {sign}")
        hold = str(p["input_hold"]).strip()
        if hold not in INPUT_HOLDS:
            raise ValueError(f"sbw_reference: input_hold must be one of {INPUT_HOLDS}, got {hold!r}")
        self.params = p
        self.input_hold = hold
        self.max_substep = float(p["max_substep"])

        self.Isw = float(p["Isw"])
        self.Bsc = float(p["Bsc"])
        self.Ksc = float(p["Ksc"])
        self.KT = float(p["KT"])
        self.Rp = float(p["Rp"])
        self.Mrack = float(p["Mrack"])
        self.Brack = float(p["Brack"])
        self.KL = float(p["KL"])
        self.NL = float(p["NL"])
        self.Iw = float(p["Iw"])
        self.Bw = float(p["Bw"])
        self.Tv = float(p["Tv"])
        self.spin_stiffness = float(p["Iwy"]) * float(p["tire_spin"]) ** 2
        self.Mz = (float(p["Mz0"]), float(p["Mz1"]), float(p["Mz2"]), float(p["Mz3"]))
        self.mz_sign = sign
        self.mz_per_rad = 1.0 / _DEG if unit == "deg" else 1.0

        self.boost = OddTable(
            [_DEG * float(x) for x in p["boost_twist"]], p["boost_force"], "boost table"
        ).scaled(float(p["boost_scale"]))
        self.sc_friction = OddTable(p["sc_friction_speed"], p["sc_friction_torque"], "column friction")
        self.rack_friction = OddTable(p["rack_friction_speed"], p["rack_friction_force"], "rack friction")
        self.kp_friction = OddTable(p["kp_friction_speed"], p["kp_friction_torque"], "kingpin friction")

        # the state and the input history (for the extrapolating hold)
        self.x = [0.0] * 7
        self._last_t: float | None = None
        self._last_tau = 0.0
        self._last_slope: float | None = None
        self.substeps_taken = 0
        self.mean_acceleration = 0.0
        self._tau_sample: float | None = None  # the tau_sw sample of the last step
        self._tau_end = 0.0  # the held input at the end of the last step
        self._input_slope = 0.0
        self.kink_splits = 0
        self.kink_trials = 0  # the bisection's trial steps
        self.stage2: tuple[float, ...] = tuple(self.x)
        self._bounds = self._piece_bounds(self.x)
        self._bounds_at = self.x[:]  # the state self._bounds belongs to
        self.kink_bisections = int(p["kink_bisections"])
        self.tolerance = float(p["tolerance"])
        self.rtol = float(p["rtol"])
        self.min_substep = float(p["min_substep"])
        tol = self.tolerance
        #: error scale per state: tolerance on the angles, mapped to the rack and the road wheel by
        #: the kinematics (y ~ Rp*theta, theta_rw ~ y/NL) and to the speeds by 1000 1/s (the column mode)
        self._error_scale = (
            tol, 1e3 * tol, tol, self.Rp * tol, 1e3 * self.Rp * tol, self.Rp / self.NL * tol,
            1e3 * self.Rp / self.NL * tol,
        )
        self._error = 0.0
        self._h_next = self.max_substep
        self._constants = self._substep_constants()
        self.rejected_steps = 0
        flag = p["exact_linear_steps"]
        if isinstance(flag, str):
            if flag.strip().lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"sbw_reference: exact_linear_steps must be true or false, got {flag!r}")
            flag = flag.strip().lower() in ("true", "1")
        self.exact_linear_steps = bool(flag)
        #: (piece bounds, step) -> the exact step's coefficients (see _exact_coefficients)
        self._exact: dict[tuple[tuple[float, ...], float], tuple[Any, ...]] = {}
        self.exact_steps = 0
        #: the governor's bound on the driver torque (inf: off), and the last sample it limited
        self.tau_sw_max = self._governed_torque(float(p["wheel_torque_limit"]))
        self.governed = 0.0
        #: the trajectory limits (inf: off) and the rendered wheel's offset from the model's: angle, speed,
        #: the acceleration of the last step and the offset's acceleration over it
        self.trajectory_limits = tuple(
            math.inf if float(p[name]) >= 1e12 else float(p[name])
            for name in ("max_acceleration", "max_speed", "max_jerk"))
        self.limits_trajectory = any(limit < math.inf for limit in self.trajectory_limits)
        self.trajectory_offset = [0.0, 0.0]
        self.command_acceleration = 0.0
        self.offset_acceleration = 0.0

    #: the feel parameters :meth:`retune` changes during a run (declared ``tunable`` in the FMU)
    TUNABLE = ("boost_scale", "Bsc", "Ksc", "Brack", "Bw", "Tv")
    #: what a retuned model takes over: the states, the input history, the sub-step control, counters
    _CARRIED = ("x", "_last_t", "_last_tau", "_last_slope", "substeps_taken", "mean_acceleration",
                "_tau_sample", "_tau_end", "_input_slope", "kink_splits", "kink_trials", "stage2", "_error",
                "_h_next", "rejected_steps", "exact_steps", "trajectory_offset", "command_acceleration",
                "offset_acceleration")

    def retune(self, params: dict[str, Any]) -> SbwReference:
        """A model with new :attr:`TUNABLE` values and this one's states (its tables and caches rebuilt,
        the parameters checked as at the start: a ``ValueError`` names a refused value)."""
        unknown = set(params) - set(self.TUNABLE)
        if unknown:
            raise ValueError(f"sbw_reference: not tunable during a run: {', '.join(sorted(unknown))}")
        new = type(self)({**self.params, **params})
        for name in self._CARRIED:
            value = getattr(self, name)
            setattr(new, name, list(value) if isinstance(value, list) else value)
        new._bounds = new._piece_bounds(new.x)
        new._bounds_at = new.x[:]
        return new

    # -- the equations ----------------------------------------------------------
    def aligning_torque(self, theta_rw: float) -> tuple[float, float]:
        """``(tau_fb, d tau_fb / d theta_rw)`` with ``theta_rw`` in rad."""
        k = self.mz_per_rad
        a = theta_rw * k
        mz0, mz1, mz2, mz3 = self.Mz
        s = self.mz_sign
        return (
            s * (((mz3 * a - mz2) * a - mz1) * a + mz0),
            s * ((3.0 * mz3 * a - 2.0 * mz2) * a - mz1) * k,
        )

    def derivatives(self, x: Sequence[float], tau_sw: float) -> list[float]:
        """Time derivative of the state ``x`` (order of :data:`STATE_NAMES`)."""
        return list(self._rhs(*x, tau_sw)[:7])

    def _rhs(
        self, th: float, w: float, sp: float, y: float, u: float, rw: float, wrw: float, tau: float
    ) -> tuple[float, ...]:
        """Derivatives plus the table slopes the Jacobian needs."""
        KT = self.KT
        tb = sp - y / self.Rp
        s = w + (self.Ksc * (th - sp) - KT * tb) / self.Bsc
        fsc, a = self.sc_friction.value_and_slope(s)
        fb, b = self.boost.value_and_slope(tb)
        frk, c = self.rack_friction.value_and_slope(u)
        fkp, d = self.kp_friction.value_and_slope(wrw)
        tfb, dtfb = self.aligning_torque(rw)
        NL = self.NL
        twist_l = y / NL - rw
        dw = (tau - KT * tb - fsc + self.Tv * sp * abs(sp)) / self.Isw
        du = (KT / self.Rp * tb - self.Brack * u - 2.0 * self.KL / NL * twist_l - frk + fb) / self.Mrack
        dwrw = (self.KL * twist_l - self.Bw * wrw - fkp - tfb - self.spin_stiffness * rw) / self.Iw
        return w, dw, s, u, du, wrw, dwrw, a, b, c, d, dtfb, s, tb

    def jacobian(self, x: Sequence[float], tau_sw: float = 0.0) -> list[list[float]]:
        """The analytic Jacobian d(derivatives)/dx as a dense 7x7 list (for tests and tools)."""
        th, w, sp, y, u, rw, wrw = x
        a, b, c, d, dtfb = self._rhs(th, w, sp, y, u, rw, wrw, tau_sw)[7:12]
        return self._dense(self._jacobian_entries(sp, a, b, c, d, dtfb))

    @staticmethod
    def _dense(entries: Sequence[float]) -> list[list[float]]:
        """The 7x7 matrix of the chain structure from :meth:`_jacobian_entries`' 14 entries."""
        J21, J22, J23, J24, J31, J33, J34, J53, J54, J55, J56, J74, J76, J77 = entries
        return [
            [0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [J21, J22, J23, J24, 0.0, 0.0, 0.0],
            [J31, 1.0, J33, J34, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0],
            [0.0, 0.0, J53, J54, J55, J56, 0.0],
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0, J74, 0.0, J76, J77],
        ]

    def _jacobian_entries(
        self, sp: float, a: float, b: float, c: float, d: float, dtfb: float
    ) -> tuple[float, ...]:
        Isw, Bsc, Ksc, KT, Rp = self.Isw, self.Bsc, self.Ksc, self.KT, self.Rp
        M, NL, KL, Iw = self.Mrack, self.NL, self.KL, self.Iw
        J21 = -a * Ksc / (Bsc * Isw)
        J22 = -a / Isw
        J23 = (-KT + a * (Ksc + KT) / Bsc + 2.0 * self.Tv * abs(sp)) / Isw
        J24 = KT / Rp * (1.0 - a / Bsc) / Isw
        J31 = Ksc / Bsc
        J33 = -(Ksc + KT) / Bsc
        J34 = KT / (Rp * Bsc)
        J53 = (KT / Rp + b) / M
        J54 = -(KT / Rp + b) / (Rp * M) - 2.0 * KL / (NL * NL * M)
        J55 = -(self.Brack + c) / M
        J56 = 2.0 * KL / (NL * M)
        J74 = KL / (NL * Iw)
        J76 = -(KL + dtfb + self.spin_stiffness) / Iw
        J77 = -(self.Bw + d) / Iw
        return J21, J22, J23, J24, J31, J33, J34, J53, J54, J55, J56, J74, J76, J77

    # -- the integrator -----------------------------------------------------------
    def _ros2_substep_readable(
        self,
        x: list[float],
        h: float,
        tau0: float,
        tau1: float,
        slopes_at: Sequence[float] | None,
        bounds: tuple[float, ...],
    ) -> int:
        """One ROS2 step of size ``h`` in place; ``tau0``/``tau1`` the input at its start/end.

        The readable form of :meth:`_ros2_substep` (which is this step written out, bit for bit
        the same: ``tests/test_sbw_reference.py`` checks it).  The Jacobian is evaluated at the
        start state, or with the table slopes taken at ``slopes_at`` (a predicted state) when
        given (and then with that state's theta_sp, see the NOTE below).  Returns 0 if the
        stage-2 point and the end lie inside ``bounds`` (the linear pieces of the four tables, see
        :meth:`_piece_bounds`), 1 if the end left them, 2 if only the stage-2 point did (kept in
        ``self.stage2``).
        """
        g = ROS2_GAMMA * h
        gg = g * g
        th, w, sp, y, u, rw, wrw = x
        f1, f2, f3, f4, f5, f6, f7, a, b, c, d, dtfb = self._rhs(th, w, sp, y, u, rw, wrw, tau0)[:12]
        if slopes_at is not None:
            a, b, c, d, dtfb = self._slopes(slopes_at)
            # NOTE: from here on the step uses the slope state's theta_sp, not x's (the stage-2
            # point, the result, the error scale), as it always has.  Starting at x's instead is
            # the cleaner ROS2 step and no less accurate against Radau, but it re-draws the rig
            # systems' quantised figures (docs/performance.md, "sbw_reference"), so it is kept.
            sp = slopes_at[2]
        (J21, J22, J23, J24, J31, J33, J34, J53, J54, J55, J56, J74, J76, J77) = self._jacobian_entries(
            sp, a, b, c, d, dtfb
        )
        # elimination of (I - g*J) k = r, J the chain-structured Jacobian (see module docstring)
        D7 = 1.0 - g * J77 - gg * J76
        q7 = gg * J74 / D7
        D5 = 1.0 - g * J55 - gg * J54 - gg * J56 * q7
        q5 = g * J53 / D5
        A22 = 1.0 - g * J22 - gg * J21
        B23 = -g * J23 - gg * J24 * q5
        A32 = -g - gg * J31
        B33 = 1.0 - g * J33 - gg * J34 * q5
        inv_det = 1.0 / (A22 * B33 - B23 * A32)
        gJ21, gJ24, gJ31, gJ34 = g * J21, g * J24, g * J31, g * J34
        gJ54, gJ56, gJ74, gJ76 = g * J54, g * J56, g * J74, g * J76
        ggJ24, ggJ34, ggJ56 = gg * J24, gg * J34, gg * J56

        def solve(r1: float, r2: float, r3: float, r4: float, r5: float, r6: float, r7: float) -> tuple[
            float, float, float, float, float, float, float
        ]:
            # back-substitution through the factored (I - g*J), the same for both stages
            p7 = (r7 + gJ74 * r4 + gJ76 * r6) / D7
            p5 = (r5 + gJ54 * r4 + gJ56 * r6 + ggJ56 * p7) / D5
            S2 = r2 + gJ21 * r1 + gJ24 * r4 + ggJ24 * p5
            S3 = r3 + gJ31 * r1 + gJ34 * r4 + ggJ34 * p5
            k2 = (S2 * B33 - B23 * S3) * inv_det
            k3 = (A22 * S3 - A32 * S2) * inv_det
            k5 = p5 + q5 * k3
            k7 = p7 + q7 * k5
            return r1 + g * k2, k2, k3, r4 + g * k5, k5, r6 + g * k7, k7

        # stage 1
        k1, k2, k3, k4, k5, k6, k7 = solve(f1, f2, f3, f4, f5, f6, f7)

        # stage 2
        stage2 = (th + h * k1, w + h * k2, sp + h * k3, y + h * k4, u + h * k5, rw + h * k6, wrw + h * k7)
        self.stage2 = stage2
        r = self._rhs(*stage2, tau1)
        s_lo, s_hi, tb_lo, tb_hi, u_lo, u_hi, w_lo, w_hi = bounds
        stage2_out = not (
            s_lo <= r[12] < s_hi and tb_lo <= r[13] < tb_hi
            and u_lo <= stage2[4] < u_hi and w_lo <= stage2[6] < w_hi
        )
        l1, l2, l3, l4, l5, l6, l7 = solve(
            r[0] - 2.0 * k1, r[1] - 2.0 * k2, r[2] - 2.0 * k3, r[3] - 2.0 * k4,
            r[4] - 2.0 * k5, r[5] - 2.0 * k6, r[6] - 2.0 * k7,
        )

        h1, h2 = 1.5 * h, 0.5 * h
        x[0] = th + h1 * k1 + h2 * l1
        x[1] = w + h1 * k2 + h2 * l2
        x[2] = sp + h1 * k3 + h2 * l3
        x[3] = y + h1 * k4 + h2 * l4
        x[4] = u + h1 * k5 + h2 * l5
        x[5] = rw + h1 * k6 + h2 * l6
        x[6] = wrw + h1 * k7 + h2 * l7
        if self.tolerance > 0.0:
            # local error of the embedded linearly implicit Euler solution x + h*k1, per state scale
            a = self._error_scale
            r = self.rtol
            e = 0.5 * h * max(
                abs(k1 + l1) / (a[0] + r * abs(th)), abs(k2 + l2) / (a[1] + r * abs(w)),
                abs(k3 + l3) / (a[2] + r * abs(sp)), abs(k4 + l4) / (a[3] + r * abs(y)),
                abs(k5 + l5) / (a[4] + r * abs(u)), abs(k6 + l6) / (a[5] + r * abs(rw)),
                abs(k7 + l7) / (a[6] + r * abs(wrw)),
            )
            if e > self._error:
                self._error = e
        if not self._in_pieces(x, bounds):
            return 1
        return 2 if stage2_out else 0

    def _substep_constants(self) -> tuple[float, ...]:
        """The parameter products :meth:`_ros2_substep` uses, each formed as the readable form forms it."""
        Isw, Bsc, Ksc, KT, Rp = self.Isw, self.Bsc, self.Ksc, self.KT, self.Rp
        M, NL, KL, Iw = self.Mrack, self.NL, self.KL, self.Iw
        mz0, mz1, mz2, mz3 = self.Mz
        return (
            Isw, Bsc, Ksc, KT, Rp, M, NL, KL, Iw, self.Brack, self.Bw, self.Tv, self.spin_stiffness,
            KT / Rp, 2.0 * KL / NL, Bsc * Isw, Ksc + KT, Ksc / Bsc, -(Ksc + KT) / Bsc, KT / (Rp * Bsc),
            Rp * M, 2.0 * KL / (NL * NL * M), 2.0 * KL / (NL * M), KL / (NL * Iw),
            self.mz_per_rad, self.mz_sign, mz0, mz1, mz2, mz3, 3.0 * mz3, 2.0 * mz2,
            # each table's piece through 0 (OddTable.value_and_slope's fast path, inline)
            self.sc_friction.x1, self.sc_friction.k1, self.boost.x1, self.boost.k1,
            self.rack_friction.x1, self.rack_friction.k1, self.kp_friction.x1, self.kp_friction.k1,
            # and the column friction's second piece (where a slip runs), as value_and_slope has it
            *self._second_piece(self.sc_friction),
        )

    @staticmethod
    def _second_piece(table: OddTable) -> tuple[float, float, float]:
        """``(x2, y1, k2)``: the end, start value and slope of the piece from ``x1`` (an empty
        piece, ``x2 = x1``, for a table of two points: beyond ``x1`` it is held)."""
        if len(table.x) < 3:
            return table.x1, 0.0, 0.0
        return table.x[2], table.y[1], table.slopes[2]

    def _ros2_substep(
        self,
        x: list[float],
        h: float,
        tau0: float,
        tau1: float,
        slopes_at: Sequence[float] | None,
        bounds: tuple[float, ...],
    ) -> int:
        """:meth:`_ros2_substep_readable` written out (the hot loop: ``_rhs``, the Jacobian and the
        two back-substitutions inline, the parameters as locals); the same operations in the same
        order, so the same result to the last bit.  Returns 0, 1 or 2 as that method does."""
        (Isw, Bsc, Ksc, KT, Rp, M, NL, KL, Iw, Brack, Bw, Tv, spin,
         KT_Rp, KL2_NL, BscIsw, KscKT, J31, J33, J34, RpM, KL2_NNM, J56, J74,
         mzk, mzs, mz0, mz1, mz2, mz3, mz3_3, mz2_2,
         sc_x1, sc_k1, bo_x1, bo_k1, ra_x1, ra_k1, kp_x1, kp_k1, sc_x2, sc_y1, sc_k2) = self._constants
        sc, boost, rack, kp = self.sc_friction, self.boost, self.rack_friction, self.kp_friction
        g = ROS2_GAMMA * h
        gg = g * g
        th, w, sp, y, u, rw, wrw = x
        # the right-hand side at the start (_rhs)
        tb = sp - y / Rp
        s = w + (Ksc * (th - sp) - KT * tb) / Bsc
        if -sc_x1 < s < sc_x1:
            fsc, a = sc_k1 * s, sc_k1
        elif sc_x1 <= s < sc_x2:  # OddTable.value_and_slope on the second piece, inline
            fsc, a = sc_y1 + sc_k2 * (s - sc_x1), sc_k2
        elif -sc_x2 < s <= -sc_x1:
            fsc, a = -(sc_y1 + sc_k2 * (-s - sc_x1)), sc_k2
        else:
            fsc, a = sc.value_and_slope(s)
        if -bo_x1 < tb < bo_x1:
            fb, b = bo_k1 * tb, bo_k1
        else:
            fb, b = boost.value_and_slope(tb)
        if -ra_x1 < u < ra_x1:
            frk, c = ra_k1 * u, ra_k1
        else:
            frk, c = rack.value_and_slope(u)
        if -kp_x1 < wrw < kp_x1:
            fkp, d = kp_k1 * wrw, kp_k1
        else:
            fkp, d = kp.value_and_slope(wrw)
        am = rw * mzk
        tfb = mzs * (((mz3 * am - mz2) * am - mz1) * am + mz0)
        dtfb = mzs * ((mz3_3 * am - mz2_2) * am - mz1) * mzk
        twist_l = y / NL - rw
        f1 = w
        f2 = (tau0 - KT * tb - fsc + Tv * sp * abs(sp)) / Isw
        f3 = s
        f4 = u
        f5 = (KT_Rp * tb - Brack * u - KL2_NL * twist_l - frk + fb) / M
        f6 = wrw
        f7 = (KL * twist_l - Bw * wrw - fkp - tfb - spin * rw) / Iw
        if slopes_at is not None:
            a, b, c, d, dtfb = self._slopes(slopes_at)
            sp = slopes_at[2]  # as _ros2_substep_readable (see the NOTE there)
        # the Jacobian (_jacobian_entries)
        J21 = -a * Ksc / BscIsw
        J22 = -a / Isw
        J23 = (-KT + a * KscKT / Bsc + 2.0 * Tv * abs(sp)) / Isw
        J24 = KT_Rp * (1.0 - a / Bsc) / Isw
        J53 = (KT_Rp + b) / M
        J54 = -(KT_Rp + b) / RpM - KL2_NNM
        J55 = -(Brack + c) / M
        J76 = -(KL + dtfb + spin) / Iw
        J77 = -(Bw + d) / Iw
        # elimination of (I - g*J) k = r (as _ros2_substep_readable)
        D7 = 1.0 - g * J77 - gg * J76
        q7 = gg * J74 / D7
        D5 = 1.0 - g * J55 - gg * J54 - gg * J56 * q7
        q5 = g * J53 / D5
        A22 = 1.0 - g * J22 - gg * J21
        B23 = -g * J23 - gg * J24 * q5
        A32 = -g - gg * J31
        B33 = 1.0 - g * J33 - gg * J34 * q5
        inv_det = 1.0 / (A22 * B33 - B23 * A32)
        gJ21, gJ24, gJ31, gJ34 = g * J21, g * J24, g * J31, g * J34
        gJ54, gJ56, gJ74, gJ76 = g * J54, g * J56, g * J74, g * J76
        ggJ24, ggJ34, ggJ56 = gg * J24, gg * J34, gg * J56
        # stage 1
        p7 = (f7 + gJ74 * f4 + gJ76 * f6) / D7
        p5 = (f5 + gJ54 * f4 + gJ56 * f6 + ggJ56 * p7) / D5
        S2 = f2 + gJ21 * f1 + gJ24 * f4 + ggJ24 * p5
        S3 = f3 + gJ31 * f1 + gJ34 * f4 + ggJ34 * p5
        k2 = (S2 * B33 - B23 * S3) * inv_det
        k3 = (A22 * S3 - A32 * S2) * inv_det
        k5 = p5 + q5 * k3
        k7 = p7 + q7 * k5
        k1, k4, k6 = f1 + g * k2, f4 + g * k5, f6 + g * k7
        # stage 2: the right-hand side at the stage point (values only)
        th2, w2, sp2, y2, u2, rw2, wrw2 = stage2 = (
            th + h * k1, w + h * k2, sp + h * k3, y + h * k4, u + h * k5, rw + h * k6, wrw + h * k7)
        self.stage2 = stage2
        tb2 = sp2 - y2 / Rp
        s2 = w2 + (Ksc * (th2 - sp2) - KT * tb2) / Bsc
        am = rw2 * mzk
        twist_l = y2 / NL - rw2
        if -sc_x1 < s2 < sc_x1:
            fsc = sc_k1 * s2
        elif sc_x1 <= s2 < sc_x2:
            fsc = sc_y1 + sc_k2 * (s2 - sc_x1)
        elif -sc_x2 < s2 <= -sc_x1:
            fsc = -(sc_y1 + sc_k2 * (-s2 - sc_x1))
        else:
            fsc = sc.value_and_slope(s2)[0]
        fb = bo_k1 * tb2 if -bo_x1 < tb2 < bo_x1 else boost.value_and_slope(tb2)[0]
        frk = ra_k1 * u2 if -ra_x1 < u2 < ra_x1 else rack.value_and_slope(u2)[0]
        fkp = kp_k1 * wrw2 if -kp_x1 < wrw2 < kp_x1 else kp.value_and_slope(wrw2)[0]
        r1 = w2 - 2.0 * k1
        r2 = (tau1 - KT * tb2 - fsc + Tv * sp2 * abs(sp2)) / Isw - 2.0 * k2
        r3 = s2 - 2.0 * k3
        r4 = u2 - 2.0 * k4
        r5 = (KT_Rp * tb2 - Brack * u2 - KL2_NL * twist_l - frk + fb) / M - 2.0 * k5
        r6 = wrw2 - 2.0 * k6
        r7 = (KL * twist_l - Bw * wrw2 - fkp - mzs * (((mz3 * am - mz2) * am - mz1) * am + mz0)
              - spin * rw2) / Iw - 2.0 * k7
        s_lo, s_hi, tb_lo, tb_hi, u_lo, u_hi, w_lo, w_hi = bounds
        stage2_out = not (s_lo <= s2 < s_hi and tb_lo <= tb2 < tb_hi
                          and u_lo <= u2 < u_hi and w_lo <= wrw2 < w_hi)
        p7 = (r7 + gJ74 * r4 + gJ76 * r6) / D7
        p5 = (r5 + gJ54 * r4 + gJ56 * r6 + ggJ56 * p7) / D5
        S2 = r2 + gJ21 * r1 + gJ24 * r4 + ggJ24 * p5
        S3 = r3 + gJ31 * r1 + gJ34 * r4 + ggJ34 * p5
        l2 = (S2 * B33 - B23 * S3) * inv_det
        l3 = (A22 * S3 - A32 * S2) * inv_det
        l5 = p5 + q5 * l3
        l7 = p7 + q7 * l5
        l1, l4, l6 = r1 + g * l2, r4 + g * l5, r6 + g * l7
        h1, h2 = 1.5 * h, 0.5 * h
        x0 = x[0] = th + h1 * k1 + h2 * l1
        x1 = x[1] = w + h1 * k2 + h2 * l2
        x2 = x[2] = sp + h1 * k3 + h2 * l3
        x3 = x[3] = y + h1 * k4 + h2 * l4
        x4 = x[4] = u + h1 * k5 + h2 * l5
        x[5] = rw + h1 * k6 + h2 * l6
        x6 = x[6] = wrw + h1 * k7 + h2 * l7
        if self.tolerance > 0.0:
            # local error of the embedded linearly implicit Euler solution x + h*k1, per state scale
            e0, e1, e2, e3, e4, e5, e6 = self._error_scale
            r = self.rtol
            e = 0.5 * h * max(
                abs(k1 + l1) / (e0 + r * abs(th)), abs(k2 + l2) / (e1 + r * abs(w)),
                abs(k3 + l3) / (e2 + r * abs(sp)), abs(k4 + l4) / (e3 + r * abs(y)),
                abs(k5 + l5) / (e4 + r * abs(u)), abs(k6 + l6) / (e5 + r * abs(rw)),
                abs(k7 + l7) / (e6 + r * abs(wrw)),
            )
            if e > self._error:
                self._error = e
        tb = x2 - x3 / Rp
        s = x1 + (Ksc * (x0 - x2) - KT * tb) / Bsc
        if not (s_lo <= s < s_hi and tb_lo <= tb < tb_hi and u_lo <= x4 < u_hi and w_lo <= x6 < w_hi):
            return 1
        return 2 if stage2_out else 0

    def _slopes(self, x: Sequence[float]) -> tuple[float, float, float, float, float]:
        s, tb, u, wrw = self._table_arguments(x)
        return (
            self.sc_friction.value_and_slope(s)[1],
            self.boost.value_and_slope(tb)[1],
            self.rack_friction.value_and_slope(u)[1],
            self.kp_friction.value_and_slope(wrw)[1],
            self.aligning_torque(x[5])[1],
        )

    def _table_arguments(self, x: Sequence[float]) -> tuple[float, float, float, float]:
        """The arguments of the four tables: dtheta_sp, theta_tbar, dy_rack, dtheta_rw."""
        th, w, sp, y, u, rw, wrw = x
        tb = sp - y / self.Rp
        return w + (self.Ksc * (th - sp) - self.KT * tb) / self.Bsc, tb, u, wrw

    def _in_pieces(self, x: Sequence[float], bounds: tuple[float, ...]) -> bool:
        """Whether the table arguments of state ``x`` lie on the pieces ``bounds`` (as
        :meth:`_piece_bounds` gives them)."""
        s, tb, u, wrw = self._table_arguments(x)
        s_lo, s_hi, tb_lo, tb_hi, u_lo, u_hi, w_lo, w_hi = bounds
        return s_lo <= s < s_hi and tb_lo <= tb < tb_hi and u_lo <= u < u_hi and w_lo <= wrw < w_hi

    def _piece_bounds(self, x: Sequence[float]) -> tuple[float, ...]:
        """The kinks around each table argument of state ``x``: the linear piece it is in."""
        s, tb, u, wrw = self._table_arguments(x)
        return (
            *self.sc_friction.piece_bounds(s),
            *self.boost.piece_bounds(tb),
            *self.rack_friction.piece_bounds(u),
            *self.kp_friction.piece_bounds(wrw),
        )

    def _kinked_substep(
        self,
        x: list[float],
        h: float,
        tau0: float,
        tau1: float,
        budget: int = 3,
        slopes_at: Sequence[float] | None = None,
    ) -> None:
        """A ROS2 sub-step that stops at a table kink and restarts beyond it.

        Between kinks the right-hand side is smooth and ROS2 is second order.
        A Jacobian taken on the wrong side of the stiff column-friction kink
        is much worse than a lost order: entering the linear zone with the
        saturated-side Jacobian treats an eigenvalue of -1.8e5 1/s explicitly
        (a step that only *probes* the zone at its second stage is pushed
        back out, and the solution misses the stick phase altogether).  So
        when the stage-2 point or the end of a step lies on another linear
        piece of any table than the start, the crossing is located by
        bisection on the step length (``kink_bisections`` halvings), the step
        is taken up to just before the kink, and the rest is taken with the
        table slopes of the piece beyond it (ROS2 is a W-method: second order
        for any Jacobian, so this choice only decides stability).  At most
        ``budget`` kinks per sub-step; only the steps that hold a kink pay.
        ``kink_bisections = 0`` switches this off (plain ROS2 sub-steps).

        ``self._bounds`` holds the pieces of the current state (or of
        ``slopes_at``) and is kept up to date.
        """
        start = x[:]
        code = self._ros2_substep(x, h, tau0, tau1, slopes_at, self._bounds)
        if code:
            self._past_kink(x, start, code, h, tau0, tau1, budget, slopes_at)

    def _past_kink(self, x: list[float], start: list[float], code: int, h: float, tau0: float, tau1: float,
                   budget: int, slopes_at: Sequence[float] | None) -> None:
        """The rest of :meth:`_kinked_substep` after its first try from ``start`` left the pieces of
        ``self._bounds`` (``code`` 1 or 2; ``x`` holds that try): bisect, step to the kink, go on."""
        bounds = self._bounds
        ros2 = self._ros2_substep
        if budget <= 0 or self.kink_bisections <= 0:  # kink handling exhausted or switched off
            self._bounds = self._piece_bounds(x)
            return
        self.kink_splits += 1
        beyond: Sequence[float] = x[:] if code == 1 else self.stage2
        lo, hi = 0.0, 1.0
        x_lo: list[float] = start
        dtau = tau1 - tau0
        for _ in range(self.kink_bisections):
            mid = 0.5 * (lo + hi)
            trial = start[:]
            code = ros2(trial, mid * h, tau0, tau0 + dtau * mid, slopes_at, bounds)
            self.kink_trials += 1
            if code == 0:
                lo, x_lo = mid, trial
            else:
                hi = mid
                beyond = trial if code == 1 else self.stage2
        x[:] = x_lo
        self._bounds = self._piece_bounds(beyond)
        self._kinked_substep(x, (1.0 - lo) * h, tau0 + dtau * lo, tau1, budget - 1, beyond)

    def linear_part(self, x: Sequence[float]) -> tuple[list[list[float]], list[float]]:
        """``(L, c)``: the right-hand side on the linear pieces of every table that ``x`` lies in,
        ``f = L x + c + B*tau_sw + n(x)``, without the input and the nonlinear rest ``n``.

        ``n`` is the aligning torque's quadratic and cubic terms (on the road wheel's speed) and
        the spool term ``Tv*sgn(theta_sp)*theta_sp^2`` (on the steering wheel's); ``L`` holds
        the aligning torque's linear term, and ``B`` is ``1/Isw`` on ``dtheta_sw``."""
        s, tb, u, wrw = self._table_arguments(x)
        a, o_a = self.sc_friction.piece_line(s)
        b, o_b = self.boost.piece_line(tb)
        c, o_c = self.rack_friction.piece_line(u)
        d, o_d = self.kp_friction.piece_line(wrw)
        mz0, mz1 = self.Mz[0], self.Mz[1]
        linear_slope = -self.mz_sign * mz1 * self.mz_per_rad  # d/dtheta_rw of mz_sign*(Mz0 - Mz1*a)
        # theta_sp = 0: without the Tv term's slope, which belongs to the rest
        L = self._dense(self._jacobian_entries(0.0, a, b, c, d, linear_slope))
        constant = [0.0, -o_a / self.Isw, 0.0, 0.0, (o_b - o_c) / self.Mrack, 0.0,
                    -(o_d + self.mz_sign * mz0) / self.Iw]
        return L, constant

    def _exact_coefficients(self, x: Sequence[float], h: float) -> tuple[Any, ...]:
        """The exact step over ``h`` on the pieces of ``x`` (see :meth:`_exact_step`):
        ``(E rows, d, u1, u2, u7, v1, v7)``, each a tuple of 7 floats (``E`` 7 of them)."""
        L, constant = self.linear_part(x)
        E, P1, P2 = phi_matrices(L, h, self._error_scale if self.tolerance > 0.0 else None)
        d = tuple(sum(P1[i][j] * constant[j] for j in range(7)) for i in range(7))
        return (
            tuple(tuple(row) for row in E), d,
            tuple(P1[i][1] / self.Isw for i in range(7)), tuple(P2[i][1] / self.Isw for i in range(7)),
            tuple(P1[i][6] / self.Iw for i in range(7)),
            tuple(P2[i][1] / (h * self.Isw) for i in range(7)),
            tuple(P2[i][6] / (h * self.Iw) for i in range(7)),
        )

    def _exact_step(self, x: list[float], h: float, tau0: float, slope: float) -> bool:
        """The step from ``x`` over ``h`` with the input ``tau0 + slope*s``, solved exactly on the
        linear pieces of the tables ``x`` lies in, if the end lies in them too; ``False`` (and
        ``x`` unchanged) if it does not or if the nonlinear rest changes too much over the step.

        On fixed pieces the model is ``x' = L x + c + B*tau + n(x)`` (:meth:`linear_part`), ``n``
        small (the aligning torque's curvature).  The step is the exponential time differencing
        scheme ETD2RK of Cox and Matthews (J. Comput. Phys. 176, 2002): the exact solution with
        ``n`` held at its start value (a predictor ``z``), corrected by ``n`` varying linearly to its
        value at ``z``; the correction is the predictor's error, and must be within the sub-steps'
        error tolerance.  The stiff column mode and the ~167 Hz ringing are part of ``L``: they
        cost nothing here, where ROS2 needs sub-steps of 1/8 ms to follow the ringing.
        """
        key = (self._bounds, h)
        co = self._exact.get(key)
        if co is None:
            if len(self._exact) >= 256:  # a master with varying step sizes: keep the cache small
                self._exact.clear()
            co = self._exact[key] = self._exact_coefficients(x, h)
        E, d, u1, u2, u7, v1, v7 = co
        mzk, mzs = self.mz_per_rad, self.mz_sign
        mz2, mz3 = self.Mz[2], self.Mz[3]
        Tv = self.Tv
        sp, rw = x[2], x[5]
        am = rw * mzk
        n7 = -mzs * (mz3 * am - mz2) * am * am  # the aligning torque's curvature, on the wheel
        n2 = Tv * sp * abs(sp)
        drive = tau0 + n2
        z = [
            row[0] * x[0] + row[1] * x[1] + row[2] * x[2] + row[3] * x[3] + row[4] * x[4]
            + row[5] * x[5] + row[6] * x[6] + di + a1 * drive + a2 * slope + a7 * n7
            for row, di, a1, a2, a7 in zip(E, d, u1, u2, u7, strict=True)
        ]
        am = z[5] * mzk
        dn7 = -mzs * (mz3 * am - mz2) * am * am - n7
        dn2 = Tv * z[2] * abs(z[2]) - n2
        scale, rtol = self._error_scale, self.rtol
        error = 0.0
        for i in range(7):
            correction = v1[i] * dn2 + v7[i] * dn7
            z[i] += correction
            e = abs(correction) / (scale[i] + rtol * abs(z[i]))
            if e > error:
                error = e
        if error > 1.0:
            return False
        # _in_pieces(z, self._bounds), inline: this is the step of 99 % of the macro steps, and the
        # two calls cost 2 us of its ~13 us
        s_lo, s_hi, tb_lo, tb_hi, u_lo, u_hi, w_lo, w_hi = self._bounds
        tb = z[2] - z[3] / self.Rp
        s = z[1] + (self.Ksc * (z[0] - z[2]) - self.KT * tb) / self.Bsc
        if not (s_lo <= s < s_hi and tb_lo <= tb < tb_hi and u_lo <= z[4] < u_hi and w_lo <= z[6] < w_hi):
            return False
        x[:] = z
        self.exact_steps += 1
        return True

    def held_input(self, t: float, dt: float, inputs: dict[str, Any]) -> tuple[float, float]:
        """``(tau at t, slope)``: the input over the step from ``t`` to ``t + dt`` as a line.

        ``extrapolate`` (the sample belongs to the step's start, FMI semantics as in FMPy and
        libcosim): the line through the last two samples, unless the newest increment looks like
        a jump (its slope more than :data:`JUMP_RATIO` times the one before, as at a step or a
        table kink), then constant for this step, so a step input is held, not overshot.
        ``interpolate`` (the sample belongs to the step's end, as a Gauss-Seidel master delivers
        an upstream unit's output): the line from the previous sample to this one.
        ``derivative``: the sample and the input ``dtau_sw`` as its slope.  ``zoh``: constant.
        The first step (and a step after a jump back in time) holds the sample constant.
        """
        raw = float(inputs["tau_sw"])
        tau = self.govern(raw) if self.tau_sw_max < math.inf else raw
        self.governed = raw - tau
        hold = self.input_hold
        if hold == "zoh":
            return tau, 0.0
        if hold == "derivative":
            return tau, (float(inputs.get("dtau_sw", 0.0)) if tau == raw else 0.0)
        last_t, last_tau = self._last_t, self._last_tau
        self._last_t, self._last_tau = t, tau
        if last_t is None or not t > last_t:
            self._last_slope = None
            return tau, 0.0
        if hold == "interpolate":
            return last_tau, (tau - last_tau) / dt
        slope = (tau - last_tau) / (t - last_t)
        previous = self._last_slope
        self._last_slope = slope
        if previous is None or abs(slope) > JUMP_RATIO * abs(previous) + 1e-9:
            return tau, 0.0
        return tau, slope

    def _adaptive_steps(self, x: list[float], dt: float, tau0: float, slope: float) -> None:
        """Sub-steps with error control: the embedded first-order solution ``x + h*k1`` of ROS2
        estimates the local error (scaled per state, see ``tolerance``); a step above 1 is
        redone with a smaller ``h`` (but not below ``min_substep``: a real-time bound on the
        work per macro step), the next one grows by at most 5x, never beyond ``max_substep``.
        """
        done = 0.0
        h = min(self._h_next, self.max_substep, dt)
        h_min = min(self.min_substep, dt)
        ros2 = self._ros2_substep
        while done < dt:
            left = dt - done
            if h >= left or left - h < 0.01 * h:
                h = left
            start = x[:]
            bounds = self._bounds
            self._error = 0.0
            # _kinked_substep(x, h, ...), its first try inline
            t0, t1 = tau0 + slope * done, tau0 + slope * (done + h)
            code = ros2(x, h, t0, t1, None, bounds)
            if code:
                self._past_kink(x, start, code, h, t0, t1, 3, None)
            error = self._error
            factor = 0.9 * error ** -0.5 if error > 0.0 else 5.0
            # a last piece under 1.01*h_min is taken whole (h = left above): rejecting it would only
            # stretch h_min back to it again, forever, so it is accepted like a step at h_min
            if error > 1.0 and h > h_min and not (h == left and left < 1.01 * h_min):
                x[:] = start
                self._bounds = bounds
                h = max(h * max(0.1, factor), h_min)
                self.rejected_steps += 1
                continue
            done += h
            self.substeps_taken += 1
            h_new = max(h * min(5.0, factor), h_min)
            if h < left:  # not cut short by the end of the macro step
                self._h_next = min(h_new, self.max_substep)
            else:
                self._h_next = min(max(h_new, self._h_next), self.max_substep)
            h = self._h_next

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        """Advance the state from ``t`` to ``t + dt`` with the held input (see module docstring)."""
        if not dt > 0.0:
            if dt == 0.0:
                return
            raise ValueError(f"sbw_reference: step size must be >= 0, got {dt}")
        tau0, slope = self.held_input(t, dt, inputs)
        x = self.x
        speed_before = x[1]
        if x != self._bounds_at:
            # else the pieces of the last step's end are still in self._bounds: a sub-step leaves
            # the pieces of its end there (or of the state beyond a kink, which its end lies in)
            self._bounds = self._piece_bounds(x)
        sub = self._kinked_substep
        if self.tolerance <= 0.0:
            n = max(1, math.ceil(dt / self.max_substep - 1e-9))
            h = dt / n
            for i in range(n):
                sub(x, h, tau0 + slope * (i * h), tau0 + slope * ((i + 1) * h))
            self.substeps_taken += n
        elif not (self.exact_linear_steps and self._exact_step(x, dt, tau0, slope)):
            if self.exact_linear_steps:
                # the exact solution left the pieces within the step (or its rest grew): a kink
                # lies ahead, which a long first ROS2 sub-step can step over unseen
                self._h_next = min(self._h_next, FALLBACK_SUBSTEP * dt)
            self._adaptive_steps(x, dt, tau0, slope)
        self.mean_acceleration = (x[1] - speed_before) / dt
        if self.limits_trajectory:
            self._limit_trajectory(dt, speed_before)
        self._tau_sample = float(inputs["tau_sw"])
        self._tau_end = tau0 + slope * dt
        self._input_slope = slope
        for v in x:
            if not -1e6 < v < 1e6:  # also catches NaN
                raise FloatingPointError(self._blow_up_message(t + dt, tau0 + slope * dt))
        self._bounds_at = x[:]

    def _limit_trajectory(self, dt: float, speed_before: float) -> None:
        """One step of the authority-aware trajectory (a command filter, Farrell et al. 2009).

        The rendered wheel is the model's plus an offset (d, v): its acceleration over the step is the
        model's mean acceleration plus the offset's return ``-w^2*d - 2*w*v`` (critically damped at
        ``trajectory_return_hz``), limited to +-max_acceleration, to within max_jerk*dt of the last
        step's and to a speed within +-max_speed.  The offset takes what is left out.  While the offset
        is 0 and the model's wheel is within the limits, the offset's acceleration is exactly 0: the
        outputs are the model's, to the bit.
        """
        a_max, v_max, j_max = self.trajectory_limits
        d, v = self.trajectory_offset
        a_model = self.mean_acceleration
        w = 2.0 * math.pi * float(self.params["trajectory_return_hz"])
        wanted = a_model - w * w * d - 2.0 * w * v
        last = self.command_acceleration
        a = min(a_max, last + j_max * dt, max(-a_max, last - j_max * dt, wanted))
        speed = speed_before + v + dt * a
        if speed > v_max or speed < -v_max:
            a = (math.copysign(v_max, speed) - speed_before - v) / dt
        offset_acceleration = a - a_model
        v_new = v + dt * offset_acceleration
        self.trajectory_offset = [d + 0.5 * dt * (v + v_new), v_new]
        self.command_acceleration = a
        self.offset_acceleration = offset_acceleration

    # -- diagnosis of a blow-up ------------------------------------------------------
    def wheel_restoring_range(self) -> tuple[tuple[float, float] | None, tuple[float, float] | None]:
        """The peaks of the road wheel's restoring torque ``tau_fb + Iwy*tire_spin^2*theta_rw``.

        ``(negative side, positive side)``, each ``(theta_rw [rad], torque [N.m])`` of the first
        angle from 0 where its slope vanishes (the CarSim fit peaks at 7.57 deg, 316 N.m), or
        ``None`` if it keeps rising on that side (or is not restoring at 0).  Beyond a peak the
        wheel's stiffness to ground is negative: the linearised model has a positive eigenvalue
        and a rack force above the peak torque has no equilibrium at all.
        """
        mz0, mz1, mz2, mz3 = self.Mz
        k, s, spin = self.mz_per_rad, self.mz_sign, self.spin_stiffness
        # d/dtheta (tau_fb + spin*theta) = s*k*(3*mz3*a^2 - 2*mz2*a - mz1) + spin, a = k*theta
        qa, qb, qc = 3.0 * s * k * mz3, -2.0 * s * k * mz2, spin - s * k * mz1
        if not qc > 0.0:  # not restoring at 0: no restoring range
            return None, None
        if qa == 0.0:
            roots = [-qc / qb] if qb != 0.0 else []
        else:
            disc = qb * qb - 4.0 * qa * qc
            root = math.sqrt(disc) if disc >= 0.0 else math.nan
            roots = [] if disc < 0.0 else [(-qb - root) / (2.0 * qa), (-qb + root) / (2.0 * qa)]
        angles = [a / k for a in roots]
        sides: list[tuple[float, float] | None] = []
        for positive in (False, True):
            side = [a for a in angles if (a > 0.0) == positive and a != 0.0]
            if not side:
                sides.append(None)
                continue
            a = min(side, key=abs)
            sides.append((a, self.aligning_torque(a)[0] + spin * a))
        return sides[0], sides[1]

    def _governed_torque(self, wheel_torque: float) -> float:
        """The driver torque whose road wheel holds ``wheel_torque`` at rest (inf for >= 1e12: off).

        :meth:`quasi_static_wheel_torque` rises with the driver torque (the boost table is odd and
        non-decreasing), so bisection finds it; the side of negative torques is its mirror."""
        if wheel_torque >= 1e12:
            return math.inf
        lo, hi = 0.0, 1.0
        while self.quasi_static_wheel_torque(hi) < wheel_torque:
            hi *= 2.0
            if hi > 1e6:
                return math.inf
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            if self.quasi_static_wheel_torque(mid) < wheel_torque:
                lo = mid
            else:
                hi = mid
        return lo

    def govern(self, tau_sw: float) -> float:
        """The driver torque the model steers on: ``tau_sw`` within +-:attr:`tau_sw_max` (the governor)."""
        limit = self.tau_sw_max
        if tau_sw > limit:
            return limit
        if tau_sw < -limit:
            return -limit
        return tau_sw

    def quasi_static_wheel_torque(self, tau_sw: float) -> float:
        """The torque the linkage puts on the road wheel at rest under a constant ``tau_sw``.

        At rest every friction is 0: theta_tbar = tau_sw/KT, the rack balance gives
        2*KL/NL*(y/NL - theta_rw) = tau_sw/Rp + F_boost(tau_sw/KT), so the wheel must hold
        NL/2*(tau_sw/Rp + F_boost(tau_sw/KT)) (for Tv = 0).
        """
        return 0.5 * self.NL * (tau_sw / self.Rp + self.boost(tau_sw / self.KT))

    def _blow_up_message(self, t: float, tau_sw: float) -> str:
        """Which state blew up, when, and the likely cause (physical or numerical)."""
        states = ", ".join(f"{name}={v:.6g}" for name, v in zip(STATE_NAMES, self.x, strict=True))
        head = f"sbw_reference: state blew up at t={t:.6g} s ({states})"
        if not self.spin_stiffness - self.mz_sign * self.mz_per_rad * self.Mz[1] > 0.0:
            return (f"{head}. Likely cause (physical): the aligning torque is not restoring "
                    f"(mz_sign={self.mz_sign:g}, mz_angle_unit={self.params['mz_angle_unit']}): "
                    "d tau_fb/d theta_rw < 0 at 0 gives the road wheel a negative stiffness.")
        demand = self.quasi_static_wheel_torque(tau_sw)
        negative, positive = self.wheel_restoring_range()
        peak = positive if demand >= 0.0 else negative
        if peak is not None and abs(demand) > abs(peak[1]):
            return (
                f"{head}. Likely cause (physical, not the integrator): the driver torque "
                f"tau_sw={tau_sw:.4g} N.m with boost_scale={float(self.params['boost_scale']):g} asks the "
                f"road wheel for NL/2*(tau_sw/Rp + F_boost(tau_sw/KT)) = {demand:.4g} N.m at rest, more than "
                f"the peak {peak[1]:.4g} N.m of the aligning-torque fit (at theta_rw = "
                f"{peak[0] / _DEG:.4g} deg; the fit is valid only up to it, spec sbw.md 3.2). Beyond the "
                "peak the fit's slope is negative, the linearised model has a positive eigenvalue and "
                "the road wheel runs away: lower tau_sw or boost_scale."
            )
        if peak is not None:
            return (f"{head}. No quasi-static cause: tau_sw={tau_sw:.4g} N.m asks the road wheel for "
                    f"{demand:.4g} N.m at rest, below the aligning-torque fit's peak {peak[1]:.4g} N.m (at "
                    f"theta_rw = {peak[0] / _DEG:.4g} deg). Possible causes: a transient carried the road "
                    "wheel past that peak, where the fit's slope is negative (a positive eigenvalue), or a "
                    "numerical failure (try a smaller min_substep / tolerance).")
        return f"{head}. Cause unknown (numerical?): try a smaller min_substep / tolerance."

    # -- outputs -------------------------------------------------------------------
    def acceleration(self, tau: float, slope: float, rates: tuple[float, ...] | None = None) -> float:
        """ddtheta_sw at the current state for the input ``tau`` changing at ``slope`` [N.m/s].

        On a stiff piece of the column friction (slope a with a/Isw > :data:`STIFF_RATE`, the
        linear zone) the raw right-hand side multiplies the state's distance from the slow
        manifold by a/Isw (1.8e5 1/s): there the acceleration of the slow manifold is returned,
        from differentiating the quasi-static balance a*dtheta_sp = tau - KT*theta_tbar + ...:
        ddtheta_sw = d(dtheta_sp)/dt - d/dt[(Ksc*(theta_sw - theta_sp) - KT*theta_tbar)/Bsc].
        Elsewhere (saturated friction: no stiffness) the raw right-hand side.
        """
        th, w, sp, y, u, rw, wrw = self.x
        if rates is None:
            rates = self._rhs(th, w, sp, y, u, rw, wrw, tau)
        a = rates[7]
        if not a > STIFF_RATE * self.Isw:
            return rates[1]
        s = rates[2]
        dtb = s - u / self.Rp
        ds = (slope - self.KT * dtb + 2.0 * self.Tv * abs(sp) * s) / a
        return ds - (self.Ksc * (w - s) - self.KT * dtb) / self.Bsc

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, float]:
        """Every output at the current state.

        The input the feedthrough outputs see: the held input at the end of the last step
        while ``tau_sw`` is still the sample that step used (a master reading outputs right
        after a step); a new sample set since then is taken as the value at ``t``.
        """
        tau = float(inputs.get("tau_sw", 0.0))
        if self._tau_sample is not None and tau == self._tau_sample:
            tau = self._tau_end
        elif self.tau_sw_max < math.inf:
            tau = self.govern(tau)
        th, w, sp, y, u, rw, wrw = self.x
        rates = self._rhs(th, w, sp, y, u, rw, wrw, tau)
        s, du, dwrw, tb = rates[2], rates[4], rates[6], rates[13]
        dw = self.acceleration(tau, self._input_slope, rates)
        tfb = self.aligning_torque(rw)[0]
        mean = self.mean_acceleration
        if self.limits_trajectory:  # the wheel the motors can render (the model's states unchanged)
            d, v = self.trajectory_offset
            th, w, mean = th + d, w + v, self.command_acceleration
            if d or v or self.offset_acceleration:
                a_max = self.trajectory_limits[0]
                dw = min(a_max, max(-a_max, dw + self.offset_acceleration))
        return {
            "theta_sw": th,
            "dtheta_sw": w,
            "ddtheta_sw": dw,
            "ddtheta_sw_mean": mean,
            "theta_sp": sp,
            "dtheta_sp": s,
            "y_rack": y,
            "dy_rack": u,
            "ddy_rack": du,
            "theta_rw": rw,
            "dtheta_rw": wrw,
            "ddtheta_rw": dwrw,
            "theta_tbar": tb,
            "F_boost": self.boost(tb),
            "tau_fb": tfb,
            "tau_road": -tfb,
            "tau_fr_sc": self.sc_friction(s),
            "F_fr_rack": self.rack_friction(u),
            "tau_fr_kp": self.kp_friction(wrw),
            "tau_sw_governed": self.governed,
        }
