"""The rig in simulation (sbw_sensors, motor limits, sbw_*_rig systems) and the MRAC's claims on it.

* the sensor/bus model is the one the emulated rig uses (same functions, same numbers);
* the motors of sbw_plant clamp and lag as stated (closed form);
* ``sbw_*_rig.ssp`` through plain ``cosim run`` agree with ``--rig hil/configs/emulated.toml`` within
  one encoder count on theta_1 and theta_2 (the independent reference: the emulator over CAN);
* the default MRAC on the rig: no safety fault, estimates bounded, errors as docs/design/rig_mrac.md
  reports them;
* driver-torque steps: commands within the motor limits, no windup; the plain thesis law winds up;
* hypothesis property tests over driver torques and plant parameters, on the plain closed loop and
  on the rig system (sensors, bus, safety layer).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.metrics import sbw as metrics
from cosim.simulation import open_system, simulate
from fmus.mrac.model import Mrac
from fmus.sbw_plant.model import SbwPlant
from fmus.sbw_sensors.model import (
    EncoderVelocity,
    LevelCrossingEstimator,
    SbwSensors,
    limit_command,
    quantise_sensor,
)

Q = 2.0 * math.pi / 72_000  # one encoder count, rad
PLAIN_LAW = {"mrac.regressor": "measured", "mrac.anti_windup": "none", "mrac.noise_factor": 0.0,
             "mrac.zone_filter_hz": 0.0, "mrac.T_1_limit": 1e12,
             "mrac.T_2_limit": 1e12, "mrac.T_1_rate": 1e12, "mrac.T_2_rate": 1e12}


# -- the model pieces ------------------------------------------------------------------------------

def test_the_rig_uses_the_sensor_model() -> None:
    import hil.velocity
    from hil import safety
    from hil.matrix import quantise_sensor as rig_quantise

    assert hil.velocity.EncoderVelocity is EncoderVelocity
    rng = np.random.default_rng(3)
    previous = 0.0
    for request in rng.normal(0.0, 40.0, 500):
        mine = limit_command(previous, float(request), 70.0, 7.0)
        theirs, finite = safety.limit_command(previous, float(request), 70.0, 7.0)
        assert finite and mine == theirs
        previous = mine
    for value in rng.normal(0.0, 4.0, 200):
        assert rig_quantise(float(value), (5.0, 0.1)) == quantise_sensor(float(value), (5.0, 0.1))


def test_level_crossings_estimate_the_torque_within_the_readings_cell() -> None:
    """The slalom's driver torque through the 0.1 N.m sensor: the estimate never leaves the reading's
    cell (so it is never further from the torque than q), it is exact at the crossings, and where the
    torque moves (|slope| > half its peak) it is closer to the torque than the reading is."""
    q, h = 0.1, 1e-3
    t = np.arange(0.0, 10.0, h)
    torque = 0.8 * np.sin(5 * t) * (1 - np.exp(-3 * t))
    reading = np.array([quantise_sensor(x, (5.0, q)) for x in torque])
    estimator = LevelCrossingEstimator(q)
    estimate = np.array([estimator.update(r, h) for r in reading])
    assert np.max(np.abs(estimate - reading)) <= q / 2 + 1e-12
    moving = (np.abs(np.cos(5 * t)) > 0.5) & (t > 1.0)

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x[moving] ** 2)))

    assert rms(estimate - torque) < 0.7 * rms(reading - torque)  # measured 0.018 vs 0.029 N.m
    # at a change of the reading the estimate starts from the boundary crossed (half a cycle ago, at
    # the slope of the last crossings: at most 4 N.m/s here)
    for change in np.flatnonzero(np.diff(reading) != 0)[5:50] + 1:
        boundary = 0.5 * (reading[change] + reading[change - 1])
        assert abs(estimate[change] - boundary) <= 4.0 * h / 2 + 1e-12
    # an ideal sensor (resolution 0): the reading itself
    ideal = LevelCrossingEstimator(0.0)
    assert [ideal.update(x, h) for x in torque[:50]] == list(torque[:50])


def test_noise_aware_dead_zone_grows_with_the_noise_and_holds_the_estimates() -> None:
    """The MRAC at rest on the reference (e = 0) with white velocity noise like the rig's (uniform,
    +-0.06 rad/s): the zones grow to noise_factor x the noise left after the zone filter, and the
    estimates stay where the fixed zones let them random-walk.  Without noise the zones are the
    fixed ones."""
    rng = np.random.default_rng(3)
    rest = dict(theta_sw=0.01, dtheta_sw=0.0, ddtheta_sw=0.0, theta_1=0.01, theta_2=0.01,
                tau_sw_meas=0.3, tau_road_meas=-4.0)
    noise = rng.uniform(-0.06, 0.06, size=(3000, 2))
    moved = {}
    for factor in (6.0, 0.0):
        ctl = Mrac({"noise_factor": factor})
        for k, (n_1, n_2) in enumerate(noise):
            ctl.step(k * 1e-3, 1e-3, dict(rest, dtheta_1=n_1, dtheta_2=n_2))
        moved[factor] = max(abs(p) for p in ctl.phi1_hat + ctl.phi2_hat)
        if factor:
            sigma_2 = ctl.noise()[1]
            assert sigma_2 == pytest.approx(math.sqrt(2) * 0.06 / math.sqrt(3), rel=0.15)  # de_2 = n_1 - n_2
            a = 1e-3 / (1.0 / (2 * math.pi * 50.0) + 1e-3)
            assert ctl.zones()[1] == pytest.approx(factor * sigma_2 * math.sqrt(a / (2 - a)), rel=1e-12)
            assert ctl.zones()[1] > 2 * ctl.gains.dead_zone_2
    assert moved[6.0] < 1e-3 * moved[0.0]
    quiet = Mrac()
    for k in range(500):
        quiet.step(k * 1e-3, 1e-3, dict(rest, theta_sw=0.01 + 1e-4 * math.sin(k * 1e-2), dtheta_1=0.0,
                                        dtheta_2=0.0))
    assert quiet.zones() == (quiet.gains.dead_zone_1, quiet.gains.dead_zone_2)


def test_sensors_quantise_and_estimate_velocity_from_counts() -> None:
    sensors = SbwSensors()
    omega = 0.3  # rad/s, constant: the filtered difference of the counts converges to it
    sensors.outputs(0.0, {"theta_1": 0.0, "theta_2": 0.0})
    for k in range(1, 400):
        sensors.step((k - 1) * 1e-3, 1e-3, {"theta_1": omega * k * 1e-3, "theta_2": -omega * k * 1e-3,
                                            "tau_sw": 0.234, "tau_road": 12.6})
    out = sensors.outputs(0.4, {})
    assert out["counts_1"] == round(omega * 0.399 / Q)
    assert out["theta_1_meas"] == out["counts_1"] * Q
    assert abs(out["dtheta_1_meas"] - omega) < Q / 1e-3  # within one count per cycle
    assert abs(out["dtheta_2_meas"] + omega) < Q / 1e-3
    assert out["tau_sw_meas"] == pytest.approx(0.2) and out["tau_road_meas"] == pytest.approx(13.0)
    assert out["tau_sw_filtered"] == pytest.approx(0.2, abs=1e-9)  # the 20 Hz filter has settled
    ideal = SbwSensors({"counts_per_turn": 0, "tau_sw_resolution": 0.0})
    ideal.outputs(0.0, {})
    ideal.step(0.0, 1e-3, {"theta_1": 0.1234567, "dtheta_1": 0.5, "tau_sw": 0.234})
    out = ideal.outputs(1e-3, {})
    assert out["theta_1_meas"] == 0.1234567 and out["dtheta_1_meas"] == 0.5 and out["tau_sw_meas"] == 0.234


def test_command_path_clamps_rate_limits_and_delays() -> None:
    sensors = SbwSensors({"command_delay": 1})
    sensors.outputs(0.0, {})
    sent = []
    for k in range(15):
        sensors.step(k * 1e-3, 1e-3, {"T_1_request": 100.0, "T_2_request": -100.0})
        sent.append((sensors.outputs(0.0, {})["T_1"], sensors.outputs(0.0, {})["T_2"]))
    assert sent[0] == (0.0, 0.0)  # one cycle of transport delay
    assert sent[1] == pytest.approx((0.5, -7.0)) and sent[2] == pytest.approx((1.0, -14.0))
    assert sent[-1] == pytest.approx((5.0, -70.0))  # clamped to the motors


def test_plant_motor_limits_and_lag_in_closed_form() -> None:
    limited = SbwPlant()
    at_limit = SbwPlant()
    free = SbwPlant({"T_1_max": math.inf, "T_2_max": math.inf})
    for k in range(50):
        limited.step(k * 1e-3, 1e-3, {"T_1": 100.0, "T_2": -300.0})
        at_limit.step(k * 1e-3, 1e-3, {"T_1": 5.0, "T_2": -70.0})
        free.step(k * 1e-3, 1e-3, {"T_1": 100.0, "T_2": -300.0})
    out = limited.outputs(0.05, {})
    assert (out["T_1_motor"], out["T_2_motor"]) == (5.0, -70.0)
    assert limited.feedback.theta == at_limit.feedback.theta and limited.drive.theta == at_limit.drive.theta
    assert free.feedback.theta > 10 * limited.feedback.theta
    # first-order lag: the torque after time t of a held command u is u*(1 - exp(-t/tau))
    lagged = SbwPlant({"T_2_lag": 2e-3, "K2": 1e6})  # a stiff axis barely moves: the torque is the test
    for k in range(3):
        lagged.step(k * 1e-3, 1e-3, {"T_2": 10.0})
    assert lagged.motor_2.torque == pytest.approx(10.0 * (1 - math.exp(-3e-3 / 2e-3)), rel=1e-12)
    mean_last = 10.0 * (1 - (2e-3 / 1e-3) * (math.exp(-2e-3 / 2e-3) - math.exp(-3e-3 / 2e-3)))
    assert lagged.applied[1] == pytest.approx(mean_last, rel=1e-12)
    with pytest.raises(ValueError, match="T_2_max"):
        SbwPlant({"T_2_max": 0.0})


def test_mrac_clamps_its_commands_and_freezes_while_clamped() -> None:
    x = dict(theta_sw=0.3, dtheta_sw=2.0, ddtheta_sw=50.0, theta_1=0.2, dtheta_1=0.0, theta_2=0.0,
             dtheta_2=0.0, tau_sw_meas=0.9, tau_road_meas=-5.0)
    ctl = Mrac({"T_1_rate": 1e12, "T_2_rate": 1e12})
    out = ctl.outputs(0.0, x)
    assert out["T_1"] == 5.0 and out["T_2"] == 70.0  # r_1 = 17 rad/s, r_2 = 30 rad/s: far beyond
    assert out["saturated_1"] == 1.0 and out["saturated_2"] == 1.0
    ctl.step(0.0, 1e-3, x)
    assert ctl.phi1_hat == [0.0] * 5 and ctl.phi2_hat == [0.0] * 10  # frozen: no windup
    # the defaults know the rig's rate limit (0.5 / 7 N.m per cycle): from rest the first command is
    # one rate step, and the feedback part is bounded to inertia*rate/(k*h) (1.93 / 27.0 N.m)
    rig = Mrac()
    rig.step(0.0, 1e-3, x)
    out = rig.outputs(1e-3, x)
    assert (out["T_1"], out["T_2"]) == pytest.approx((0.5, 7.0))
    assert rig.pd_bound == pytest.approx((1.16e-2 * 0.5 / 3e-3, 0.235 * 7.0 / 61e-3))
    assert rig.phi1_hat == [0.0] * 5 and rig.phi2_hat == [0.0] * 10  # clamped and bounded: frozen
    plain = Mrac({"anti_windup": "none"})
    plain.step(0.0, 1e-3, x)
    assert any(p != 0.0 for p in plain.phi2_hat)
    with pytest.raises(ValueError, match="anti_windup"):
        Mrac({"anti_windup": "sometimes"})


# -- the rig systems against the emulated rig ----------------------------------------------------

def emulated_rig_run(system_name: str, stop: float, set_values: dict | None = None):
    """``--rig emulated``, unpaced (test_hil_loop.UnpacedClock: the paced run bit for bit; these
    tests judge the control, not the timing, so they share the machine in the parallel part)."""
    from test_hil_loop import slack_for_a_shared_machine, unpaced

    from hil.rig import load_config, units_for

    system, owned = open_system(f"{system_name}.ssp")
    units = unpaced(units_for(slack_for_a_shared_machine(load_config("emulated")), system, verbose=False))
    try:
        res = simulate(system, stop_time=stop, replace_units=units, set_values=set_values or {})
        return res, system
    finally:
        for unit in units.values():
            unit.close()
        if owned:
            system.close()


def _after(res, name: str, t0: float = 1.0) -> float:
    return float(np.max(np.abs(res[name][res.time >= t0 - 1e-9])))


def _rig_system_agrees_with_the_emulated_rig_within_one_count(case: str, rig, stop: float = 3.0) -> None:
    """The *_rig system against the emulated rig over ``stop`` s: each measured angle within one count.
    ``rig``: an emulated rig run of at least ``stop`` s (its first ``stop`` s are a ``stop`` s run's,
    bit for bit: the run is deterministic and nothing in it depends on its stop time)."""
    sim = simulate(f"sbw_{case}_rig.ssp", stop_time=stop)
    n = len(sim.time)
    assert np.allclose(rig.time[:n], sim.time, rtol=0.0, atol=1e-12)
    for angle in ("theta_1", "theta_2"):
        diff = np.abs(np.asarray(rig[f"sbw_plant.{angle}"])[:n] - sim[f"sbw_sensors.{angle}_meas"])
        assert diff.max() <= 1.0 * Q * (1 + 1e-9), f"{angle}: {diff.max() / Q:.2f} counts"
    # and the run is not trivially equal: the loop moves by hundreds of counts
    assert np.max(np.abs(sim["sbw_sensors.counts_1"])) > 100


@pytest.mark.parametrize("case", ["circle", "slalom"])
def test_default_gains_on_the_emulated_rig(case: str) -> None:
    """10 s through ``--rig emulated`` with the MRAC's defaults (no [controller.set]): no safety fault,
    every rig claim met (errors within max(2 % of peak, 3 counts), estimates settled).

    Measured (docs/design/rig_mrac.md): circle e_1 1.2, e_2 6 counts (claim 34), settling 3.0 %;
    slalom e_1 3.7, e_2 4 counts (claim 4.7), settling 0.

    The same run's first 3 s against the *_rig system, within one count (once its own test, with its
    own 3 s emulated run: the first 3 s of this one are that run bit for bit).
    """
    res, system = emulated_rig_run(f"sbw_{case}", 10.0)
    assert np.max(res["sbw_plant.safety_fault"]) == 0.0
    _rig_system_agrees_with_the_emulated_rig_within_one_count(case, res)
    m = metrics.compute(res, system)
    est = max(float(np.max(np.abs(res[n]))) for n in metrics.ESTIMATES)
    assert est < 200.0  # bounded (the thesis law on this rig: COMMAND_SATURATED after 0.34 s)
    assert not m.violations, m.violations
    claim = max(0.02 * m.values["theta_sw_peak"], 3 * Q)
    assert _after(res, "mrac.e_1") <= claim and _after(res, "mrac.e_2") <= claim


def test_the_rig_claim_is_in_counts() -> None:
    res = simulate("sbw_slalom_rig.ssp", stop_time=2.0)
    system, owned = open_system("sbw_slalom_rig.ssp")
    m = metrics.compute(res, system)
    if owned:
        system.close()
    assert m.values["e_limit"] == pytest.approx(max(0.02 * m.values["theta_sw_peak"], 3 * Q))
    assert any("counts" in line and "max(2 % of peak |theta_sw|, 3 counts)" in line for line in m.lines)
    ideal = metrics.compute(simulate("sbw_slalom.ssp", stop_time=2.0), None)
    assert ideal.values["e_limit"] == pytest.approx(0.02 * ideal.values["theta_sw_peak"])


# -- driver-torque steps -------------------------------------------------------------------------

@functools.lru_cache(maxsize=6)
def _default_step(system: str, amplitude: float):
    """10 s of a step with the default MRAC (shared by the larger-step tests)."""
    return step_run(system, amplitude)


def step_run(system: str, amplitude: float, extra: dict | None = None, stop: float = 10.0):
    sets = {"driver.profile": "step", "driver.step_amplitude": amplitude, **(extra or {})}
    return simulate(system, stop_time=stop, set_values=sets)


def test_step_0p9_on_the_ideal_circle_within_the_motors_and_the_claim() -> None:
    res = step_run("sbw_circle.ssp", 0.9)
    _within_the_rig(res)
    assert np.max(np.abs(res["sbw_plant.T_2_motor"])) <= 70.0
    m = metrics.compute(res, None)
    limit = m.values["e_limit"]
    assert _after(res, "mrac.e_1", 1.1) <= limit and _after(res, "mrac.e_2", 1.1) <= limit
    assert m.values["estimate_drift_max"] < metrics.DRIFT_FRACTION


def _within_the_rig(res) -> None:
    """Commands within the motors and the rig's rate limit (0.5 / 7 N.m per cycle) at every step."""
    for name, limit, rate in (("mrac.T_1", 5.0, 0.5), ("mrac.T_2", 70.0, 7.0)):
        command = np.asarray(res[name])
        assert np.max(np.abs(command)) <= limit and np.max(np.abs(np.diff(command))) <= rate + 1e-9, name


