"""FMI shell of the steer-by-wire reference model (equations in :mod:`.model`)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, UnitStepError, Var, enumeration_parameter
from .model import DEFAULTS, INPUT_HOLDS, SbwReference

#: the feel parameters that may change during a run (SbwReference.retune), with their bounds
_TUNABLE = {"boost_scale": (0.0, 5.0), "Bsc": (1e-3, 10.0), "Ksc": (0.0, 500.0), "Brack": (0.0, 1e5),
            "Bw": (0.0, 2000.0), "Tv": (-10.0, 10.0)}


def _param(name: str, unit: str, description: str, type: str = "Real", start: Any = None) -> Var:
    default = DEFAULTS[name] if start is None else start
    if isinstance(default, list):
        return Var(name, "parameter", unit, description, start=tuple(default), size=len(default))
    if name in _TUNABLE:
        lo, hi = _TUNABLE[name]
        return Var(name, "parameter", unit, description, start=default, type=type, variability="tunable",
                   minimum=lo, maximum=hi)
    return Var(name, "parameter", unit, description, start=default, type=type)


class _SteppedReference(SbwReference):
    """The plain model, with a blow-up reported the way the shell expects."""

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        try:
            super().step(t, dt, inputs)
        except (FloatingPointError, ValueError, ZeroDivisionError) as exc:
            raise UnitStepError(str(exc)) from exc


class sbw_reference(ShellSlave):
    description = (
        "Reference steering system (the target feel: a hydraulic power steering, spec sbw.md section 3, "
        "thesis eqs. 4.5-4.9): 7 states, odd piecewise-linear boost and friction tables, the CarSim-fit "
        "aligning torque; exact steps on the tables' linear pieces, error-controlled ROS2 sub-steps across "
        "their kinks, tau_sw held per input_hold. Equations and numerics: docs/systems/sbw.md."
    )

    VARIABLES = (
        Var("tau_sw", "input", "N.m", "driver torque on the steering wheel"),
        Var("dtau_sw", "input", "N.m/s", "time derivative of tau_sw (read only if input_hold='derivative')"),
        Var("theta_sw", "output", "rad", "steering wheel angle"),
        Var("dtheta_sw", "output", "rad/s", "steering wheel angular velocity"),
        Var("ddtheta_sw", "output", "rad/s2",
            "steering wheel angular acceleration (slow-manifold value in the stiff friction zone)",
            depends_on=("tau_sw",)),
        Var("ddtheta_sw_mean", "output", "rad/s2",
            "mean steering wheel acceleration over the last macro step (smooth; see model docs)"),
        Var("theta_sp", "output", "rad", "spool valve angle"),
        Var("dtheta_sp", "output", "rad/s", "spool valve angular velocity (column friction argument)"),
        Var("y_rack", "output", "m", "rack displacement"),
        Var("dy_rack", "output", "m/s", "rack velocity"),
        Var("ddy_rack", "output", "m/s2", "rack acceleration"),
        Var("theta_rw", "output", "rad", "road-wheel angle"),
        Var("dtheta_rw", "output", "rad/s", "road-wheel angular velocity"),
        Var("ddtheta_rw", "output", "rad/s2", "road-wheel angular acceleration"),
        Var("theta_tbar", "output", "rad", "torsion bar twist theta_sp - y_rack/Rp"),
        Var("F_boost", "output", "N", "hydraulic boost force on the rack"),
        Var("tau_fb", "output", "N.m", "tire aligning torque resisting the road wheel (mz_sign*Mz)"),
        Var("tau_road", "output", "N.m", "road reaction torque on the drive assembly (= -tau_fb)"),
        Var("tau_fr_sc", "output", "N.m", "steering column dry friction torque"),
        Var("F_fr_rack", "output", "N", "rack friction force"),
        Var("tau_fr_kp", "output", "N.m", "kingpin friction torque"),
        Var("tau_sw_governed", "output", "N.m", "driver torque the governor (wheel_torque_limit) kept from "
            "the model at the last step: what the driver feels as a stiff wheel"),
        _param("Isw", "kg.m2", "steering wheel and column inertia"),
        _param("Bsc", "N.m.s/rad", "spool valve damping"),
        _param("Ksc", "N.m/rad", "spool valve centring stiffness"),
        _param("KT", "N.m/rad", "torsion bar stiffness"),
        _param("Rp", "m", "pinion radius"),
        _param("Mrack", "kg", "rack mass"),
        _param("Brack", "N.s/m", "rack viscous damping"),
        _param("KL", "N.m/rad", "tie-rod / steering linkage stiffness"),
        _param("NL", "m/rad", "rack travel per road-wheel radian"),
        _param("Iw", "kg.m2", "road-wheel inertia about the kingpin"),
        _param("Bw", "N.m.s/rad", "road-wheel viscous damping"),
        _param("Iwy", "kg.m2", "wheel spin inertia (tire-spin term -Iwy*tire_spin^2*theta_rw)"),
        _param("tire_spin", "rad/s", "tire spin speed of the tire-spin term (0: off)"),
        _param("Tv", "N.m/rad2", "spool term +Tv*sgn(theta_sp)*theta_sp^2 on the steering wheel (0: off)"),
        _param("boost_twist", "deg", "boost table breakpoints: torsion bar twist (first 0, increasing)"),
        _param("boost_force", "N", "boost table values at boost_twist (first 0); odd, held beyond"),
        _param("boost_scale", "1", "factor on every boost_force value (steering feel)"),
        _param("wheel_torque_limit", "N.m", "reference governor: the driver torque the model steers on is "
               "limited to the torque whose road wheel holds this at rest, so the road load stays within a "
               "drive motor's authority (1e12: off)"),
        _param("max_acceleration", "rad/s2", "authority-aware trajectory (a command filter): theta_sw, "
               "dtheta_sw, ddtheta_sw(_mean) are the model's steering wheel kept within this acceleration, "
               "max_speed and max_jerk, returning to the model's at trajectory_return_hz (1e12: off)"),
        _param("max_speed", "rad/s", "authority-aware trajectory: steering wheel speed limit (1e12: off)"),
        _param("max_jerk", "rad/s3", "authority-aware trajectory: steering wheel jerk limit (1e12: off)"),
        _param("trajectory_return_hz", "Hz", "authority-aware trajectory: bandwidth of the critically damped "
               "return of the limited wheel to the model's"),
        _param("sc_friction_speed", "rad/s", "column friction breakpoints: dtheta_sp (first 0)"),
        _param("sc_friction_torque", "N.m", "column friction torque at sc_friction_speed; odd, held beyond"),
        _param("rack_friction_speed", "m/s", "rack friction breakpoints: dy_rack (first 0)"),
        _param("rack_friction_force", "N", "rack friction force at rack_friction_speed; odd, held beyond"),
        _param("kp_friction_speed", "rad/s", "kingpin friction breakpoints: dtheta_rw (first 0)"),
        _param("kp_friction_torque", "N.m", "kingpin friction torque at kp_friction_speed; odd, held beyond"),
        _param("Mz0", "N.m", "aligning torque fit Mz3*a^3 - Mz2*a^2 - Mz1*a + Mz0: constant"),
        _param("Mz1", "1", "aligning torque fit: linear coefficient, N.m per mz_angle_unit"),
        _param("Mz2", "1", "aligning torque fit: quadratic coefficient, N.m per mz_angle_unit^2"),
        _param("Mz3", "1", "aligning torque fit: cubic coefficient, N.m per mz_angle_unit^3"),
        enumeration_parameter("mz_angle_unit", ("deg", "rad"), "unit of the fit's road-wheel angle argument",
                              DEFAULTS["mz_angle_unit"]),
        _param("mz_sign", "1", "tau_fb = mz_sign*Mz: -1 restoring (spec), +1 the literal thesis sign"),
        # start: the bundled systems' value, so a host applying no SSP parameter bindings runs them
        enumeration_parameter("input_hold", tuple(zip(INPUT_HOLDS, (
            "line through the last two samples (samples at the step start, FMI semantics)",
            "linear from the previous sample (samples at the step end, Gauss-Seidel)",
            "slope from the dtau_sw input", "held constant"), strict=True)),
            "tau_sw hold over a macro step", "interpolate"),
        _param("max_substep", "s", "largest ROS2 sub-step inside a macro step"),
        _param("tolerance", "rad", "local error tolerance of the sub-steps on angles (0: fixed sub-steps)"),
        _param("rtol", "1", "relative part of the sub-steps' local error tolerance"),
        _param("min_substep", "s", "smallest error-controlled sub-step (bounds the work per macro step)"),
        _param("kink_bisections", "1", "bisections locating a table kink in a sub-step (0: off)",
               "Integer"),
        _param("exact_linear_steps", "1", "a macro step on one linear piece of every table is solved exactly "
               "(matrix exponential; false: ROS2 sub-steps only, the results before this option)", "Boolean"),
    )

    def make_model(self, params: dict[str, Any]) -> SbwReference:
        return _SteppedReference(params)
