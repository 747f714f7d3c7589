"""The SBW systems end to end: the thesis's claims on sbw_circle.ssp / sbw_slalom.ssp, and steering feel.

Claims (issue 3) with their tolerances: over [1 s, 10 s] max |e_1|, |e_2| <= 2 % of the run's peak
|theta_sw| (measured with the default gains and dead zones: 78 % and 63 % of that limit in the slalom,
2 % and 9 % in the circle); peak |T_1| <= 5 N.m and |T_2| <= 70 N.m (measured 0.21 and 22.8 N.m); every
estimate moves < 5 % of its swing over the last 2 s (measured: 0 % in the slalom, where the drive
estimates adapt until 1.8 s and then stay in the dead zone, 2.0 % in the circle with the normalised
update, 1.25 % without).  The settling test also
checks that it is the MRAC's dead zone that does it: the plain thesis law (dead zones 0) misses the claim
in the slalom (worst about 24 %).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.metrics import sbw as claims
from fmus.mrac.model import DEFAULT_GAINS

CASES = ("sbw_circle", "sbw_slalom")


@pytest.fixture(scope="module")
def runs() -> dict:
    from cosim.export.systems import resolve_system
    from cosim.simulation import simulate

    out = {}
    for name in CASES:
        path = resolve_system(name)
        out[name] = simulate(str(path), quiet=True)
    return out


@pytest.fixture(scope="module")
def plain_loops() -> dict:
    """The thesis cases' 10 s loops of the plain models (default gains, regressors recorded), run once for
    the tests that compare with them (a shorter run of the same loop is a prefix of this one)."""
    from cosim.tuning.sbw_gains import closed_loop

    return {case: closed_loop(case, record_regressors=True) for case in ("slalom", "circle")}


@pytest.mark.parametrize("name", CASES)
def test_tracking_and_torque_claims_hold(runs: dict, name: str) -> None:
    res = runs[name]
    m = claims.compute(res)
    v = m.values
    assert res.time[-1] == pytest.approx(10.0) and np.diff(res.time) == pytest.approx(1e-3)
    assert v["theta_sw_peak"] > 0.01  # a real steering manoeuvre
    assert v["e1_max_after_1s"] <= v["e_limit"], m.lines
    assert v["e2_max_after_1s"] <= v["e_limit"], m.lines
    assert v["T1_peak"] <= claims.T1_LIMIT
    assert v["T2_peak"] <= claims.T2_LIMIT
    # the plant does follow: theta_2 ends within the error limit of theta_sw
    assert abs(res["sbw_plant.theta_2"][-1] - res["sbw_reference.theta_sw"][-1]) <= v["e_limit"]
    printed = "\n".join(m.lines)
    assert printed.count("PASS") >= 4 and "e_1" in printed and "70 N.m" in printed


@pytest.mark.parametrize("name", CASES)
def test_estimates_settle(runs: dict, name: str) -> None:
    res = runs[name]
    v = claims.compute(res).values
    # with a margin: the worst estimate moves under half the 5 % allowed
    assert v["estimate_drift_max"] < 0.5 * claims.DRIFT_FRACTION
    # not vacuously: the drive assembly's estimates do adapt (the road torque needs them) ...
    swings = {name: float(np.ptp(res[name])) for name in claims.ESTIMATES}
    drive = [swings[f"mrac.phi2_hat[{i}]"] for i in (6, 7)]  # B2 and K2 entries: 0.15 .. 50
    assert min(drive) > 0.1, swings
    # the default regressor (mrac.regressor = "mixed", docs/design/rig_mrac.md) carries the drive
    # assembly's terms in entries 6-8 only: 1-3 (their collinear twins) stay at 0
    assert all(swings[f"mrac.phi2_hat[{i}]"] == 0.0 for i in (1, 2, 3)), swings
    # ... and then stop: over the last 2 s |r_2| stays within the dead zone
    zone = DEFAULT_GAINS["dead_zone_2"]  # the FMU's default, which the SSP does not override
    late = res.time >= res.time[-1] - 2.0 + 1e-9
    if name == "sbw_slalom":
        assert np.max(np.abs(res["mrac.r_2"][late])) <= zone


def test_the_plain_thesis_law_misses_the_settling_claim_in_the_slalom() -> None:
    # the robust modification is what makes the estimates settle: dead zones 0 give the thesis law back
    from cosim.tuning.sbw_gains import claims as loop_claims
    from cosim.tuning.sbw_gains import closed_loop

    plain = loop_claims(closed_loop("slalom", {"dead_zone_1": 0.0, "dead_zone_2": 0.0}))
    assert plain["drift"] > 2.0  # worst estimate moves more than 10 % of its swing over the last 2 s


@pytest.mark.parametrize("name", CASES)
def test_ssp_run_equals_the_plain_model_loop(runs: dict, plain_loops: dict, name: str) -> None:
    # the SSP's wiring and the master's Gauss-Seidel order give exactly the loop of the plain models
    plain = plain_loops[name.removeprefix("sbw_")]
    res = runs[name]
    n = int(np.searchsorted(plain.time, 2.0 + 1e-9))  # the first 2 s
    assert plain.time[n - 1] == pytest.approx(2.0)
    for column, key in (("mrac.e_1", "e_1"), ("mrac.T_2", "T_2"), ("sbw_plant.theta_2", "theta_2"),
                        ("mrac.phi2_hat[9]", None)):
        expected = plain[key][:n] if key else plain["phi2_hat"][:n, 8]
        assert np.allclose(res[column][:n], expected, rtol=1e-9, atol=1e-12), column


def test_driver_torque_profiles_of_the_two_cases(runs: dict) -> None:
    t = runs["sbw_circle"].time
    assert np.allclose(runs["sbw_circle"]["driver.tau_sw"], 0.9 * (1 - np.exp(-3 * t)), atol=1e-12)
    assert np.allclose(runs["sbw_slalom"]["driver.tau_sw"], 0.8 * np.sin(5 * t) * (1 - np.exp(-3 * t)),
                       atol=1e-12)


def frictionless_static_theta_sw(tau: float, boost_scale: float = 1.0, Ksc: float = 33.898) -> float:
    """Steering-wheel angle at rest for a constant tau_sw without friction (spec section 3, by hand).

    At rest KT*theta_tbar = tau; the rack force F = KT/Rp*theta_tbar + F_boost(theta_tbar) balances the
    linkage, 2*KL/NL*(y/NL - theta_rw) = F; the wheel KL*(y/NL - theta_rw) = tau_fb = -Mz(theta_rw);
    theta_sp = theta_tbar + y/Rp and theta_sw - theta_sp = KT*theta_tbar/Ksc = tau/Ksc.
    """
    from scipy.optimize import brentq

    KT, Rp, KL, NL = 75.797, 8e-3, 48.816e3, 0.11816
    twist = tau / KT
    boost = boost_scale * np.interp(math.degrees(twist), [0, 0.25, 0.5, 1, 1.5, 2, 3, 4, 5],
                                    [0, 25, 100, 600, 1400, 2500, 4800, 7000, 8000])
    force = KT / Rp * twist + boost

    def mz(theta: float) -> float:
        d = math.degrees(theta)
        return 0.3655 * d**3 - 0.027 * d**2 - 62.467 * d + 7e-5

    theta_rw = brentq(lambda th: force * NL / 2 + mz(th), 0.0, 0.1)
    y = NL * (theta_rw + force * NL / (2 * KL))
    return twist + y / Rp + tau / Ksc


def test_steering_feel_changes_theta_sw_as_physics_says_and_the_plant_follows(plain_loops: dict) -> None:
    from cosim.tuning.sbw_gains import closed_loop

    settings = {"default": {}, "high_boost": {"boost_scale": 1.5}, "stiff_column": {"Ksc": 2 * 33.898}}
    final = {}
    for label, ref in settings.items():
        run = closed_loop("circle", reference=ref) if ref else plain_loops["circle"]
        after = run.time >= 1.0
        limit = claims.ERROR_FRACTION * float(np.max(np.abs(run["theta_sw"])))
        # the MRAC makes the plant follow each target
        assert np.max(np.abs(run["e_1"][after])) <= limit, label
        assert np.max(np.abs(run["e_2"][after])) <= limit, label
        final[label] = (run["theta_sw"][-1], run["theta_2"][-1])
    tau = 0.9 * (1 - math.exp(-30.0))
    static = {"default": frictionless_static_theta_sw(tau),
              "high_boost": frictionless_static_theta_sw(tau, 1.5),
              "stiff_column": frictionless_static_theta_sw(tau, Ksc=2 * 33.898)}
    for label, (theta_sw, theta_2) in final.items():
        # friction holds the wheel slightly short of the frictionless balance (it still creeps at 10 s)
        assert 0.9 * static[label] < theta_sw <= static[label], label
        assert theta_2 == pytest.approx(theta_sw, abs=1e-3), label
    # more boost: the rack needs less twist per road-wheel angle, so more steering angle for the same torque
    assert final["high_boost"][0] > 1.15 * final["default"][0]
    # stiffer column: the column twist tau/Ksc halves (the rest of the balance is unchanged)
    column_twist_change = tau / 33.898 - tau / 67.796
    assert final["default"][0] - final["stiff_column"][0] == pytest.approx(column_twist_change, rel=0.05)
    assert final["default"][1] - final["stiff_column"][1] == pytest.approx(column_twist_change, rel=0.05)


# --- driver-torque steps: the normalised update keeps the sampled adaptation stable ---------------------

#: motors without limits (sbw_plant's T_i_max and the MRAC's T_i_limit off): what these tests study is
#: the sampled adaptation on a step, not the motors (steps on the 5 / 70 N.m rig: tests/test_sbw_rig.py)
UNLIMITED = {"T_1_limit": 1e12, "T_2_limit": 1e12, "T_1_rate": 1e12, "T_2_rate": 1e12}


def _step_run(amplitude: float, gains: dict, stop_time: float = 10.0):
    from cosim.tuning.sbw_gains import closed_loop

    return closed_loop(lambda t: amplitude if t >= 0.1 else 0.0, {**gains, **UNLIMITED}, stop_time=stop_time,
                       plant={"T_1_max": math.inf, "T_2_max": math.inf})


@pytest.mark.parametrize("amplitude", [0.9, 2.0, -2.0])
def test_driver_torque_steps_stay_bounded_and_converge(amplitude: float) -> None:
    """Measured (10 s, default gains): 0.9 N.m: peak |e_1| 6.3e-3, |e_2| 3.8e-3 rad, after 1 s 4.9e-5 and
    2.33e-4 (= dead_zone_2/mu_2); 2 N.m: peaks 2.8e-2 and 1.6e-2, after 1 s 2.2e-4 and 2.33e-4; worst
    estimate movement over the last 2 s 1.0 % (0.9 N.m) and 0.8 % of its swing (phi2_hat adapts
    intermittently until 8.7 s and 8.0 s, as in the circle).  The plain law (normalisation 0) diverges on
    both (phi2_hat to 1e20 within 3 ms of the step)."""
    run = _step_run(amplitude, dict(DEFAULT_GAINS, **UNLIMITED))
    t = run.time
    estimates = np.hstack([run["phi1_hat"], run["phi2_hat"]])
    assert np.all(np.isfinite(estimates)) and np.max(np.abs(estimates)) < 100.0
    peak = float(np.max(np.abs(run["theta_sw"])))
    for name in ("e_1", "e_2"):
        e = np.abs(run[name])
        # converge: after 1 s within the claim's 2 % of the peak steering angle, and 10x below the transient
        assert e[t >= 1.0].max() <= claims.ERROR_FRACTION * peak, name
        assert e[t >= 1.0].max() < 0.1 * e.max(), name
    # e_2 ends at the dead zone's floor dead_zone_2/mu_2 (inside the zone de_2 = -mu_2*e_2 + r_2); the
    # noise-aware zone, opened a little by the step's tail, is back at dead_zone_2 over the last 2 s
    floor = 1.01 * DEFAULT_GAINS["dead_zone_2"] / DEFAULT_GAINS["mu_2"]
    assert np.abs(run["e_2"][t >= t[-1] - 2.0]).max() <= floor
    # the estimates settle (the claim: < 5 % of their swing over the last 2 s)
    drifts = [claims.estimate_drift(t, estimates[:, i], window=2.0) for i in range(15)]
    assert max(drifts) < claims.DRIFT_FRACTION, np.round(drifts, 3)


def test_plain_sampled_law_diverges_on_a_step() -> None:
    # the defect the normalisation fixes: the same step with normalisation off
    with pytest.raises(Exception, match="diverged|not finite"):
        _step_run(0.9, dict(DEFAULT_GAINS, normalisation_1=0.0, normalisation_2=0.0, regressor="measured",
                            anti_windup="none"),
                  stop_time=0.5)


@pytest.mark.parametrize("case", ["slalom", "circle"])
def test_normalisation_is_about_one_along_the_thesis_cases(case: str, plain_loops: dict) -> None:
    """Measured: m_2^2 = 1 + h*Y_2^T Gamma_2 Y_2/normalisation_2 peaks at 1.27 (slalom; circle 1.25); on
    the steps where phi2_hat adapts (|r_2| > dead_zone_2: 44 in the slalom, 338 in the circle) its median
    is 1.008 and 1.020, its maximum 1.009 and 1.25; m_1^2 - 1 < 1e-3 (phi1_hat does not adapt there)."""
    run = plain_loops[case]  # the default gains: DEFAULT_GAINS
    h = 1e-3
    m2_1 = 1 + h * np.sum(np.array(DEFAULT_GAINS["Gamma_1"]) * run["Y_1"] ** 2, axis=1) / DEFAULT_GAINS[
        "normalisation_1"]
    m2_2 = 1 + h * np.sum(np.array(DEFAULT_GAINS["Gamma_2"]) * run["Y_2"] ** 2, axis=1) / DEFAULT_GAINS[
        "normalisation_2"]
    assert m2_1.max() < 1.001
    assert m2_2.max() < 1.3
    adapting = np.abs(run["r_2"]) > DEFAULT_GAINS["dead_zone_2"]
    assert adapting.sum() > 10
    assert np.median(m2_2[adapting]) < 1.05
