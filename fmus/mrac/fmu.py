"""FMI shell of the sampled MRAC (equations in :mod:`.model`)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var, enumeration_parameter
from .model import DEFAULT_GAINS, PHI1_NAMES, PHI2_NAMES, Mrac, MracGains

_INPUTS = ("theta_sw", "dtheta_sw", "ddtheta_sw", "theta_1", "dtheta_1", "theta_2", "dtheta_2",
           "tau_sw_meas", "tau_road_meas")
_PHI1_UNITS = ("N.m.s/rad", "N.m/rad", "N.m", "1", "kg.m2")
_PHI2_UNITS = ("N.m.s/rad", "N.m/rad", "N.m", "1", "1", "N.m.s/rad", "N.m/rad", "N.m", "1", "kg.m2")


class mrac(ShellSlave):
    description = (
        "Model-reference adaptive controller of the steer-by-wire haptic interface (thesis eqs. 4.11-4.20, "
        "appendix E; spec section 5): e_1 = theta_sw - theta_1, e_2 = theta_1 - theta_2, r_i = de_i + "
        "mu_i*e_i, T_1 = k_1*r_1 + Y_1.phi1_hat (computed first, enters Y_2), T_2 = k_2*r_2 + Y_2.phi2_hat, "
        "d(phi_hat)/dt = Gamma*Y^T*r with diagonal Gamma, all estimates starting at phi1_hat_0/phi2_hat_0 "
        "(default 0). Robust modification: an adaptation dead zone on the filtered errors (Slotine & Li, "
        "Applied Nonlinear Control, sec. 8.7; Ioannou & Sun, Robust Adaptive Control, ch. 8): phi_i_hat "
        "adapts only while |r_i| > dead_zone_i (dead_zone_1 = dead_zone_2 = 0: the plain thesis law). "
        "Chosen over sigma-leakage (which made the estimates follow the periodic slalom excitation: worst "
        "movement 28-96 % of the swing) because inside the zone the estimate part of the Lyapunov function "
        "stays constant and outside it decreases as in the thesis. Sampled at the macro step: reads the "
        "measurements, outputs T (direct feedthrough), holds it over the step and advances the estimates by "
        "one explicit Euler step; sgn is the plain sign of the measured velocity. Default gains from "
        "cosim/tuning/sbw_gains.py: k_i = 0.26*I_i/h (k_1 = 3, k_2 = 61 N.m.s/rad: the sampled pole "
        "1 - k*h/I well inside the unit circle at h = 1 ms), mu_i = 0.15/h = 150 1/s (error poles at damping "
        "0.66); Gamma_i = c_i*k/mean(Y_i^2) (the regressor's mean square in the thesis case that excites it "
        "most) with rates c = 1 1/s for the drive entries, 20 1/s for its angle-proportional entries "
        "(theta_1, theta_2, tau_road: they carry the circle's quasi-static road torque), 0.01 for "
        "sgn(dtheta_2) (a negative Tsc2 estimate makes the drive stick), 0.04 1/s for the feedback entries; "
        "dead zones 1.2 x the floor of |r_i| after 1 s that adaptation cannot remove: dead_zone_2 = 0.035 "
        "rad/s (the floor with the true plant parameters held fixed: sampling, held torque, tanh friction), "
        "dead_zone_1 = 0.084 rad/s (the PD-only floor: the reference's velocity jumps at its column-friction "
        "transitions, on which the plain law only ratchets the phi1 estimates; so phi1_hat stays at its "
        "start in the thesis cases and adapts only for larger errors; raised to 0.15 rad/s, above a rig's "
        "encoder noise on r_1). On the rig (docs/design/rig_mrac.md): commands clamped to "
        "T_1_limit/T_2_limit, "
        "adaptation frozen while clamped (anti_windup), drive regressors on the reference trajectory "
        "(regressor='mixed'; 'measured' is the thesis's), rate limited to T_1_rate/T_2_rate with the "
        "feedback part bounded to what that rate delivers (pd_rate_margin), and a predictor over "
        "command_delay/measurement_delay cycles."
    )

    VARIABLES = (
        Var("theta_sw", "input", "rad", "reference steering-wheel angle"),
        Var("dtheta_sw", "input", "rad/s", "reference steering-wheel velocity"),
        Var("ddtheta_sw", "input", "rad/s2", "reference steering-wheel acceleration"),
        Var("theta_1", "input", "rad", "measured feedback assembly angle"),
        Var("dtheta_1", "input", "rad/s", "measured feedback assembly velocity"),
        Var("theta_2", "input", "rad", "measured drive assembly angle"),
        Var("dtheta_2", "input", "rad/s", "measured drive assembly velocity"),
        Var("tau_sw_meas", "input", "N.m", "measured driver torque"),
        Var("tau_road_meas", "input", "N.m", "measured road torque on the drive assembly"),
        Var("T_1", "output", "N.m", "feedback motor torque command", depends_on=_INPUTS),
        Var("T_2", "output", "N.m", "drive motor torque command", depends_on=_INPUTS),
        Var("e_1", "output", "rad", "driver experience error theta_sw - theta_1",
            depends_on=("theta_sw", "theta_1")),
        Var("e_2", "output", "rad", "locked error theta_1 - theta_2", depends_on=("theta_1", "theta_2")),
        Var("r_1", "output", "rad/s", "filtered error de_1 + mu_1*e_1",
            depends_on=("theta_sw", "dtheta_sw", "theta_1", "dtheta_1")),
        Var("r_2", "output", "rad/s", "filtered error de_2 + mu_2*e_2",
            depends_on=("theta_1", "dtheta_1", "theta_2", "dtheta_2")),
        Var("phi1_hat", "output", _PHI1_UNITS, "estimates of phi_1 = [" + ", ".join(PHI1_NAMES) + "]",
            size=5),
        Var("phi2_hat", "output", _PHI2_UNITS, "estimates of phi_2 = [" + ", ".join(PHI2_NAMES) + "]",
            size=10),
        Var("k_1", "parameter", "N.m.s/rad", "feedback gain on r_1", start=DEFAULT_GAINS["k_1"]),
        Var("k_2", "parameter", "N.m.s/rad", "feedback gain on r_2", start=DEFAULT_GAINS["k_2"]),
        Var("mu_1", "parameter", "1/s", "filtered-error gain of e_1", start=DEFAULT_GAINS["mu_1"]),
        Var("mu_2", "parameter", "1/s", "filtered-error gain of e_2", start=DEFAULT_GAINS["mu_2"]),
        Var("Gamma_1", "parameter", "1", "adaptation gains of phi1_hat (diagonal of Gamma_1)",
            start=tuple(DEFAULT_GAINS["Gamma_1"]), size=5),
        Var("Gamma_2", "parameter", "1", "adaptation gains of phi2_hat (diagonal of Gamma_2)",
            start=tuple(DEFAULT_GAINS["Gamma_2"]), size=10),
        Var("dead_zone_1", "parameter", "rad/s", "adaptation dead zone: phi1_hat adapts only while "
            "|r_1| > it (0: the plain thesis law)", start=DEFAULT_GAINS["dead_zone_1"]),
        Var("dead_zone_2", "parameter", "rad/s", "adaptation dead zone: phi2_hat adapts only while "
            "|r_2| > it (0: the plain thesis law)", start=DEFAULT_GAINS["dead_zone_2"]),
        Var("normalisation_1", "parameter", "N.m.s/rad", "normalised update of phi1_hat: each step "
            "divided by m^2 = 1 + h*Y_1^T Gamma_1 Y_1/normalisation_1 (0: off, the plain law)",
            start=DEFAULT_GAINS["normalisation_1"]),
        Var("normalisation_2", "parameter", "N.m.s/rad", "normalised update of phi2_hat: each step "
            "divided by m^2 = 1 + h*Y_2^T Gamma_2 Y_2/normalisation_2 (0: off, the plain law)",
            start=DEFAULT_GAINS["normalisation_2"]),
        Var("saturated_1", "output", "1", "1 while T_1 is clamped to T_1_limit", depends_on=_INPUTS),
        Var("saturated_2", "output", "1", "1 while T_2 is clamped to T_2_limit", depends_on=_INPUTS),
        Var("T_1_limit", "parameter", "N.m", "T_1 clamped to +-T_1_limit (inf: off)",
            start=DEFAULT_GAINS["T_1_limit"]),
        Var("T_2_limit", "parameter", "N.m", "T_2 clamped to +-T_2_limit (inf: off)",
            start=DEFAULT_GAINS["T_2_limit"]),
        Var("T_1_rate", "parameter", "N.m", "T_1 rate limited to T_1_rate per sample (1e12: off)",
            start=DEFAULT_GAINS["T_1_rate"]),
        Var("T_2_rate", "parameter", "N.m", "T_2 rate limited to T_2_rate per sample (1e12: off)",
            start=DEFAULT_GAINS["T_2_rate"]),
        Var("pd_rate_margin", "parameter", "1", "k_i*r_i bounded to pd_rate_margin*inertia_i*T_i_rate/"
            "(k_i*h) (1e12: off)", start=DEFAULT_GAINS["pd_rate_margin"]),
        Var("command_delay", "parameter", "1", "cycles from command to motor the law predicts over",
            start=DEFAULT_GAINS["command_delay"], type="Integer"),
        Var("measurement_delay", "parameter", "1", "cycles of measurement delay the law predicts over",
            start=DEFAULT_GAINS["measurement_delay"], type="Integer"),
        Var("predictor_cutoff_hz", "parameter", "Hz", "low-pass of the commands the predictor subtracts",
            start=DEFAULT_GAINS["predictor_cutoff_hz"]),
        enumeration_parameter("anti_windup", (
            ("freeze", "estimates held while a command is clamped"),
            ("augmented", "augmented error (Karason & Annaswamy)"),
            ("none", "the thesis law"),
        ), "adaptation while a command is clamped", DEFAULT_GAINS["anti_windup"]),
        enumeration_parameter("regressor", (
            ("desired", "on the reference trajectory (Sadegh & Horowitz)"),
            ("measured", "on the measured states (the thesis's)"),
            ("mixed", "drive loop on the reference trajectory (docs/design/rig_mrac.md)"),
        ), "regressors of the adaptation", DEFAULT_GAINS["regressor"]),
        Var("inertia_1", "parameter", "kg.m2", "nominal I1 of the augmented-error filter", start=1.16e-2),
        Var("inertia_2", "parameter", "kg.m2", "nominal I2 of the augmented-error filter", start=0.235),
        Var("phi1_hat_min", "parameter", _PHI1_UNITS, "projection: lower bounds of phi1_hat (-1e12: none)",
            start=tuple(DEFAULT_GAINS["phi1_hat_min"]), size=5),
        Var("phi1_hat_max", "parameter", _PHI1_UNITS, "projection: upper bounds of phi1_hat (1e12: none)",
            start=tuple(DEFAULT_GAINS["phi1_hat_max"]), size=5),
        Var("phi2_hat_min", "parameter", _PHI2_UNITS, "projection: lower bounds of phi2_hat (-1e12: none)",
            start=tuple(DEFAULT_GAINS["phi2_hat_min"]), size=10),
        Var("phi2_hat_max", "parameter", _PHI2_UNITS, "projection: upper bounds of phi2_hat (1e12: none)",
            start=tuple(DEFAULT_GAINS["phi2_hat_max"]), size=10),
        Var("phi1_hat_0", "parameter", _PHI1_UNITS, "initial estimates of phi_1", start=(0.0,) * 5, size=5),
        Var("phi2_hat_0", "parameter", _PHI2_UNITS, "initial estimates of phi_2", start=(0.0,) * 10, size=10),
    )

    def make_model(self, params: dict[str, Any]) -> Mrac:
        return Mrac(MracGains.from_mapping(params))
