"""The rig loop across the envelope (issue 22): a subset of benchmarks/sbw_rig_envelope.py for CI.

What the cases assert: no runaway for driver torques up to 4.5 N.m (the true road-wheel lag
|theta_1 - theta_2| within 100 counts after 1 s) and the claim recovered after a let-go, the
reference governor against its closed form, the demand outputs against the law before the clamp,
an unbiased driver torque at the reference for a held torque, the rig under Jacobi stepping with
its ``jacobi`` parameter set, a told CAN delay, chirps to 10 Hz of up to 1.5 N.m bounded with estimates
not growing under both steppings (the authority-aware trajectory of the reference), the let-go under
Jacobi, and the MRAC no worse than the same loop with every Gamma = 0 (and better where the plant is off
nominal).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.metrics import sbw as metrics
from cosim.simulation import open_system, simulate
from fmus.driver.model import Driver
from fmus.mrac.model import Mrac
from fmus.sbw_reference.model import SbwReference
from fmus.sbw_sensors.model import LevelCrossingEstimator, quantise_sensor

Q = 2.0 * math.pi / 72_000  # one encoder count, rad
LAG_BOUND = 100  # counts, issue 22 section 1
#: the rig systems' authority-aware trajectory (systems/sbw_*_rig.toml)
LIMITS = {"max_acceleration": 50.0, "max_jerk": 30000.0, "max_speed": 17.5}
GAMMA_ZERO = {**{f"mrac.Gamma_1[{i}]": 0.0 for i in range(1, 6)},
              **{f"mrac.Gamma_2[{i}]": 0.0 for i in range(1, 11)}}


def _rig(case: str, stop: float, set_values: dict | None = None, algorithm: str = "gauss-seidel",
         parameter_set: str | None = None):
    system, owned = open_system(f"sbw_{case}_rig.ssp")
    try:
        res = simulate(system, stop_time=stop, set_values=set_values or {}, algorithm=algorithm,
                       parameter_set=parameter_set)
        return res, metrics.compute(res, system)
    finally:
        if owned:
            system.close()


def _true_errors(res, t0: float, t1: float = math.inf) -> tuple[float, float]:
    """max |theta_sw - theta_1|, |theta_1 - theta_2| of the plant (not the readings) over [t0, t1], counts."""
    t = np.asarray(res.time)
    window = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
    th_sw, th_1, th_2 = (np.asarray(res[n])[window] for n in
                         ("sbw_reference.theta_sw", "sbw_plant.theta_1", "sbw_plant.theta_2"))
    return float(np.max(np.abs(th_sw - th_1))) / Q, float(np.max(np.abs(th_1 - th_2))) / Q


def test_the_demand_is_the_law_before_the_clamp_and_the_rate_limit() -> None:
    """T_i = the demand clamped to +-T_i_limit and reached from the last command by at most T_i_rate."""
    limits, rates = (0.05, 1.0), (0.01, 0.2)
    mrac = Mrac({"T_1_limit": limits[0], "T_2_limit": limits[1], "T_1_rate": rates[0], "T_2_rate": rates[1],
                 "pd_rate_margin": 1e12})
    inputs = {"theta_sw": 0.02, "dtheta_sw": 0.5, "ddtheta_sw": 0.0, "theta_1": 0.0, "dtheta_1": 0.0,
              "theta_2": -0.01, "dtheta_2": 0.0, "tau_sw_meas": 0.5, "tau_road_meas": 3.0}
    previous, clamped, free = [0.0, 0.0], 0, 0
    for k in range(60):
        mrac.step(k * 1e-3, 1e-3, inputs)
        out = mrac.outputs((k + 1) * 1e-3, inputs)
        for i in (0, 1):
            demand, command = out[f"T_{i + 1}_demand"], out[f"T_{i + 1}"]
            expected = min(limits[i], max(-limits[i], demand))
            expected = min(previous[i] + rates[i], max(previous[i] - rates[i], expected))
            assert command == pytest.approx(expected, abs=1e-15)
            clamped += abs(demand) > limits[i]
            free += command == demand
            previous[i] = command
        if k == 30:  # on the reference from now on: the demand falls within the clamp
            inputs = {**inputs, "theta_1": 0.02, "dtheta_1": 0.5, "theta_2": 0.02, "dtheta_2": 0.5,
                      "tau_road_meas": 0.0}
    assert clamped > 0 and free > 0  # both sides of the clamp are met


def test_the_governor_bounds_the_road_load_at_its_closed_form() -> None:
    ref, free = SbwReference({"wheel_torque_limit": 40.0}), SbwReference()
    tau_max = ref.tau_sw_max
    # the closed form: NL/2*(tau/Rp + F_boost(tau/KT)) = 40 N.m at rest
    assert 0.5 * ref.NL * (tau_max / ref.Rp + ref.boost(tau_max / ref.KT)) == pytest.approx(40.0, rel=1e-9)
    assert free.tau_sw_max == math.inf  # off by default (the thesis systems)
    road, free_road = [], []
    for k in range(2000):  # 2 s of a held 4.5 N.m
        for model, seen in ((ref, road), (free, free_road)):
            model.step(k * 1e-3, 1e-3, {"tau_sw": 4.5})
            seen.append(abs(model.outputs((k + 1) * 1e-3, {"tau_sw": 4.5})["tau_road"]))
    assert max(road) <= 40.0
    assert max(free_road) > 45.0  # without the governor the road load runs past the bound
    assert ref.outputs(2.0, {"tau_sw": 4.5})["tau_sw_governed"] == pytest.approx(4.5 - tau_max)


@pytest.mark.parametrize("torque", [0.9, 1.4, -0.5, 2.0])
def test_a_held_driver_torque_reaches_the_reference_unbiased(torque: float) -> None:
    """Within one sensor quantum / 10 (0.01 N.m) once held; before, a held 0.9 N.m was seen as 0.85."""
    q = 0.1
    for ramp in (0.0, 0.3):  # a step, and a ramp to the torque
        estimator = LevelCrossingEstimator(q)
        old = LevelCrossingEstimator(q, hold_time=0.0)
        worst = old_worst = 0.0
        for k in range(1, 2001):
            t = k * 1e-3
            tau = torque * min(1.0, (t - 0.1) / ramp) if ramp else torque
            tau = tau if t >= 0.1 else 0.0
            reading = quantise_sensor(tau, (5.0, q))
            estimate, previous = estimator.update(reading, 1e-3), old.update(reading, 1e-3)
            assert abs(estimate - reading) <= 0.5 * q + 1e-12  # never outside the reading's cell
            if t >= 0.1 + ramp + 0.75:
                worst, old_worst = max(worst, abs(estimate - tau)), max(old_worst, abs(previous - tau))
        assert worst <= 0.01, (ramp, worst)
        assert old_worst >= 0.04  # the estimate without the hold sat at the cell's edge


def test_a_moving_torque_keeps_the_level_crossing_estimate() -> None:
    """The slalom's torque crosses a cell within 0.15 s: the hold never acts, the estimate is unchanged."""
    new, old = LevelCrossingEstimator(0.1), LevelCrossingEstimator(0.1, hold_time=0.0)
    for k in range(1, 10001):
        t = k * 1e-3
        reading = quantise_sensor(0.8 * math.sin(5 * t) * (1 - math.exp(-3 * t)), (5.0, 0.1))
        assert new.update(reading, 1e-3) == old.update(reading, 1e-3)


