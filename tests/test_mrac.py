"""MRAC: regressors and control law against the spec, and the thesis's Lyapunov argument checked numerically.

The Lyapunov function of the thesis (eq. 4.26)::

    V = 1/2*I1*r_1^2 + 1/2*I2*r_2^2
        + 1/2*phi1_tilde^T Gamma_1^-1 phi1_tilde + 1/2*phi2_tilde^T Gamma_2^-1 phi2_tilde

with phi_tilde = phi - phi_hat, has dV/dt = -k_1*r_1^2 - k_2*r_2^2 <= 0 (eq. 4.28) in continuous time.

Discretisation bound.  The test plant is eqs. (4.1), (4.2) with the plain sign friction (the regressor is
then exact) advanced by forward Euler at the controller's sample step h, the reference by forward Euler of
a prescribed acceleration, and the MRAC advances its estimates by forward Euler (as in the unit).  Then
r and phi_tilde move by exactly h times their continuous derivatives, and because V is quadratic

    V_{k+1} - V_k = -h*(k_1*r_1^2 + k_2*r_2^2) + h^2*Q_k,
    Q_k = 1/2*(I1*dr_1^2 + I2*dr_2^2 + sum Gamma_1*(Y_1*r_1)^2 + sum Gamma_2*(Y_2*r_2)^2),

with dr_i = (Y_i.phi_tilde_i - k_i*r_i)/I_i.  So V may rise in a step by at most h^2*Q_k (the stated
bound), and over a run by at most sum(h^2*Q_k).  A wrong regressor entry or sign breaks the identity.

Dead zone (the MRAC's robust modification: loop i adapts only while |r_i| > dead_zone_i).  On a step where
loop i is inside the zone its estimates stay put, so its estimate part of V is unchanged and its
cross term r_i*Y_i.phi_tilde_i is no longer cancelled by the adaptation:

    V_{k+1} - V_k = -h*(k_1*r_1^2 + k_2*r_2^2) + h*W_k + h^2*Q_k,
    W_k = sum over the loops inside the zone of r_i*Y_i.phi_tilde_i,

with Q_k as above but without the Gamma terms of the loops inside.  Since |r_i| <= dead_zone_i there,
|W_k| <= sum_inside dead_zone_i*|Y_i.phi_tilde_i|: V may rise in a step by at most
h*sum_inside dead_zone_i*|Y_i.phi_tilde_i| + h^2*Q_k (the stated bound), and with both loops inside
the estimate part of V is exactly constant.  Zero dead zones give back the identity above.

Normalised update (the MRAC's default: outside the zone the step is divided by
m_i^2 = 1 + h*Y_i^T Gamma_i Y_i/normalisation_i).  Write s_i for the update's factor (0 inside the zone,
1/m_i^2 outside).  The adaptation then cancels only the fraction s_i of the cross term, and

    V_{k+1} - V_k = -h*(k_1*r_1^2 + k_2*r_2^2) + h*W_k + h^2*Q_k,
    W_k = sum_i (1 - s_i)*r_i*Y_i.phi_tilde_i,
    Q_k = 1/2*(I1*dr_1^2 + I2*dr_2^2 + s_1^2*sum Gamma_1*(Y_1*r_1)^2 + s_2^2*sum Gamma_2*(Y_2*r_2)^2),

so the stated per-step bound is h*sum_i b_i + h^2*Q_k with b_i = dead_zone_i*|Y_i.phi_tilde_i| inside the
zone and b_i = (1 - 1/m_i^2)*|r_i*Y_i.phi_tilde_i| outside (0 when m_i = 1: the plain law).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from cosim.metrics.sbw import estimate_drift
from fmus.mrac.model import Mrac, sgn, true_parameters

PLANT = dict(I1=1.16e-2, B1=0.19, K1=0.0, Tsc1=0.1, alpha1=0.1,
             I2=0.235, B2=0.6, K2=1.0, Tsc2=0.5, alpha2=1.0)
GAINS = dict(k_1=3.0, k_2=60.0, mu_1=50.0, mu_2=50.0, Gamma_1=[100.0, 100.0, 10.0, 10.0, 1.0],
             Gamma_2=[100.0, 100.0, 10.0, 10.0, 20.0, 100.0, 100.0, 10.0, 10.0, 10.0],
             dead_zone_1=0.0, dead_zone_2=0.0,
             normalisation_1=0.0, normalisation_2=0.0,
             # the plain thesis law: measured regressors, no clamp
             regressor="measured", anti_windup="none", T_1_limit=math.inf, T_2_limit=math.inf,
             noise_factor=0.0, zone_filter_hz=0.0, T_1_rate=math.inf, T_2_rate=math.inf)


#: the reference steering-wheel angle sum A*(1 - cos(w*t)): bounded, several frequencies
REFERENCE_TERMS = ((0.1, 2.0), (0.05, 5.3), (0.08, 0.9))


def reference_acceleration(t: float) -> float:
    return sum(a * w * w * math.cos(w * t) for a, w in REFERENCE_TERMS)


def driver_torque(t: float) -> float:
    return 0.5 * math.sin(1.7 * t)


def road_torque(theta_2: float) -> float:
    return -2.0 * theta_2


def exact_regressor_run(h: float, stop_time: float, friction_sign: float = 1.0,
                        dead_zones: tuple[float, float] = (0.0, 0.0),
                        normalisations: tuple[float, float] = (0.0, 0.0),
                        limits: tuple[float, float] = (math.inf, math.inf),
                        rates: tuple[float, float] = (math.inf, math.inf),
                        anti_windup: str = "none") -> dict[str, np.ndarray]:
    """The loop of the module docstring; returns V, the bound terms and the signals per sample.

    ``friction_sign = -1`` flips the feedback assembly's friction in the plant only (the regressor is
    then wrong), to show the check can fail.  ``dead_zones`` = (dead_zone_1, dead_zone_2) of the MRAC;
    ``inside_i`` marks the samples where loop i does not adapt, ``W`` the term ``sum over the loops
    inside the zone of r_i*Y_i.phi_tilde_i`` of the dead-zone identity (see the test).

    The loop records what the MRAC evaluated at each sample (errors, regressors, estimates, torques,
    its update factors); V and the terms of the identity are then computed from those records, column
    by column with numpy, in the order of operations of the formulas above (elementwise, so every
    sample's value is what the same formula gives for that sample alone)."""
    p = PLANT
    ctl = Mrac(dict(GAINS, dead_zone_1=dead_zones[0], dead_zone_2=dead_zones[1],
                    normalisation_1=normalisations[0], normalisation_2=normalisations[1],
                    T_1_limit=limits[0], T_2_limit=limits[1], T_1_rate=rates[0], T_2_rate=rates[1],
                    anti_windup=anti_windup))
    phi1, phi2 = true_parameters(**p)
    g1, g2 = GAINS["Gamma_1"], GAINS["Gamma_2"]
    th_sw = om_sw = th1 = om1 = th2 = om2 = 0.0
    n = int(round(stop_time / h))
    scalars = ("r_1", "r_2", "e_1", "e_2", "pd_1", "pd_2", "dT_1", "dT_2", "clamp_1", "clamp_2",
               "bounded_1", "bounded_2")
    record: dict[str, list] = {k: [] for k in (*scalars, "Y_1", "Y_2", "estimates", "scale")}
    for k in range(n + 1):
        t = k * h
        a_sw = reference_acceleration(t)
        tau_sw = driver_torque(t)
        tau_road = road_torque(th2)
        inputs = dict(theta_sw=th_sw, dtheta_sw=om_sw, ddtheta_sw=a_sw, theta_1=th1, dtheta_1=om1,
                      theta_2=th2, dtheta_2=om2, tau_sw_meas=tau_sw, tau_road_meas=tau_road)
        # the values the update of this sample uses (step() starts the rate limit from the last
        # command sent, as here), so the torque applied below is the one the identity sees
        ctl.T_base = ctl.T_sent
        v = ctl.evaluate(inputs)
        for name in scalars:
            record[name].append(v[name])
        record["Y_1"].append(v["Y_1"])
        record["Y_2"].append(v["Y_2"])
        record["estimates"].append(ctl.phi1_hat + ctl.phi2_hat)
        record["scale"].append(ctl.adaptation_scale(h, v))  # the update factors s_i the MRAC applies
        if k == n:
            break
        # plant (4.1), (4.2) with plain sign friction, forward Euler at h with T held
        friction_1 = friction_sign * p["Tsc1"] * sgn(om1)
        acc1 = (p["alpha1"] * tau_sw + v["T_1"] - p["B1"] * om1 - p["K1"] * th1 - friction_1) / p["I1"]
        friction_2 = p["Tsc2"] * sgn(om2)
        acc2 = (p["alpha2"] * tau_road + v["T_2"] - p["B2"] * om2 - p["K2"] * th2 - friction_2) / p["I2"]
        ctl.step(t, h, inputs)
        th_sw, om_sw = th_sw + h * om_sw, om_sw + h * a_sw
        th1, om1 = th1 + h * om1, om1 + h * acc1
        th2, om2 = th2 + h * om2, om2 + h * acc2
    v = {name: np.array(record[name], dtype=float) for name in scalars}
    Y1, Y2 = np.array(record["Y_1"], dtype=float), np.array(record["Y_2"], dtype=float)
    est = np.array(record["estimates"], dtype=float)
    r1, r2 = v["r_1"], v["r_2"]
    f1 = [a - est[:, i] for i, a in enumerate(phi1)]  # phi_tilde = phi - phi_hat, per entry
    f2 = [a - est[:, 5 + i] for i, a in enumerate(phi2)]

    def total(terms: list[np.ndarray]) -> np.ndarray:  # sum() of the terms, left to right
        out = terms[0]
        for term in terms[1:]:
            out = out + term
        return out

    rows: dict[str, np.ndarray] = {}
    rows["V_phi1"] = 0.5 * total([x * x / g for x, g in zip(f1, g1, strict=True)])
    v_estimates = rows["V_phi1"] + 0.5 * total([x * x / g for x, g in zip(f2, g2, strict=True)])
    rows["V_estimates"] = v_estimates
    rows["V"] = 0.5 * p["I1"] * r1 * r1 + 0.5 * p["I2"] * r2 * r2 + v_estimates
    mismatch_1 = total([Y1[:, i] * x for i, x in enumerate(f1)])  # Y_1 . phi1_tilde
    mismatch_2 = total([Y2[:, i] * x for i, x in enumerate(f2)])
    # the clamp's torque deficit dT_i = T_i - T_i_unclamped enters the error dynamics:
    # I_i*dr_i/dt = Y_i.phi_tilde_i - k_i*r_i - dT_i
    # (the feedback part pd_i = k_i*r_i, or its rate-aware bound)
    dr1 = (mismatch_1 - v["pd_1"] - v["dT_1"]) / p["I1"]
    dr2 = (mismatch_2 - v["pd_2"] - v["dT_2"]) / p["I2"]
    rows["S"] = -(r1 * v["dT_1"] + r2 * v["dT_2"])  # the saturation term of dV/dt
    rows["clamped_1"], rows["clamped_2"] = (v["dT_1"] != 0.0) * 1.0, (v["dT_2"] != 0.0) * 1.0
    inside_1, inside_2 = np.abs(r1) <= dead_zones[0], np.abs(r2) <= dead_zones[1]
    rows["inside_1"], rows["inside_2"] = inside_1 * 1.0, inside_2 * 1.0
    # the update's factor s_i: 0 inside the zone, else 1/m_i^2, m_i^2 = 1 + h*Y_i^T Gamma_i Y_i/c_i
    q1 = h * total([g * Y1[:, i] * Y1[:, i] for i, g in enumerate(g1)])
    q2 = h * total([g * Y2[:, i] * Y2[:, i] for i, g in enumerate(g2)])
    m2_1 = 1.0 + q1 / normalisations[0] if normalisations[0] > 0 else np.ones(n + 1)
    m2_2 = 1.0 + q2 / normalisations[1] if normalisations[1] > 0 else np.ones(n + 1)
    rows["m2_1"], rows["m2_2"] = m2_1, m2_2
    # freeze: while a command is clamped to its limit or its feedback part is bounded
    freeze = anti_windup == "freeze"
    held_1 = freeze & ((v["clamp_1"] != 0.0) | (v["bounded_1"] != 0.0))
    held_2 = freeze & ((v["clamp_2"] != 0.0) | (v["bounded_2"] != 0.0))
    rows["bounded_1"], rows["bounded_2"] = v["bounded_1"], v["bounded_2"]
    s1 = np.where(inside_1 | held_1, 0.0, 1.0 / m2_1)
    s2 = np.where(inside_2 | held_2, 0.0, 1.0 / m2_2)
    # the MRAC applies these factors (pytest.approx(rel=1e-12) per sample, its default abs 1e-12)
    scale = np.array(record["scale"], dtype=float)
    for mine, its in ((s1, scale[:, 0]), (s2, scale[:, 1])):
        worst = int(np.argmax(np.abs(mine - its) - np.maximum(1e-12 * np.abs(its), 1e-12)))
        assert abs(mine[worst] - its[worst]) <= max(1e-12 * abs(its[worst]), 1e-12), \
            (worst, mine[worst], its[worst])
    rows["Q"] = 0.5 * (p["I1"] * dr1 * dr1 + p["I2"] * dr2 * dr2
                       + s1 * s1 * total([g * (Y1[:, i] * r1) ** 2 for i, g in enumerate(g1)])
                       + s2 * s2 * total([g * (Y2[:, i] * r2) ** 2 for i, g in enumerate(g2)]))
    rows["W"] = (1.0 - s1) * r1 * mismatch_1 + (1.0 - s2) * r2 * mismatch_2
    rows["W_bound"] = (np.where(inside_1, dead_zones[0] * np.abs(mismatch_1),
                                (1.0 - s1) * np.abs(r1 * mismatch_1))
                       + np.where(inside_2, dead_zones[1] * np.abs(mismatch_2),
                                  (1.0 - s2) * np.abs(r2 * mismatch_2)))
    rows["Vdot_h"] = -h * (r1 * v["pd_1"] + r2 * v["pd_2"])  # -h*(k_1*r_1^2 + k_2*r_2^2) unbounded
    rows["e_1"], rows["e_2"] = v["e_1"], v["e_2"]
    rows["r_1"], rows["r_2"] = r1, r2
    rows["estimates"] = est
    rows["time"] = np.arange(n + 1) * h
    return rows


@pytest.fixture(scope="module")
def fine_run() -> dict[str, np.ndarray]:
    return exact_regressor_run(h=1e-4, stop_time=20.0)


def test_lyapunov_function_rises_at_most_by_the_discretisation_bound(fine_run: dict[str, np.ndarray]) -> None:
    V, Q, Vdot_h = fine_run["V"], fine_run["Q"], fine_run["Vdot_h"]
    h = 1e-4
    dV = np.diff(V)
    # per step: V_{k+1} - V_k = -h*(k1 r1^2 + k2 r2^2) + h^2 Q_k exactly (up to rounding of V)
    rounding = 1e-12 * V[:-1]
    assert np.all(dV <= h * h * Q[:-1] + rounding)
    assert np.allclose(dV, Vdot_h[:-1] + h * h * Q[:-1], rtol=0, atol=1e-11 * V[0])
    # over the run: V(t) <= V(0) + sum of the per-step bounds, and that bound is small (O(h))
    cumulative_bound = np.concatenate([[0.0], np.cumsum(h * h * Q[:-1])])
    assert np.all(V <= V[0] + cumulative_bound + 1e-12 * V[0])
    assert cumulative_bound[-1] < 1e-3 * V[0]
    # and it does decrease: the dissipation sum(h*k*r^2) dominates the discretisation terms tenfold
    dissipated = -np.sum(Vdot_h[:-1])
    assert dissipated > 10.0 * cumulative_bound[-1]
    assert V[-1] < V[0] - 0.9 * dissipated


DEAD_ZONES = (0.01, 0.01)  # rad/s: about the 95th percentile of |r_1| and 85th of |r_2| of the plain run


@pytest.fixture(scope="module")
def dead_zone_run() -> dict[str, np.ndarray]:
    return exact_regressor_run(h=1e-4, stop_time=20.0, dead_zones=DEAD_ZONES)


def test_lyapunov_bound_with_the_dead_zone(dead_zone_run: dict[str, np.ndarray]) -> None:
    run, h = dead_zone_run, 1e-4
    V, Q, W, W_bound = run["V"], run["Q"], run["W"], run["W_bound"]
    dV = np.diff(V)
    inside_1, inside_2 = run["inside_1"][:-1] > 0, run["inside_2"][:-1] > 0
    # both branches of the law are exercised: each loop adapts on some steps and not on others
    assert 0.02 < inside_1.mean() < 0.99 and 0.02 < inside_2.mean() < 0.99
    # the identity with the dead-zone term, exactly (up to rounding), and the stated per-step bound
    assert np.allclose(dV, run["Vdot_h"][:-1] + h * W[:-1] + h * h * Q[:-1], rtol=0, atol=1e-11 * V[0])
    assert np.all(np.abs(W) <= W_bound * (1 + 1e-12))
    assert np.all(dV <= h * W_bound[:-1] + h * h * Q[:-1] + 1e-12 * V[:-1])
    # with both loops inside the zone the estimate part of V does not change at all
    both = inside_1 & inside_2
    assert both.sum() > 1000
    assert np.all(np.diff(run["V_estimates"])[both] == 0.0)
    # over the run: V stays below V(0) plus the summed bounds, and that sum is under 1 % of V(0)
    cumulative_bound = np.concatenate([[0.0], np.cumsum(h * W_bound[:-1] + h * h * Q[:-1])])
    assert np.all(V <= V[0] + cumulative_bound + 1e-12 * V[0])
    assert cumulative_bound[-1] < 0.01 * V[0]
    assert V[-1] < V[0]


NORMALISATIONS = (0.02, 0.02)  # N.m.s/rad: small enough that m^2 reaches well above 1 in this run


@pytest.fixture(scope="module")
def normalised_run() -> dict[str, np.ndarray]:
    return exact_regressor_run(h=1e-4, stop_time=5.0, dead_zones=DEAD_ZONES, normalisations=NORMALISATIONS)


def test_lyapunov_bound_with_the_normalised_update(normalised_run: dict[str, np.ndarray]) -> None:
    run, h = normalised_run, 1e-4
    V, Q, W, W_bound = run["V"], run["Q"], run["W"], run["W_bound"]
    dV = np.diff(V)
    # the normalisation acts (m^2 well above 1 on some steps of each loop), so the test can see it
    assert run["m2_1"].max() > 1.1 and run["m2_2"].max() > 1.1  # measured 1.19 and 1.4
    # the identity with the term h*W_k, exactly (up to rounding), and the stated per-step bound
    assert np.allclose(dV, run["Vdot_h"][:-1] + h * W[:-1] + h * h * Q[:-1], rtol=0, atol=1e-11 * V[0])
    assert np.all(np.abs(W) <= W_bound * (1 + 1e-12) + 1e-300)
    assert np.all(dV <= h * W_bound[:-1] + h * h * Q[:-1] + 1e-12 * V[:-1])
    # over the run V stays below V(0) plus the summed bounds (< 1 % of V(0)), and it decreases
    cumulative_bound = np.concatenate([[0.0], np.cumsum(h * W_bound[:-1] + h * h * Q[:-1])])
    assert np.all(V <= V[0] + cumulative_bound + 1e-12 * V[0])
    assert cumulative_bound[-1] < 0.01 * V[0]
    assert V[-1] < V[0]
    # the normalisation's share of W matters: on steps with both loops outside the zone the identity
    # without it (the plain law's) misses dV by far more than rounding
    outside = (run["inside_1"][:-1] == 0) & (run["inside_2"][:-1] == 0) & (run["m2_2"][:-1] > 1.05)
    assert outside.sum() > 100
    plain_error = np.abs(dV - run["Vdot_h"][:-1] - h * h * Q[:-1])[outside]
    assert plain_error.max() > 1e3 * 1e-11 * V[0]


def test_dead_zone_settles_every_estimate_where_the_plain_law_does_not(
        fine_run: dict[str, np.ndarray], dead_zone_run: dict[str, np.ndarray]) -> None:
    """Measured (20 s, 0.1 ms): plain law 8 of 15 estimates under 5 % movement over the last 2 s, worst
    about 18 %; with the dead zones every one under 5 % (they stop once |r_i| stays in the zone), and
    the errors stay within a few dead_zone/mu (inside the zone de = -mu*e + r with |r| <= dead_zone)."""
    t = dead_zone_run["time"]

    def drifts(run: dict[str, np.ndarray]) -> np.ndarray:
        return np.array([estimate_drift(t, run["estimates"][:, i], window=2.0) for i in range(15)])

    plain, robust = drifts(fine_run), drifts(dead_zone_run)
    assert np.sum(plain >= 0.05) >= 5, np.round(plain, 3)
    assert np.all(robust < 0.05), np.round(robust, 3)
    late = t > 15.0
    for i, (zone, mu) in enumerate(zip(DEAD_ZONES, (GAINS["mu_1"], GAINS["mu_2"]), strict=True), start=1):
        assert np.max(np.abs(dead_zone_run[f"e_{i}"][late])) <= 2.0 * zone / mu


def test_errors_converge_and_estimates_settle(fine_run: dict[str, np.ndarray]) -> None:
    """Measured (20 s, h = 0.1 ms): e_1 falls 12x from its early peak, e_2 2x; 8 of the 15 estimates move
    less than 5 % of their swing over the last 2 s, 14 less than 8 %; the slowest (phi2_hat[4], of the
    (I2/I1)*alpha1 entry, which tau_sw excites only through theta_1 - theta_2) about 18 %: three sines are
    not persistently exciting for 15 parameters, so the estimates settle slowly, not to the true values."""
    t = fine_run["time"]
    early = (t > 0.5) & (t < 3.0)
    late = t > 15.0
    e_1, e_2 = np.abs(fine_run["e_1"]), np.abs(fine_run["e_2"])
    assert e_1[late].max() < 0.1 * e_1[early].max()
    assert e_2[late].max() < 0.5 * e_2[early].max()
    est = fine_run["estimates"]
    drifts = np.array([estimate_drift(t, est[:, i], window=2.0) for i in range(15)])
    assert np.sum(drifts < 0.05) >= 8, np.round(drifts, 3)
    assert np.sum(drifts < 0.08) >= 14, np.round(drifts, 3)
    assert drifts.max() < 0.25, np.round(drifts, 3)


def test_discrete_identity_breaks_with_a_wrong_regressor_sign() -> None:
    # the same check fails when the plant disagrees with the regressor (friction of the other sign)
    h = 1e-4

    def identity_error(friction_sign: float) -> float:
        run = exact_regressor_run(h=h, stop_time=0.5, friction_sign=friction_sign)
        return float(np.max(np.abs(np.diff(run["V"]) - run["Vdot_h"][:-1] - h * h * run["Q"][:-1])))

    assert identity_error(-1.0) > 1e4 * identity_error(1.0)


def test_control_law_and_regressors_by_hand() -> None:
    gains = dict(k_1=2.0, k_2=30.0, mu_1=5.0, mu_2=7.0, phi1_hat_0=[1, 2, 3, 4, 5],
                 phi2_hat_0=[1, 2, 3, 4, 5, 6, 7, 8, 9, 10], regressor="measured", T_1_limit=math.inf,
                 T_2_limit=math.inf, T_1_rate=math.inf, T_2_rate=math.inf)
    ctl = Mrac(gains)
    x = dict(theta_sw=0.3, dtheta_sw=0.2, ddtheta_sw=-1.0, theta_1=0.1, dtheta_1=-0.4, theta_2=0.05,
             dtheta_2=0.0, tau_sw_meas=0.7, tau_road_meas=-2.0)
    v = ctl.evaluate(x)
    e1, de1 = 0.3 - 0.1, 0.2 + 0.4
    e2, de2 = 0.1 - 0.05, -0.4 - 0.0
    r1, r2 = de1 + 5 * e1, de2 + 7 * e2
    Y1 = [-0.4, 0.1, -1.0, -0.7, -1.0 + 5 * de1]
    T1 = 2 * r1 + sum(a * b for a, b in zip(Y1, [1, 2, 3, 4, 5], strict=True))
    Y2 = [0.4, -0.1, 1.0, 0.7, T1, 0.0, 0.05, 0.0, 2.0, 7 * de2]  # sgn(0) = 0
    T2 = 30 * r2 + sum(a * b for a, b in zip(Y2, range(1, 11), strict=True))
    assert v["e_1"] == pytest.approx(e1) and v["e_2"] == pytest.approx(e2)
    assert v["r_1"] == pytest.approx(r1) and v["r_2"] == pytest.approx(r2)
    assert list(v["Y_1"]) == pytest.approx(Y1) and list(v["Y_2"]) == pytest.approx(Y2)
    assert v["T_1"] == pytest.approx(T1) and v["T_2"] == pytest.approx(T2)
    # one sample-and-hold step of the normalised adaptation law: phi_hat += h*Gamma*Y*r/m^2 with
    # m^2 = 1 + h*Y^T Gamma Y/normalisation (Gamma, normalisation = defaults)
    before1, before2 = list(ctl.phi1_hat), list(ctl.phi2_hat)
    ctl.step(0.0, 1e-3, x)
    g = ctl.gains
    m2_1 = 1 + 1e-3 * sum(gi * y * y for gi, y in zip(g.Gamma_1, Y1, strict=True)) / g.normalisation_1
    m2_2 = 1 + 1e-3 * sum(gi * y * y for gi, y in zip(g.Gamma_2, Y2, strict=True)) / g.normalisation_2
    assert m2_1 > 1.003 and m2_2 > 1.01  # the normalisation acts here (1.0038 and more)
    step1 = [b + 1e-3 * gi * y * r1 / m2_1 for b, gi, y in zip(before1, g.Gamma_1, Y1, strict=True)]
    step2 = [b + 1e-3 * gi * y * r2 / m2_2 for b, gi, y in zip(before2, g.Gamma_2, Y2, strict=True)]
    assert ctl.phi1_hat == pytest.approx(step1)
    assert ctl.phi2_hat == pytest.approx(step2)
    assert ctl.outputs(0.0, x)["phi1_hat"] == pytest.approx(ctl.phi1_hat)


def test_dead_zone_switches_each_loop_by_its_own_filtered_error() -> None:
    x = dict(theta_sw=0.3, dtheta_sw=0.2, ddtheta_sw=-1.0, theta_1=0.1, dtheta_1=-0.4, theta_2=0.05,
             dtheta_2=-0.3, tau_sw_meas=0.7, tau_road_meas=-2.0)
    r_1 = 0.6 + 5 * 0.2  # de_1 + mu_1*e_1 = 1.6
    r_2 = -0.1 + 7 * 0.05  # de_2 + mu_2*e_2 = 0.25
    base = dict(k_1=2.0, k_2=30.0, mu_1=5.0, mu_2=7.0, T_1_rate=math.inf, T_2_rate=math.inf)
    for zone_1, zone_2, moves_1, moves_2 in ((0.0, 0.0, True, True), (1.0, 0.3, True, False),
                                             (r_1, 0.2, False, True), (2.0, 0.3, False, False)):
        ctl = Mrac(dict(base, dead_zone_1=zone_1, dead_zone_2=zone_2))
        assert ctl.evaluate(x)["r_1"] == pytest.approx(r_1) and ctl.evaluate(x)["r_2"] == pytest.approx(r_2)
        ctl.step(0.0, 1e-3, x)
        assert any(p != 0.0 for p in ctl.phi1_hat) is moves_1, (zone_1, zone_2)
        assert any(p != 0.0 for p in ctl.phi2_hat) is moves_2, (zone_1, zone_2)


def test_divergence_names_the_estimate_that_diverged() -> None:
    # the message used to list phi1_hat only, so a diverged phi2_hat showed as harmless numbers
    ctl = Mrac(dict(phi2_hat_0=[0.0, 0.0, 3e12, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]))
    with pytest.raises(Exception, match=r"estimates diverged at t=0.001: phi2_hat\[3\] = 3e\+12 "
                                        r"\(\|estimate\| >= 1e12\)$"):
        ctl.step(0.0, 1e-3, {})


@pytest.mark.parametrize("bad", [dict(k_1=0.0), dict(mu_2=-1.0), dict(Gamma_1=[1.0] * 4),
                                 dict(Gamma_2=[-1.0] + [1.0] * 9), dict(dead_zone_1=-0.01),
                                 dict(dead_zone_2=float("nan")), dict(normalisation_1=-1.0),
                                 dict(normalisation_2=float("nan"))])
def test_bad_gains_are_rejected(bad: dict) -> None:
    with pytest.raises(ValueError, match="mrac"):
        Mrac(bad)


def test_fmu_equals_the_plain_model(tmp_path: Path) -> None:
    fmpy = pytest.importorskip("fmpy")
    from cosim.export.fmu_build import build_unit

    fmu = build_unit(Path(__file__).resolve().parent.parent / "fmus" / "mrac", tmp_path)
    x = dict(theta_sw=0.2, dtheta_sw=0.1, ddtheta_sw=0.5, theta_1=0.15, dtheta_1=0.05, theta_2=0.1,
             dtheta_2=-0.02, tau_sw_meas=0.6, tau_road_meas=-5.0)
    # the commands' clamp off (these inputs ask for 450 N.m: clamped, the update would freeze)
    unclamped = {"T_1_limit": 1e12, "T_2_limit": 1e12, "T_1_rate": 1e12, "T_2_rate": 1e12}
    result = fmpy.simulate_fmu(str(fmu), stop_time=0.01, step_size=1e-3, output_interval=1e-3,
                               start_values={**x, **unclamped})
    ctl = Mrac(unclamped)
    expected = []
    for k in range(11):
        if k == 10:
            # the FMU's last output row is the estimate after 10 steps: the 11th update, by hand,
            # undone (normalised: the factor 1/m_2^2 of that sample)
            values = ctl.evaluate(x)
            scale_2 = ctl.adaptation_scale(1e-3, values)[1]
            assert 0.0 < scale_2 < 1.0
            last_update = scale_2 * 1e-3 * ctl.gains.Gamma_2[8] * 5.0 * values["r_2"]  # Y_2[9] = -tau_road
        expected.append(ctl.outputs(k * 1e-3, x)["T_2"])
        ctl.step(k * 1e-3, 1e-3, x)
    assert np.allclose(result["T_2"], expected, rtol=1e-12, atol=1e-12)
    assert result["phi2_hat[9]"][-1] == pytest.approx(ctl.phi2_hat[8] - last_update, rel=1e-9)


#: small enough that both commands clamp on part of this run (measured at h = 1 ms: 86 % / 32 %)
LIMITS = (0.12, 1.5)


@pytest.fixture(scope="module")
def clamped_run() -> dict[str, np.ndarray]:
    return exact_regressor_run(h=1e-4, stop_time=5.0, dead_zones=DEAD_ZONES, limits=LIMITS,
                               anti_windup="freeze")


def test_lyapunov_bound_with_the_clamp_and_frozen_adaptation(clamped_run: dict[str, np.ndarray]) -> None:
    """Clamped commands (T_i limited to +-T_i_limit) and the freeze anti-windup (the MRAC's default).

    With the torque deficit dT_i = T_i - T_i_unclamped, I_i*dr_i/dt = Y_i.phi_tilde_i - k_i*r_i - dT_i,
    so the identity gains the saturation term h*S_k, S_k = -(r_1*dT_1 + r_2*dT_2):

        V_{k+1} - V_k = -h*(k_1*r_1^2 + k_2*r_2^2) + h*W_k + h*S_k + h^2*Q_k,

    with W_k = sum_i (1 - s_i)*r_i*Y_i.phi_tilde_i and s_i = 0 while loop i is clamped (frozen), so its
    estimate part of V stays constant: the adaptation cannot wind up.  S_k is what the motor limit
    costs, |S_k| <= |r_1*dT_1| + |r_2*dT_2|; it vanishes once the commands are within the limits.
    """
    run, h = clamped_run, 1e-4
    V, Q, W, S = run["V"], run["Q"], run["W"], run["S"]
    dV = np.diff(V)
    clamped_1, clamped_2 = run["clamped_1"][:-1] > 0, run["clamped_2"][:-1] > 0
    assert 0.01 < clamped_1.mean() < 0.99 and 0.01 < clamped_2.mean() < 0.99  # both branches run
    assert np.allclose(dV, run["Vdot_h"][:-1] + h * W[:-1] + h * S[:-1] + h * h * Q[:-1], rtol=0,
                       atol=1e-11 * V[0])
    # frozen while clamped: loop 1's estimate part of V does not move on those steps
    assert np.all(np.diff(run["V_phi1"])[clamped_1] == 0.0)
    # the saturation term is what makes V rise beyond the previous bound, and only while clamped
    assert np.all(S[:-1][~(clamped_1 | clamped_2)] == 0.0)
    assert np.all(dV <= h * run["W_bound"][:-1] + h * np.abs(S[:-1]) + h * h * Q[:-1] + 1e-12 * V[:-1])
    # over the run V stays below V(0) plus the summed bounds; the estimates stay bounded (the clamp
    # costs tracking, V may end above V(0), but the adaptation does not wind up)
    per_step = h * run["W_bound"][:-1] + h * np.abs(S[:-1]) + h * h * Q[:-1]
    bound = np.concatenate([[0.0], np.cumsum(per_step)])
    assert np.all(V <= V[0] + bound + 1e-12 * V[0])
    assert np.all(np.isfinite(run["estimates"]))
    assert np.max(np.abs(run["estimates"])) < 10.0 * np.max(np.abs(np.concatenate(true_parameters(**PLANT))))


def test_the_clamp_without_anti_windup_winds_the_estimates_up() -> None:
    """The same loop with the plain update while clamped: the estimate part of V moves on clamped steps."""
    run = exact_regressor_run(h=1e-4, stop_time=5.0, dead_zones=DEAD_ZONES, limits=LIMITS, anti_windup="none")
    clamped = run["clamped_1"][:-1] > 0
    moved = np.diff(run["V_phi1"])[clamped]
    assert np.count_nonzero(moved) > 0.5 * clamped.sum()


#: per-sample rates (at h = 0.1 ms) small enough that the rate limit and the rate-aware bound of the
#: feedback part both act on part of the run
RATES = (3e-3, 3e-2)  # measured: bounded 41 % / 4 % of the samples, rate-limited 7 %


def test_lyapunov_bound_with_the_rate_limit_and_the_bounded_feedback() -> None:
    """Rate-limited commands and the rate-aware PD: k_i*r_i bounded to L_i = inertia_i*rate_i/(k_i*h).

    The feedback part pd_i = sat(k_i*r_i, L_i) replaces k_i*r_i in the identity, so its term is
    -h*(r_1*pd_1 + r_2*pd_2) <= 0 (the bounded feedback still only takes energy out); the rate
    limit's deficit enters S_k as the clamp's does; the estimates hold while a loop is bounded.
    """
    h = 1e-4
    run = exact_regressor_run(h=h, stop_time=2.0, dead_zones=DEAD_ZONES, rates=RATES, anti_windup="freeze")
    V, Q, W, S = run["V"], run["Q"], run["W"], run["S"]
    bounded_1, bounded_2 = run["bounded_1"][:-1] > 0, run["bounded_2"][:-1] > 0
    limited = (run["clamped_1"][:-1] > 0) | (run["clamped_2"][:-1] > 0)  # dT != 0: here the rate limit
    assert 0.01 < bounded_1.mean() < 0.99 and 0.01 < bounded_2.mean() < 0.99 and limited.mean() > 0.01
    dV = np.diff(V)
    assert np.allclose(dV, run["Vdot_h"][:-1] + h * W[:-1] + h * S[:-1] + h * h * Q[:-1], rtol=0,
                       atol=1e-11 * V[0])
    assert np.all(run["Vdot_h"] <= 0.0)  # the bounded feedback is dissipative
    assert np.all(np.diff(run["V_phi1"])[bounded_1] == 0.0)  # held while bounded
    per_step = h * run["W_bound"][:-1] + h * np.abs(S[:-1]) + h * h * Q[:-1]
    assert np.all(V <= V[0] + np.concatenate([[0.0], np.cumsum(per_step)]) + 1e-12 * V[0])
    assert np.all(np.isfinite(run["estimates"]))


def test_outputs_after_a_step_reuse_its_evaluation_bit_for_bit() -> None:
    """``outputs`` right after ``step`` on the same input objects reuses step's evaluation of the command
    it sent; any other inputs (even equal ones such as -0.0 for 0.0) are evaluated anew.  Either way the
    outputs are those of a fresh evaluation, to the bit, with the rig's noise zones, rate limits and
    the predictor in play."""
    import copy

    rng = np.random.default_rng(7)
    names = ("theta_sw", "dtheta_sw", "ddtheta_sw", "theta_1", "dtheta_1", "theta_2", "dtheta_2",
             "tau_sw_meas", "tau_road_meas")
    for gains in ({}, {"command_delay": 1, "measurement_delay": 1}):
        model = Mrac(gains)
        hits = 0
        for k in range(300):
            inputs = {n: float(x) for n, x in zip(names, rng.normal(0.0, 0.3, len(names)), strict=True)}
            if k % 7 == 0:
                inputs["theta_sw"] = inputs["theta_1"] = 0.0
            model.step(k * 1e-3, 1e-3, inputs)
            fresh = copy.deepcopy(model)
            fresh._last_evaluation = None  # no reuse: evaluate() from scratch
            expected = repr(fresh.outputs((k + 1) * 1e-3, inputs))
            hits += model._last_evaluation is not None
            assert repr(model.outputs((k + 1) * 1e-3, inputs)) == expected
            if k % 7 == 0:  # an equal, not identical input: evaluated anew (e_1's sign of zero)
                signed = dict(inputs, theta_sw=-0.0)  # == inputs, but e_1 = -0.0 - 0.0 = -0.0
                fresh2 = copy.deepcopy(model)
                fresh2._last_evaluation = None
                assert repr(model.outputs(0.0, signed)) == repr(fresh2.outputs(0.0, signed))
                if not gains:  # (the predictor moves theta_1 off 0)
                    assert math.copysign(1.0, model.outputs(0.0, signed)["e_1"]) == -1.0
        assert hits == 300


def test_leakage_relaxes_the_estimates_towards_their_start_values() -> None:
    """leakage_2 = 2/s (sigma-modification): on the reference (r = 0, no update) each drive estimate's
    offset from its start value decays as exp(-2 t), the feedback loop's (leakage_1 = 0) stay, and the
    estimates stay in the projection box; off (the default), nothing moves."""
    start = [0.0] * 8 + [1.0, 0.0]
    leaky = Mrac({"leakage_2": 2.0, "phi2_hat_0": start, "phi2_hat_min": [0.0] * 10,
                  "phi2_hat_max": [3.0] * 10})
    plain = Mrac({"phi2_hat_0": start})
    moved_1, moved_2 = [0.1, 0.0, 0.02, 0.01, 0.0], [0.5, 1.0, 0.2, 0.3, 2.0, 0.4, 1.5, 0.1, 2.5, 0.2]
    for ctl in (leaky, plain):
        ctl.phi1_hat, ctl.phi2_hat = list(moved_1), list(moved_2)
    rest = dict(theta_sw=0.0, dtheta_sw=0.0, ddtheta_sw=0.0, theta_1=0.0, dtheta_1=0.0, theta_2=0.0,
                dtheta_2=0.0, tau_sw_meas=0.0, tau_road_meas=0.0)
    for k in range(500):
        for ctl in (leaky, plain):
            ctl.step(k * 1e-3, 1e-3, rest)
        assert all(0.0 <= p <= 3.0 for p in leaky.phi2_hat)
    decay = math.exp(-2.0 * 0.5)
    expected = [p0 + decay * (p - p0) for p, p0 in zip(moved_2, start, strict=True)]
    assert leaky.phi2_hat == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert leaky.phi1_hat == moved_1
    assert plain.phi1_hat == moved_1 and plain.phi2_hat == moved_2
