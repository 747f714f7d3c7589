"""FMI shell of the sampled MRAC (equations in :mod:`.model`)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var, enumeration_parameter
from .model import DEFAULT_GAINS, PHI1_NAMES, PHI2_NAMES, Mrac, MracGains

_INPUTS = ("theta_sw", "dtheta_sw", "ddtheta_sw", "theta_1", "dtheta_1", "theta_2", "dtheta_2",
           "tau_sw_meas", "tau_road_meas")
_PHI1_UNITS = ("N.m.s/rad", "N.m/rad", "N.m", "1", "kg.m2")
_PHI2_UNITS = ("N.m.s/rad", "N.m/rad", "N.m", "1", "1", "N.m.s/rad", "N.m/rad", "N.m", "1", "kg.m2")


def _tunable(minimum: float, maximum: float) -> dict[str, Any]:
    """A gain that may change during a run (:meth:`Mrac.retune`), within [minimum, maximum]."""
    return {"variability": "tunable", "minimum": minimum, "maximum": maximum}


class mrac(ShellSlave):
    description = (
        "Model-reference adaptive controller of the steer-by-wire haptic interface (thesis eqs. 4.11-4.20, "
        "spec section 5) with the rig's modifications: clamped, rate-limited commands with frozen "
        "adaptation, the mixed regressor, noise-aware dead zones and a predictor over the CAN delay "
        "(docs/design/rig_mrac.md; the thesis law is one --set away)."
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
        Var("T_1_demand", "output", "N.m", "torque the control law asks for, before the clamp and rate limit",
            depends_on=_INPUTS),
        Var("T_2_demand", "output", "N.m", "torque the control law asks for, before the clamp and rate limit",
            depends_on=_INPUTS),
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
        Var("k_1", "parameter", "N.m.s/rad", "feedback gain on r_1",
            start=DEFAULT_GAINS["k_1"], **_tunable(1e-3, 30.0)),
        Var("k_2", "parameter", "N.m.s/rad", "feedback gain on r_2",
            start=DEFAULT_GAINS["k_2"], **_tunable(1e-3, 600.0)),
        Var("mu_1", "parameter", "1/s", "filtered-error gain of e_1",
            start=DEFAULT_GAINS["mu_1"], **_tunable(1e-3, 1e4)),
        Var("mu_2", "parameter", "1/s", "filtered-error gain of e_2",
            start=DEFAULT_GAINS["mu_2"], **_tunable(1e-3, 1e4)),
        Var("Gamma_1", "parameter", "1", "adaptation gains of phi1_hat (diagonal of Gamma_1)",
            start=tuple(DEFAULT_GAINS["Gamma_1"]), size=5, **_tunable(0.0, 1e7)),
        Var("Gamma_2", "parameter", "1", "adaptation gains of phi2_hat (diagonal of Gamma_2)",
            start=tuple(DEFAULT_GAINS["Gamma_2"]), size=10, **_tunable(0.0, 1e7)),
        Var("dead_zone_1", "parameter", "rad/s", "adaptation dead zone: phi1_hat adapts only while "
            "|r_1| > it (0: the plain thesis law)", start=DEFAULT_GAINS["dead_zone_1"],
            **_tunable(0.0, 10.0)),
        Var("dead_zone_2", "parameter", "rad/s", "adaptation dead zone: phi2_hat adapts only while "
            "|r_2| > it (0: the plain thesis law)", start=DEFAULT_GAINS["dead_zone_2"],
            **_tunable(0.0, 10.0)),
        Var("noise_factor", "parameter", "1", "noise-aware dead zones: zone_i = max(dead_zone_i, "
            "noise_factor*noise_i), noise_i the measurement noise of r_i estimated online (0: fixed zones)",
            start=DEFAULT_GAINS["noise_factor"], **_tunable(0.0, 100.0)),
        Var("noise_window", "parameter", "s", "averaging time of the noise estimate",
            start=DEFAULT_GAINS["noise_window"]),
        Var("zone_filter_hz", "parameter", "Hz", "the dead zones decide on r_i through this low-pass "
            "(0: on r_i); the update uses r_i", start=DEFAULT_GAINS["zone_filter_hz"]),
        Var("max_zone_1", "parameter", "rad/s", "phi1_hat holds while zone_1 is above this: r_1 rings beyond "
            "measurement noise (a delay, a plant far from nominal), which no estimate explains (1e12: off)",
            start=DEFAULT_GAINS["max_zone_1"]),
        Var("max_zone_2", "parameter", "rad/s", "phi2_hat holds while zone_2 is above this: r_2 rings beyond "
            "measurement noise (a delay, a plant far from nominal), which no estimate explains (1e12: off)",
            start=DEFAULT_GAINS["max_zone_2"]),
        Var("speed_zone_1", "parameter", "1", "zone_1 at least this times the envelope of |dtheta_sw| "
            "(peak, decaying over noise_window): the part of r_1 a fast reference makes through the loop's "
            "lags (0: off)",
            start=DEFAULT_GAINS["speed_zone_1"]),
        Var("speed_zone_2", "parameter", "1", "zone_2 at least this times the envelope of |dtheta_sw| "
            "(peak, decaying over noise_window): the part of r_2 a fast reference makes through the loop's "
            "lags (0: off)",
            start=DEFAULT_GAINS["speed_zone_2"]),
        Var("acceleration_zone_1", "parameter", "s", "zone_1 at least this times the envelope of "
            "|ddtheta_sw| (peak, decaying over noise_window): the lag error grows with the reference's "
            "frequency (0: off)", start=DEFAULT_GAINS["acceleration_zone_1"]),
        Var("acceleration_zone_2", "parameter", "s", "zone_2 at least this times the envelope of "
            "|ddtheta_sw| (peak, decaying over noise_window): the lag error grows with the reference's "
            "frequency (0: off)", start=DEFAULT_GAINS["acceleration_zone_2"]),
        Var("leakage_1", "parameter", "1/s", "leakage (sigma-modification): phi1_hat relaxes towards "
            "phi1_hat_0 at this rate (0: off)", start=DEFAULT_GAINS["leakage_1"]),
        Var("leakage_2", "parameter", "1/s", "leakage (sigma-modification): phi2_hat relaxes towards "
            "phi2_hat_0 at this rate (0: off)", start=DEFAULT_GAINS["leakage_2"]),
        Var("zone_1", "output", "rad/s", "dead zone of phi1_hat in force (noise-aware)"),
        Var("zone_2", "output", "rad/s", "dead zone of phi2_hat in force (noise-aware)"),
        Var("normalisation_1", "parameter", "N.m.s/rad", "normalised update of phi1_hat: each step "
            "divided by m^2 = 1 + h*Y_1^T Gamma_1 Y_1/normalisation_1 (0: off, the plain law)",
            start=DEFAULT_GAINS["normalisation_1"], **_tunable(0.0, 1e4)),
        Var("normalisation_2", "parameter", "N.m.s/rad", "normalised update of phi2_hat: each step "
            "divided by m^2 = 1 + h*Y_2^T Gamma_2 Y_2/normalisation_2 (0: off, the plain law)",
            start=DEFAULT_GAINS["normalisation_2"], **_tunable(0.0, 1e4)),
        Var("saturated_1", "output", "1", "1 while T_1 is clamped to T_1_limit", depends_on=_INPUTS),
        Var("saturated_2", "output", "1", "1 while T_2 is clamped to T_2_limit", depends_on=_INPUTS),
        Var("T_1_limit", "parameter", "N.m", "T_1 clamped to +-T_1_limit (inf: off)",
            start=DEFAULT_GAINS["T_1_limit"], infinite=True),
        Var("T_2_limit", "parameter", "N.m", "T_2 clamped to +-T_2_limit (inf: off)",
            start=DEFAULT_GAINS["T_2_limit"], infinite=True),
        Var("T_1_rate", "parameter", "N.m", "T_1 rate limited to T_1_rate per sample (1e12: off)",
            start=DEFAULT_GAINS["T_1_rate"], infinite=True),
        Var("T_2_rate", "parameter", "N.m", "T_2 rate limited to T_2_rate per sample (1e12: off)",
            start=DEFAULT_GAINS["T_2_rate"], infinite=True),
        Var("pd_rate_margin", "parameter", "1", "k_i*r_i bounded to pd_rate_margin*inertia_i*T_i_rate/"
            "(k_i*h) (1e12: off)", start=DEFAULT_GAINS["pd_rate_margin"], infinite=True),
        Var("command_delay", "parameter", "1", "cycles from command to motor the law predicts over",
            start=DEFAULT_GAINS["command_delay"], type="Integer"),
        Var("measurement_delay", "parameter", "1", "cycles of measurement delay the law predicts over",
            start=DEFAULT_GAINS["measurement_delay"], type="Integer"),
        Var("predictor_cutoff_hz", "parameter", "Hz", "low-pass of the commands the predictor subtracts",
            start=DEFAULT_GAINS["predictor_cutoff_hz"]),
        enumeration_parameter("predictor", (
            ("lowpass", "the commands in flight less their low-pass accelerate the inertias"),
            ("model", "an observer on the nominal plant from the encoder angles, rolled forward"),
        ), "how the assemblies are predicted over the delay", DEFAULT_GAINS["predictor"]),
        Var("observer_hz", "parameter", "Hz", "error poles of the model predictor's observers "
            "[feedback, drive]",
            start=tuple(DEFAULT_GAINS["observer_hz"]), size=2),
        Var("nominal_1", "parameter", ("N.m.s/rad", "N.m/rad", "N.m"), "the model predictor's feedback "
            "assembly [B1, K1, Tsc1] (inertia: inertia_1)", start=tuple(DEFAULT_GAINS["nominal_1"]), size=3),
        Var("nominal_2", "parameter", ("N.m.s/rad", "N.m/rad", "N.m"), "the model predictor's drive "
            "assembly [B2, K2, Tsc2] (inertia: inertia_2)", start=tuple(DEFAULT_GAINS["nominal_2"]), size=3),
        Var("inertia_gate_2", "parameter", "N.m", "the model predictor's drive inertia scheduled on an "
            "on-line estimate, learnt while the command band-passed to inertia_band_hz has an RMS above this "
            "over inertia_window (a drive that rings; 0: off; predictor = model only)",
            start=DEFAULT_GAINS["inertia_gate_2"]),
        Var("inertia_band_hz", "parameter", "Hz", "the inertia estimate's band [high-pass, low-pass]",
            start=tuple(DEFAULT_GAINS["inertia_band_hz"]), size=2),
        Var("inertia_window", "parameter", "s", "averaging time of the inertia estimate's gate",
            start=DEFAULT_GAINS["inertia_window"]),
        Var("inertia_range_2", "parameter", "1", "the scheduled drive inertia kept within [min, max] times "
            "inertia_2", start=tuple(DEFAULT_GAINS["inertia_range_2"]), size=2),
        Var("inertia_tolerance_2", "parameter", "1", "the predictor's drive stays at inertia_2 while the "
            "estimate is within this fraction of it", start=DEFAULT_GAINS["inertia_tolerance_2"]),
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
