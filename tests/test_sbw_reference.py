"""SBW reference model (spec sbw.md section 3): balance, tables, Jacobian, Radau agreement, feel, FMU.

Tolerances and where they come from:
* static equilibrium: 1e-7 relative after 150 s at 10 ms steps (the slowest mode near rest decays
  at 0.3..1 1/s; a Rosenbrock step leaves an equilibrium exactly in place, so the step size does
  not matter there);
* Radau agreement (the issue's acceptance): theta_sw, y_rack, theta_rw within 0.5 % of their
  peak, theta_sw within one encoder count 2*pi/72000 rad, both driver cases, 1 ms macro step,
  the FMU's default sub-stepping; the reference is scipy Radau (rtol 1e-7, atol 1e-10: RADAU_TOL)
  driven by the continuous tau_sw(t), the model sees tau_sw only at the 1 ms grid (start-of-step
  samples, FMI semantics; end-of-step samples, as cosim run's Gauss-Seidel delivers them, with
  input_hold = interpolate).  Measured: slalom 0.059 counts, circle 0.006 counts (ROS2 sub-steps
  only, exact_linear_steps = false: 0.167 and 0.004).  The reference's own error is far below
  that: against Radau at rtol 1e-9, atol 1e-12 (a third of the speed) it differs by at most
  1.7e-6 counts in theta_sw and 6e-13 m in y_rack, in both cases and the four steering feels,
  and its slow-manifold accelerations by 9e-6 rad/s^2 rms (slalom) and 4e-8 (circle);
* Jacobian vs central differences: 1e-6 relative; the structured ROS2 solve vs a dense numpy
  ROS2 step: 1e-12 relative;
* accelerations: with ROS2 sub-steps only, the outputs at least 10x closer (rms) to Radau's than
  the raw right-hand side at the integrated state; with the exact steps (the default), closer to
  Radau's than with ROS2.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from fmus.driver.model import Driver
from fmus.sbw_common.tables import OddTable, TableError, read_csv_table
from fmus.sbw_reference.model import DEFAULTS, ROS2_GAMMA, STATE_NAMES, SbwReference

ENCODER_COUNT = 2.0 * math.pi / 72000.0
DEG = math.pi / 180.0
ROOT = Path(__file__).resolve().parent.parent


# -- helpers ------------------------------------------------------------------------
def run_model(model: SbwReference, tau, stop: float, dt: float = 1e-3) -> np.ndarray:
    """States at t = 0, dt, ..., stop with tau_sw sampled at the macro-step grid (as a master does)."""
    n = int(round(stop / dt))
    out = np.empty((n + 1, 7))
    out[0] = model.x
    for k in range(n):
        t = k * dt
        model.step(t, dt, {"tau_sw": tau(t)})
        out[k + 1] = model.x
    return out


def static_balance(tau: float, params: dict | None = None) -> dict[str, float]:
    """Hand-derived rest state for a constant driver torque (all speeds 0, so every friction is 0).

    ddtheta_sw = 0          ->  theta_tbar = tau/KT
    dtheta_sp  = 0          ->  theta_sw - theta_sp = KT*theta_tbar/Ksc = tau/Ksc
    ddy_rack   = 0          ->  2*KL/NL*(y/NL - theta_rw) = KT/Rp*theta_tbar + F_boost(theta_tbar)
    ddtheta_rw = 0          ->  KL*(y/NL - theta_rw) = tau_fb(theta_rw)
    so tau_fb(theta_rw) = NL/2*(tau/Rp + F_boost(tau/KT)), solved for theta_rw with the default
    (restoring) sign and the fit in degrees; tau_fb(a) = -(Mz3*d^3 - Mz2*d^2 - Mz1*d + Mz0), d in deg.
    """
    p = dict(DEFAULTS)
    p.update(params or {})
    KT, Ksc, Rp, KL, NL = p["KT"], p["Ksc"], p["Rp"], p["KL"], p["NL"]
    tb = tau / KT
    twist_deg = abs(tb) / DEG
    boost = float(np.interp(twist_deg, p["boost_twist"], p["boost_force"])) * p["boost_scale"]
    boost = math.copysign(boost, tb)
    rack_force = tau / Rp + boost
    wheel_torque = NL / 2.0 * rack_force

    def tau_fb(theta: float) -> float:
        d = theta / DEG
        return -(p["Mz3"] * d**3 - p["Mz2"] * d**2 - p["Mz1"] * d + p["Mz0"])

    theta_rw = brentq(lambda a: tau_fb(a) - wheel_torque, -7.0 * DEG, 7.0 * DEG, xtol=1e-15)
    y = NL * (theta_rw + wheel_torque / KL)
    theta_sp = tb + y / Rp
    return {"theta_sw": theta_sp + tau / Ksc, "theta_sp": theta_sp, "y_rack": y, "theta_rw": theta_rw,
            "theta_tbar": tb}


# -- static equilibrium -------------------------------------------------------------------
@pytest.mark.parametrize("tau", [0.9, -0.9, 0.3, 2.0])
def test_static_equilibrium_matches_hand_balance(tau: float) -> None:
    model = SbwReference({"max_substep": 1e-2})
    states = run_model(model, lambda t: tau, 150.0, dt=1e-2)
    want = static_balance(tau)
    out = model.outputs(150.0, {"tau_sw": tau})
    for name in ("theta_sw", "theta_sp", "y_rack", "theta_rw", "theta_tbar"):
        assert out[name] == pytest.approx(want[name], rel=1e-7), name
    # at rest: speeds and frictions vanish, the aligning torque balances the linkage
    for name in ("dtheta_sw", "dy_rack", "dtheta_rw", "tau_fr_sc", "F_fr_rack", "tau_fr_kp"):
        assert abs(out[name]) < 1e-7, name
    assert out["tau_road"] == pytest.approx(-out["tau_fb"])
    assert np.all(np.isfinite(states))


def test_equilibrium_is_odd_apart_from_the_fit_offset() -> None:
    """With the fit's even terms off (Mz0 = Mz2 = 0) the model is odd: tau -> -tau mirrors the state."""
    params = {"Mz0": 0.0, "Mz2": 0.0, "max_substep": 1e-3}
    a = run_model(SbwReference(params), lambda t: 0.9 * (1 - math.exp(-3 * t)), 3.0)
    b = run_model(SbwReference(params), lambda t: -0.9 * (1 - math.exp(-3 * t)), 3.0)
    np.testing.assert_allclose(a, -b, rtol=0, atol=1e-12 * np.abs(a).max())


