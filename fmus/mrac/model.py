"""Model-reference adaptive controller of the steer-by-wire haptic interface.

Spec section 5 (thesis eqs. (4.11)-(4.20), appendix E)::

    e_1 = theta_sw - theta_1          r_1 = de_1 + mu_1*e_1
    e_2 = theta_1  - theta_2          r_2 = de_2 + mu_2*e_2
    Y_1 = [dtheta_1, theta_1, sgn(dtheta_1), -tau_sw, ddtheta_sw + mu_1*de_1]
    Y_2 = [-dtheta_1, -theta_1, -sgn(dtheta_1), tau_sw, T_1,
           dtheta_2, theta_2, sgn(dtheta_2), -tau_road, mu_2*de_2]
    T_1 = k_1*r_1 + Y_1 . phi1_hat     (computed first: it enters Y_2)
    T_2 = k_2*r_2 + Y_2 . phi2_hat
    d phi1_hat/dt = Gamma_1 * Y_1^T * r_1,   d phi2_hat/dt = Gamma_2 * Y_2^T * r_2

with ``phi_1 = [B1, K1, Tsc1, alpha1, I1]`` and ``phi_2 = [(I2/I1)*B1,
(I2/I1)*K1, (I2/I1)*Tsc1, (I2/I1)*alpha1, I2/I1, B2, K2, Tsc2, alpha2, I2]``
the true values the estimates stand for.

Robust modification (off with ``dead_zone_1 = dead_zone_2 = 0``: then the
plain thesis law above): an adaptation dead zone on the filtered errors,
``d phi_i_hat/dt = Gamma_i * Y_i^T * r_i`` while ``|r_i| > dead_zone_i`` and 0
otherwise (the switching dead zone: Slotine & Li, Applied Nonlinear Control,
sec. 8.7 on robustness; Ioannou & Sun, Robust Adaptive Control, ch. 8).
Outside the zone the thesis's Lyapunov function decreases as before
(dV/dt = -k_1*r_1^2 - k_2*r_2^2); inside it the estimate part of V is
constant, so the estimates cannot learn the part of the error that no
parameter explains (the sampling and friction-model floor) and settle.

Normalised update (off with ``normalisation_1 = normalisation_2 = 0``): each loop's step is divided by
``m_i^2 = 1 + h*Y_i^T Gamma_i Y_i / normalisation_i`` (the normalised gradient law, Ioannou & Sun, Robust
Adaptive Control, ch. 4 and 8).  ``h*Y^T Gamma Y`` [N.m.s/rad] is the torque the next sample's T gets
per unit r from one update, a gain in parallel with k_i; the plain sampled law is stable only while it
stays below about ``2*I_i/h``, and a driver-torque step (regressor entries T_1, mu_2*de_2, velocities
large for a few ms) took it far beyond that (phi2_hat diverged within 3 ms of a 0.7 N.m step).  With the
normalisation that gain is below ``normalisation_i`` whatever the regressor.

Sampled-data controller (the rig's loop): at each macro step it reads the
measurements, computes ``T_1``, ``T_2`` (direct feedthrough), the plant holds
them over the step, and the estimates advance by one explicit Euler step of
the adaptation law (``phi_hat += h * Gamma * Y^T * r``, evaluated at the
sample).  ``de_1 = dtheta_sw - dtheta_1`` and ``de_2 = dtheta_1 - dtheta_2``
come from the measured velocities; ``sgn`` is the plain sign (sgn(0) = 0).

On the rig (docs/design/rig_mrac.md): the commands are clamped to ``T_i_limit`` and rate limited to
``T_i_rate`` per sample (defaults: the rig's motors and safety layer), the feedback part ``k_i*r_i`` is
bounded to ``pd_rate_margin*inertia_i*T_i_rate/(k_i*h)`` (the torque the rate limit delivers within
the loop's time constant ``inertia_i/k_i``; beyond it a rate-limited loop overshoots into a growing
limit cycle), each loop's estimates hold while its command is clamped or its feedback part bounded,
and with ``command_delay``/``measurement_delay`` > 0 the law acts on the states predicted over that
delay with the commands still in flight (a Smith-style predictor; ``predictor = "model"``: observers on
the nominal plant rolled forward, :mod:`.delay_predictor`, which then also reports and adapts on the
measured errors at the readings' time).  ``T_1_demand``/``T_2_demand`` are
the law's requests before the clamp and the rate limit (what a safety layer watches, issue 22).

Run-time deps: stdlib only.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields
from operator import is_
from typing import Any

from ..shell import UnitStepError
from .delay_predictor import NominalAxis, StatePredictor
from .inertia_estimator import InertiaEstimator

#: names of the estimates in spec order (the thesis's parameter vectors)
PHI1_NAMES = ("B1", "K1", "Tsc1", "alpha1", "I1")
PHI2_NAMES = ("I2/I1*B1", "I2/I1*K1", "I2/I1*Tsc1", "I2/I1*alpha1", "I2/I1",
              "B2", "K2", "Tsc2", "alpha2", "I2")

#: the gains chosen by cosim/tuning/sbw_gains.py (see its docstring for how)
DEFAULT_GAINS: dict[str, Any] = {
    "k_1": 3.0,
    "k_2": 61.0,
    "mu_1": 150.0,
    "mu_2": 150.0,
    "Gamma_1": (26.9, 3.07, 0.12, 0.156, 0.000422),
    "Gamma_2": (13700.0, 104000.0, 61.0, 79.3, 13300.0, 13900.0, 108000.0, 0.61, 4.15, 490.0),
    # rad/s: cosim/tuning/sbw_gains.py gives 0.084 (1.2 x the ideal floor); raised above the rig's
    # quantisation noise bound of r_1 (velocity from counts: about 0.11 rad/s), so that phi1_hat does
    # not random-walk on a rig; in the thesis cases |r_1| stays below 0.084 anyway (phi1_hat stays at
    # 0 with either value: every thesis figure is unchanged, docs/design/rig_mrac.md)
    "dead_zone_1": 0.15,
    "dead_zone_2": 0.035,  # rad/s
    #: the noise-aware dead zone: zone_i = max(dead_zone_i, noise_factor * sigma_i), sigma_i the
    #: measurement noise of r_i estimated online (0: off, the fixed zones)
    "noise_factor": 6.0,
    "noise_window": 0.5,  # s, the averaging time of the noise estimate
    #: Hz, the zone decides on r_i through this low-pass (0: on r_i itself); the update uses r_i
    "zone_filter_hz": 50.0,
    #: rad/s, a loop's adaptation holds while its noise-aware zone is above this: r_i then rings (the
    #: loop's unmodelled dynamics, a delay or a plant far from nominal), which no estimate can explain
    #: and which the update would follow (1e12: off)
    "max_zone_1": 1e12,
    "max_zone_2": 1e12,
    #: the zones grow to speed_zone_i times the envelope of |dtheta_sw| (peak, decaying over
    #: noise_window): the part of r_i that a fast reference makes through the loop's delays and lags,
    #: which no estimate explains (a dead zone scaled to the excitation; 0: off)
    "speed_zone_1": 0.0,
    "speed_zone_2": 0.0,
    #: s, the zones grow to acceleration_zone_i times the envelope of |ddtheta_sw| (peak, decaying over
    #: noise_window): the lag error grows with the reference's frequency, not only its speed (r_i through a
    #: loop of lag tau is about tau*(ddtheta + mu_i*dtheta)); a frequency-aware dead zone (0: off)
    "acceleration_zone_1": 0.0,
    "acceleration_zone_2": 0.0,
    #: 1/s, leakage (sigma-modification, Ioannou & Sun ch. 8): every sample each estimate of loop i relaxes
    #: towards its start value phi_i_hat_0 at this rate, d phi_hat/dt = ... - leakage_i*(phi_hat - phi_hat_0)
    #: (0: off)
    "leakage_1": 0.0,
    "leakage_2": 0.0,
    "normalisation_1": 1.2,  # N.m.s/rad
    "normalisation_2": 24.0,  # N.m.s/rad
    "T_1_limit": 5.0,  # N.m, the rig's feedback motor
    "T_2_limit": 70.0,  # N.m, the rig's drive motor
    # N.m per sample: the rig's safety layer (hil/configs/*.toml t1_rate, t2_rate); in the thesis cases
    # the commands change by at most 0.10 / 0.81 N.m per sample, so the rate limit never acts there
    "T_1_rate": 0.5,
    "T_2_rate": 7.0,
    # the feedback part k_i*r_i bounded to pd_rate_margin * inertia_i * T_i_rate / (k_i*h): the torque
    # the rate limit delivers within the loop's time constant inertia_i/k_i (docs/design/rig_mrac.md,
    # "Rate limits"); 1.93 / 27 N.m with the defaults, against at most 0.21 / 2.4 N.m in the thesis cases
    "pd_rate_margin": 1.0,
    # cycles between the command and the motor, and of the measurements (the rig's CAN path); > 0: the
    # law acts on the states predicted over that delay with the commands in flight
    "command_delay": 0,
    "measurement_delay": 0,
    "predictor_cutoff_hz": 5.0,  # Hz, low-pass of the commands: the load the predictor leaves out
    #: how the assemblies are predicted over the delay: "lowpass" (the commands less their low-pass
    #: accelerate the inertias) or "model" (an observer on the nominal plant from the encoder angles,
    #: rolled forward through the commands in flight: fmus/mrac/delay_predictor.py)
    "predictor": "lowpass",
    #: Hz, the model predictor's observer poles [feedback, drive] (chosen by measurement: docs/sbw_rig.md)
    "observer_hz": (11.0, 12.0),
    #: the model predictor's nominal assemblies [B, K, Tsc] (spec sbw.md table 5.1; I: inertia_1/2)
    "nominal_1": (0.19, 0.0, 0.1),
    "nominal_2": (0.6, 1.0, 0.5),
    #: N.m, the drive predictor's inertia scheduled on an on-line estimate of the drive's (fmus/mrac/
    #: inertia_estimator.py), learnt while the command band-passed to inertia_band_hz has an RMS above this
    #: over inertia_window: a drive that rings (0: off, the predictor's drive at inertia_2)
    "inertia_gate_2": 0.0,
    "inertia_band_hz": (30.0, 150.0),  # Hz
    "inertia_window": 0.05,  # s
    #: the scheduled inertia kept within these factors of inertia_2 (the envelope's +-50 %)
    "inertia_range_2": (0.5, 1.5),
    #: the predictor's drive stays at inertia_2 while the estimate is within this fraction of it: a model
    #: error the nominal loop's margin holds (under Jacobi 4.5 dB at nominal, 2.6 dB for a drive 0.8x), so the
    #: loops that pass with the nominal model keep it to the bit
    "inertia_tolerance_2": 0.2,
    "anti_windup": "freeze",
    "regressor": "mixed",
    #: projection bounds of the estimates (Ioannou & Sun ch. 8), off by default (+-1e12: no bound;
    #: the FMI model description cannot carry inf as a start value)
    "phi1_hat_min": (-1e12,) * 5,
    "phi1_hat_max": (1e12,) * 5,
    "phi2_hat_min": (-1e12,) * 10,
    "phi2_hat_max": (1e12,) * 10,
}
ANTI_WINDUP = ("freeze", "augmented", "none")
PREDICTORS = ("lowpass", "model")
#: the noise estimate takes a sample while |LP(r_i)| <= NOISE_GATE * zone_i (noise alone stays near
#: zone_i / noise_factor; a larger decision signal is a real error, e.g. a driver-torque step)
NOISE_GATE = 3.0
REGRESSORS = ("desired", "measured", "mixed")


def sgn(x: float) -> float:
    """Plain sign with sgn(0) = 0 (the thesis's regressor)."""
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


def true_parameters(
    I1: float, B1: float, K1: float, Tsc1: float, alpha1: float,
    I2: float, B2: float, K2: float, Tsc2: float, alpha2: float,
) -> tuple[list[float], list[float]]:
    """phi_1 and phi_2 of a plant with these parameters (what the estimates stand for)."""
    ratio = I2 / I1
    phi1 = [B1, K1, Tsc1, alpha1, I1]
    phi2 = [ratio * B1, ratio * K1, ratio * Tsc1, ratio * alpha1, ratio, B2, K2, Tsc2, alpha2, I2]
    return phi1, phi2


@dataclass
class MracGains:
    k_1: float = DEFAULT_GAINS["k_1"]  # N.m.s/rad
    k_2: float = DEFAULT_GAINS["k_2"]  # N.m.s/rad
    mu_1: float = DEFAULT_GAINS["mu_1"]  # 1/s
    mu_2: float = DEFAULT_GAINS["mu_2"]  # 1/s
    Gamma_1: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["Gamma_1"]))
    Gamma_2: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["Gamma_2"]))
    dead_zone_1: float = DEFAULT_GAINS["dead_zone_1"]  # rad/s, no adaptation of phi1_hat while |r_1| <= it
    dead_zone_2: float = DEFAULT_GAINS["dead_zone_2"]  # rad/s, no adaptation of phi2_hat while |r_2| <= it
    #: the zones grow to noise_factor times the noise of r_i (estimated from its sample-to-sample
    #: differences over noise_window seconds); 0: fixed zones
    noise_factor: float = DEFAULT_GAINS["noise_factor"]
    noise_window: float = DEFAULT_GAINS["noise_window"]  # s
    #: Hz, the zone's decision on r_i low-passed (its noise then noise_i*sqrt(a/(2-a))); 0: on r_i
    zone_filter_hz: float = DEFAULT_GAINS["zone_filter_hz"]
    #: rad/s, loop i's adaptation holds while its zone is above this (the loop rings; 1e12: off)
    max_zone_1: float = DEFAULT_GAINS["max_zone_1"]
    max_zone_2: float = DEFAULT_GAINS["max_zone_2"]
    #: loop i's zone at least speed_zone_i * the envelope of |dtheta_sw| (0: off)
    speed_zone_1: float = DEFAULT_GAINS["speed_zone_1"]
    speed_zone_2: float = DEFAULT_GAINS["speed_zone_2"]
    #: s, loop i's zone at least acceleration_zone_i * the envelope of |ddtheta_sw| (0: off)
    acceleration_zone_1: float = DEFAULT_GAINS["acceleration_zone_1"]
    acceleration_zone_2: float = DEFAULT_GAINS["acceleration_zone_2"]
    #: 1/s, loop i's estimates relax towards phi_i_hat_0 at this rate (sigma-modification; 0: off)
    leakage_1: float = DEFAULT_GAINS["leakage_1"]
    leakage_2: float = DEFAULT_GAINS["leakage_2"]
    #: N.m.s/rad, c_i of the normalised update (divide by m_i^2 = 1 + h*Y_i^T Gamma_i Y_i / c_i; 0: off)
    normalisation_1: float = DEFAULT_GAINS["normalisation_1"]
    normalisation_2: float = DEFAULT_GAINS["normalisation_2"]
    #: N.m, commands clamped to +-T_i_limit (inf: off, the thesis law)
    T_1_limit: float = DEFAULT_GAINS["T_1_limit"]
    T_2_limit: float = DEFAULT_GAINS["T_2_limit"]
    #: N.m per sample, commands rate limited (the rig's safety layer; 1e12: off)
    T_1_rate: float = DEFAULT_GAINS["T_1_rate"]
    T_2_rate: float = DEFAULT_GAINS["T_2_rate"]
    #: the feedback part k_i*r_i bounded to pd_rate_margin*inertia_i*T_i_rate/(k_i*h) (1e12: off)
    pd_rate_margin: float = DEFAULT_GAINS["pd_rate_margin"]
    #: cycles of transport delay the law predicts over (0: none, the thesis law)
    command_delay: int = DEFAULT_GAINS["command_delay"]
    measurement_delay: int = DEFAULT_GAINS["measurement_delay"]
    predictor_cutoff_hz: float = DEFAULT_GAINS["predictor_cutoff_hz"]
    #: "lowpass" or "model" (the observer and the nominal plant, :mod:`.delay_predictor`)
    predictor: str = DEFAULT_GAINS["predictor"]
    observer_hz: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["observer_hz"]))  # Hz
    #: [B, K, Tsc] of the nominal assemblies the model predictor rolls forward
    nominal_1: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["nominal_1"]))
    nominal_2: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["nominal_2"]))
    #: N.m, the drive predictor's inertia scheduled on an estimate learnt while the band-passed command's RMS
    #: is above this (0: off; with predictor = "lowpass" there is no model to schedule: off too)
    inertia_gate_2: float = DEFAULT_GAINS["inertia_gate_2"]
    inertia_band_hz: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["inertia_band_hz"]))
    inertia_window: float = DEFAULT_GAINS["inertia_window"]  # s
    inertia_range_2: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["inertia_range_2"]))
    #: the predictor's drive stays at inertia_2 while |estimate/inertia_2 - 1| <= this
    inertia_tolerance_2: float = DEFAULT_GAINS["inertia_tolerance_2"]
    #: adaptation while a command is clamped: "freeze" (no update of that loop), "augmented" (the
    #: update driven by r_i minus the error the clamp caused, Karason & Annaswamy 1994), "none"
    anti_windup: str = DEFAULT_GAINS["anti_windup"]
    #: "desired": regressors on the reference's noise-free trajectory (Sadegh & Horowitz 1990);
    #: "measured": the thesis's regressors on the measured states
    regressor: str = DEFAULT_GAINS["regressor"]
    #: kg.m2, the nominal inertias of the augmented error's filter (anti_windup = "augmented")
    inertia_1: float = 1.16e-2
    inertia_2: float = 0.235
    phi1_hat_0: list[float] = field(default_factory=lambda: [0.0] * 5)
    phi2_hat_0: list[float] = field(default_factory=lambda: [0.0] * 10)
    #: projection: each estimate kept within [min, max] (the update is clipped; +-1e12: off)
    phi1_hat_min: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["phi1_hat_min"]))
    phi1_hat_max: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["phi1_hat_max"]))
    phi2_hat_min: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["phi2_hat_min"]))
    phi2_hat_max: list[float] = field(default_factory=lambda: list(DEFAULT_GAINS["phi2_hat_max"]))

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> MracGains:
        known = {f.name for f in fields(cls)}
        gains = cls(**{k: v for k, v in values.items() if k in known})
        gains.validate()
        return gains

    def validate(self) -> None:
        for name in ("k_1", "k_2", "mu_1", "mu_2"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"mrac: {name} must be > 0, got {getattr(self, name)!r}")
        for name in ("T_1_limit", "T_2_limit", "T_1_rate", "T_2_rate", "inertia_1", "inertia_2",
                     "pd_rate_margin", "predictor_cutoff_hz"):
            value = float(getattr(self, name))
            if not value > 0.0:  # also rejects NaN; inf turns a limit off
                raise ValueError(f"mrac: {name} must be > 0 (a limit may be inf), got {value!r}")
            setattr(self, name, value)
        for name in ("command_delay", "measurement_delay"):
            value = getattr(self, name)
            if not (float(value) >= 0.0 and float(value) == int(value)):
                raise ValueError(f"mrac: {name} must be a whole number of cycles >= 0, got {value!r}")
            setattr(self, name, int(value))
        if self.predictor not in PREDICTORS:
            raise ValueError(f"mrac: predictor must be one of {PREDICTORS}, got {self.predictor!r}")
        observer_hz = [float(x) for x in self.observer_hz]
        if len(observer_hz) != 2 or not all(0.0 < x < math.inf for x in observer_hz):
            raise ValueError(f"mrac: observer_hz needs 2 finite values > 0 ([feedback, drive]), "
                             f"got {observer_hz}")
        self.observer_hz = observer_hz
        for name in ("nominal_1", "nominal_2"):
            value = [float(x) for x in getattr(self, name)]
            if len(value) != 3 or not all(x >= 0.0 and math.isfinite(x) for x in value):
                raise ValueError(f"mrac: {name} needs 3 finite values >= 0 ([B, K, Tsc]), got {value}")
            setattr(self, name, value)
        for name in ("inertia_gate_2", "inertia_window", "inertia_tolerance_2"):
            value = float(getattr(self, name))
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(f"mrac: {name} must be finite and >= 0, got {getattr(self, name)!r}")
            setattr(self, name, value)
        self.inertia_band_hz = [float(x) for x in self.inertia_band_hz]
        band = self.inertia_band_hz
        if len(band) != 2 or not 0.0 < band[0] < band[1] < math.inf:
            raise ValueError(f"mrac: inertia_band_hz needs [low, high] with 0 < low < high, got {band}")
        self.inertia_range_2 = [float(x) for x in self.inertia_range_2]
        span = self.inertia_range_2
        if len(span) != 2 or not 0.0 < span[0] <= 1.0 <= span[1] < math.inf:
            raise ValueError(f"mrac: inertia_range_2 needs [min, max] factors of inertia_2 with "
                             f"0 < min <= 1 <= max, got {span}")
        if self.anti_windup not in ANTI_WINDUP:
            raise ValueError(f"mrac: anti_windup must be one of {ANTI_WINDUP}, got {self.anti_windup!r}")
        if self.regressor not in REGRESSORS:
            raise ValueError(f"mrac: regressor must be one of {REGRESSORS}, got {self.regressor!r}")
        if not self.noise_window > 0.0:
            raise ValueError(f"mrac: noise_window must be > 0, got {self.noise_window!r}")
        for name in ("dead_zone_1", "dead_zone_2", "normalisation_1", "normalisation_2", "noise_factor",
                     "zone_filter_hz", "max_zone_1", "max_zone_2", "speed_zone_1", "speed_zone_2",
                     "acceleration_zone_1", "acceleration_zone_2", "leakage_1", "leakage_2"):
            value = float(getattr(self, name))
            if not value >= 0.0:  # also rejects NaN
                raise ValueError(f"mrac: {name} must be >= 0, got {getattr(self, name)!r}")
            setattr(self, name, value)
        for name, size in (("Gamma_1", 5), ("Gamma_2", 10), ("phi1_hat_0", 5), ("phi2_hat_0", 10),
                           ("phi1_hat_min", 5), ("phi1_hat_max", 5), ("phi2_hat_min", 10),
                           ("phi2_hat_max", 10)):
            value = [float(x) for x in getattr(self, name)]
            if len(value) != size:
                raise ValueError(f"mrac: {name} needs {size} elements, got {len(value)}")
            if name.startswith("Gamma") and any(g < 0.0 for g in value):
                raise ValueError(f"mrac: {name} must be >= 0 elementwise, got {value}")
            setattr(self, name, value)
        for k in (1, 2):
            # |bound| >= 1e12 means no bound (the model description's stand-in for inf)
            for side, sign in (("min", -1.0), ("max", 1.0)):
                name = f"phi{k}_hat_{side}"
                setattr(self, name, [sign * math.inf if sign * b >= 1e12 else b for b in getattr(self, name)])
            lo, hi, start = (getattr(self, f"phi{k}_hat_{x}") for x in ("min", "max", "0"))
            for i, (a, b, x0) in enumerate(zip(lo, hi, start, strict=True), start=1):
                if not a <= x0 <= b:
                    raise ValueError(f"mrac: phi{k}_hat[{i}]: needs phi{k}_hat_min <= phi{k}_hat_0 <= "
                                     f"phi{k}_hat_max, got {a} <= {x0} <= {b}")


