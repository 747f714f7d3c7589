"""sbw_plant: free decay against closed forms, friction models, sub-step convergence, the FMU."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fmus.sbw_plant.model import PlantParameters, SbwPlant

H = 1e-3


def underdamped(t: float, I: float, B: float, K: float, theta0: float, omega0: float) -> float:
    wn = math.sqrt(K / I)
    zeta = B / (2.0 * math.sqrt(K * I))
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    sine = (zeta * wn * theta0 + omega0) / wd
    return math.exp(-zeta * wn * t) * (theta0 * math.cos(wd * t) + sine * math.sin(wd * t))


@pytest.mark.parametrize(("scheme", "bound"), [({}, 1e-12), (dict(tol_theta=0.0), 1e-7)])
def test_free_decay_matches_closed_form_without_friction(scheme: dict, bound: float) -> None:
    """Without friction each axis is linear: the default takes the exact 2x2 step (rounding only,
    measured 5e-15 rad); the fixed grid, TR-BDF2 at 0.1 ms, is second order (errors ~ (h*lambda)^2
    relative, measured 2.4e-9 rad)."""
    # drive assembly (table 5.1: I2, B2, K2 give zeta = 0.62) and a feedback assembly without spring
    plant = SbwPlant(dict(Tsc1=0.0, Tsc2=0.0, theta_1_0=0.1, dtheta_1_0=1.0, theta_2_0=0.3, dtheta_2_0=-0.5,
                          **scheme))
    p = plant.params
    worst_1 = worst_2 = 0.0
    for k in range(5000):
        plant.step(k * H, H, {})
        t = (k + 1) * H
        # K1 = 0: theta_1 = theta0 + omega0*I1/B1*(1 - exp(-B1 t/I1))
        exact_1 = 0.1 + 1.0 * p.I1 / p.B1 * (1.0 - math.exp(-p.B1 * t / p.I1))
        exact_2 = underdamped(t, p.I2, p.B2, p.K2, 0.3, -0.5)
        worst_1 = max(worst_1, abs(plant.feedback.theta - exact_1))
        worst_2 = max(worst_2, abs(plant.drive.theta - exact_2))
    assert worst_1 < bound
    assert worst_2 < bound
    assert abs(plant.drive.theta) < 0.3 * math.exp(-0.5 * p.B2 / p.I2 * 5.0) * 3  # it really decayed


def test_constant_torque_reaches_the_friction_balance_velocity() -> None:
    # B1*v + Tsc1*tanh(v/v_eps) = alpha1*tau_sw + T_1 at steady state (K1 = 0)
    plant = SbwPlant()
    u = 0.1 * 0.5 + 0.2  # alpha1*tau_sw + T_1
    for k in range(3000):
        plant.step(k * H, H, {"tau_sw": 0.5, "T_1": 0.2})
    p = plant.params
    v = plant.feedback.omega
    assert p.B1 * v + p.Tsc1 * math.tanh(v / p.v_eps) == pytest.approx(u, rel=1e-6)
    assert v == pytest.approx((u - p.Tsc1) / p.B1, rel=1e-4)  # tanh saturated


def test_sign_friction_sticks_below_and_slips_above_the_coulomb_level() -> None:
    stuck = SbwPlant(dict(friction="sign"))
    for k in range(200):
        stuck.step(k * H, H, {"T_1": 0.099, "T_2": 0.49})  # below Tsc1 = 0.1, Tsc2 = 0.5 (K2*theta=0 at rest)
    assert stuck.feedback.omega == 0.0 and stuck.feedback.theta == 0.0
    assert stuck.drive.omega == 0.0 and stuck.drive.theta == 0.0
    slipping = SbwPlant(dict(friction="sign"))
    slipping.step(0.0, H, {"T_1": 0.15})
    # sliding from rest: I1*domega/dt = T_1 - Tsc1 - B1*omega, so omega = (T_1 - Tsc1)/B1*(1 - exp(-B1 t/I1))
    exact = (0.15 - 0.1) / 0.19 * (1.0 - math.exp(-0.19 * H / 1.16e-2))
    assert slipping.feedback.omega == pytest.approx(exact, rel=1e-6)


def test_tanh_friction_is_the_stiff_case_and_substeps_converge() -> None:
    def run(max_substep: float) -> np.ndarray:
        plant = SbwPlant(dict(max_substep=max_substep, tol_theta=0.0))  # the fixed grid
        rows = []
        for k in range(1500):
            t = k * H
            plant.step(t, H, {"T_1": 0.12 * math.sin(4 * t), "T_2": 1.5 * math.sin(3 * t), "tau_sw": 0.05})
            rows.append((plant.feedback.theta, plant.feedback.omega, plant.drive.theta, plant.drive.omega))
        return np.array(rows)

    coarse = run(1e-3)  # one sub-step per macro step: L-stable, so no blow-up at h*Tsc/(I*v_eps) = 8.6
    default = run(1e-4)
    # second order: 1e-5 is within 2e-8 (relative) of 2e-6, a hundredth of the default's error
    fine = run(1e-5)
    assert np.all(np.isfinite(coarse))
    scale = np.max(np.abs(fine), axis=0)
    err_default = np.max(np.abs(default - fine), axis=0) / scale
    err_coarse = np.max(np.abs(coarse - fine), axis=0) / scale
    assert np.all(err_default < 2e-3), err_default
    assert np.all(err_default <= err_coarse + 1e-12)


def test_measurements_feed_through_and_road_torque_from_the_drive_angle() -> None:
    plant = SbwPlant()
    out = plant.outputs(0.0, {"tau_sw": 0.7, "tau_road": -3.0})
    assert out["tau_sw_meas"] == 0.7 and out["tau_road_meas"] == -3.0
    own = SbwPlant(dict(tau_road_source="drive_angle", theta_2_0=0.5))
    p = own.params
    x = math.degrees(0.5 * p.drive_to_road_wheel)
    mz = p.Mz3 * x**3 - p.Mz2 * x**2 - p.Mz1 * x + p.Mz0
    out = own.outputs(0.0, {"tau_road": 99.0})
    assert out["tau_road_meas"] == pytest.approx(mz)  # -mz_sign*Mz with mz_sign = -1: restoring
    assert out["tau_road_meas"] < 0.0


@pytest.mark.parametrize("bad", [dict(I1=0.0), dict(friction="coulomb"), dict(v_eps=-1.0), dict(Tsc2=-0.1),
                                 dict(tau_road_source="road"), dict(mz_angle_unit="grad")])
def test_bad_parameters_are_rejected(bad: dict) -> None:
    with pytest.raises(ValueError, match="sbw_plant"):
        SbwPlant(PlantParameters.from_mapping(bad))


def test_fmu_equals_the_plain_model(tmp_path: Path) -> None:
    fmpy = pytest.importorskip("fmpy")
    from cosim.export.fmu_build import build_unit

    fmu = build_unit(Path(__file__).resolve().parent.parent / "fmus" / "sbw_plant", tmp_path)
    result = fmpy.simulate_fmu(str(fmu), stop_time=0.5, step_size=H, output_interval=H,
                               start_values={"T_1": 0.3, "T_2": 2.0, "tau_sw": 0.4, "Tsc2": 0.3})
    plant = SbwPlant(dict(Tsc2=0.3))
    inputs = {"T_1": 0.3, "T_2": 2.0, "tau_sw": 0.4}
    expected = [plant.outputs(0.0, inputs)["theta_2"]]
    for k in range(500):
        plant.step(k * H, H, inputs)
        expected.append(plant.drive.theta)
    assert np.allclose(result["theta_2"], expected, rtol=0, atol=1e-12)
    assert result["tau_sw_meas"][-1] == 0.4


def test_written_out_substep_is_the_reference_tr_bdf2_bit_for_bit() -> None:
    """``advance`` (written out for speed) against TR-BDF2 composed from ``acceleration`` and
    ``_solve_stage``: every state equal to the last bit, both friction models, with and without a
    spring, held torques from below to above the Coulomb level, two sub-step lengths."""
    import random

    from fmus.sbw_plant.model import _BDF_NEW, _BDF_OLD, _D, _GAMMA, CoulombAxis

    def reference(ax: CoulombAxis, h: float, u: float) -> None:
        theta0, omega0 = ax.theta, ax.omega
        acc0 = ax.acceleration(theta0, omega0, u)
        gh, dh = _GAMMA * h, _D * h
        c_theta, c_omega = theta0 + 0.5 * gh * omega0, omega0 + 0.5 * gh * acc0
        omega_g = ax._solve_stage(c_theta, c_omega, dh, u)
        theta_g = c_theta + dh * omega_g
        c_theta, c_omega = _BDF_NEW * theta_g - _BDF_OLD * theta0, _BDF_NEW * omega_g - _BDF_OLD * omega0
        omega1 = ax._solve_stage(c_theta, c_omega, dh, u)
        ax.theta, ax.omega = c_theta + dh * omega1, omega1

    rng = random.Random(7)
    for sign in (False, True):
        for K in (0.0, 1.0):
            fast = CoulombAxis(1.16e-2, 0.19, K, 0.1, 1e-3, sign)
            slow = CoulombAxis(1.16e-2, 0.19, K, 0.1, 1e-3, sign)
            u = peak = 0.0
            for k in range(20000):
                if k % 50 == 0:
                    u = rng.uniform(-0.3, 0.3)
                h = 1e-4 if k % 7 else 1e-3 / 3
                fast.advance(h, u)
                reference(slow, h, u)
                assert (fast.theta, fast.omega) == (slow.theta, slow.omega), (sign, K, k)
                peak = max(peak, abs(fast.omega))
            assert peak > 0.1  # the axis slid, not only stuck



def _held_torque_cases() -> dict[str, list[tuple[int, float, float]]]:
    """Axis torques as segments (macro steps of 1 ms, u1, u2), each held over its segment: the
    sinusoid of the convergence test sampled every 4 ms, torque steps across and below the
    Coulomb levels, and a slow triangle that sticks, breaks away, slides and stops (5 ms samples).
    (Held for several macro steps so that the Radau reference restarts only where a torque jumps.)"""
    levels = ((0.15, 0.8), (0.05, 0.3), (-0.15, -1.2), (0.0, 0.0), (0.3, 2.0), (-0.08, -0.45))

    def triangle(t: float) -> float:
        return 2.0 * abs((t / 0.75) % 2.0 - 1.0) - 1.0

    return {
        "sine": [(4, 0.1 * 0.05 + 0.12 * math.sin(4 * t), 1.5 * math.sin(3 * t))
                 for t in np.arange(0.0, 1.0, 4 * H)],
        "steps": [(150, u1, u2) for u1, u2 in levels],
        "stick_slip": [(5, 0.13 * triangle(t), 0.65 * triangle(t) + 0.5 * math.sin(2 * t))
                       for t in np.arange(0.0, 0.75, 5 * H)],
    }


def _radau_reference(segments: list[tuple[int, float, float]]) -> np.ndarray:
    """Both axes (tanh friction, table 5.1) by scipy's Radau, restarted at every torque jump:
    the states at the end of each segment.  rtol 1e-8, atol 1e-12: within 7e-11 (relative to each
    state's peak) of rtol 1e-10, atol 1e-14 in all three cases, four orders below the closest
    margin the test decides on (sine, theta_2: controlled 4.72e-9 against the grid's 4.94e-9),
    at a third of the cost."""
    from scipy.integrate import solve_ivp

    p = PlantParameters()
    axes = ((p.I1, p.B1, p.K1, p.Tsc1), (p.I2, p.B2, p.K2, p.Tsc2))

    def rhs(t: float, y: np.ndarray, u1: float, u2: float) -> list[float]:
        out = []
        for (I, B, K, Tsc), u, (theta, omega) in zip(axes, (u1, u2), (y[:2], y[2:]), strict=True):
            out += [omega, (u - B * omega - K * theta - Tsc * math.tanh(omega / p.v_eps)) / I]
        return out

    def jac(t: float, y: np.ndarray, u1: float, u2: float) -> np.ndarray:
        j = np.zeros((4, 4))
        for i, (I, B, K, Tsc) in enumerate(axes):
            sech2 = 1.0 - math.tanh(y[2 * i + 1] / p.v_eps) ** 2
            j[2 * i, 2 * i + 1] = 1.0
            j[2 * i + 1, 2 * i] = -K / I
            j[2 * i + 1, 2 * i + 1] = -(B + Tsc * sech2 / p.v_eps) / I
        return j

    y = np.zeros(4)
    rows = []
    for n, u1, u2 in segments:
        y = solve_ivp(rhs, (0.0, n * H), y, method="Radau", rtol=1e-8, atol=1e-12, jac=jac,
                      args=(u1, u2)).y[:, -1]
        rows.append(y)
    return np.array(rows)


@pytest.mark.parametrize("case", ["sine", "steps", "stick_slip"])
def test_error_controlled_substeps_are_at_least_as_accurate_as_the_fixed_grid(case: str) -> None:
    """The default (error-controlled sub-steps, exact steps where the friction saturates) against
    scipy's Radau: per state, the largest error is no larger than the fixed 10 x 0.1 ms grid's."""
    segments = _held_torque_cases()[case]
    reference = _radau_reference(segments)

    def run(params: dict) -> tuple[np.ndarray, SbwPlant]:
        plant = SbwPlant(dict(params, alpha1=1.0, alpha2=1.0))  # u_i = T_i (tau = 0)
        rows, k = [], 0
        for n, u1, u2 in segments:
            for _ in range(n):
                plant.step(k * H, H, {"T_1": u1, "T_2": u2})
                k += 1
            rows.append((plant.feedback.theta, plant.feedback.omega, plant.drive.theta, plant.drive.omega))
        return np.array(rows), plant

    controlled, plant = run({})
    fixed, _ = run(dict(tol_theta=0.0))
    scale = np.max(np.abs(reference), axis=0)
    err_controlled = np.max(np.abs(controlled - reference), axis=0) / scale
    err_fixed = np.max(np.abs(fixed - reference), axis=0) / scale
    assert np.all(err_fixed < 1e-3), err_fixed  # the reference integrates the same model
    assert np.all(err_controlled <= err_fixed), (err_controlled, err_fixed)
    # and cheaper than the grid's 10 TR-BDF2 steps per axis and macro step
    steps = sum(n for n, _, _ in segments)
    assert plant.feedback.tr_bdf2_steps + plant.drive.tr_bdf2_steps < 20 * steps


#: the motor limits off: a huge command reaches the integrator as it is
_UNLIMITED = dict(T_1_max=math.inf, T_2_max=math.inf)


@pytest.mark.parametrize("params", [{}, dict(tol_theta=0.0), dict(theta_1_0=0.1, dtheta_1_0=2.0)])
@pytest.mark.parametrize("bad", [math.nan, math.inf, 1e308])
def test_non_finite_torque_is_a_step_error_not_a_hang(params: dict, bad: float) -> None:
    """Without the motor limits, a torque the integrator cannot carry ends the step with an error
    (the controlled loop must not shrink its sub-step forever on a NaN error estimate)."""
    from fmus.shell import UnitStepError

    plant = SbwPlant({**params, **_UNLIMITED})
    with pytest.raises(UnitStepError, match="not finite"):
        plant.step(0.0, H, {"T_1": bad, "T_2": 0.1})


@pytest.mark.parametrize("params", [{}, dict(tol_theta=0.0)])
def test_nan_command_is_a_step_error_even_through_the_motor_clamp(params: dict) -> None:
    from fmus.shell import UnitStepError

    plant = SbwPlant(params)
    with pytest.raises(UnitStepError, match="not finite"):
        plant.step(0.0, H, {"T_1": math.nan, "T_2": 0.1})


@pytest.mark.parametrize("params", [{}, dict(tol_theta=0.0)])
@pytest.mark.parametrize("bad", [math.inf, 1e308])
def test_huge_command_is_clamped_by_the_motor_and_the_plant_stays_bounded(params: dict, bad: float) -> None:
    """With the motor limits (default 5 / 70 N.m) an infinite or huge command acts as the limit:
    from rest, |omega_i| stays below T_i_max/B_i (the viscous bound), both integrators alike."""
    p = PlantParameters()
    plant = SbwPlant(params)
    for k in range(200):
        plant.step(k * H, H, {"T_1": bad, "T_2": -bad})
        assert plant.applied == (p.T_1_max, -p.T_2_max)
    assert 0.0 < plant.feedback.omega < p.T_1_max / p.B1
    assert -p.T_2_max / p.B2 < plant.drive.omega < 0.0