def test_step_0p9_on_the_rig_meets_the_claims_with_the_rate_limit() -> None:
    """The rig's safety layer rate limits the commands (7 N.m per cycle on T_2).  The MRAC knows that
    rate (its defaults) and bounds its feedback part to inertia*rate/(k*h): the 0.9 N.m step on
    sbw_circle_rig then meets every claim (measured: e_1 1.0, e_2 7.0 counts from 1 s after the step,
    against a claim of 28 counts, settling 2.5 %).  With the plain rate clamp (bound off) the drive
    loop falls into a limit cycle (T_2 between +-70 N.m, e_2 of thousands of counts within 1 s)."""
    res = step_run("sbw_circle_rig.ssp", 0.9)
    _within_the_rig(res)
    system, owned = open_system("sbw_circle_rig.ssp")
    m = metrics.compute(res, system)
    if owned:
        system.close()
    limit = m.values["e_limit"]
    assert _after(res, "mrac.e_1", 1.1) <= limit and _after(res, "mrac.e_2", 1.1) <= limit
    assert m.values["estimate_drift_max"] < metrics.DRIFT_FRACTION
    # the rig system's road-load estimate starts at its nominal 1 and its estimates are kept in a box
    # (issue 22); from the thesis's 0 and without the box the plain rate clamp falls into the limit cycle
    # (on the measured states: the rig system's observers, mrac.predictor = "model", hold even that loop)
    unboxed = {f"mrac.phi{k}_hat_{side}[{i}]": sign * 1e12 for k, n in ((1, 5), (2, 10))
               for side, sign in (("min", -1.0), ("max", 1.0)) for i in range(1, n + 1)}
    # (and without the authority-aware trajectory and the adaptation's rig zones, issue 22 section 3)
    before = {"sbw_reference.max_acceleration": 1e12, "sbw_reference.max_jerk": 1e12,
              "sbw_reference.max_speed": 1e12, "mrac.zone_filter_hz": 50.0, "mrac.dead_zone_2": 0.035,
              "mrac.max_zone_2": 1e12, "mrac.speed_zone_2": 0.0, "mrac.acceleration_zone_1": 0.0,
              "mrac.acceleration_zone_2": 0.0}
    clamp = step_run("sbw_circle_rig.ssp", 0.9, {"mrac.pd_rate_margin": 1e12, "mrac.phi2_hat_0[9]": 0.0,
                                                 "mrac.predictor": "lowpass", **unboxed, **before}, stop=1.0)
    assert _after(clamp, "mrac.e_2", 0.5) > 100 * Q and np.max(np.abs(clamp["mrac.T_2"])) == 70.0