def _limit(previous: float, request: float, limit: float, rate: float) -> float:
    """The request clamped to +-limit and reached from ``previous`` by at most ``rate`` (the rig's safety
    layer does the same: the controller's command is then what the motor gets)."""
    value = limit if request > limit else (-limit if request < -limit else request)
    if value > previous + rate:
        return previous + rate
    if value < previous - rate:
        return previous - rate
    return value


_FLOAT = {float}


def _same_objects(names: tuple[str, ...], values: tuple[Any, ...], inputs: dict[str, Any]) -> bool:
    """Whether ``inputs`` holds ``names`` with the very same objects ``values`` (identity, not equality:
    ``0.0 == -0.0``)."""
    return tuple(inputs) == names and all(map(is_, values, inputs.values()))


def _clip(value: float, bound: float) -> float:
    return bound if value > bound else (-bound if value < -bound else value)


def project(values: list[float], lower: list[float], upper: list[float]) -> list[float]:
    """Each estimate clipped to its bounds (the projection for a diagonal Gamma and box bounds)."""
    return [lo if x < lo else (hi if x > hi else x) for x, lo, hi in zip(values, lower, upper, strict=True)]


class Mrac:
    """The sampled MRAC with the unit contract ``outputs(t, inputs)`` / ``step(t, dt, inputs)``."""

    def __init__(self, gains: MracGains | dict[str, Any] | None = None) -> None:
        if gains is None:
            gains = MracGains()
        elif isinstance(gains, dict):
            gains = MracGains.from_mapping(gains)
        else:
            gains.validate()
        self.gains = gains
        self.phi1_hat = list(gains.phi1_hat_0)
        self.phi2_hat = list(gains.phi2_hat_0)
        #: the commands of the previous sample (the rate limit's start) and of this one
        self.T_base = (0.0, 0.0)
        self.T_sent = (0.0, 0.0)
        #: augmented errors (anti_windup = "augmented"): I_i*de_a/dt = -k_i*e_a - (T_i - T_i_unclamped)
        self.e_aug = [0.0, 0.0]
        #: the noise estimate: last r_i and the running mean of (r_i[k] - r_i[k-1])^2; r_i low-passed
        self.r_last: list[float] | None = None
        self.dr2 = [0.0, 0.0]
        self.dr2_weight = [0.0, 0.0]  # 1 - (1 - a)^n after n differences taken
        self.r_filtered: list[float] | None = None
        #: the sample time (known from the first step; the PD bound and the predictor need it)
        self.h: float | None = None
        self.pd_bound = (math.inf, math.inf)
        #: the commands in flight (oldest first) and their low-pass (the load the predictor leaves out)
        self.in_flight: deque[tuple[float, float]] = deque([(0.0, 0.0)] * (gains.command_delay
                                                                           + gains.measurement_delay))
        self.T_mean = [0.0, 0.0]
        #: the model predictor (predictor = "model" with a delay to predict over; None otherwise)
        self.state_predictor = (StatePredictor((NominalAxis(gains.inertia_1, *gains.nominal_1),
                                                NominalAxis(gains.inertia_2, *gains.nominal_2)),
                                               gains.observer_hz, gains.measurement_delay,
                                               gains.command_delay + gains.measurement_delay)
                                if gains.predictor == "model" else None)
        #: the drive's inertia estimate the predictor's drive is scheduled on (inertia_gate_2 > 0)
        self.inertia_estimator = (InertiaEstimator(gains.inertia_gate_2, gains.inertia_band_hz,
                                                   gains.inertia_window)
                                  if gains.inertia_gate_2 > 0.0 and self.state_predictor is not None
                                  else None)
        #: (the inputs' names and objects, step's last evaluation on them), (dt, the decision filter's gains)
        self._last_evaluation: tuple[tuple[str, ...], tuple[Any, ...], dict[str, Any]] | None = None
        self._filter_gains: tuple[float | None, tuple[float, float]] = (None, (1.0, 1.0))
        self._noise_gain: tuple[float | None, float] = (None, 0.0)  # (dt, 1 - exp(-dt/noise_window))
        #: the envelope of |dtheta_sw| (speed_zone_i): its peak, decaying with noise_window
        self.speed_envelope = 0.0
        #: the envelope of |ddtheta_sw| (acceleration_zone_i), the same way
        self.acceleration_envelope = 0.0

    #: the gains :meth:`retune` changes during a run (declared ``tunable`` in the FMU)
    TUNABLE = ("k_1", "k_2", "mu_1", "mu_2", "Gamma_1", "Gamma_2", "dead_zone_1", "dead_zone_2",
               "noise_factor", "normalisation_1", "normalisation_2")

    def retune(self, params: dict[str, Any]) -> Mrac:
        """New values of the :attr:`TUNABLE` gains from the next sample on (estimates and filters kept).

        Validated as at the start (a ``ValueError`` names a refused value; the gains stay as they were).
        """
        unknown = set(params) - set(self.TUNABLE)
        if unknown:
            raise ValueError(f"mrac: not tunable during a run: {', '.join(sorted(unknown))}")
        current = {f.name: getattr(self.gains, f.name) for f in fields(self.gains)}
        gains = MracGains.from_mapping({**current, **{k: v for k, v in params.items()}})
        self.gains = gains
        if self.h is not None:
            self._set_sample_time(self.h)  # the PD bound depends on k_i
        self._last_evaluation = None  # evaluated with the old gains
        self._filter_gains = (None, (1.0, 1.0))
        self._noise_gain = (None, 0.0)
        return self

    def _set_sample_time(self, h: float) -> None:
        g = self.gains
        self.h = h
        self.pd_bound = tuple(g.pd_rate_margin * inertia * rate / (k * h) for inertia, rate, k in
                              ((g.inertia_1, g.T_1_rate, g.k_1), (g.inertia_2, g.T_2_rate, g.k_2)))

    def predicted(self, inputs: dict[str, Any]) -> dict[str, Any]:
        """The measurements propagated over the loop's transport delay (a Smith predictor).

        The assemblies over ``measurement_delay + command_delay`` cycles with the commands in flight
        (``predictor = "lowpass"``: their deviation from the commands' low-pass, the rest of the torque,
        which the low-pass balances, left out; ``"model"``: the observers on the nominal plant,
        :mod:`.delay_predictor`), the reference over ``command_delay`` cycles with its derivatives.
        """
        g = self.gains
        h = self.h
        if h is None or not (self.in_flight or self.state_predictor is not None):
            return inputs
        out = dict(inputs)
        get = inputs.get
        if self.state_predictor is not None:  # predictor = "model": the observers, rolled forward
            readings = [(float(get(f"theta_{i}", 0.0)), float(get(f"dtheta_{i}", 0.0))) for i in (1, 2)]
            for i, (theta, omega) in enumerate(self.state_predictor.predict(readings, self.in_flight, h), 1):
                out[f"theta_{i}"], out[f"dtheta_{i}"] = theta, omega
        else:
            for i, inertia in ((1, g.inertia_1), (2, g.inertia_2)):
                theta = float(get(f"theta_{i}", 0.0))
                omega = float(get(f"dtheta_{i}", 0.0))
                mean = self.T_mean[i - 1]
                for command in self.in_flight:
                    a = (command[i - 1] - mean) / inertia
                    theta += h * omega + 0.5 * h * h * a
                    omega += h * a
                out[f"theta_{i}"], out[f"dtheta_{i}"] = theta, omega
        ahead = g.command_delay * h
        acc = float(get("ddtheta_sw", 0.0))
        dtheta_sw = float(get("dtheta_sw", 0.0))
        out["theta_sw"] = float(get("theta_sw", 0.0)) + ahead * dtheta_sw + 0.5 * ahead * ahead * acc
        out["dtheta_sw"] = dtheta_sw + ahead * acc
        return out

    def evaluate(self, inputs: dict[str, Any]) -> dict[str, Any]:
        """Errors, regressors and torques for one sample of the measurements."""
        g = self.gains
        readings = inputs
        if self.in_flight or self.state_predictor is not None:
            inputs = self.predicted(inputs)
        get = inputs.get
        theta_sw = float(get("theta_sw", 0.0))
        dtheta_sw = float(get("dtheta_sw", 0.0))
        ddtheta_sw = float(get("ddtheta_sw", 0.0))
        theta_1 = float(get("theta_1", 0.0))
        dtheta_1 = float(get("dtheta_1", 0.0))
        theta_2 = float(get("theta_2", 0.0))
        dtheta_2 = float(get("dtheta_2", 0.0))
        tau_sw = float(get("tau_sw_meas", 0.0))
        tau_road = float(get("tau_road_meas", 0.0))
        e_1 = theta_sw - theta_1
        de_1 = dtheta_sw - dtheta_1
        e_2 = theta_1 - theta_2
        de_2 = dtheta_1 - dtheta_2
        r_1 = de_1 + g.mu_1 * e_1
        r_2 = de_2 + g.mu_2 * e_2
        if g.regressor == "desired" or g.regressor == "mixed":
            # Sadegh & Horowitz: the regressors on the desired trajectory theta_1 = theta_2 = theta_sw
            # (noise-free: the reference model's states); Y_2's first five entries stand for
            # I2*ddtheta_1, which the desired trajectory gives as I2*ddtheta_sw (entry 10)
            s_sw = sgn(dtheta_sw)
            Y_1 = (dtheta_sw, theta_sw, s_sw, -tau_sw, ddtheta_sw)
            s1 = sgn(dtheta_1)
        else:
            s1 = sgn(dtheta_1)
            Y_1 = (dtheta_1, theta_1, s1, -tau_sw, ddtheta_sw + g.mu_1 * de_1)
        p1 = self.phi1_hat
        ff_1 = Y_1[0] * p1[0] + Y_1[1] * p1[1] + Y_1[2] * p1[2] + Y_1[3] * p1[3] + Y_1[4] * p1[4]
        pd_1 = _clip(g.k_1 * r_1, self.pd_bound[0])  # the feedback part, bounded (rate limits)
        T_1u = pd_1 + ff_1
        base_1, base_2 = self.T_base
        T_1 = _limit(base_1, T_1u, g.T_1_limit, g.T_1_rate)
        if g.regressor == "desired":
            Y_2 = (0.0, 0.0, 0.0, 0.0, 0.0, dtheta_sw, theta_sw, s_sw, -tau_road, ddtheta_sw)
        elif g.regressor == "mixed":
            # the drive loop's desired compensation: its states on the reference trajectory and the
            # feedback loop's feedforward (T_1 without the feedback k_1*r_1, which carries the noise)
            Y_2 = (0.0, 0.0, 0.0, tau_sw, ff_1, dtheta_sw, theta_sw, s_sw, -tau_road, 0.0)
        else:
            Y_2 = (-dtheta_1, -theta_1, -s1, tau_sw, T_1, dtheta_2, theta_2, sgn(dtheta_2), -tau_road,
                   g.mu_2 * de_2)
        p2 = self.phi2_hat
        # sum(y * p for y, p in zip(Y_2, p2)) written out: the same additions, from 0.0, in the same order
        ff_2 = (0.0 + Y_2[0] * p2[0] + Y_2[1] * p2[1] + Y_2[2] * p2[2] + Y_2[3] * p2[3] + Y_2[4] * p2[4]
                + Y_2[5] * p2[5] + Y_2[6] * p2[6] + Y_2[7] * p2[7] + Y_2[8] * p2[8] + Y_2[9] * p2[9])
        pd_2 = _clip(g.k_2 * r_2, self.pd_bound[1])
        T_2u = pd_2 + ff_2
        T_2 = _limit(base_2, T_2u, g.T_2_limit, g.T_2_rate)
        values = {"T_1": T_1, "T_2": T_2, "T_1_demand": T_1u, "T_2_demand": T_2u,
                  "e_1": e_1, "e_2": e_2, "r_1": r_1, "r_2": r_2,
                  "Y_1": Y_1, "Y_2": Y_2, "dT_1": T_1 - T_1u, "dT_2": T_2 - T_2u, "pd_1": pd_1, "pd_2": pd_2,
                  "clamp_1": _clip(T_1u, g.T_1_limit) - T_1u, "clamp_2": _clip(T_2u, g.T_2_limit) - T_2u,
                  "bounded_1": pd_1 != g.k_1 * r_1, "bounded_2": pd_2 != g.k_2 * r_2}
        if self.state_predictor is not None:  # e_i and the adaptation's r_i: measured, like with like
            values.update(self.state_predictor.measured_errors(readings, g.mu_1, g.mu_2))
        return values

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        last = self._last_evaluation
        if last is not None and _same_objects(last[0], last[1], inputs):
            values = last[2]  # step's evaluation of the command it sent, on these very inputs
        else:
            values = self.evaluate(inputs)
        zones = self.zones()
        return {
            "T_1": values["T_1"], "T_2": values["T_2"],
            "T_1_demand": values["T_1_demand"], "T_2_demand": values["T_2_demand"],
            "e_1": values["e_1"], "e_2": values["e_2"],
            "r_1": values["r_1"], "r_2": values["r_2"],
            "phi1_hat": list(self.phi1_hat), "phi2_hat": list(self.phi2_hat),
            # clamped to the limit (what freezes the adaptation); a rate-limited sample alone is not
            "saturated_1": float(values["clamp_1"] != 0.0), "saturated_2": float(values["clamp_2"] != 0.0),
            "zone_1": zones[0], "zone_2": zones[1],
        }

    def adaptation_errors(self, values: dict[str, Any]) -> tuple[float, float]:
        """The errors that drive the update: r_i, or r_i - e_a_i with the augmented error."""
        # with the model predictor the measured r_i at the readings' time (the predicted r_i is the
        # feedback's, delay_predictor.py says why)
        r_1, r_2 = values.get("r_1_measured", values["r_1"]), values.get("r_2_measured", values["r_2"])
        if self.gains.anti_windup == "augmented":
            return r_1 - self.e_aug[0], r_2 - self.e_aug[1]
        return r_1, r_2

    def noise(self) -> tuple[float, float]:
        """The estimated measurement noise (standard deviation) of r_1 and r_2 [rad/s].

        White noise n on r gives differences r[k] - r[k-1] of variance 2*var(n), the signal's own
        change per sample adds (dr/dt*h)^2, which is negligible at the rig's 1 kHz: in the thesis
        cases the estimate is 1e-6 .. 3e-5 rad/s, on the emulated rig 0.017 .. 0.033 rad/s.
        """
        (m_1, m_2), (w_1, w_2) = self.dr2, self.dr2_weight  # the start-up bias removed (/ w)
        return (math.sqrt(0.5 * m_1 / w_1) if w_1 else 0.0), (math.sqrt(0.5 * m_2 / w_2) if w_2 else 0.0)

    def _filter_gain(self, dt: float) -> tuple[float, float]:
        """The decision low-pass's factor a = h/(tau + h) and its white-noise gain sqrt(a/(2 - a))."""
        cached = self._filter_gains
        if cached[0] == dt:
            return cached[1]
        fc = self.gains.zone_filter_hz
        if not fc:
            gains = 1.0, 1.0
        else:
            a = dt / (1.0 / (2.0 * math.pi * fc) + dt)
            gains = a, math.sqrt(a / (2.0 - a))
        self._filter_gains = (dt, gains)
        return gains

    def zones(self, dt: float | None = None) -> tuple[float, float]:
        """The dead zones in force: ``max(dead_zone_i, noise_factor * noise_i * filter gain)``, the
        noise as it remains on the decision signal (r_i through the zone filter)."""
        return self._with_speed_zones(*self._noise_zones(dt))

    def _with_speed_zones(self, zone_1: float, zone_2: float) -> tuple[float, float]:
        """The zones ``zone_i`` raised to ``speed_zone_i`` times the envelope of |dtheta_sw| and to
        ``acceleration_zone_i`` times the envelope of |ddtheta_sw| (when on)."""
        g = self.gains
        if g.speed_zone_1 or g.speed_zone_2:
            v = self.speed_envelope
            zone_1, zone_2 = max(zone_1, g.speed_zone_1 * v), max(zone_2, g.speed_zone_2 * v)
        if g.acceleration_zone_1 or g.acceleration_zone_2:
            a = self.acceleration_envelope
            zone_1, zone_2 = max(zone_1, g.acceleration_zone_1 * a), max(zone_2, g.acceleration_zone_2 * a)
        return zone_1, zone_2

    def _noise_zones(self, dt: float | None) -> tuple[float, float]:
        g = self.gains
        if not g.noise_factor:
            return g.dead_zone_1, g.dead_zone_2
        n_1, n_2 = self.noise()
        h = dt if dt is not None else (self.h or 1e-3)  # between steps: the sample time
        k = g.noise_factor * self._filter_gain(h)[1]
        return max(g.dead_zone_1, k * n_1), max(g.dead_zone_2, k * n_2)

    def decision_errors(self, values: dict[str, Any]) -> tuple[float, float]:
        """What the zones compare: the adaptation errors, low-passed (zone_filter_hz) once stepping."""
        if self.gains.zone_filter_hz and self.r_filtered is not None:
            return self.r_filtered[0], self.r_filtered[1]
        return self.adaptation_errors(values)

    def update_noise(self, dt: float, r_1: float, r_2: float) -> None:
        """One sample of the noise estimate (a running mean over noise_window of the squared
        sample-to-sample differences of r_i) and of the decision low-pass."""
        if self.r_last is not None:
            # a sample counts while the decision signal is within NOISE_GATE zones: a real transient (a
            # driver-torque step: r_i of rad/s) is signal, not noise, and would hold the zones open
            cached = self._noise_gain
            if cached[0] == dt:
                a = cached[1]
            else:
                a = 1.0 - math.exp(-dt / self.gains.noise_window)
                self._noise_gain = (dt, a)
            zone_1, zone_2 = self._noise_zones(dt)  # the noise's own zones (not the speed's)
            filtered = self.r_filtered or [r_1, r_2]
            dr2, weight = self.dr2, self.dr2_weight
            if abs(filtered[0]) <= NOISE_GATE * zone_1:
                d = r_1 - self.r_last[0]
                dr2[0] += a * (d * d - dr2[0])
                weight[0] += a * (1.0 - weight[0])
            if abs(filtered[1]) <= NOISE_GATE * zone_2:
                d = r_2 - self.r_last[1]
                dr2[1] += a * (d * d - dr2[1])
                weight[1] += a * (1.0 - weight[1])
        self.r_last = [r_1, r_2]
        if self.r_filtered is None:
            self.r_filtered = [r_1, r_2]
        else:
            a = self._filter_gain(dt)[0]
            f = self.r_filtered
            self.r_filtered = [f[0] + a * (r_1 - f[0]), f[1] + a * (r_2 - f[1])]

    def adaptation_scale(self, dt: float, values: dict[str, Any]) -> tuple[float, float]:
        """The factor s_i of each loop's update ``phi_i_hat += s_i*h*Gamma_i*Y_i*r_i`` at this sample.

        0 inside the dead zone (|r_i| <= zone_i, r_i low-passed by zone_filter_hz, :meth:`zones`),
        else ``1/m_i^2`` with the normalisation
        ``m_i^2 = 1 + h*Y_i^T Gamma_i Y_i / normalisation_i`` (1 with normalisation_i = 0: the plain law).
        """
        g = self.gains
        scales = []
        r_1, r_2 = self.decision_errors(values)
        freeze = g.anti_windup == "freeze"
        # freeze: while the command is clamped to its limit (not for a rate-limited sample alone: the
        # rig's velocity noise makes single ones), or while the rate-aware bound of k_i*r_i acts
        # the noise-aware zones alone (without the speed's) tell a ringing loop
        noise_1, noise_2 = self._noise_zones(dt)
        zone_1, zone_2 = self._with_speed_zones(noise_1, noise_2)
        loops = ((r_1, zone_1, g.normalisation_1, g.Gamma_1, values["Y_1"], values["clamp_1"],
                  values["bounded_1"], noise_1 > g.max_zone_1),
                 (r_2, zone_2, g.normalisation_2, g.Gamma_2, values["Y_2"], values["clamp_2"],
                  values["bounded_2"], noise_2 > g.max_zone_2))
        for r, zone, c, gamma, y, clamped, bounded, ringing in loops:
            if freeze and (clamped != 0.0 or bounded):
                scales.append(0.0)  # the command is clamped: this loop's estimates hold
            elif ringing:
                scales.append(0.0)  # r_i rings beyond what measurement noise makes: hold
            elif not abs(r) > zone:
                scales.append(0.0)
            elif c > 0.0:
                weighted = sum(gi * yi * yi for gi, yi in zip(gamma, y, strict=True))  # Y^T Gamma Y
                scales.append(1.0 / (1.0 + dt * weighted / c))
            else:
                scales.append(1.0)
        return scales[0], scales[1]

    def _leak(self, dt: float) -> None:
        """Leakage (sigma-modification): each estimate of loop i relaxes towards its start value over the
        sample, ``phi_hat - phi_hat_0`` times ``exp(-leakage_i*dt)`` (exact for d phi/dt = -leakage_i*
        (phi - phi_0)); a convex combination of two points of the box stays in the box."""
        g = self.gains
        if g.leakage_1:
            c = math.exp(-g.leakage_1 * dt)
            self.phi1_hat = [p0 + c * (p - p0) for p, p0 in zip(self.phi1_hat, g.phi1_hat_0, strict=True)]
        if g.leakage_2:
            c = math.exp(-g.leakage_2 * dt)
            self.phi2_hat = [p0 + c * (p - p0) for p, p0 in zip(self.phi2_hat, g.phi2_hat_0, strict=True)]

    def _schedule_drive(self, theta_2: float, applied: float, dt: float) -> None:
        """The drive's reading and the command that acted up to it into the inertia estimate; the predictor's
        drive at the estimate once there is one off inertia_2 by more than inertia_tolerance_2 (kept within
        inertia_range_2 of inertia_2), else at inertia_2."""
        estimate = self.inertia_estimator.update(theta_2, applied, dt)
        if estimate is not None:
            g = self.gains
            nominal = g.inertia_2
            if abs(estimate / nominal - 1.0) <= g.inertia_tolerance_2:
                scheduled = nominal
            else:
                scheduled = min(max(estimate, g.inertia_range_2[0] * nominal), g.inertia_range_2[1] * nominal)
            self.state_predictor.set_inertia(1, scheduled)

    @property
    def drive_inertia(self) -> float:
        """The inertia the predictor's drive model has now [kg.m2] (inertia_2 without a predictor)."""
        predictor = self.state_predictor
        return predictor.axes[1].inertia if predictor is not None else self.gains.inertia_2

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        if not dt > 0.0:
            raise UnitStepError(f"step size must be > 0, got {dt!r}")
        if self.h != dt:
            self._set_sample_time(dt)
        self.T_base = self.T_sent  # this sample's command starts from the last one sent
        if self.in_flight:  # the command of the last sample is now on its way
            applied = self.in_flight.popleft()  # it acted over the cycle since the last reading
            self.in_flight.append(self.T_sent)
            a = 1.0 - math.exp(-2.0 * math.pi * self.gains.predictor_cutoff_hz * dt)
            self.T_mean = [m + a * (c - m) for m, c in zip(self.T_mean, self.T_sent, strict=True)]
            if self.state_predictor is not None:
                self.state_predictor.advance(applied, dt)
        else:  # no delay: the last command acted over the last cycle
            applied = self.T_sent
            if self.state_predictor is not None:
                self.state_predictor.advance(applied, dt)
        if self.inertia_estimator is not None:
            self._schedule_drive(float(inputs.get("theta_2", 0.0)), applied[1], dt)
        values = self.evaluate(inputs)
        g = self.gains
        if g.speed_zone_1 or g.speed_zone_2:
            decay = math.exp(-dt / g.noise_window)
            self.speed_envelope = max(abs(float(inputs.get("dtheta_sw", 0.0))), self.speed_envelope * decay)
        if g.acceleration_zone_1 or g.acceleration_zone_2:
            decay = math.exp(-dt / g.noise_window)
            self.acceleration_envelope = max(abs(float(inputs.get("ddtheta_sw", 0.0))),
                                             self.acceleration_envelope * decay)
        if self.state_predictor is not None:
            # the measured r_i of this reading with the regressors of its time (delay_predictor.py)
            values = {**values, **self.state_predictor.aligned_regressors(values["Y_1"], values["Y_2"])}
        r_1, r_2 = self.adaptation_errors(values)
        self.update_noise(dt, r_1, r_2)
        # dead zone: adapt only while |r| > the zone; normalised: the step divided by m^2
        s_1, s_2 = self.adaptation_scale(dt, values)
        if g.anti_windup == "augmented":
            loops = ((g.k_1, g.inertia_1, "dT_1"), (g.k_2, g.inertia_2, "dT_2"))
            for i, (k, inertia, key) in enumerate(loops):
                # I*dr/dt = -k*r + Y.phi_tilde - dT: the part of r the clamp's torque deficit dT made,
                # I*de_a/dt = -k*e_a - dT, stepped exactly over the sample (dT held)
                a = math.exp(-k * dt / inertia)
                self.e_aug[i] = self.e_aug[i] * a - values[key] / k * (1.0 - a)
        if s_1 > 0.0:
            a1 = s_1 * dt * r_1
            self.phi1_hat = project([p + a1 * gamma * y for p, gamma, y in
                                     zip(self.phi1_hat, g.Gamma_1, values["Y_1"], strict=True)],
                                    g.phi1_hat_min, g.phi1_hat_max)
        if s_2 > 0.0:
            a2 = s_2 * dt * r_2
            self.phi2_hat = project([p + a2 * gamma * y for p, gamma, y in
                                     zip(self.phi2_hat, g.Gamma_2, values["Y_2"], strict=True)],
                                    g.phi2_hat_min, g.phi2_hat_max)
        if g.leakage_1 or g.leakage_2:
            self._leak(dt)
        estimates = self.phi1_hat + self.phi2_hat
        # the sum bounds every |estimate| (and is NaN with one); only when it does not, look closer
        if not sum(map(abs, estimates)) < 1e12 and not all(abs(p) < 1e12 for p in estimates):
            # name the estimate that left the bound (the message used to show phi1_hat only, even
            # when it was phi2_hat that diverged)
            worst = [(f"phi{k}_hat[{i}]", p) for k, est in ((1, self.phi1_hat), (2, self.phi2_hat))
                     for i, p in enumerate(est, start=1) if not abs(p) < 1e12]
            listed = ", ".join(f"{name} = {p:.6g}" for name, p in worst)
            raise UnitStepError(f"estimates diverged at t={t + dt:.9g}: {listed} (|estimate| >= 1e12)")
        after = self.evaluate(inputs)  # the command sent for this sample (new estimates)
        if self.state_predictor is not None:  # this reading corrects the predictor's observers
            get = inputs.get
            self.state_predictor.commit([(float(get(f"theta_{i}", 0.0)), float(get(f"dtheta_{i}", 0.0)))
                                         for i in (1, 2)], dt,
                                        (float(get("theta_sw", 0.0)), float(get("dtheta_sw", 0.0))))
        self.T_sent = (after["T_1"], after["T_2"])
        # outputs() right after this step, on the same input objects, evaluates exactly this again;
        # floats only: a float cannot change in place, a list could
        values = tuple(inputs.values())
        self._last_evaluation = ((tuple(inputs), values, after) if set(map(type, values)) <= _FLOAT
                                 else None)