@pytest.mark.parametrize("amplitude", [4.5, -1.75])
def test_no_runaway_on_a_driver_torque_step(amplitude: float) -> None:
    """A 1.75 N.m step ran the road wheel 6.7 turns behind (issue 22); now every step up to 4.5 N.m
    keeps the true lag within 100 counts after 1 s and the drive within its motor."""
    res, _ = _rig("circle", 2.5, {"driver.profile": "step", "driver.step_amplitude": amplitude})
    e_1, e_2 = _true_errors(res, 1.0)
    assert e_2 <= LAG_BOUND and e_1 <= LAG_BOUND, (e_1, e_2)
    assert np.max(np.abs(res["sbw_plant.T_2_motor"])) < 70.0
    if abs(amplitude) > 1.3:  # beyond the governor's 1.22 N.m the driver feels the stiff wheel
        assert np.max(np.abs(res["sbw_reference.tau_sw_governed"])) > 0.0


def test_after_letting_go_the_loop_recovers_its_claim() -> None:
    """Let go from 2 N.m at 1.5 s: bounded while it settles, and within the nominal claim after it."""
    times, torques = [0.0, 0.3, 1.5, 1.501], [0.0, 2.0, 2.0, 0.0]
    sets = {"driver.profile": "table", "driver.table_points": 4}
    for i, (t, v) in enumerate(zip(times, torques, strict=True), start=1):
        sets[f"driver.table_time[{i}]"], sets[f"driver.table_torque[{i}]"] = t, v
    res, m = _rig("circle", 3.5, sets)
    assert max(_true_errors(res, 1.0)) <= LAG_BOUND
    assert max(_true_errors(res, 2.5)) <= m.values["e_limit"] / Q