# -- tables ---------------------------------------------------------------------------------
def test_default_tables_are_the_spec_tables() -> None:
    assert DEFAULTS["boost_twist"] == [0, 0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 5.0]
    assert DEFAULTS["boost_force"] == [0, 25, 100, 600, 1400, 2500, 4800, 7000, 8000]
    m = SbwReference()
    assert m.sc_friction(0.05) == pytest.approx(0.6) and m.sc_friction(0.025) == pytest.approx(0.3)
    assert m.rack_friction(0.005) == pytest.approx(240.484)
    assert m.rack_friction(0.0025) == pytest.approx(120.242)
    assert m.kp_friction(0.01) == pytest.approx(0.5) and m.kp_friction(0.005) == pytest.approx(0.25)
    # held beyond the last point
    assert m.sc_friction(10.0) == pytest.approx(0.6) and m.rack_friction(-3.0) == pytest.approx(-240.484)
    assert m.boost(10 * DEG) == pytest.approx(8000.0) and m.boost(-6 * DEG) == pytest.approx(-8000.0)
    # linear between points: 1.25 deg lies halfway between 600 N and 1400 N
    assert m.boost(1.25 * DEG) == pytest.approx(1000.0)
    assert m.boost(-0.375 * DEG) == pytest.approx(-62.5)
    # the CSV files the defaults come from hold the same numbers
    assert read_csv_table(ROOT / "fmus/sbw_reference/tables/boost.csv")[1] == DEFAULTS["boost_force"]


@given(st.floats(min_value=-20.0, max_value=20.0, allow_nan=False))
def test_boost_table_is_odd_and_monotone(v: float) -> None:
    m = SbwReference()
    twist = v * DEG
    assert m.boost(-twist) == -m.boost(twist)
    value, slope = m.boost.value_and_slope(twist)
    assert value == m.boost(twist) and slope >= 0.0
    assert m.boost(twist + 0.01 * DEG) >= m.boost(twist)


def test_table_slope_and_pieces() -> None:
    t = OddTable([0.0, 1.0, 2.0], [0.0, 2.0, 3.0])
    assert t.value_and_slope(0.5) == (1.0, 2.0)
    assert t.value_and_slope(-1.5) == (-2.5, 1.0)
    assert t.value_and_slope(5.0) == (3.0, 0.0)
    assert t.piece_bounds(0.3) == (-1.0, 1.0)  # the piece through 0 is one straight piece
    assert t.piece_bounds(1.5) == (1.0, 2.0)
    assert t.piece_bounds(-7.0) == (-math.inf, -2.0)


@pytest.mark.parametrize(
    ("x", "y"),
    [([0.1, 1.0], [0.0, 1.0]), ([0.0, 1.0], [0.5, 1.0]), ([0.0, 1.0, 1.0], [0, 1, 2]), ([0.0], [0.0]),
     ([0.0, 1.0], [0.0]), ([0.0, float("nan")], [0.0, 1.0])],
)
def test_bad_tables_are_rejected(x: list, y: list) -> None:
    with pytest.raises(TableError):
        OddTable(x, y)


@pytest.mark.parametrize(
    "params",
    [{"mz_angle_unit": "grad"}, {"mz_sign": 0.5}, {"Isw": 0.0}, {"input_hold": "cubic"},
     {"boost_twist": [0.0, 0.5, 0.4, 1, 1.5, 2, 3, 4, 5]}, {"no_such_parameter": 1.0}],
)
def test_bad_parameters_are_rejected(params: dict) -> None:
    with pytest.raises(ValueError):
        SbwReference(params)