@pytest.mark.parametrize("system", ["sbw_circle.ssp", "sbw_circle_rig.ssp"])
@pytest.mark.parametrize("amplitude", [2.0, -2.0, 4.0])
def test_larger_steps_stay_within_the_motors_without_windup(system: str, amplitude: float) -> None:
    """2 and 4 N.m: the reference's aligning torque exceeds the 70 N.m drive motor (92 N.m at 10 s for
    2 N.m), so theta_2 cannot follow (no controller can); what the MRAC must do is keep its commands
    within the limits at every step and its estimates bounded and settled by the end of 10 s.  On the rig
    system the reference governor (``sbw_reference.wheel_torque_limit`` = 40 N.m) keeps the road load
    within the drive, and theta_2 follows."""
    res = _default_step(system, amplitude)
    _within_the_rig(res)
    est = max(float(np.max(np.abs(res[n]))) for n in metrics.ESTIMATES)
    assert est < 500.0  # measured: at most 22
    drift = max(metrics.estimate_drift(res.time, np.asarray(res[n])) for n in metrics.ESTIMATES)
    road = np.max(np.abs(res["sbw_reference.tau_road"]))
    if system == "sbw_circle_rig.ssp":
        # the rig system's reference governor (issue 22) keeps the road load within the drive, and the
        # road wheel then follows: no runaway (tests/test_sbw_rig_envelope.py); the estimates keep
        # learning there (not frozen behind a clamp) and stay in their projection box, but need not
        # settle: on a held wheel the K2 estimate wanders within its box (measured at -2 N.m: 72 % of
        # its swing over the last 2 s; docs/sbw_rig.md)
        assert road <= 40.0
        assert _after(res, "mrac.e_2", 1.1) <= 100 * Q
    else:
        assert drift < metrics.DRIFT_FRACTION
        assert road > 70.0  # the road torque the drive motor would have to hold


