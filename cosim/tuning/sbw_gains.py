"""How the default MRAC gains were chosen (offline; reproduces ``fmus/mrac/model.py:DEFAULT_GAINS``).

Run ``python -m cosim.tuning.sbw_gains`` (about 10 s): it closes the SBW loop
with the plain models (driver -> sbw_reference -> mrac <-> sbw_plant, the
order and sampling of a Gauss-Seidel master at the 1 ms macro step), derives
the gains below and prints the thesis claims for both cases.

1. Feedback gains from the sampling limit.  With T held over the step h, the
   filtered-error loop ``I*dr/dt = -k*r`` is a discrete pole at ``1 - k*h/I``;
   we take ``k_i*h/I_i = 0.26`` (well below 1): k_1 = 3 N.m.s/rad on
   I1 = 1.16e-2, k_2 = 60 N.m.s/rad on I2 = 0.235.  ``mu_i*h = 0.15``
   (mu = 150 1/s) puts the PD poles of the error at damping ratio 0.66, and the
   disturbance stiffness k*mu (450 and 9150 N.m/rad) already keeps e_1, e_2 of
   the slalom within the 2 % claim without adaptation.
2. Adaptation gains by regressor size (Jacobi scaling): a probe run with the PD
   part only gives the mean square of every regressor entry in each case;
   ``Gamma_i = c_i * k / max_case(mean(Y_i^2))`` gives every entry the nominal
   adaptation rate c_i [1/s] in the case that excites it most, so the sampled
   adaptation stays stable in both (tau_road is 10 times larger in the circle
   than in the slalom).
3. The rates.  Drive assembly: c = 1 1/s, except 20 1/s for the entries
   proportional to the steering angle (theta_1, theta_2, tau_road: entries 2,
   7, 9 of phi2_hat), which carry the circle's quasi-static road torque (22 N.m
   at 10 s) and otherwise converge too slowly to be settled over the last 2 s
   (measured: x5 on any one of them lowers the circle's worst movement by a
   third; x5 on the other entries does not help), and 0.01 for the sgn(dtheta_2) entry (the spec: a
   negative Tsc2 estimate makes the drive stick).  Feedback assembly: c = 0.04
   1/s (K1 x0.3, I1 x0.01).  Without the dead zone these rates still run (the
   plain law at these rates: slalom e_2 at 32 % of its limit) but its
   estimates oscillate with the slalom's 1.26 s period (worst 24 % of the swing
   over the last 2 s); no scale of Gamma fixes that (previous scans, and a
   sigma-leakage towards 0 at 0.1 ... 3 1/s made it worse: 28 ... 96 %).
4. Robust modification: an adaptation dead zone on r_1, r_2 (``dead_zones``;
   the switching dead zone of Slotine & Li ch. 8 / Ioannou & Sun ch. 8: no
   adaptation while |r_i| <= dead_zone_i).  Each zone is 1.2 x the floor of
   |r_i| after 1 s (worst of the two cases) that no adaptation removes.  Loop
   2: the floor with the true plant parameters held fixed, 0.029 rad/s (the
   sampling, the held torque and the tanh friction).  Loop 1: the PD-only
   floor with the estimates at their initial 0, 0.070 rad/s: the r_1 of the
   thesis cases is dominated by the reference's velocity jumps at its
   column-friction transitions (a sampled loop cannot follow a jump within a
   step); the plain law does not learn them away but ratchets every phi1
   estimate at every jump (measured: with a zone of 0.035 ... 0.06 the phi1
   estimates step at every jump and the slalom's worst one moves 12 ... 33 %
   of its swing over the last 2 s; 0.07 still fails with high_boost, 50 %).  So in both thesis cases phi1_hat
   stays at 0 (the PD part and phi2_hat carry the claims), and adapts only
   for larger errors.  Measured scan of dead_zone_2 (dead_zone_1 = 0.08): all
   claims in all five parameter sets hold for 0.015 ... 0.035 (0.012 lets the
   slalom's drive estimates oscillate again: 6.9 % with high_boost); smaller zones give a smaller
   e_2 (0.02: slalom e_2 at 38 % of its limit, 0.035: 63 %).
5. Normalised update (``normalisations``): each Euler step of phi_i_hat is
   divided by ``m_i^2 = 1 + h*Y_i^T Gamma_i Y_i / c_i``.  One update adds
   ``h*Y^T Gamma Y * r`` to the next sample's torque: a gain in parallel with
   k_i, and with T held the sampled loop is stable only while
   ``(k_i + that gain)*h/I_i`` stays below about 2.  In the thesis cases
   h*Y_2^T Gamma_2 Y_2 peaks at 6.4 N.m.s/rad (h/I_2 times it: 0.027), but a
   driver-torque step makes T_1, mu_2*de_2 and the velocities large for a few
   ms and the plain law diverged (0.7 N.m: phi2_hat to 1e20 within 3 ms).  The
   normalisation caps the gain at c_i; ``c_i = 0.1*I_i/h`` (1.2 and 24
   N.m.s/rad): measured (3 s runs, steps at 0.1 s), c_2 = 240 diverges on
   every step from 0.7 N.m (the I2 estimate phi2_hat[10] reaches 4x its true
   value within 4 samples, and with it the sampled loop's gain on de_2), 60
   on 3 N.m, 24 and 10 keep 0.7 ... 3 N.m bounded (5 N.m exceeds the
   reference model's own range: its road wheel runs away); 24 is the
   largest of these, so the thesis cases see the least change: at
   24 m_2^2 stays <= 1.27 along the thesis cases, so their figures barely move
   (the circle's worst settling 1.25 % -> 2.0 %; every other figure within
   0.01 of its limit fraction).  m_1^2 - 1 < 1e-3 there.

What this reaches (printed by the script, ``--parameter-sets`` for all five
sets of systems/sbw_*.toml; the claims of issue 3): slalom e_1, e_2 after 1 s
at 78 % and 63 % of the 2 % limit, estimates 0 % (the drive estimates adapt
until 1.8 s, then |r_2| stays in the zone); circle 2 % and 9 %, worst estimate
2.0 % of its swing over the last 2 s (40 % of the 5 % limit; 1.25 % without
the normalisation); |T_1| <= 0.21 N.m, |T_2| <= 22.9 N.m.  Parameter sets:
worst e_1 89 % (slalom, stiff_column), worst settling 2.0 % (circle, default
and stiction).  See
/work/notes/readme_sbw.md.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: macro step of the SSP systems and the rig's loop period [s]
STEP = 1e-3
#: k*h/I and mu*h (see the docstring)
K_STEP_RATIO = 0.26
MU_STEP = 0.15
#: nominal adaptation rates c_i [1/s] per entry of Gamma_1 (5) and Gamma_2 (10)
RATE_1 = (0.04, 0.012, 0.04, 0.04, 0.0004)
RATE_2 = (1.0, 20.0, 1.0, 1.0, 1.0, 1.0, 20.0, 0.01, 20.0, 1.0)
#: normalisation c_i of the update = this times I_i/h (step 5)
NORMALISATION_STEP = 0.1
#: dead zone = this margin times the measured floor of |r_i| after 1 s (step 4)
DEAD_ZONE_MARGIN = 1.2
#: rad/s, the least dead_zone_1: above the rig's noise on r_1 (the thesis cases' floor gives 0.084)
RIG_NOISE_DEAD_ZONE_1 = 0.15
CASES = ("slalom", "circle")
#: the parameter sets of systems/sbw_*.toml as (reference, plant) overrides
PARAMETER_SETS: dict[str, tuple[dict[str, Any], dict[str, Any]]] = {
    "default": ({}, {}),
    "high_boost": ({"boost_scale": 1.5}, {}),
    "low_boost": ({"boost_scale": 0.5}, {}),
    "stiff_column": ({"Ksc": 67.796}, {}),
    "stiction": ({}, {"friction": "sign"}),
}
#: the plant's defaults (fmus/sbw_plant, table 5.1): the true values for the floor of loop 2
PLANT_PARAMETERS = dict(I1=1.16e-2, B1=0.19, K1=0.0, Tsc1=0.1, alpha1=0.1,
                        I2=0.235, B2=0.6, K2=1.0, Tsc2=0.5, alpha2=1.0)


@dataclass
class LoopRun:
    """Sampled signals of one closed-loop run (one row per macro step)."""

    time: np.ndarray
    signals: dict[str, np.ndarray] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


def closed_loop(
    profile: str | Callable[[float], float] = "circle",
    gains: dict[str, Any] | None = None,
    plant: dict[str, Any] | None = None,
    reference: dict[str, Any] | None = None,
    stop_time: float = 10.0,
    step: float = STEP,
    record_regressors: bool = False,
) -> LoopRun:
    """Run driver -> sbw_reference -> mrac <-> sbw_plant with the plain models.

    Exactly the Gauss-Seidel master of :mod:`cosim.engine.master` on the SSP systems: the units step in the
    order driver, sbw_reference, sbw_plant, mrac, each with its inputs written from the freshest
    values right before it steps.  So over [t, t+h] the reference sees tau_sw(t+h), the plant the
    torques T computed at t (held), and the controller then reads the measurements at t+h, advances
    its estimates with them and outputs T(t+h).  ``profile`` is a driver profile name or a function
    tau_sw(t).
    """
    from fmus.driver.model import Driver
    from fmus.mrac.model import Mrac
    from fmus.sbw_plant.model import SbwPlant
    from fmus.sbw_reference.model import SbwReference

    driver = Driver({"profile": profile}) if isinstance(profile, str) else None
    # as in systems/sbw_*.toml: the reference gets tau_sw(t+h), so it interpolates from the last sample
    ref = SbwReference({"input_hold": "interpolate", **dict(reference or {})})
    ctl = Mrac(dict(gains or {}))
    plt = SbwPlant(dict(plant or {}))
    n = int(round(stop_time / step))
    names = ("tau_sw", "theta_sw", "dtheta_sw", "ddtheta_sw", "tau_road", "theta_1", "dtheta_1", "theta_2",
             "dtheta_2", "T_1", "T_2", "e_1", "e_2", "r_1", "r_2")
    out = {name: np.empty(n + 1) for name in names}
    out["phi1_hat"] = np.empty((n + 1, 5))
    out["phi2_hat"] = np.empty((n + 1, 10))
    if record_regressors:
        out["Y_1"] = np.empty((n + 1, 5))
        out["Y_2"] = np.empty((n + 1, 10))

    def driver_torque(t: float) -> dict[str, float]:
        if driver is not None:
            d_out = driver.outputs(t, {})
            return {"tau_sw": d_out["tau_sw"], "dtau_sw": d_out.get("dtau_sw", 0.0)}
        return {"tau_sw": float(profile(t)), "dtau_sw": 0.0}  # type: ignore[operator]

    r_in = driver_torque(0.0)
    r_out = ref.outputs(0.0, r_in)
    p_in = {"tau_sw": r_in["tau_sw"], "tau_road": r_out["tau_road"], "T_1": 0.0, "T_2": 0.0}
    for k in range(n + 1):
        t = k * step
        p_out = plt.outputs(t, p_in)
        c_in = {"theta_sw": r_out["theta_sw"], "dtheta_sw": r_out["dtheta_sw"],
                "ddtheta_sw": r_out["ddtheta_sw"], **p_out}
        if k > 0:
            ctl.step(t - step, step, c_in)
        c_out = ctl.outputs(t, c_in)
        row = {**c_in, **c_out, "tau_sw": r_in["tau_sw"], "tau_road": r_out["tau_road"]}
        for name in names:
            out[name][k] = row[name]
        out["phi1_hat"][k] = c_out["phi1_hat"]
        out["phi2_hat"][k] = c_out["phi2_hat"]
        if record_regressors:
            values = ctl.evaluate(c_in)
            out["Y_1"][k] = values["Y_1"]
            out["Y_2"][k] = values["Y_2"]
        if k == n:
            break
        if driver is not None:
            driver.step(t, step, {})
        r_in = driver_torque(t + step)
        ref.step(t, step, r_in)
        r_out = ref.outputs(t + step, r_in)
        p_in = {"tau_sw": r_in["tau_sw"], "tau_road": r_out["tau_road"],
                "T_1": c_out["T_1"], "T_2": c_out["T_2"]}
        plt.step(t, step, p_in)
    return LoopRun(np.arange(n + 1) * step, out)


def claims(run: LoopRun) -> dict[str, float]:
    """The issue-3 figures of a run, each as a fraction of its limit (< 1 passes)."""
    from cosim.metrics import sbw as m

    t = run.time
    peak = float(np.max(np.abs(run["theta_sw"])))
    after = t >= t[0] + m.SETTLE_AFTER - 1e-9
    estimates = np.hstack([run["phi1_hat"], run["phi2_hat"]])
    drifts = [m.estimate_drift(t, estimates[:, i]) for i in range(estimates.shape[1])]
    return {
        "e1": float(np.max(np.abs(run["e_1"][after]))) / (m.ERROR_FRACTION * peak),
        "e2": float(np.max(np.abs(run["e_2"][after]))) / (m.ERROR_FRACTION * peak),
        "drift": max(drifts) / m.DRIFT_FRACTION,
        "drift_worst": float(int(np.argmax(drifts))),
        "T1": float(np.max(np.abs(run["T_1"]))) / m.T1_LIMIT,
        "T2": float(np.max(np.abs(run["T_2"]))) / m.T2_LIMIT,
    }


def feedback_gains(I1: float = 1.16e-2, I2: float = 0.235, step: float = STEP) -> dict[str, float]:
    """Step 1: k_i = 0.26*I_i/h, mu_i = 0.15/h (rounded to 2 significant digits)."""
    def round2(x: float) -> float:
        return float(f"{x:.2g}")

    mu = round2(MU_STEP / step)
    return {"k_1": round2(K_STEP_RATIO * I1 / step), "k_2": round2(K_STEP_RATIO * I2 / step),
            "mu_1": mu, "mu_2": mu}


def _round(x: float, digits: int) -> float:
    return float(f"{x:.{digits}g}")


def probe_runs(pd: dict[str, float], stop_time: float = 10.0) -> dict[str, LoopRun]:
    """The PD-only probe runs of steps 2 and 4 (adaptation off, estimates at their initial 0)."""
    probe = dict(pd, Gamma_1=[0.0] * 5, Gamma_2=[0.0] * 10)
    return {case: closed_loop(case, probe, stop_time=stop_time, record_regressors=True) for case in CASES}


def adaptation_gains(pd: dict[str, float], stop_time: float = 10.0,
                     probes: dict[str, LoopRun] | None = None) -> dict[str, list[float]]:
    """Step 2: Gamma_i = c_i*k/max_case(mean Y_i^2) from probe runs with the PD part only."""
    probes = probes or probe_runs(pd, stop_time)
    mean_sq_1 = np.max([np.mean(run["Y_1"] ** 2, axis=0) for run in probes.values()], axis=0)
    mean_sq_2 = np.max([np.mean(run["Y_2"] ** 2, axis=0) for run in probes.values()], axis=0)
    gamma_1 = [_round(c * pd["k_1"] / s, 3) for c, s in zip(RATE_1, mean_sq_1, strict=True)]
    gamma_2 = [_round(c * pd["k_2"] / s, 3) for c, s in zip(RATE_2, mean_sq_2, strict=True)]
    return {"Gamma_1": gamma_1, "Gamma_2": gamma_2}


def _max_after(run: LoopRun, name: str, after: float = 1.0) -> float:
    return float(np.max(np.abs(run[name][run.time >= after - 1e-9])))


def dead_zones(pd: dict[str, float], stop_time: float = 10.0,
               probes: dict[str, LoopRun] | None = None) -> dict[str, float]:
    """Step 4: each dead zone 1.2 x the floor of |r_i| (after 1 s, worst case) that adaptation cannot remove.

    Loop 2 (drive): the floor with the true plant parameters held fixed (Gamma = 0, phi_hat = phi): what
    the sampling, the held torque and the tanh friction leave even with perfect estimates.  Loop 1
    (feedback): the floor of the PD-only probe (estimates at their initial 0): the r_1 of the thesis cases
    is dominated by the reference's velocity jumps at its column-friction transitions (a sampled loop
    cannot follow a jump within a step), which only an I1 feedforward of ddtheta_sw would shrink, and
    the plain law does not learn I1 from those few-sample spikes: it ratchets the other estimates on
    them instead (measured: with any zone below this floor the phi1 estimates step at every spike).
    """
    from fmus.mrac.model import true_parameters

    probes = probes or probe_runs(pd, stop_time)
    phi1, phi2 = true_parameters(**PLANT_PARAMETERS)
    exact = dict(pd, Gamma_1=[0.0] * 5, Gamma_2=[0.0] * 10, phi1_hat_0=phi1, phi2_hat_0=phi2)
    floor_1 = max(_max_after(run, "r_1") for run in probes.values())
    floor_2 = max(_max_after(closed_loop(case, exact, stop_time=stop_time), "r_2") for case in CASES)
    # loop 1's zone is at least the rig's quantisation noise bound of r_1 (issue 10: 72,000-count
    # encoders, velocity from counts; docs/design/rig_mrac.md), so phi1_hat does not random-walk on noise
    return {"dead_zone_1": max(_round(DEAD_ZONE_MARGIN * floor_1, 2), RIG_NOISE_DEAD_ZONE_1),
            "dead_zone_2": _round(DEAD_ZONE_MARGIN * floor_2, 2)}


def normalisations(I1: float = 1.16e-2, I2: float = 0.235, step: float = STEP) -> dict[str, float]:
    """Step 5: c_i = 0.1*I_i/h (2 significant digits): the gain one update adds on r stays <= 0.1*I_i/h."""
    return {"normalisation_1": _round(NORMALISATION_STEP * I1 / step, 2),
            "normalisation_2": _round(NORMALISATION_STEP * I2 / step, 2)}


def tune(stop_time: float = 10.0) -> dict[str, Any]:
    pd = feedback_gains()
    probes = probe_runs(pd, stop_time)
    return {**pd, **adaptation_gains(pd, stop_time, probes), **dead_zones(pd, stop_time, probes),
            **normalisations()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check-only", action="store_true", help="evaluate the current DEFAULT_GAINS")
    parser.add_argument("--parameter-sets", action="store_true",
                        help="also print the claims for the systems' parameter sets (about 10 more runs)")
    args = parser.parse_args(argv)
    from fmus.mrac.model import DEFAULT_GAINS

    gains = dict(DEFAULT_GAINS) if args.check_only else tune()
    if not args.check_only:
        print("gains:")
        for key, value in gains.items():
            print(f"  {key} = {value}")
        same = all(np.allclose(np.atleast_1d(gains[k]), np.atleast_1d(DEFAULT_GAINS[k]), rtol=1e-9)
                   for k in gains)
        print("equal to fmus/mrac/model.py DEFAULT_GAINS:", same)
    sets = list(PARAMETER_SETS) if args.parameter_sets else ["default"]
    for set_name in sets:
        reference, plant = PARAMETER_SETS[set_name]
        for case in CASES:
            result = claims(closed_loop(case, gains, plant=plant, reference=reference))
            text = ", ".join(f"{k} {v:.3f}" for k, v in result.items() if k != "drift_worst")
            worst = int(result["drift_worst"])
            label = case if set_name == "default" else f"{case} [{set_name}]"
            fails = max(v for k, v in result.items() if k != "drift_worst") >= 1
            print(f"{label}: fraction of each limit: {text} (worst estimate: entry {worst + 1} of 15)"
                  f"{'  [a claim fails]' if fails else ''}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


__all__ = ["closed_loop", "claims", "feedback_gains", "adaptation_gains", "dead_zones", "normalisations",
           "probe_runs", "tune",
           "LoopRun"]
