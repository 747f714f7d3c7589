"""The rig loop under CAN delay and Jacobi stepping (issue 22, section 2; docs/sbw_rig.md, "Delay margin
and the host's stepping"): the MRAC's model predictor (fmus/mrac/delay_predictor.py).

* the observer's gain places its error poles where asked (numpy's eigenvalues of the closed form);
* the predictor, fed the encoder angles of the real plant model (sbw_plant: tanh friction, TR-BDF2) through
  a delay, predicts the plant's angle when the next command arrives within a count or two (rms below one),
  and its ramp load is what makes it so;
* told CAN delays on both rig systems and Jacobi stepping: every claim judged on a short run holds, and the
  plant's true errors are within the claim;
* one cycle more than told on both paths: within 3x the claim, and no ringing (the low-pass predictor, and
  no predictor at all, ring there);
* what the MRAC reports as e_1 with a told measurement delay is the reading against the reference of its
  time, exactly; the thesis law has no predictor.

Short runs (3 s) of the ``*_rig`` systems, each in its own results (no files, no ports).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.metrics import sbw as metrics
from cosim.simulation import open_system, simulate
from fmus.mrac.delay_predictor import NominalAxis, StatePredictor, observer_gain, transition
from fmus.mrac.model import Mrac
from fmus.sbw_plant.model import SbwPlant

Q = 2.0 * math.pi / 72_000  # one encoder count, rad
H = 1e-3
STOP = 3.0


def delay(told: int, actual: int) -> dict:
    return {"sbw_bus.command_delay": actual, "sbw_sensors.measurement_delay": actual,
            "mrac.command_delay": told, "mrac.measurement_delay": told}


def rig_run(system: str, sets: dict, algorithm: str = "gauss-seidel", parameter_set: str | None = None):
    sys_, owned = open_system(f"sbw_{system}_rig.ssp")
    try:
        res = simulate(sys_, stop_time=STOP, quiet=True, set_values=sets, algorithm=algorithm,
                       parameter_set=parameter_set)
        m = metrics.compute(res, sys_)
    finally:
        if owned:
            sys_.close()
    return res, m


def true_errors(res) -> tuple[float, float]:
    t = np.asarray(res.time)
    after = t >= 1.0 - 1e-9
    th_sw, th_1, th_2 = (np.asarray(res[n]) for n in ("sbw_reference.theta_sw", "sbw_plant.theta_1",
                                                       "sbw_plant.theta_2"))
    return float(np.max(np.abs(th_sw - th_1)[after])) / Q, float(np.max(np.abs(th_1 - th_2)[after])) / Q


def ringing(res) -> float:
    """The largest deviation of the true e_2 from its 25 ms moving mean after 2 s, in counts."""
    t = np.asarray(res.time)
    e_2 = ((np.asarray(res["sbw_plant.theta_1"]) - np.asarray(res["sbw_plant.theta_2"])) / Q)[t > 2.0]
    return float(np.max(np.abs(e_2 - np.convolve(e_2, np.ones(25) / 25, mode="same"))[50:-50]))


# -- the predictor --------------------------------------------------------------------------------

@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("hz", [11.0, 40.0])
def test_the_observer_gain_places_every_error_pole(order: int, hz: float) -> None:
    pole = math.exp(-2.0 * math.pi * hz * H)
    gain = np.array(observer_gain(0.235, H, pole, order))
    a = np.array(transition(0.235, H, order))
    c = np.zeros(len(gain))
    c[0] = 1.0
    closed = (np.eye(len(gain)) - np.outer(gain, c)) @ a
    # a repeated root: the computed eigenvalues split by about eps^(1/n) around it
    assert np.allclose(np.linalg.eigvals(closed), pole, atol=5e-3)
    assert np.allclose(np.poly(closed), np.poly(np.full(len(gain), pole)), atol=1e-9)


def _prediction_errors(load_order: int) -> np.ndarray:
    """The model predictor's error of the drive angle when the next command arrives [counts], on sbw_plant's
    drive (tanh friction, TR-BDF2 sub-steps) under a slalom-like command against a road torque that grows
    with its angle (100 N.m/rad: about the slalom's 2.3 N.m at 0.02 rad), read by a 72,000-count encoder
    3 cycles late, its commands 3 cycles late; after the observer has settled (1.5 s)."""
    m = c = 3
    plant = SbwPlant({"tol_theta": 0.0})
    predictor = StatePredictor((NominalAxis(1.16e-2, 0.19, 0.0, 0.1), NominalAxis(0.235, 0.6, 1.0, 0.5)),
                               (11.0, 12.0), m, m + c, load_order)
    steps = 4000
    w_1, w_2 = 2.0 * math.pi * 0.8, 2.0 * math.pi * 3.0
    commands = [(0.0, 2.3 * math.sin(w_1 * k * H) + 0.2 * math.sin(w_2 * k * H)) for k in range(steps)]
    states = []  # the plant's (theta_1, theta_2) at the start of each cycle
    for k in range(steps):
        out = plant.outputs(k * H, {})
        states.append((out["theta_1"], out["theta_2"]))
        plant.step(k * H, H, {"T_1": commands[k][0], "T_2": commands[k][1], "tau_sw": 0.0,
                              "tau_road": -100.0 * out["theta_2"]})
    errors = []
    for k in range(m + 1, steps - c):
        # commands[j] acts over cycle j; the reading of cycle k is the plant at the start of cycle k - m, and
        # the commands in flight act from there to the start of cycle k + c, where the next one takes over
        predictor.advance(commands[k - m - 1], H)
        reading = [(round(x / Q) * Q, 0.0) for x in states[k - m]]
        predicted = predictor.predict(reading, commands[k - m:k + c], H)
        predictor.commit(reading, H)
        if k > 1500:
            errors.append(predicted[1][0] - states[k + c][1])
    return np.asarray(errors) / Q


def test_the_predictor_sees_the_real_plant_through_the_delay() -> None:
    """Within 3 counts (rms 0.5-0.7) six cycles ahead of a 72,000-count reading; the same observer with a
    constant load (what the road torque growing with the angle defeats) is off by 6 (rms 2.8)."""
    ramp, constant = _prediction_errors(2), _prediction_errors(1)
    assert np.max(np.abs(ramp)) < 3.0 and np.sqrt(np.mean(ramp ** 2)) < 1.0
    assert abs(np.mean(ramp)) < 0.2  # no lag
    assert np.sqrt(np.mean(constant ** 2)) > 3.0 * np.sqrt(np.mean(ramp ** 2))


def test_the_thesis_law_has_no_predictor_and_the_model_predictor_is_checked() -> None:
    assert Mrac().state_predictor is None
    assert Mrac({"predictor": "model"}).state_predictor is not None
    with pytest.raises(ValueError, match="predictor"):
        Mrac({"predictor": "smith"})
    with pytest.raises(ValueError, match="observer_hz"):
        Mrac({"predictor": "model", "observer_hz": [11.0]})
    with pytest.raises(ValueError, match="nominal_2"):
        Mrac({"predictor": "model", "nominal_2": [0.6, 1.0, -0.5]})


# -- told delays and Jacobi on the rig systems ------------------------------------------------------

@pytest.fixture(scope="module")
def slalom_told_3():
    return rig_run("slalom", delay(3, 3))


@pytest.mark.parametrize("case", ["slalom, told 3", "circle, told 2", "slalom, Jacobi",
                                  "circle, Jacobi + 1 told"])
def test_a_told_delay_keeps_every_claim(case: str, slalom_told_3) -> None:
    """Measured over 10 s (docs/sbw_rig.md): slalom told 3 e_1 / e_2 true 4.3 / 4.3 counts against 4.7;
    with the low-pass predictor 7.3 / 11.3."""
    if case == "slalom, told 3":
        res, m = slalom_told_3
    elif case == "circle, told 2":
        res, m = rig_run("circle", delay(2, 2))
    elif case == "slalom, Jacobi":
        res, m = rig_run("slalom", {}, "jacobi", "jacobi")
    else:
        res, m = rig_run("circle", {**delay(0, 1), "mrac.command_delay": 3, "mrac.measurement_delay": 2},
                         "jacobi")
    assert not m.violations, m.violations
    judged = [line for line in m.lines if "[PASS]" in line or "[FAIL]" in line]
    assert len(judged) >= 5  # e_1, e_2, safety, the two motors (a 3 s run does not judge the settling)
    assert max(true_errors(res)) <= m.values["e_limit"] / Q


def test_the_reported_error_is_the_reading_against_the_reference_of_its_time(slalom_told_3) -> None:
    res, _ = slalom_told_3
    e_1 = np.asarray(res["mrac.e_1"])
    reading = np.asarray(res["sbw_sensors.theta_1_meas"])
    reference = np.asarray(res["sbw_reference.theta_sw"])
    assert np.array_equal(e_1[10:], reference[7:-3] - reading[10:])  # 3 cycles back: like with like


# -- one cycle more than told -----------------------------------------------------------------------

@pytest.mark.parametrize("system, told", [("slalom", 1), ("circle", 2), ("slalom", 0)])
def test_one_cycle_more_than_told_stays_within_three_claims_and_does_not_ring(system: str, told: int) -> None:
    """One cycle more on the commands and on the readings than the MRAC is told: two cycles of loop delay
    it does not know of.  Measured over 10 s (benchmarks/sbw_rig_delay.py): slalom e_2 5.5-7.6 counts (3x
    the claim: 14.1), ringing at most 3; with the low-pass predictor (and, told 0, without observers) e_2
    35-902 counts, ringing 25-87 at 23-43 Hz."""
    res, m = rig_run(system, delay(told, told + 1))
    assert max(true_errors(res)) <= 3.0 * m.values["e_limit"] / Q
    assert ringing(res) < 5.0
    assert not np.any(np.asarray(res["sbw_bus.fault"]))


def test_the_ringing_measure_sees_the_limit_cycle_of_the_low_pass_predictor() -> None:
    """The same case with the predictor of earlier releases: a limit cycle (so the test above can fail)."""
    res, _ = rig_run("slalom", {**delay(1, 2), "mrac.predictor": "lowpass"})
    assert ringing(res) > 15.0


# -- a light drive under Jacobi stepping ----------------------------------------------------------------

#: the reduced envelope's slalom Monte Carlo sample 5 (benchmarks/sbw_rig_envelope.py): a light drive (0.55x)
LIGHT_DRIVE = {"I1": 0.0074, "B1": 0.2518, "Tsc1": 0.1168, "alpha1": 0.0685, "I2": 0.129, "B2": 0.6191,
               "K2": 0.5323, "Tsc2": 0.7125, "alpha2": 1.0063}


@pytest.mark.parametrize("schedule", ["as carried", "off"])
def test_a_light_drive_under_jacobi_stays_within_100_counts(schedule: str) -> None:
    """The issue's 100-count bound on the reduced envelope's slalom Monte Carlo sample 5 under Jacobi with the
    systems' ``jacobi`` set. With the predictor's drive at the nominal inertia (``mrac.inertia_gate_2 = 0``,
    the systems before) Jacobi's three cycles leave the drive loop 4.5 dB of gain margin at 38 Hz
    (benchmarks/sbw_rig_drive_margin.py), and this drive (0.55x) limit-cycles within 3 s (e_2 374 counts,
    ringing 65), for Gamma = 0 alike. As carried, the predictor's drive is scheduled on the on-line estimate
    of the drive's inertia, learnt while the drive rings (fmus/mrac/inertia_estimator.py): measured e_2 5.4
    counts."""
    sets = {f"sbw_plant.{k}": v for k, v in LIGHT_DRIVE.items()}
    if schedule == "off":
        sets["mrac.inertia_gate_2"] = 0.0
    res, _ = rig_run("slalom", sets, "jacobi", "jacobi")
    within = true_errors(res)[1] <= 100.0 and ringing(res) < 30.0
    assert within == (schedule == "as carried")  # off: the margin rings, and the schedule is what holds it
    assert not np.any(np.asarray(res["sbw_bus.fault"]))


def test_the_schedule_leaves_a_loop_that_tracks_to_the_bit() -> None:
    """The nominal slalom under Jacobi: the drive never rings, the estimate never counts, and the run with the
    schedule is the run without it, sample for sample (so is every row of the envelope that passed before,
    docs/sbw_rig.md)."""
    with_schedule, _ = rig_run("slalom", {}, "jacobi", "jacobi")
    without, _ = rig_run("slalom", {"mrac.inertia_gate_2": 0.0}, "jacobi", "jacobi")
    for name in ("mrac.T_1", "mrac.T_2", "sbw_plant.theta_2"):
        assert np.array_equal(np.asarray(with_schedule[name]), np.asarray(without[name])), name
