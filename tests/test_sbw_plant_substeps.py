"""The fixed grid's fused sub-step loop (:meth:`CoulombAxis.advance_repeated`) against its definition.

A TR-BDF2 sub-step is :meth:`CoulombAxis.acceleration` and two :meth:`CoulombAxis._solve_stage`
calls (the spec's equations, written plainly); the fused loop must give the same state to the last
bit, for both friction models, at rest (stiction holding), sliding and reversing, so the FMU, the
replays of ``cosim identify`` and the thesis systems' figures are unchanged by it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.sbw_plant.model import _BDF_NEW, _BDF_OLD, _D, _GAMMA, CoulombAxis, SbwPlant


def _reference_step(axis: CoulombAxis, h: float, u: float) -> None:
    theta0, omega0 = axis.theta, axis.omega
    acc0 = axis.acceleration(theta0, omega0, u)
    dh, gh = _D * h, _GAMMA * h
    c_theta = theta0 + 0.5 * gh * omega0
    c_omega = omega0 + 0.5 * gh * acc0
    omega_g = axis._solve_stage(c_theta, c_omega, dh, u)
    theta_g = c_theta + dh * omega_g
    c_theta = _BDF_NEW * theta_g - _BDF_OLD * theta0
    c_omega = _BDF_NEW * omega_g - _BDF_OLD * omega0
    omega1 = axis._solve_stage(c_theta, c_omega, dh, u)
    axis.theta, axis.omega = c_theta + dh * omega1, omega1


@pytest.mark.parametrize("sign", [True, False])
@pytest.mark.parametrize("tsc", [0.0, 0.35])
def test_fused_substeps_equal_the_plain_step_to_the_last_bit(sign, tsc):
    rng = np.random.default_rng(7)
    fused = CoulombAxis(0.2, 0.78, 1.2, tsc, 1e-3, sign)
    plain = CoulombAxis(0.2, 0.78, 1.2, tsc, 1e-3, sign)
    at_rest = moving = 0
    # torques below and above the friction level: the axis sticks, breaks away and reverses
    torques = 1.5 * np.sin(np.arange(600) / 40.0) + rng.normal(0.0, 0.05, 600)
    for u in torques.tolist() + [0.0] * 50 + [0.2] * 50:
        fused.advance_repeated(1e-4, u, 10)
        for _ in range(10):
            _reference_step(plain, 1e-4, u)
        assert (fused.theta, fused.omega) == (plain.theta, plain.omega), u
        at_rest += fused.omega == 0.0
        moving += abs(fused.omega) > 1e-2
    assert moving > 300 and (at_rest >= 5 or not sign or tsc == 0.0), (moving, at_rest)
    assert math.isfinite(fused.theta)


def test_plant_step_with_fused_axes_equals_interleaved_sub_steps():
    """SbwPlant.step (tau_road an input: each axis's sub-steps in one loop) against the sub-steps
    interleaved axis by axis, as the step is specified."""
    params = {"friction": "sign", "T_1_lag": 0.002, "T_2_lag": 0.005, "Tsc1": 0.14, "Tsc2": 0.35}
    plant, ref = SbwPlant(params), SbwPlant(params)
    rng = np.random.default_rng(3)
    for k in range(300):
        inputs = {"T_1": float(rng.normal(0, 0.5)), "T_2": float(rng.normal(0, 3)), "tau_sw": 0.0,
                  "tau_road": float(rng.normal(0, 0.5))}
        plant.step(k * 1e-3, 1e-3, inputs)
        u1 = ref.motor_1.advance(inputs["T_1"], 1e-3)
        u2 = ref.params.alpha2 * inputs["tau_road"] + ref.motor_2.advance(inputs["T_2"], 1e-3)
        for _ in range(10):
            _reference_step(ref.feedback, 1e-4, ref.params.alpha1 * 0.0 + u1)  # tau_sw = 0
            _reference_step(ref.drive, 1e-4, u2)
        assert (plant.feedback.theta, plant.feedback.omega, plant.drive.theta, plant.drive.omega) == \
            (ref.feedback.theta, ref.feedback.omega, ref.drive.theta, ref.drive.omega), k
