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

Run-time deps: stdlib only.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

from ..shell import UnitStepError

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
    "dead_zone_1": 0.084,  # rad/s
    "dead_zone_2": 0.035,  # rad/s
    "normalisation_1": 1.2,  # N.m.s/rad
    "normalisation_2": 24.0,  # N.m.s/rad
}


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
    #: N.m.s/rad, c_i of the normalised update (divide by m_i^2 = 1 + h*Y_i^T Gamma_i Y_i / c_i; 0: off)
    normalisation_1: float = DEFAULT_GAINS["normalisation_1"]
    normalisation_2: float = DEFAULT_GAINS["normalisation_2"]
    phi1_hat_0: list[float] = field(default_factory=lambda: [0.0] * 5)
    phi2_hat_0: list[float] = field(default_factory=lambda: [0.0] * 10)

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
        for name in ("dead_zone_1", "dead_zone_2", "normalisation_1", "normalisation_2"):
            value = float(getattr(self, name))
            if not value >= 0.0:  # also rejects NaN
                raise ValueError(f"mrac: {name} must be >= 0, got {getattr(self, name)!r}")
            setattr(self, name, value)
        for name, size in (("Gamma_1", 5), ("Gamma_2", 10), ("phi1_hat_0", 5), ("phi2_hat_0", 10)):
            value = [float(x) for x in getattr(self, name)]
            if len(value) != size:
                raise ValueError(f"mrac: {name} needs {size} elements, got {len(value)}")
            if name.startswith("Gamma") and any(g < 0.0 for g in value):
                raise ValueError(f"mrac: {name} must be >= 0 elementwise, got {value}")
            setattr(self, name, value)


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

    def evaluate(self, inputs: dict[str, Any]) -> dict[str, Any]:
        """Errors, regressors and torques for one sample of the measurements."""
        g = self.gains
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
        s1 = sgn(dtheta_1)
        Y_1 = (dtheta_1, theta_1, s1, -tau_sw, ddtheta_sw + g.mu_1 * de_1)
        p1 = self.phi1_hat
        T_1 = g.k_1 * r_1 + (Y_1[0] * p1[0] + Y_1[1] * p1[1] + Y_1[2] * p1[2] + Y_1[3] * p1[3]
                             + Y_1[4] * p1[4])
        Y_2 = (-dtheta_1, -theta_1, -s1, tau_sw, T_1, dtheta_2, theta_2, sgn(dtheta_2), -tau_road,
               g.mu_2 * de_2)
        T_2 = g.k_2 * r_2 + sum(y * p for y, p in zip(Y_2, self.phi2_hat, strict=True))
        return {"T_1": T_1, "T_2": T_2, "e_1": e_1, "e_2": e_2, "r_1": r_1, "r_2": r_2,
                "Y_1": Y_1, "Y_2": Y_2}

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        values = self.evaluate(inputs)
        return {
            "T_1": values["T_1"], "T_2": values["T_2"],
            "e_1": values["e_1"], "e_2": values["e_2"],
            "r_1": values["r_1"], "r_2": values["r_2"],
            "phi1_hat": list(self.phi1_hat), "phi2_hat": list(self.phi2_hat),
        }

    def adaptation_scale(self, dt: float, values: dict[str, Any]) -> tuple[float, float]:
        """The factor s_i of each loop's update ``phi_i_hat += s_i*h*Gamma_i*Y_i*r_i`` at this sample.

        0 inside the dead zone (|r_i| <= dead_zone_i), else ``1/m_i^2`` with the normalisation
        ``m_i^2 = 1 + h*Y_i^T Gamma_i Y_i / normalisation_i`` (1 with normalisation_i = 0: the plain law).
        """
        g = self.gains
        scales = []
        loops = ((values["r_1"], g.dead_zone_1, g.normalisation_1, g.Gamma_1, values["Y_1"]),
                 (values["r_2"], g.dead_zone_2, g.normalisation_2, g.Gamma_2, values["Y_2"]))
        for r, zone, c, gamma, y in loops:
            if not abs(r) > zone:
                scales.append(0.0)
            elif c > 0.0:
                weighted = sum(gi * yi * yi for gi, yi in zip(gamma, y, strict=True))  # Y^T Gamma Y
                scales.append(1.0 / (1.0 + dt * weighted / c))
            else:
                scales.append(1.0)
        return scales[0], scales[1]

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        if not dt > 0.0:
            raise UnitStepError(f"step size must be > 0, got {dt!r}")
        values = self.evaluate(inputs)
        r_1, r_2 = values["r_1"], values["r_2"]
        g = self.gains
        # dead zone: adapt only while |r| > dead_zone; normalised: the step divided by m^2
        s_1, s_2 = self.adaptation_scale(dt, values)
        if s_1 > 0.0:
            a1 = s_1 * dt * r_1
            self.phi1_hat = [p + a1 * gamma * y
                             for p, gamma, y in zip(self.phi1_hat, g.Gamma_1, values["Y_1"], strict=True)]
        if s_2 > 0.0:
            a2 = s_2 * dt * r_2
            self.phi2_hat = [p + a2 * gamma * y
                             for p, gamma, y in zip(self.phi2_hat, g.Gamma_2, values["Y_2"], strict=True)]
        if not all(abs(p) < 1e12 for p in self.phi1_hat + self.phi2_hat):
            # name the estimate that left the bound (the message used to show phi1_hat only, even
            # when it was phi2_hat that diverged)
            worst = [(f"phi{k}_hat[{i}]", p) for k, est in ((1, self.phi1_hat), (2, self.phi2_hat))
                     for i, p in enumerate(est, start=1) if not abs(p) < 1e12]
            listed = ", ".join(f"{name} = {p:.6g}" for name, p in worst)
            raise UnitStepError(f"estimates diverged at t={t + dt:.9g}: {listed} (|estimate| >= 1e12)")
