"""The drive inertia the MRAC's delay predictor is scheduled on (fmus/mrac/inertia_estimator.py; issue 22,
docs/sbw_rig.md "The drive loop's margin under Jacobi").

* the band-pass is scipy's Butterworth design, sample for sample;
* the predictor's drive set to another inertia predicts as a predictor built at that inertia (the observer's
  gains rescaled, not re-placed);
* fed the quantised encoder angle of the real plant model (tanh friction, road torque, TR-BDF2) and the
  commands, the estimate is the true inertia within 3 % when the drive rings, for a light, the nominal and a
  heavy drive; while the loop only tracks (nothing in the band) there is no estimate at all;
* the schedule is off by default and checked.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.mrac.delay_predictor import NominalAxis, StatePredictor, observer_gain
from fmus.mrac.inertia_estimator import BandPass, InertiaEstimator
from fmus.mrac.model import Mrac
from fmus.sbw_plant.model import SbwPlant

H = 1e-3
Q = 2.0 * math.pi / 72_000
I2 = 0.235


def test_the_band_pass_is_scipys_butterworth() -> None:
    signal = pytest.importorskip("scipy.signal")
    x = np.random.default_rng(22).normal(size=2000)
    band = BandPass((30.0, 150.0), H)
    ours = np.array([band(v) for v in x])
    b1, a1 = signal.butter(2, 30.0, btype="high", fs=1 / H)
    b2, a2 = signal.butter(2, 150.0, btype="low", fs=1 / H)
    assert np.allclose(ours, signal.lfilter(b2, a2, signal.lfilter(b1, a1, x)), rtol=0, atol=1e-12)


def test_a_predictor_set_to_another_inertia_predicts_as_one_built_there() -> None:
    axes = (NominalAxis(1.16e-2, 0.19, 0.0, 0.1), NominalAxis(I2, 0.6, 1.0, 0.5))
    light = (axes[0], NominalAxis(0.55 * I2, 0.6, 1.0, 0.5))
    scheduled, built = StatePredictor(axes, (11.0, 12.0), 1, 3), StatePredictor(light, (11.0, 12.0), 1, 3)
    scheduled.gains(H)  # the gains are placed at the nominal inertia first, then rescaled
    scheduled.set_inertia(1, 0.55 * I2)
    pole = math.exp(-2.0 * math.pi * 12.0 * H)
    # to observer_gain's own rounding (a repeated root placed through the characteristic polynomial)
    assert np.allclose(scheduled.gains(H)[1], observer_gain(0.55 * I2, H, pole, 2), rtol=1e-7, atol=0)
    assert scheduled.gains(H)[0] == built.gains(H)[0]
    rng = np.random.default_rng(5)
    for k in range(300):
        commands = [(0.01 * math.sin(k / 30), 3.0 * math.sin(k / 7) + rng.normal())] * 3
        reading = [(round(0.02 * math.sin(k / m) / Q) * Q, 0.0) for m in (40, 41)]
        a, b = scheduled.predict(reading, commands, H), built.predict(reading, commands, H)
        # rad, rad/s: 1e-4 counts; what differs is observer_gain's rounding, carried on by the observers
        assert np.allclose(a, b, rtol=0, atol=1e-8)
        for p in (scheduled, built):
            p.advance(commands[0], H)
            p.commit(reading, H)


def drive_run(inertia: float, ringing: float, seconds: float = 1.5,
              estimator: InertiaEstimator | None = None) -> tuple[InertiaEstimator, list]:
    """sbw_plant's drive (tanh friction, a road torque growing with the angle, 0.1 ms sub-steps) under a
    slalom-like command plus ``ringing`` N.m at 45 Hz (what a light drive's limit cycle under Jacobi looks
    like), its angle read by a 72,000-count encoder; the estimator fed each reading and the command that acted
    up to it."""
    plant = SbwPlant({"I2": inertia, "tol_theta": 0.0})
    estimator = estimator or InertiaEstimator(2.0)
    estimates = []
    command = 0.0
    for k in range(int(seconds / H)):
        t = k * H
        out = plant.outputs(t, {})
        estimates.append(estimator.update(round(out["theta_2"] / Q) * Q, command, H))
        command = 2.3 * math.sin(2 * math.pi * 0.8 * t) + ringing * math.sin(2 * math.pi * 45.0 * t)
        plant.step(t, H, {"T_1": 0.0, "T_2": command, "tau_sw": 0.0, "tau_road": -100.0 * out["theta_2"]})
    return estimator, estimates


@pytest.mark.parametrize("factor", [0.55, 1.0, 1.45])
def test_a_ringing_drive_gives_its_inertia_within_3_percent(factor: float) -> None:
    estimator, estimates = drive_run(factor * I2, 12.0)
    assert estimator.gated
    assert estimates[-1] == pytest.approx(factor * I2, rel=0.03)
    # the ordinary least-squares ratio sum(a*u)/sum(a^2) would be biased low by the counts' noise; the reverse
    # ratio is not: it does not under- or over-shoot by much either way on the way there
    settled = [e for e in estimates[300:] if e is not None]
    assert settled and all(abs(e / (factor * I2) - 1.0) < 0.1 for e in settled)


def test_a_drive_that_only_tracks_gives_no_estimate() -> None:
    """0.5 N.m at 45 Hz (in-band RMS 0.35 N.m, below the 2 N.m gate; the rigs' tracking: at most 1.4)."""
    estimator, estimates = drive_run(0.55 * I2, 0.5)
    assert not estimator.gated and all(e is None for e in estimates)
    assert estimator.power > 0.0  # it did see the band


def test_the_schedule_is_off_by_default_and_checked() -> None:
    assert Mrac().inertia_estimator is None
    assert Mrac({"predictor": "model"}).inertia_estimator is None
    assert Mrac({"predictor": "model", "inertia_gate_2": 2.0}).inertia_estimator is not None
    assert Mrac({"inertia_gate_2": 2.0}).inertia_estimator is None  # the low-pass predictor has no model
    for bad, match in (({"predictor": "model", "inertia_gate_2": -1.0}, "inertia_gate_2"),
                       ({"predictor": "model", "inertia_band_hz": [150.0, 30.0]}, "inertia_band_hz"),
                       ({"predictor": "model", "inertia_range_2": [1.2, 1.5]}, "inertia_range_2")):
        with pytest.raises(ValueError, match=match):
            Mrac(bad)


def test_the_scheduled_inertia_stays_within_its_range() -> None:
    """A drive ringing at a quarter of the nominal inertia: the predictor's drive goes to the range's end."""
    ctl = Mrac({"predictor": "model", "inertia_gate_2": 2.0, "command_delay": 2, "measurement_delay": 1})
    assert ctl.drive_inertia == I2
    _, estimates = drive_run(0.25 * I2, 12.0, seconds=0.6, estimator=ctl.inertia_estimator)
    assert estimates[-1] == pytest.approx(0.25 * I2, rel=0.05)
    ctl._schedule_drive(0.0, 0.0, H)  # the next reading: the estimate goes to the predictor, clipped
    assert ctl.drive_inertia == pytest.approx(0.5 * I2, rel=1e-12)