def test_the_rig_meets_its_claims_under_jacobi_stepping() -> None:
    """libcosim, FMPy and fmusim step like Jacobi: the circle rig's claims hold with its ``jacobi`` set
    (without it, e_2 was 311 counts against 34: FAIL)."""
    res, m = _rig("circle", 4.0, algorithm="jacobi", parameter_set="jacobi")
    assert not m.violations, m.violations


def test_a_told_can_delay_keeps_the_claims() -> None:
    """Two cycles on the commands and two on the readings, the MRAC told: every claim holds."""
    delay = {"sbw_bus.command_delay": 2, "sbw_sensors.measurement_delay": 2,
             "mrac.command_delay": 2, "mrac.measurement_delay": 2}
    res, m = _rig("circle", 4.0, delay)
    assert not m.violations, m.violations


def _growth(res) -> float:
    """The estimates' largest second-half excursion over the largest first-half one (> 3: growing)."""
    t = np.asarray(res.time)
    est = np.array([np.asarray(res[n]) for n in metrics.ESTIMATES])
    half = t >= t[-1] / 2
    first, second = np.ptp(est[:, ~half], axis=1).max(), np.ptp(est[:, half], axis=1).max()
    return float(second / max(first, 1e-12)) if second > 0 else 0.0


def _reference_run(torque: dict, params: dict, stop: float) -> np.ndarray:
    """theta_sw, dtheta_sw, ddtheta_sw_mean, ddtheta_sw of the reference alone on a driver profile (1 ms)."""
    driver, ref = Driver(torque), SbwReference({"input_hold": "interpolate", **params})
    rows = []
    for k in range(int(round(stop / 1e-3))):
        tau = driver.value((k + 1) * 1e-3)[0]
        ref.step(k * 1e-3, 1e-3, {"tau_sw": tau})
        out = ref.outputs((k + 1) * 1e-3, {"tau_sw": tau})
        rows.append([out["theta_sw"], out["dtheta_sw"], out["ddtheta_sw_mean"], out["ddtheta_sw"]])
    return np.array(rows)