@pytest.mark.parametrize("amplitude", [2.0, -2.0, 4.0])
def test_the_plain_law_winds_up_on_the_larger_steps(amplitude: float) -> None:
    """The plain thesis law on the same plant (which clamps at 5 / 70 N.m) winds its estimates up."""
    res = _default_step("sbw_circle.ssp", amplitude)
    first = res.time <= 4.0 + 1e-9
    est = max(float(np.max(np.abs(np.asarray(res[n])[first]))) for n in metrics.ESTIMATES)
    plain_est = _plain_law_estimates(amplitude)
    assert plain_est > 10 * est, (plain_est, est)  # measured over 4 s: 3.5e3 vs 7 (2 N.m); 10 s: 4.9e6


def _plain_law_estimates(amplitude: float) -> float:
    from cosim.errors import SimulationError

    try:
        res = step_run("sbw_circle.ssp", amplitude, PLAIN_LAW, stop=4.0)
    except SimulationError:  # the estimates diverged (>= 1e12): windup at its end
        return math.inf
    return max(float(np.max(np.abs(res[n]))) for n in metrics.ESTIMATES)


def test_plain_law_asks_beyond_the_motors_on_the_0p9_step() -> None:
    """The thesis law's requests on a 0.9 N.m step exceed both motors (measured 15.8 / 150 N.m) while
    the plant gives at most 5 / 70; its estimates survive this step (they wind up from 2 N.m on, the
    test above), the default law's requests stay within the limits."""
    res = step_run("sbw_circle.ssp", 0.9, PLAIN_LAW, stop=2.0)
    assert np.max(np.abs(res["mrac.T_1"])) > 5.0 and np.max(np.abs(res["mrac.T_2"])) > 70.0
    assert np.max(np.abs(res["sbw_plant.T_2_motor"])) <= 70.0  # the plant saturates