# -- aligning torque -------------------------------------------------------------------------
def test_aligning_torque_fit_units_and_sign() -> None:
    m = SbwReference()
    theta = 5.0 * DEG
    d = 5.0
    mz = 0.3655 * d**3 - 0.027 * d**2 - 62.467 * d + 7e-5
    tau_fb, slope = m.aligning_torque(theta)
    assert tau_fb == pytest.approx(-mz)
    assert slope > 0.0  # restoring: resists the road wheel
    # the fit peaks near 7.6 deg (about 316 N.m)
    angles = np.linspace(0, 12, 2401) * DEG
    values = [m.aligning_torque(a)[0] for a in angles]
    assert angles[int(np.argmax(values))] / DEG == pytest.approx(7.6, abs=0.1)
    assert max(values) == pytest.approx(316.0, rel=0.01)
    literal = SbwReference({"mz_sign": 1.0, "mz_angle_unit": "rad"})
    assert literal.aligning_torque(theta)[0] == pytest.approx(
        0.3655 * theta**3 - 0.027 * theta**2 - 62.467 * theta + 7e-5)
    assert literal.aligning_torque(theta)[1] < 0.0


# -- Jacobian and the structured solve -----------------------------------------------------------
STATES = [
    [0.01, 0.02, 0.008, 5e-5, 1e-3, 4e-4, 2e-3],  # column friction in its linear zone
    [0.1, 0.4, 0.09, 6e-4, 3e-3, 5e-3, 8e-3],  # saturated column friction, boost in a steep piece
    [-0.05, -0.3, -0.04, -3e-4, -0.01, -2e-3, -0.03],  # every friction saturated
    [0.01, 0.25, 0.008, 5e-5, 1e-3, 4e-4, 2e-3],  # column friction on its second piece (a slip), +
    [-0.01, -0.25, -0.008, -5e-5, -1e-3, -4e-4, -2e-3],  # and -
]


@pytest.mark.parametrize("x", STATES)
def test_analytic_jacobian_matches_finite_differences(x: list[float]) -> None:
    m = SbwReference({"Tv": 0.3, "tire_spin": 20.0})
    J = np.array(m.jacobian(x, 0.4))
    for j in range(7):
        h = 1e-9 * max(1e-3, abs(x[j]))
        xp, xm = list(x), list(x)
        xp[j] += h
        xm[j] -= h
        column = (np.array(m.derivatives(xp, 0.4)) - np.array(m.derivatives(xm, 0.4))) / (2 * h)
        np.testing.assert_allclose(J[:, j], column, rtol=1e-6, atol=1e-6 * np.abs(J).max(),
                                   err_msg=f"d/d{STATE_NAMES[j]}")


@pytest.mark.parametrize("x", STATES)
def test_structured_ros2_step_equals_dense_ros2(x: list[float]) -> None:
    """The hand-eliminated solve is the ROS2 formula with a dense numpy solve."""
    m = SbwReference({"Tv": 0.3, "tire_spin": 20.0})
    h, tau0, tau1 = 2e-4, 0.4, 0.45
    J = np.array(m.jacobian(x, tau0))
    W = np.eye(7) - ROS2_GAMMA * h * J
    f0 = np.array(m.derivatives(x, tau0))
    k1 = np.linalg.solve(W, f0)
    f1 = np.array(m.derivatives(list(np.array(x) + h * k1), tau1))
    k2 = np.linalg.solve(W, f1 - 2 * k1)
    want = np.array(x) + 1.5 * h * k1 + 0.5 * h * k2
    got = list(x)
    m._ros2_substep(got, h, tau0, tau1, None, (-math.inf, math.inf) * 4)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("slopes_from", [None, *range(len(STATES))])
@pytest.mark.parametrize("params", [{}, {"Tv": 0.3, "tire_spin": 20.0}, {"tolerance": 0.0}])
def test_written_out_ros2_substep_is_the_readable_one_bit_for_bit(params: dict,
                                                                 slopes_from: int | None) -> None:
    """The hot-loop ROS2 step (everything inline) against its readable form: the same state,
    stage-2 point, piece code and error estimate to the last bit, with the start's Jacobian and
    with one whose table slopes come from another state (the step beyond a kink)."""
    for x in STATES:
        slopes_at = None if slopes_from is None else STATES[slopes_from]
        fast, slow = SbwReference(params), SbwReference(params)
        bounds = fast._piece_bounds(x)
        for h, tau0, tau1 in ((2e-4, 0.4, 0.45), (1e-3, -0.9, -0.9), (6.25e-5, 0.0, 1.5)):
            got, want = list(x), list(x)
            code = fast._ros2_substep(got, h, tau0, tau1, slopes_at, bounds)
            assert code == slow._ros2_substep_readable(want, h, tau0, tau1, slopes_at, bounds)
            assert got == want and fast.stage2 == slow.stage2 and fast._error == slow._error



def test_pieces_kept_from_the_last_step_are_the_states_and_follow_a_set_state() -> None:
    """A step takes the table pieces of its start from the last step's end (not recomputed):
    over the slalom's slip phases they are the pieces of the state every step, and a state set
    from outside (a restore, a test) is looked up afresh: a model given another's state mid-run
    then follows it to the last bit."""
    driver = CASES["slalom"]
    m = SbwReference({"input_hold": "interpolate"})
    for k in range(1500):
        m.step(k * 1e-3, 1e-3, {"tau_sw": driver.value((k + 1) * 1e-3)[0]})
        assert m._bounds == m._piece_bounds(m.x), f"t = {(k + 1) * 1e-3:.3f} s"
    assert m.kink_splits > 10  # the slip phases were crossed
    other = SbwReference({"input_hold": "interpolate"})
    other.x = m.x[:]
    other.held_input(1.499, 1e-3, {"tau_sw": driver.value(1.5)[0]})  # the same input history
    other._h_next = m._h_next
    for k in range(1500, 2500):
        inputs = {"tau_sw": driver.value((k + 1) * 1e-3)[0]}
        m.step(k * 1e-3, 1e-3, inputs)
        other.step(k * 1e-3, 1e-3, inputs)
        assert other.x == m.x, f"t = {(k + 1) * 1e-3:.3f} s"