def test_the_trajectory_limits_pass_a_feasible_wheel_to_the_bit_and_bound_an_infeasible_one() -> None:
    """The authority-aware trajectory: the slalom's wheel (within the limits) is the model's to the bit; a
    1.5 N.m chirp to 10 Hz, whose light wheel accelerates at over 1,000 rad/s2, is rendered within
    50 rad/s2, 30,000 rad/s3 and 17.5 rad/s, and returns to the model's once the chirp is over."""
    slalom = {"profile": "slalom"}
    assert np.array_equal(_reference_run(slalom, {}, 3.0), _reference_run(slalom, LIMITS, 3.0))
    chirp = {"profile": "chirp", "chirp_amplitude": 1.5, "chirp_duration": 3.0}
    free, rendered = _reference_run(chirp, {}, 4.5), _reference_run(chirp, LIMITS, 4.5)
    assert np.max(np.abs(free[:, 2])) > 10 * LIMITS["max_acceleration"]  # the model's wheel: infeasible
    acceleration = np.diff(rendered[:, 1]) / 1e-3  # the rendered speed's change per cycle
    assert np.max(np.abs(acceleration)) <= LIMITS["max_acceleration"] * (1 + 1e-9)
    assert np.allclose(acceleration, rendered[1:, 2], rtol=0, atol=1e-6)  # ddtheta_sw_mean is that change
    assert np.max(np.abs(np.diff(rendered[:, 2]))) / 1e-3 <= LIMITS["max_jerk"] * (1 + 1e-9)
    assert np.max(np.abs(rendered[:, 3])) <= LIMITS["max_acceleration"]  # the feedforward's too
    assert np.max(np.abs(rendered[:, 1])) <= LIMITS["max_speed"]
    assert np.max(np.abs(rendered[-200:, 0] - free[-200:, 0])) < 1e-9  # back on the model's wheel


@pytest.mark.parametrize(("amplitude", "algorithm"), [
    (0.8, "gauss-seidel"), (1.5, "gauss-seidel"),
    # without the acceleration zones the drive's estimates idled through the first half and moved from
    # 5.36 s on, in the chirp's fast half (phi2_hat[4] by 2.4, growth 300; the feedback loop's alpha1 by
    # 0.076 once the drive's was held, growth 9.4): the lag error a fast reference makes, learned
    (1.5, "jacobi"),
])
def test_a_chirp_stays_bounded_and_the_estimates_do_not_grow(amplitude: float, algorithm: str) -> None:
    """Chirps 0.1 -> 10 Hz over 10 s (issue 22: e_2 reached 1,191 counts at 0.8 N.m, and 1,800 at 1.5 N.m
    for Gamma = 0 too, where the reference's light wheel asked more than the motors can render): the true
    e_2 within 100 counts after 1 s, the estimates' second-half excursion within 3x the first half's."""
    res, _ = _rig("circle", 10.0, {"driver.profile": "chirp", "driver.chirp_amplitude": amplitude,
                                   "driver.chirp_duration": 10.0}, algorithm=algorithm,
                  parameter_set="jacobi" if algorithm == "jacobi" else None)
    assert _true_errors(res, 1.0)[1] <= LAG_BOUND
    assert _growth(res) <= 3.0


def test_after_letting_go_from_2_nm_under_jacobi_the_loop_recovers() -> None:
    """Jacobi stepping, let go from 2 N.m at 3 s: within 100 counts throughout (124 counts without the
    authority-aware trajectory: the light wheel's release asks more than the drive can follow) and within
    the nominal claim half a second after."""
    times, torques = [0.0, 0.3, 3.0, 3.001], [0.0, 2.0, 2.0, 0.0]
    sets = {"driver.profile": "table", "driver.table_points": 4}
    for i, (t, v) in enumerate(zip(times, torques, strict=True), start=1):
        sets[f"driver.table_time[{i}]"], sets[f"driver.table_torque[{i}]"] = t, v
    res, m = _rig("circle", 4.5, sets, algorithm="jacobi", parameter_set="jacobi")
    assert max(_true_errors(res, 1.0)) <= LAG_BOUND
    assert max(_true_errors(res, 3.5)) <= m.values["e_limit"] / Q


#: plant samples of benchmarks/sbw_rig_envelope.py (random.Random(22), within +-50 %): the first, and the
#: fifth, whose light drive (I2 0.55x) rings under Jacobi stepping for Gamma = 0 too
PLANT_1 = {"I1": 0.0169, "B1": 0.1217, "Tsc1": 0.0524, "alpha1": 0.1499, "I2": 0.1608, "B2": 0.3724,
           "K2": 1.1514, "Tsc2": 0.4228, "alpha2": 1.3896}