# -- transport delay -------------------------------------------------------------------------------

def test_the_predictor_propagates_the_states_with_the_commands_in_flight() -> None:
    """command_delay = 1: the law acts on the assemblies one cycle ahead, moved by the command sent last
    cycle (less its low-pass, the part that balances the load), and on the reference one cycle ahead."""
    h, u = 1e-3, (0.4, 12.0)
    ctl = Mrac({"command_delay": 1, "predictor_cutoff_hz": 5.0})
    ctl.step(0.0, h, {})
    ctl.T_sent = u  # as if these had been sent at the last sample
    ctl.step(h, h, {})
    a = 1.0 - math.exp(-2.0 * math.pi * 5.0 * h)
    x = dict(theta_sw=0.2, dtheta_sw=0.5, ddtheta_sw=3.0, theta_1=0.1, dtheta_1=0.3, theta_2=0.05,
             dtheta_2=-0.2)
    out = ctl.predicted(x)
    for i, inertia in ((1, 1.16e-2), (2, 0.235)):
        acc = (u[i - 1] - a * u[i - 1]) / inertia
        assert out[f"dtheta_{i}"] == pytest.approx(x[f"dtheta_{i}"] + h * acc, rel=1e-12)
        assert out[f"theta_{i}"] == pytest.approx(x[f"theta_{i}"] + h * x[f"dtheta_{i}"] + 0.5 * h * h * acc,
                                                  rel=1e-12)
    assert out["theta_sw"] == pytest.approx(0.2 + h * 0.5 + 0.5 * h * h * 3.0, rel=1e-12)
    assert out["dtheta_sw"] == pytest.approx(0.5 + h * 3.0, rel=1e-12)
    assert Mrac().predicted(x) == x  # no delay: the thesis law on the measurements
    with pytest.raises(ValueError, match="command_delay"):
        Mrac({"command_delay": 0.5})


