"""The full SSPs rehab_2link and rehab_3link: the thesis's chapter 3 claims (issue 4) as assertions.

Each system runs once per module (10 s, the default experiment: about three laps) through
``cosim.simulation.simulate`` with the FMUs; the claims are checked on the result columns
and through ``cosim.metrics.rehab`` (what ``cosim run`` prints).  Tolerances are stated at
each assertion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.metrics import rehab as rehab_metrics
from cosim.simulation import simulate
from fmus.rehab_common.arms import make_arm
from fmus.rehab_common.planner import nominal_measures
from fmus.rehab_common.scenarios import scenario

C = "rehab_controller."


@pytest.fixture(scope="module")
def run_2link():
    res = simulate("rehab_2link.ssp")
    return res, rehab_metrics.compute(res, res.system)


@pytest.fixture(scope="module")
def run_2link_thesis_q0():
    res = simulate("rehab_2link.ssp", parameter_set="thesis_q0", stop_time=6.5)
    return res, rehab_metrics.compute(res, res.system)


@pytest.fixture(scope="module")
def run_3link():
    res = simulate("rehab_3link.ssp")
    return res, rehab_metrics.compute(res, res.system)


@pytest.fixture(scope="module")
def run_3link_spec_q0():
    res = simulate("rehab_3link.ssp", parameter_set="spec_q0")
    return res, rehab_metrics.compute(res, res.system)


def lap_maxima(res, name="e_1", dim=2):
    e = np.linalg.norm(np.column_stack([res[f"{C}{name}[{i}]"] for i in range(1, dim + 1)]), axis=1)
    lap = res[f"{C}lap"].astype(int)
    return [float(e[lap == k].max()) for k in range(lap.max() + 1)], lap


# -- tier 1 as the runs see it ----------------------------------------------------------------

@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_planned_contour_keeps_measures_positive_where_the_nominal_one_enters_the_obstacle(
    kind, run_2link, run_3link
):
    res, _ = run_2link if kind == "2link" else run_3link
    for name in ("psi1_d", "psi2_d", "psi3_d"):
        assert res[C + name].min() > 0.0, name
    nominal = nominal_measures(make_arm(kind), scenario(kind), np.linspace(0, 2 * math.pi, 2001))
    assert nominal[:, 2].min() < 0.0  # psi3 of the nominal contour: it passes through the obstacle


def test_metrics_apply_to_the_rehab_systems_only(run_2link):
    res, _ = run_2link
    assert rehab_metrics.applies(res.system)

    class Other:
        components = {"driver": None, "sbw_reference": None}

    assert not rehab_metrics.applies(Other())


# -- 2-link, on_path (default set) --------------------------------------------------------------

def test_2link_runs_three_laps_and_no_link_enters_the_obstacle(run_2link):
    res, m = run_2link
    assert res.time[-1] == pytest.approx(10.0)
    assert res[C + "lap"].max() == 3  # lap 4 begun: about three laps in 10 s (v_d1 -> F_u/B_u = 2 m/s)
    assert res[C + "v_d[1]"][-1] == pytest.approx(2.0, rel=0.01)
    assert res[C + "clearance"].min() > 0.0
    assert m.values["clearance_min"] > 0.0
    assert not any("obstacle" in v for v in m.violations)


def test_2link_sharp_turns_excite_the_error_each_lap_and_it_does_not_grow(run_2link):
    """Starting on the path e_1(0) = 0; each lap's two sharp turns kick e_2 to ~3.6 m/s (the
    desired velocity turns 167 degrees within 3 mm) and e_1 to ~0.13 m, from which it decays:
    the laps repeat (lap 3 within 5 % of lap 2), and e_1 falls to below half its lap maximum
    before the next turn."""
    res, m = run_2link
    e1_laps, lap = lap_maxima(res)
    e2_laps, _ = lap_maxima(res, "e_2")
    assert e1_laps[0] < 0.2 and e2_laps[0] > 1.0
    assert e1_laps[2] == pytest.approx(e1_laps[1], rel=0.05)
    assert e2_laps[2] == pytest.approx(e2_laps[1], rel=0.1)
    e1 = np.linalg.norm(np.column_stack([res[f"{C}e_1[{i}]"] for i in (1, 2)]), axis=1)
    for k in (1, 2):
        assert e1[lap == k].min() < 0.5 * e1_laps[k]
    assert m.values["e1_max_lap2"] == pytest.approx(e1_laps[1])


def test_2link_torque_peaks_are_bounded_and_sit_at_the_sharp_turn(run_2link):
    """Peaks of a few hundred N.m (spec section 3), at s = 4.50 + 2 pi k within 0.1."""
    res, m = run_2link
    assert 100.0 < m.values["tau_peak"] < 1000.0
    s_peak = m.values["tau_peak_s"] % (2 * math.pi)
    assert abs(s_peak - 4.50) < 0.1 or abs(s_peak - 2.54) < 0.1
    tau = np.abs(np.column_stack([res[f"{C}tau_q[{i}]"] for i in (1, 2)]))
    assert np.isfinite(tau).all()
    assert np.median(tau.max(axis=1)) < 30.0  # away from the turns the torques are small


def test_2link_actual_arm_passes_the_joint_limit_and_the_run_reports_it(run_2link):
    """The planner protects the desired path only: the actual arm lags (e_1 ~ 0.06 m) and q_1
    dips below pi/16 in every lap; the metrics flag each interval with its time."""
    res, m = run_2link
    q1 = np.mod(res["arm_plant.q[1]"], 2 * math.pi)
    assert q1.min() < math.pi / 16
    assert res[C + "psi2"].min() < 0.0
    limit_violations = [v for v in m.violations if "joint limit" in v]
    assert len(limit_violations) >= 3  # one per lap
    assert all("t = " in v for v in limit_violations)
    assert res[C + "psi1"].min() > 0.0 and res[C + "psi3"].min() > 0.0


def test_2link_passivity_and_energy_balance(run_2link):
    """W(t) >= -c_2 (2.46) at every sample; (2.21) to 1e-4 of the energy turned over; (2.22)."""
    res, m = run_2link
    assert m.values["W_min"] >= m.values["W_bound"]
    assert res[C + "W"][-1] > 30.0  # 2 N along a path at 2 m/s for ~10 s
    kinetic = res[C + "V_d"]
    residual = res[C + "W_d"] - (kinetic - kinetic[0]) - res[C + "D_d"]
    assert np.abs(residual).max() < 1e-4 * (res[C + "D_d"][-1] + kinetic.max())
    assert res[C + "W_d"].min() >= -kinetic[0]
    assert not any("passivity" in v or "energy" in v for v in m.violations)


# -- 2-link, thesis_q0 ------------------------------------------------------------------------------

def test_2link_thesis_q0_elbow_passes_through_the_obstacle_and_the_run_says_so(run_2link_thesis_q0):
    """The thesis's q(0): the tip starts 0.43 m from x_d(0), the arm swings through the stretched
    singularity (psi1 ~ 0) and runs elbow-flipped; its elbow enters the obstacle: reported with
    times, while the planned contour stays clear."""
    res, m = run_2link_thesis_q0
    e1 = np.linalg.norm(np.column_stack([res[f"{C}e_1[{i}]"] for i in (1, 2)]), axis=1)
    assert e1[0] == pytest.approx(0.43, abs=0.01)
    assert res[C + "psi1"].min() < 1e-3
    assert res[C + "clearance"].min() < -0.1
    inside = [v for v in m.violations if "inside the obstacle" in v]
    assert inside and all("t = " in v for v in inside)
    first = rehab_metrics.negative_intervals(res.time, res[C + "clearance"])[0]
    assert 0.5 < first[0] < 3.5  # during the elbow-flipped phase of about 3.5 s
    assert res[C + "psi3_d"].min() > 0.0
    e1_laps, _ = lap_maxima(res)
    assert e1_laps[1] < 0.5 * e1_laps[0]  # the initial transient is gone in lap 2


# -- 3-link, spec q(0) (parameter set spec_q0) and on_path (default set) -------------------------

def test_3link_error_shrinks_from_the_initial_metre(run_3link_spec_q0):
    """Tip starts 1 m from x_d(0): max |e_1| per lap 1 m, then < 0.15 m, then < 0.05 m."""
    res, m = run_3link_spec_q0
    e1_laps, _ = lap_maxima(res, dim=3)
    assert e1_laps[0] == pytest.approx(1.0, rel=0.01)
    assert e1_laps[1] < 0.15 and e1_laps[2] < 0.05
    assert m.values["e1_final"] < 0.05


@pytest.mark.parametrize("which", ["on_path", "spec_q0"])
def test_3link_all_claims_hold(which, run_3link, run_3link_spec_q0):
    """Actual arm measures positive, no link end point in the obstacle, torques below 100 N.m,
    W above its bound, energy balance to 1e-4: no violation at all, from either start."""
    res, m = run_3link if which == "on_path" else run_3link_spec_q0
    for name in ("psi1", "psi2", "psi3", "clearance"):
        assert res[C + name].min() > 0.0, name
    assert m.values["tau_peak"] < 100.0
    assert m.values["W_min"] >= m.values["W_bound"]
    assert m.violations == []
    assert any("PASS" in line and "energy balance" in line for line in m.lines)


# -- report figures (cosim report) ------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_report_writes_the_chapter_3_figures(kind, run_2link, run_3link, tmp_path):
    from cosim.report import rehab as rehab_report

    res, _ = run_2link if kind == "2link" else run_3link
    written = rehab_report.make_figures(res, res.system, tmp_path)
    names = sorted(p.name for p in written)
    assert names == sorted(["measures_along_s.png", "measures_along_run.png", "workspace.png", "e1.png",
                            "torques.png", "passivity.png"])
    for path in written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000
    arm, sc = rehab_report.geometry(res.system, 3 if kind == "3link" else 2)
    assert arm.name == kind and sc.obstacles[0].radius == 0.5


def test_push_that_stops_brings_robot_to_rest_and_w_stays_bounded():
    """Patient profile 'stop' (released at 1 s): v_d1 decays with m_d/B_u = 0.1 s, the arm follows
    x_d to rest (|dx| < 1 cm/s at 3 s), and W stops growing: the robot gives back no energy
    beyond the bound (W(3 s) >= W(1 s) - c_2)."""
    res = simulate("rehab_2link.ssp", stop_time=3.0,
                   set_values={"patient.profile": "stop", "patient.stop_time": 1.0})
    m = rehab_metrics.compute(res, res.system)
    t = res.time
    v = res[C + "v_d[1]"]
    k1 = np.searchsorted(t, 1.0)
    assert v[k1] > 1.5
    assert v[np.searchsorted(t, 1.5)] == pytest.approx(v[k1] * math.exp(-5.0), rel=0.05, abs=1e-3)
    dx = np.linalg.norm(np.column_stack([res[f"arm_plant.dx[{i}]"] for i in (1, 2)]), axis=1)
    assert dx[-1] < 0.01
    force = np.linalg.norm(np.column_stack([res[f"patient.F[{i}]"] for i in (1, 2)]), axis=1)
    assert force[np.searchsorted(t, 1.01):].max() == 0.0
    work = res[C + "W"]
    assert work[-1] == pytest.approx(work[np.searchsorted(t, 1.0)], abs=0.01)  # no push, no work
    assert m.values["W_min"] >= m.values["W_bound"]


# -- the metrics' own logic on synthetic columns (no run) ---------------------------------------------

class FakeResults:
    def __init__(self, time, columns):
        self.time = np.asarray(time, float)
        self._c = {k: np.asarray(v, float) for k, v in columns.items()}

    def __getitem__(self, name):
        return self._c[name]

    def __contains__(self, name):
        return name in self._c


def synthetic(n=2001, **overrides):
    t = np.linspace(0.0, 2.0, n)
    s = 2 * math.pi * t  # one lap per second
    cols = {f"{C}s": s, f"{C}lap": np.floor(t), f"{C}W": 2.0 * t, f"{C}W_d": 2.0 * t,
            f"{C}V_d": np.zeros(n), f"{C}D_d": 2.0 * t, f"{C}psi1": np.ones(n), f"{C}psi2": np.ones(n),
            f"{C}psi3": np.ones(n), f"{C}clearance": np.ones(n), f"{C}kappa": np.ones(n)}
    for i in (1, 2):
        cols[f"{C}e_1[{i}]"] = 0.01 * np.exp(-t)
        cols[f"{C}e_2[{i}]"] = np.zeros(n)
        cols[f"{C}tau_q[{i}]"] = np.sin(3 * t) * i
        cols[f"{C}x_d[{i}]"] = np.cos(s) if i == 1 else np.sin(s)
        cols[f"arm_plant.F_meas[{i}]"] = np.ones(n)
    cols[f"{C}x_d[3]"] = np.zeros(n)
    cols.update(overrides)
    return FakeResults(t, cols)


def test_negative_intervals_finds_each_run_with_its_minimum():
    t = np.arange(10.0)
    values = np.array([1, -1, -3, 2, 2, -0.5, 1, 1, -2, -1])
    assert rehab_metrics.negative_intervals(t, values) == [(1.0, 2.0, -3.0, 2.0), (5.0, 5.0, -0.5, 5.0),
                                                          (8.0, 9.0, -2.0, 8.0)]
    assert rehab_metrics.negative_intervals(t, np.ones(10)) == []


def test_metrics_pass_a_clean_run_and_flag_each_broken_claim():
    clean = rehab_metrics.compute(synthetic())
    assert clean.violations == []
    assert clean.values["tau_peak"] == pytest.approx(2.0, rel=1e-3)
    n = 2001
    t = np.linspace(0.0, 2.0, n)
    broken = rehab_metrics.compute(synthetic(**{
        f"{C}clearance": np.where((t > 0.5) & (t < 0.7), -0.1, 1.0),  # inside the obstacle
        f"{C}psi1": np.where(t > 1.9, -1.0, 1.0),  # singularity at the end
        f"{C}W": -5.0 * t,  # the robot pushes the user: below any bound
        f"{C}D_d": 1.9 * t,  # energy balance off by 0.1 J/s
    }))
    text = "\n".join(broken.violations)
    assert "inside the obstacle: t = 0.5010..0.6990 s" in text
    assert "kinematic singularity" in text and "t = 1.9000..2.0000 s" in text
    assert "passivity bound broken" in text
    assert "energy balance (2.21) off" in text
    assert broken.values["clearance_min"] == -0.1


def test_3link_on_path_start_has_no_metre_transient(run_3link, run_3link_spec_q0):
    """Starting on the planned path (the default set), the first lap's error is the steady
    tracking error (< 0.05 m), not the 1 m initial offset of the spec's q(0)."""
    e1_on_path, _ = lap_maxima(run_3link[0], dim=3)
    e1_spec, _ = lap_maxima(run_3link_spec_q0[0], dim=3)
    assert e1_on_path[0] < 0.05 < e1_spec[0]
    assert run_3link[0][f"{C}e_1[1]"][0] == pytest.approx(0.0, abs=1e-6)