# -- agreement with a tight Radau solution -------------------------------------------------------
CASES = {"slalom": Driver({"profile": "slalom"}), "circle": Driver({"profile": "circle"})}


#: (rtol, atol) of the 10 s Radau references (see the module docstring for what it costs in accuracy)
RADAU_TOL = (1e-7, 1e-10)


def radau_run(params: dict, driver: Driver) -> np.ndarray:
    """States at t = 0, 1 ms, ..., 10 s by scipy Radau with the continuous tau_sw(t)."""
    m = SbwReference(params)
    sol = solve_ivp(lambda t, x: m.derivatives(x, driver.value(t)[0]), (0.0, 10.0), [0.0] * 7,
                    method="Radau", rtol=RADAU_TOL[0], atol=RADAU_TOL[1], t_eval=np.arange(0, 10001) * 1e-3,
                    jac=lambda t, x: m.jacobian(x, driver.value(t)[0]), max_step=0.01)
    assert sol.success
    return sol.y.T


@pytest.fixture(scope="module")
def radau_solutions() -> dict[str, np.ndarray]:
    return {case: radau_run({}, driver) for case, driver in CASES.items()}


def _errors(states: np.ndarray, ref: np.ndarray) -> dict[str, tuple[float, float]]:
    out = {}
    for name in ("theta_sw", "y_rack", "theta_rw"):
        i = STATE_NAMES.index(name)
        out[name] = (float(np.max(np.abs(states[:, i] - ref[:, i]))), float(np.max(np.abs(ref[:, i]))))
    return out


@pytest.mark.parametrize("case", ["slalom", "circle"])
def test_agrees_with_radau_at_1ms_macro_step(case: str, radau_solutions: dict[str, np.ndarray]) -> None:
    driver = CASES[case]
    states = run_model(SbwReference(), lambda t: driver.value(t)[0], 10.0)
    errors = _errors(states, radau_solutions[case])
    for name, (err, peak) in errors.items():
        assert peak > 0.0
        assert err <= 0.005 * peak, f"{case} {name}: error {err:.3g} vs 0.5 % of peak {peak:.3g}"
    assert errors["theta_sw"][0] <= ENCODER_COUNT, f"{case}: theta_sw error {errors['theta_sw'][0]:.3g} rad"


@pytest.mark.slow
@pytest.mark.parametrize("params", [{"boost_scale": 1.5}, {"boost_scale": 0.5}, {"Ksc": 67.796},
                                    {"tire_spin": 30.0, "Tv": 0.5}])
def test_agrees_with_radau_for_other_steering_feels(params: dict) -> None:
    """The steering-feel parameter sets of the systems (and the off-by-default terms) keep the
    acceptance accuracy in the slalom, the harder case (measured: 0.053..0.064 encoder counts; ROS2
    sub-steps only: 0.12..0.18)."""
    driver = CASES["slalom"]
    states = run_model(SbwReference(params), lambda t: driver.value(t)[0], 10.0)
    errors = _errors(states, radau_run(params, driver))
    for name, (err, peak) in errors.items():
        assert err <= 0.005 * peak, name
    assert errors["theta_sw"][0] <= ENCODER_COUNT


def test_gauss_seidel_samples_need_the_interpolating_hold(radau_solutions: dict[str, np.ndarray]) -> None:
    """A Gauss-Seidel master that steps the driver first hands the reference tau_sw(t + dt) at the
    start of the step from t: 'interpolate' then is a true first-order hold (within the encoder
    count), while 'extrapolate' would lead the input by one step."""
    driver = CASES["slalom"]
    ref = radau_solutions["slalom"]

    def gauss_seidel_run(hold: str) -> np.ndarray:
        m = SbwReference({"input_hold": hold})
        states = np.empty((10001, 7))
        states[0] = m.x
        for k in range(10000):
            m.step(k * 1e-3, 1e-3, {"tau_sw": driver.value((k + 1) * 1e-3)[0]})
            states[k + 1] = m.x
        return states

    assert _errors(gauss_seidel_run("interpolate"), ref)["theta_sw"][0] <= 0.5 * ENCODER_COUNT
    assert _errors(gauss_seidel_run("extrapolate"), ref)["theta_sw"][0] > ENCODER_COUNT