def test_one_cycle_of_command_delay_on_the_slalom_rig_stays_bounded() -> None:
    """A drive that latches the command at the next SYNC (sbw_bus.command_delay = 1) and the MRAC told
    so (mrac.command_delay = 1, its predictor).  Measured over 10 s: e_1 11.1, e_2 11.8 counts (without
    the delay 8.3 / 10), estimates bounded; before the rate-aware bound the loop diverged (e_2 of
    7,865 counts)."""
    res = simulate("sbw_slalom_rig.ssp", stop_time=4.0,
                   set_values={"sbw_bus.command_delay": 1, "mrac.command_delay": 1})
    _within_the_rig(res)
    assert _after(res, "mrac.e_1") <= 15 * Q and _after(res, "mrac.e_2") <= 15 * Q
    assert max(float(np.max(np.abs(res[n]))) for n in metrics.ESTIMATES) < 200.0


# -- property test -------------------------------------------------------------------------------

@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(levels=st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3),
       scales=st.lists(st.floats(0.7, 1.3), min_size=10, max_size=10))
def test_bounded_driver_torques_and_plants_keep_commands_and_estimates_bounded(levels, scales) -> None:
    from cosim.tuning.sbw_gains import PLANT_PARAMETERS, closed_loop

    plant = {name: value * s for (name, value), s in zip(PLANT_PARAMETERS.items(), scales, strict=True)}

    def torque(t: float) -> float:  # three held levels, each ramped in over 50 ms
        i = min(int(t / 0.2), 2)
        start = 0.0 if i == 0 else levels[i - 1]
        return start + (levels[i] - start) * min(1.0, (t - 0.2 * i) / 0.05)

    stop = 0.6
    run = closed_loop(torque, plant=plant, stop_time=stop)
    assert np.max(np.abs(run["T_1"])) <= 5.0 and np.max(np.abs(run["T_2"])) <= 70.0
    # a damped inertia driven by a torque bounded by u_max from rest keeps |w| <= u_max / B (the
    # spring and the friction only take energy): the motors' limits bound the plant whatever the
    # reference does (beyond its fit's peak the reference's road wheel runs away, and the road
    # torque with it: that is the reference's physics, measured here by its own tau_road)
    drive = {1: 5.0 + plant["alpha1"] * float(np.max(np.abs(run["tau_sw"]))),
             2: 70.0 + plant["alpha2"] * float(np.max(np.abs(run["tau_road"])))}
    for i in (1, 2):
        w_max = drive[i] / plant[f"B{i}"]
        for name, bound in ((f"dtheta_{i}", w_max), (f"theta_{i}", w_max * stop)):
            values = np.asarray(run[name])
            assert np.all(np.isfinite(values)) and np.max(np.abs(values)) <= 1.001 * bound, (name, bound)
    assert np.max(np.abs(run["phi1_hat"])) < 1e3 and np.max(np.abs(run["phi2_hat"])) < 1e4