PLANT_5 = {"I1": 0.0074, "B1": 0.2518, "Tsc1": 0.1168, "alpha1": 0.0685, "I2": 0.129, "B2": 0.6191,
           "K2": 0.5323, "Tsc2": 0.7125, "alpha2": 1.0063}


@pytest.mark.parametrize(("plant", "algorithm", "ratio"), [(PLANT_1, "gauss-seidel", 0.75),
                                                           (PLANT_5, "jacobi", 1.0)])
def test_the_mrac_is_no_worse_than_gamma_zero(plant: dict, algorithm: str, ratio: float) -> None:
    """The same loop with every Gamma = 0 as the yardstick (issue 22 section 3): off nominal the adaptation
    earns its keep (e_2 at most 3/4 of Gamma = 0's), and where the loop rings (a light drive under Jacobi)
    its estimates hold instead of following the ringing (no worse; before max_zone_2 the MRAC was 1.09x
    Gamma = 0's error over these 6 s and 2.3x over 10 s)."""
    sets = {f"sbw_plant.{k}": v for k, v in plant.items()}
    kwargs = {"algorithm": algorithm, "parameter_set": "jacobi" if algorithm == "jacobi" else None}
    mrac, _ = _rig("circle", 6.0, sets, **kwargs)
    fixed, _ = _rig("circle", 6.0, {**sets, **GAMMA_ZERO}, **kwargs)
    assert _true_errors(mrac, 1.0)[1] <= ratio * _true_errors(fixed, 1.0)[1]


def test_the_adaptation_holds_while_the_loop_rings() -> None:
    """r_2 ringing at 50 Hz (1 rad/s, e_2 of about 75 counts: a delayed loop's ringing, far above the
    encoders' noise): the zone grows past max_zone_2 and the drive's estimates hold from then on; without
    max_zone_2 they move."""
    rest = dict(theta_sw=0.05, dtheta_sw=0.0, ddtheta_sw=0.0, theta_1=0.05, dtheta_1=0.0, theta_2=0.05,
                tau_sw_meas=0.9, tau_road_meas=-20.0)
    moved = {}
    for max_zone in (0.075, 1e12):
        ctl = Mrac({"zone_filter_hz": 10.0, "dead_zone_2": 0.06, "max_zone_2": max_zone,
                    "phi2_hat_0": [0.0] * 8 + [1.0, 0.0]})
        held, before = None, None
        for k in range(1500):
            ringing = 1.0 * math.sin(2 * math.pi * 50 * k * 1e-3) + 0.05  # and a bias an estimate would learn
            ctl.step(k * 1e-3, 1e-3, dict(rest, dtheta_2=-ringing))
            if held is None and ctl.zones()[1] > max_zone:
                held, before = k, list(ctl.phi2_hat)
        if max_zone < 1e12:
            assert held is not None and held < 500  # the zone passes the bound within the noise window
            assert ctl.phi2_hat == before
        moved[max_zone] = max(abs(a - b) for a, b in zip(ctl.phi2_hat, [0.0] * 8 + [1.0, 0.0], strict=True))
    assert moved[1e12] > 0.0


def test_the_speed_zone_follows_the_envelope_of_the_reference_speed() -> None:
    """speed_zone_2 = 0.5: the drive's zone is at least half the peak |dtheta_sw|, decaying over noise_window
    once the wheel slows; the feedback loop's zone (speed_zone_1 = 0) is untouched; off, the zones are the
    noise-aware ones alone."""
    rest = dict(theta_sw=0.0, ddtheta_sw=0.0, theta_1=0.0, dtheta_1=0.0, theta_2=0.0, dtheta_2=0.0,
                tau_sw_meas=0.0, tau_road_meas=0.0)
    ctl, off = Mrac({"speed_zone_2": 0.5}), Mrac()
    for k in range(200):  # a 10 Hz wheel of 2 rad/s peak speed, then at rest
        speed = 2.0 * math.sin(2 * math.pi * 10 * k * 1e-3) if k < 100 else 0.0
        for c in (ctl, off):
            c.step(k * 1e-3, 1e-3, dict(rest, dtheta_sw=speed))
    peak = max(abs(2.0 * math.sin(2 * math.pi * 10 * k * 1e-3)) for k in range(100))
    expected = 0.5 * peak * math.exp(-1e-3 * (199 - 75) / ctl.gains.noise_window)  # last peak: k ~ 75
    assert ctl.zones()[1] == pytest.approx(expected, rel=1e-3)
    assert ctl.zones()[0] == off.zones()[0] and off.zones()[1] < 0.1 * ctl.zones()[1]


