"""sbw_sensors' readings in any host's call order (fmus/sbw_sensors/model.py).

The readings (angles, velocities, counts, torques) are declared direct feedthrough of the plant
inputs.  These tests hold the model to that declaration and to a correct start whatever the host
reads first: Ecos reads after its exchange, and every host's initialization reads the sensors
before the plant's initial state has reached them.
"""

from __future__ import annotations

import copy
import math

import pytest

from fmus.sbw_sensors.model import SbwSensors

H = 1e-3
READINGS = ("theta_1_meas", "dtheta_1_meas", "theta_2_meas", "dtheta_2_meas", "counts_1", "counts_2",
            "tau_sw_meas", "tau_road_meas")


def plant(theta_1: float, theta_2: float, tau_sw: float = 0.0) -> dict[str, float]:
    return {"theta_1": theta_1, "dtheta_1": 0.0, "theta_2": theta_2, "dtheta_2": 0.0, "tau_sw": tau_sw,
            "tau_road": 0.0}


def readings(model: SbwSensors, inputs: dict[str, float]) -> dict[str, float]:
    out = model.outputs(0.0, inputs)
    return {k: out[k] for k in READINGS}


@pytest.mark.parametrize("delay", [0, 2])
def test_readings_of_new_inputs_are_what_the_next_step_takes(delay: int) -> None:
    model = SbwSensors({"measurement_delay": delay})
    inputs = plant(0.0, 0.0)
    model.outputs(0.0, inputs)
    moved = 0
    for k in range(1, 8):
        model.step((k - 1) * H, H, inputs)
        taken = readings(model, inputs)
        new = plant(0.01 * k, -0.02 * k, 0.3 * k)
        ahead = readings(model, new)  # the host has set the plant's new state: the outputs follow
        assert readings(model, inputs) == taken  # and with the step's inputs, the step's reading
        twin = copy.deepcopy(model)
        twin.step(k * H, H, new)
        assert readings(twin, new) == ahead, k  # the reading the next step takes
        moved += ahead != taken
        model, inputs = twin, new
    assert moved >= 7 - delay  # the check saw the readings move


def test_initial_reading_follows_the_inputs_until_the_first_step() -> None:
    """A non-zero initial angle: the host's first read sees the inputs' defaults (0), the plant's
    initial state arrives later; the encoders must take their reference from the latter."""
    model = SbwSensors()
    assert model.outputs(0.0, plant(0.0, 0.0))["counts_1"] == 0.0
    start = plant(0.1, -0.2)
    first = model.outputs(0.0, start)
    q = 2 * math.pi / 72_000
    assert first["counts_1"] == round(0.1 / q) and first["counts_2"] == round(-0.2 / q)
    assert first["dtheta_1_meas"] == 0.0 and first["dtheta_2_meas"] == 0.0
    for k in range(3):  # the plant at rest: no velocity (it was a jump of 0.1 rad in one cycle)
        model.step(k * H, H, start)
        out = model.outputs((k + 1) * H, start)
        assert out["dtheta_1_meas"] == 0.0 and out["dtheta_2_meas"] == 0.0
        assert out["theta_1_meas"] == pytest.approx(0.1, abs=q)