def test_kink_handling_is_what_keeps_the_slalom_accurate(radau_solutions: dict[str, np.ndarray]) -> None:
    """Fixed ROS2 sub-steps without the kink handling miss a stick phase of the column friction in
    the slalom (the step that probes the stiff linear zone with the saturated-side Jacobian is
    pushed back out); with it, the same fixed sub-steps are accurate.  (Error control alone would
    also get there, but at 14x the rejected steps.)"""
    driver = CASES["slalom"]
    fixed = {"tolerance": 0.0, "max_substep": 5e-4}
    plain = run_model(SbwReference({**fixed, "kink_bisections": 0}), lambda t: driver.value(t)[0], 10.0)
    assert _errors(plain, radau_solutions["slalom"])["theta_sw"][0] > 10 * ENCODER_COUNT
    kinked = run_model(SbwReference(fixed), lambda t: driver.value(t)[0], 10.0)
    assert _errors(kinked, radau_solutions["slalom"])["theta_sw"][0] < 0.5 * ENCODER_COUNT


@pytest.mark.parametrize("exact", [True, False], ids=["exact", "ros2"])
@pytest.mark.parametrize("case", ["slalom", "circle"])
def test_accelerations_are_well_conditioned(case: str, exact: bool,
                                            radau_solutions: dict[str, np.ndarray]) -> None:
    """The raw right-hand side at a state off the stiff zone's slow manifold multiplies its
    distance from the manifold by ~1.8e5 1/s.  With ROS2 sub-steps only, the integrated state is
    off it by the integration error: the ddtheta_sw output (slow-manifold acceleration there) and
    ddtheta_sw_mean = (dtheta_sw(t) - dtheta_sw(t - dt))/dt are at least 10x closer to Radau's than
    the raw right-hand side.  The exact steps keep the state on the manifold to rounding: there
    even the raw right-hand side is close, and both outputs are closer to Radau's than with ROS2."""
    driver = CASES[case]
    ref = radau_solutions[case]
    m = SbwReference({"exact_linear_steps": exact})
    raw, instantaneous, mean = np.zeros(10001), np.zeros(10001), np.zeros(10001)
    for k in range(10000):
        speed = m.x[1]
        m.step(k * 1e-3, 1e-3, {"tau_sw": driver.value(k * 1e-3)[0]})
        tau_now = driver.value((k + 1) * 1e-3)[0]
        out = m.outputs((k + 1) * 1e-3, {"tau_sw": tau_now})
        instantaneous[k + 1], mean[k + 1] = out["ddtheta_sw"], out["ddtheta_sw_mean"]
        raw[k + 1] = m.derivatives(m.x, tau_now)[1]
        assert out["ddtheta_sw_mean"] == (m.x[1] - speed) / 1e-3
    ref_instantaneous = np.array([SbwReference().derivatives(ref[k], driver.value(k * 1e-3)[0])[1]
                                  for k in range(10001)])
    ref_mean = np.r_[0.0, np.diff(ref[:, 1]) / 1e-3]
    rms = lambda e: float(np.sqrt(np.mean(np.square(e[1000:]))))  # noqa: E731
    raw_error = rms(raw - ref_instantaneous)
    if exact:  # measured: slalom 0.68 and 0.53 (ROS2 only: 0.81, 0.60), circle 2e-5 and 7e-6
        limit = {"slalom": 0.75, "circle": 1e-4}[case]
        assert rms(instantaneous - ref_instantaneous) < limit
        assert rms(mean - ref_mean) < limit
    else:
        assert rms(instantaneous - ref_instantaneous) < 0.1 * raw_error
        assert rms(mean - ref_mean) < 0.1 * raw_error


def test_extrapolated_hold_beats_zero_order_hold(radau_solutions: dict[str, np.ndarray]) -> None:
    """Why the input is extrapolated: holding tau_sw constant delays it by half a step.

    For the slalom the zero-order hold uses most of the encoder-count budget (about 0.8 count),
    the linear extrapolation a fraction of it.
    """
    driver = CASES["slalom"]
    ref = radau_solutions["slalom"]
    zoh = run_model(SbwReference({"input_hold": "zoh"}), lambda t: driver.value(t)[0], 10.0)
    extrapolated = run_model(SbwReference(), lambda t: driver.value(t)[0], 10.0)
    assert _errors(zoh, ref)["theta_sw"][0] > 2.0 * _errors(extrapolated, ref)["theta_sw"][0]
    # with the driver's exact derivative as the slope, the hold is as good as the extrapolation
    m = SbwReference({"input_hold": "derivative"})
    states = np.empty((10001, 7))
    states[0] = m.x
    for k in range(10000):
        tau, dtau = driver.value(k * 1e-3)
        m.step(k * 1e-3, 1e-3, {"tau_sw": tau, "dtau_sw": dtau})
        states[k + 1] = m.x
    assert _errors(states, radau_solutions["slalom"])["theta_sw"][0] <= ENCODER_COUNT


@pytest.fixture(scope="module")
def step_reference() -> np.ndarray:
    """theta_sw at 101 .. 600 ms after a 1 N.m step at 0.1 s, scipy Radau restarted at the step
    (rtol 1e-8, atol 1e-11: within 2.5e-7 counts of rtol 1e-10, atol 1e-13)."""
    ref = SbwReference()
    before = solve_ivp(lambda t, x: ref.derivatives(x, 0.0), (0.0, 0.1), [0.0] * 7, method="Radau",
                       rtol=1e-8, atol=1e-11, jac=lambda t, x: ref.jacobian(x, 0.0))
    after = solve_ivp(lambda t, x: ref.derivatives(x, 1.0), (0.1, 0.6), before.y[:, -1], method="Radau",
                      rtol=1e-8, atol=1e-11, jac=lambda t, x: ref.jacobian(x, 1.0),
                      t_eval=np.arange(101, 601) * 1e-3)
    return after.y[0]