@pytest.mark.parametrize(("amplitude", "algorithm"), [(4.5, "gauss-seidel"), (-1.75, "jacobi")])
def test_a_step_leaves_the_mrac_no_worse_than_gamma_zero(amplitude: float, algorithm: str) -> None:
    """A driver-torque step's first 40 ms (the light reference wheel at its 50 rad/s2 limit, the feedback
    assembly pushed ahead of the drive) made r_2 through the loop's lags, and the drive learned it as the
    driver-torque entry (phi2_hat[4] 0.7-1.2, K2 to its bound): held, the step then kept e_2 at 3.3-4.8
    counts against Gamma = 0's 1.8-2.1 (docs/sbw_rig.md). With the acceleration zones the estimates hold
    through the transient: within 10 % of Gamma = 0 over the held part."""
    sets = {"driver.profile": "step", "driver.step_amplitude": amplitude}
    kwargs = {"algorithm": algorithm, "parameter_set": "jacobi" if algorithm == "jacobi" else None}
    mrac, _ = _rig("circle", 2.5, sets, **kwargs)
    fixed, _ = _rig("circle", 2.5, {**sets, **GAMMA_ZERO}, **kwargs)
    e_mrac, e_fixed = _true_errors(mrac, 1.0)[1], _true_errors(fixed, 1.0)[1]
    assert e_mrac <= 1.1 * e_fixed, (e_mrac, e_fixed)


def test_the_acceleration_zone_follows_the_envelope_of_the_reference_acceleration() -> None:
    """acceleration_zone_1 = acceleration_zone_2 = 0.01 s: each zone at least 0.01 s times the peak
    |ddtheta_sw|, decaying over noise_window once the wheel stops accelerating; the speed zone beside it
    (0.5 x |dtheta_sw|) still applies where it is larger; off, the zones are the noise-aware ones."""
    rest = dict(theta_sw=0.0, dtheta_sw=0.0, theta_1=0.0, dtheta_1=0.0, theta_2=0.0, dtheta_2=0.0,
                tau_sw_meas=0.0, tau_road_meas=0.0)
    ctl = Mrac({"acceleration_zone_1": 0.01, "acceleration_zone_2": 0.01, "speed_zone_2": 0.5})
    off = Mrac()
    for k in range(300):  # a 10 Hz wheel of 40 rad/s2 peak acceleration (0.64 rad/s peak speed), then at rest
        w = 2 * math.pi * 10
        acc = 40.0 * math.sin(w * k * 1e-3) if k < 100 else 0.0
        speed = -40.0 / w * math.cos(w * k * 1e-3) if k < 100 else 0.0
        for c in (ctl, off):
            c.step(k * 1e-3, 1e-3, dict(rest, dtheta_sw=speed, ddtheta_sw=acc))
    peak = max(abs(40.0 * math.sin(2 * math.pi * 10 * k * 1e-3)) for k in range(100))
    last = max(k for k in range(100) if abs(40.0 * math.sin(2 * math.pi * 10 * k * 1e-3)) >= peak - 1e-9)
    expected = 0.01 * peak * math.exp(-1e-3 * (299 - last) / ctl.gains.noise_window)
    assert ctl.zones()[0] == pytest.approx(expected, rel=1e-3)  # the feedback loop: acceleration alone
    speed_part = 0.5 * ctl.speed_envelope
    assert speed_part < ctl.zones()[0] and ctl.zones()[1] == ctl.zones()[0]
    assert off.zones() == (off.gains.dead_zone_1, off.gains.dead_zone_2)  # noise-free: the fixed zones