@settings(max_examples=4, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(levels=st.lists(st.floats(-4.0, 4.0), min_size=3, max_size=3),
       scales=st.lists(st.floats(0.7, 1.3), min_size=10, max_size=10))
def test_the_rig_path_keeps_commands_states_and_estimates_bounded(levels, scales) -> None:
    """The same property on the rig itself (``sbw_circle_rig.ssp``: quantised encoders, velocity from
    counts, torque sensors, the safety layer's clamp and rate limit, the default MRAC): random held
    driver torques within +-4 N.m (a table profile, each level ramped in over 50 ms) and the rig's
    true plant within +-30 % of its nominal parameters."""
    from cosim.tuning.sbw_gains import PLANT_PARAMETERS

    plant = {name: value * s for (name, value), s in zip(PLANT_PARAMETERS.items(), scales, strict=True)}
    times, torques = [0.0], [0.0]
    for i, level in enumerate(levels):
        times += [0.2 * i + 0.05, 0.2 * i + 0.2]
        torques += [level, level]
    sets = {"driver.profile": "table", "driver.table_points": len(times),
            **{f"driver.table_time[{i}]": x for i, x in enumerate(times, start=1)},
            **{f"driver.table_torque[{i}]": x for i, x in enumerate(torques, start=1)},
            **{f"sbw_plant.{k}": v for k, v in plant.items()}}
    stop = 0.6
    res = simulate("sbw_circle_rig.ssp", stop_time=stop, set_values=sets)
    for name, limit in (("mrac.T_1", 5.0), ("mrac.T_2", 70.0), ("sbw_bus.T_1", 5.0), ("sbw_bus.T_2", 70.0)):
        assert np.max(np.abs(res[name])) <= limit * (1 + 1e-12), name
    road = float(np.max(np.abs(res["sbw_bus.road_load"])))  # the road torque on the drive
    drive = {1: 5.0 + plant["alpha1"] * 4.0, 2: 70.0 + plant["alpha2"] * road}
    for i in (1, 2):
        w_max = drive[i] / plant[f"B{i}"]
        for name, bound in ((f"sbw_plant.dtheta_{i}", w_max), (f"sbw_plant.theta_{i}", w_max * stop)):
            values = np.asarray(res[name])
            assert np.all(np.isfinite(values)) and np.max(np.abs(values)) <= 1.001 * bound, (name, bound)
    est = max(float(np.max(np.abs(res[n]))) for n in metrics.ESTIMATES)
    assert est < 1e4