@pytest.mark.parametrize("jump_ratio", [None, math.inf])
def test_step_input_is_held_not_overshot(jump_ratio: float | None, monkeypatch: pytest.MonkeyPatch,
                                         step_reference: np.ndarray) -> None:
    """A 1 N.m step at a grid point: the extrapolating hold must see the jump and hold it
    (without the jump guard, jump_ratio = inf, it ramps the torque to 2 N.m over the next step)."""
    import fmus.sbw_reference.model as reference_module

    if jump_ratio is not None:
        monkeypatch.setattr(reference_module, "JUMP_RATIO", jump_ratio)
    driver = Driver({"profile": "step", "step_time": 0.1, "step_amplitude": 1.0})
    states = run_model(SbwReference(), lambda t: driver.value(t)[0], 0.6)
    error = np.max(np.abs(states[101:, 0] - step_reference))
    if jump_ratio is None:
        # measured 0.69 count: the ringing of the 1 kHz column mode after the step is resolved
        # down to min_substep = 1/16 ms only (0.17 count with 1/32 ms)
        assert error < ENCODER_COUNT
    else:
        assert error > 10 * ENCODER_COUNT  # measured 94 counts


def test_stable_and_accurate_with_one_substep_in_the_stiff_zone() -> None:
    """A small constant torque from rest keeps the column friction in its linear zone (eigenvalue
    ~ -1.8e5 1/s) the whole time; one fixed ROS2 step per 1 ms (h*lambda ~ 180) stays stable and
    within 1e-3 of Radau."""
    tau = 0.05
    m = SbwReference({"max_substep": 1e-3, "tolerance": 0.0})
    states = run_model(m, lambda t: tau, 2.0)
    ref = SbwReference()
    sol = solve_ivp(lambda t, x: ref.derivatives(x, tau), (0.0, 2.0), [0.0] * 7, method="Radau",
                    rtol=1e-9, atol=1e-12, jac=lambda t, x: ref.jacobian(x, tau), t_eval=[0.5, 1.0, 2.0])
    assert np.all(np.isfinite(states))
    th, w, sp, y = states[:, 0], states[:, 1], states[:, 2], states[:, 3]
    tbar = sp - y / DEFAULTS["Rp"]
    spool_speed = w + (DEFAULTS["Ksc"] * (th - sp) - DEFAULTS["KT"] * tbar) / DEFAULTS["Bsc"]
    assert np.max(np.abs(spool_speed)) < 0.05  # the column friction never left its linear zone
    for k, t in enumerate((0.5, 1.0, 2.0)):
        row = states[int(round(t * 1000))]
        for i in (0, 3, 5):
            assert row[i] == pytest.approx(sol.y[i, k], rel=1e-3), (t, STATE_NAMES[i])


# -- steering feel --------------------------------------------------------------------------------------
def test_boost_and_column_stiffness_change_the_feel_as_physics_says() -> None:
    """More boost: the same torque turns the wheels further (lighter steering); a stiffer column less."""
    tau = 0.9

    def rest_angle(params: dict) -> float:
        m = SbwReference({**params, "max_substep": 1e-2})
        run_model(m, lambda t: tau, 150.0, dt=1e-2)
        return m.x[0]

    base = rest_angle({})
    more_boost = rest_angle({"boost_scale": 1.5})
    stiff_column = rest_angle({"Ksc": 2 * DEFAULTS["Ksc"]})
    assert more_boost > base * 1.2 and stiff_column < base
    assert more_boost == pytest.approx(static_balance(tau, {"boost_scale": 1.5})["theta_sw"], rel=1e-6)
    stiff_balance = static_balance(tau, {"Ksc": 2 * DEFAULTS["Ksc"]})
    assert stiff_column == pytest.approx(stiff_balance["theta_sw"], rel=1e-6)
    # the column stiffness enters as tau/Ksc exactly
    assert base - stiff_column == pytest.approx(tau / DEFAULTS["Ksc"] - tau / (2 * DEFAULTS["Ksc"]), rel=1e-6)


# -- the FMU ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reference_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from cosim.export.fmu_build import build_unit

    return build_unit(ROOT / "fmus" / "sbw_reference", tmp_path_factory.mktemp("fmus"))


def test_fmu_equals_plain_model(reference_fmu: Path) -> None:
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(str(reference_fmu))
    names = {v.name: v for v in md.modelVariables}
    for name in ("theta_sw", "y_rack", "theta_rw", "tau_fb", "tau_road", "Mz1", "mz_angle_unit",
                 "boost_force[9]", "sc_friction_speed[2]"):
        assert name in names, name
    assert names["mz_angle_unit"].type == "Enumeration"
    assert [i.name for i in names["mz_angle_unit"].declaredType.items] == ["deg", "rad"]
    assert names["theta_sw"].unit == "rad" and names["tau_fb"].unit == "N.m"
    ddtheta = [o for o in md.outputs if o.variable.name == "ddtheta_sw"][0]
    assert [d.name for d in ddtheta.dependencies] == ["tau_sw"]

    driver = CASES["slalom"]
    t = np.arange(0, 1001) * 1e-3
    signal = np.array([(ti, driver.value(ti)[0]) for ti in t], dtype=[("time", float), ("tau_sw", float)])
    params = {"boost_scale": 1.3, "boost_force[9]": 9000.0, "Mz1": 60.0}
    res = simulate_fmu(str(reference_fmu), stop_time=1.0, step_size=1e-3, output_interval=1e-3,
                       input=signal, start_values=params, output=["theta_sw", "y_rack", "tau_road"])
    plain_params = {"boost_scale": 1.3, "Mz1": 60.0,
                    "boost_force": DEFAULTS["boost_force"][:-1] + [9000.0],
                    # the FMU's default (the systems' hold), an Enumeration start: its item's name
                    "input_hold": next(i.name for i in names["input_hold"].declaredType.items
                                       if i.value == names["input_hold"].start)}
    states = run_model(SbwReference(plain_params), lambda ti: driver.value(ti)[0], 1.0)
    np.testing.assert_allclose(res["theta_sw"], states[: len(res), 0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(res["y_rack"], states[: len(res), 3], rtol=0, atol=1e-16)


def test_fmu_state_restores_the_input_history_and_step_size(reference_fmu: Path) -> None:
    """get/set FMU state brings back the hidden state too (last input sample, next sub-step size):
    replaying the same steps after a restore gives bit-identical outputs."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    md = read_model_description(str(reference_fmu))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    unzip = extract(str(reference_fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier="sbw_reference", instanceName="ref")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    driver = CASES["slalom"]

    def advance(k0: int, n: int) -> list[float]:
        out = []
        for k in range(k0, k0 + n):
            slave.setReal([refs["tau_sw"]], [driver.value(k * 1e-3)[0]])
            slave.doStep(currentCommunicationPoint=k * 1e-3, communicationStepSize=1e-3)
            out.extend(slave.getReal([refs["theta_sw"], refs["dtheta_sw"], refs["y_rack"]]))
        return out

    advance(0, 900)  # into the first stick phase of the column friction
    state = slave.getFMUstate()
    first = advance(900, 100)
    slave.setFMUstate(state)
    second = advance(900, 100)
    slave.freeFMUstate(state)
    slave.terminate()
    slave.freeInstance()
    assert first == second


# -- where the equations have a rest state at all ---------------------------------------------------
def fit_peak() -> tuple[float, float]:
    """(angle [rad], torque [N.m]) of the restoring aligning torque -Mz(d)'s peak, d in degrees:
    the positive root of dMz/dd = 3*Mz3*d^2 - 2*Mz2*d - Mz1 (spec 3.2: about 7.6 deg, 316 N.m)."""
    p = DEFAULTS
    d = max(np.roots([3 * p["Mz3"], -2 * p["Mz2"], -p["Mz1"]]).real)
    return d * DEG, -(p["Mz3"] * d**3 - p["Mz2"] * d**2 - p["Mz1"] * d + p["Mz0"])


def quasi_static_wheel_torque(tau: float, boost_scale: float) -> float:
    """What a constant tau_sw asks of the road wheel at rest (hand balance, see static_balance):
    NL/2*(tau/Rp + boost_scale*F_boost(tau/KT))."""
    p = DEFAULTS
    boost = boost_scale * float(np.interp(abs(tau) / p["KT"] / DEG, p["boost_twist"], p["boost_force"]))
    return p["NL"] / 2.0 * (abs(tau) / p["Rp"] + boost)


def largest_stable_amplitude(boost_scale: float) -> float:
    """The driver torque whose rest state puts the road wheel at the fit's peak: above it the
    aligning torque cannot hold the rack force, no equilibrium exists and the road wheel runs off
    past the peak, where the fit's slope (the wheel's stiffness to ground) is negative."""
    peak = fit_peak()[1]
    return brentq(lambda a: quasi_static_wheel_torque(a, boost_scale) - peak, 0.0, 1e3, xtol=1e-12)


def test_divergence_beyond_the_aligning_torque_peak_is_physical() -> None:
    """The hypothesis case amplitude=4, f1=1, boost_scale=3 blew up at t=0.438 s.  That is the
    equations, not the integrator: at rest 4 N.m with 3x boost asks the road wheel for about 890 N.m,
    2.8x the aligning-torque fit's peak (316 N.m at 7.57 deg), so there is no equilibrium; scipy
    Radau (rtol 1e-9) diverges at the same time; the Jacobian's largest eigenvalue is negative while
    the road wheel is below the fit's peak and real and positive beyond it (measured: it crosses 0 at
    7.579 deg); and up to then the model follows Radau within one encoder count."""
    amplitude, boost_scale = 4.0, 3.0
    peak_angle, peak_torque = fit_peak()
    assert quasi_static_wheel_torque(amplitude, boost_scale) > 2.5 * peak_torque
    assert largest_stable_amplitude(boost_scale) < amplitude
    driver = Driver({"profile": "chirp", "chirp_amplitude": amplitude, "chirp_f0": 0.5, "chirp_f1": 1.0,
                     "chirp_duration": 0.5})
    tau = lambda t: driver.value(t)[0]  # noqa: E731
    m = SbwReference({"boost_scale": boost_scale})

    def runaway(t: float, x: np.ndarray) -> float:
        return float(np.max(np.abs(x))) - 1e4

    runaway.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(lambda t, x: m.derivatives(x, tau(t)), (0.0, 0.5), [0.0] * 7, method="Radau",
                    rtol=1e-9, atol=1e-12, jac=lambda t, x: m.jacobian(x, tau(t)), events=runaway,
                    dense_output=True)
    assert sol.status == 1 and 0.4 < sol.t[-1] < 0.45  # Radau runs away too (measured t = 0.427 s)

    below, beyond = [], []
    for t in np.linspace(0.0, 0.4, 401):
        x = sol.sol(t)
        eig = np.linalg.eigvals(np.array(m.jacobian(x, tau(t))))
        lead = eig[np.argmax(eig.real)]
        if x[5] < peak_angle - 0.05 * DEG:
            below.append(lead.real)
        elif x[5] > peak_angle + 0.05 * DEG:
            beyond.append(lead)
    assert len(below) > 100 and len(beyond) > 20
    assert max(below) < 0.0
    assert all(e.real > 0.0 and e.imag == 0.0 for e in beyond)

    # the model (exact steps and ROS2 sub-steps alike) follows Radau up to the runaway and runs
    # away with it: the road wheel passes the fit's peak within 5 ms of Radau's run passing it
    ref = sol.sol(np.arange(301) * 1e-3).T
    passed_at = float(sol.t[np.argmax(sol.y[5] > peak_angle)])
    for exact in (True, False):
        model = SbwReference({"boost_scale": boost_scale, "exact_linear_steps": exact})
        states = run_model(model, tau, 0.3)
        assert np.max(np.abs(states[:, 0] - ref[:, 0])) < ENCODER_COUNT
        assert np.max(np.abs(states[:, 5] - ref[:, 5])) < 1e-4 * np.max(np.abs(ref[:, 5]))
        k = 300
        while model.x[5] <= peak_angle:
            model.step(k * 1e-3, 1e-3, {"tau_sw": tau(k * 1e-3)})
            k += 1
        assert abs(k * 1e-3 - passed_at) < 5e-3, (exact, k, passed_at)
    # beyond the peak the solution is physically meaningless and chaotic (where it ends depends
    # on every rounding); the ROS2 sub-steps' run leaves the state bounds, and the model says why
    with pytest.raises(FloatingPointError, match=r"blew up at t=0\.4.*theta_rw=.*peak.*positive eigenvalue"):
        for j in range(k, 500):
            model.step(j * 1e-3, 1e-3, {"tau_sw": tau(j * 1e-3)})


@st.composite
def stable_chirps_and_feels(draw: st.DrawFn) -> dict:
    """Chirps and steering feels for which the equations have a rest state: the amplitude at most
    largest_stable_amplitude(boost_scale) (2.16 N.m at 3x boost, 4.0 N.m at 1x, the whole 5 N.m
    below 0.5x).  Above it no equilibrium exists and the model diverges physically (see
    test_divergence_beyond_the_aligning_torque_peak_is_physical), so boundedness is not a property
    there.  The column stiffness does not enter the rest balance."""
    boost_scale = draw(st.floats(0.0, 3.0))
    limit = min(5.0, largest_stable_amplitude(boost_scale))
    return {
        "amplitude": draw(st.floats(0.05, limit)),
        "f1": draw(st.floats(0.5, 30.0)),
        "boost_scale": boost_scale,
        "ksc_factor": draw(st.floats(0.25, 4.0)),
        "hold": draw(st.sampled_from(["extrapolate", "interpolate", "zoh"])),
    }


@settings(max_examples=12, deadline=None)
@given(case=stable_chirps_and_feels())
# found by this test: a macro step's last piece just above min_substep (stretched to the step's
# end) was rejected, shrunk to min_substep, stretched back, forever: step() never returned
@example(case={"amplitude": 1.5, "f1": 13.734360142142583, "boost_scale": 0.0,
               "ksc_factor": 1.5576808217359055, "hold": "extrapolate"})
def test_stays_bounded_for_chirps_and_feels(case: dict) -> None:
    """Chirps up to 30 Hz and 5 N.m with any boost and column stiffness that have a rest state:
    finite states, the road wheel below the aligning-torque fit's peak, frictions within their
    tables' bounds, at most 16 sub-steps per macro step (min_substep)."""
    boost_scale = case["boost_scale"]
    driver = Driver({"profile": "chirp", "chirp_amplitude": case["amplitude"], "chirp_f0": 0.5,
                     "chirp_f1": case["f1"], "chirp_duration": 0.5})
    m = SbwReference({"boost_scale": boost_scale, "Ksc": case["ksc_factor"] * DEFAULTS["Ksc"],
                      "input_hold": case["hold"]})
    states = run_model(m, lambda t: driver.value(t)[0], 0.5)
    assert np.all(np.isfinite(states))
    assert np.max(np.abs(states[:, 5])) < fit_peak()[0]
    out = m.outputs(0.5, {"tau_sw": driver.value(0.5)[0]})
    assert abs(out["tau_fr_sc"]) <= 0.6 and abs(out["F_fr_rack"]) <= 240.484 + 1e-9
    assert abs(out["F_boost"]) <= 8000.0 * boost_scale + 1e-9
    assert m.substeps_taken <= 17 * 500  # min_substep = 1/16 ms bounds the work
