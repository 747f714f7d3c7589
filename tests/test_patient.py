"""The patient unit: the push in the Frenet frame and its profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.patient.model import Patient, parse_table

FRAME = {"u": [0.6, 0.8, 0.0], "p": [-0.8, 0.6, 0.0], "b": [0.0, 0.0, 1.0]}


def test_constant_push_is_the_frenet_combination():
    """F_bar = F_u u + F_p p + F_b b, and its Frenet components are the push again."""
    patient = Patient((2.0, 2.0, 0.5))
    force = np.array(patient.outputs(0.3, FRAME)["F"])
    gamma = np.array([FRAME["u"], FRAME["p"], FRAME["b"]]).T
    assert force == pytest.approx(gamma @ [2.0, 2.0, 0.5])
    assert gamma.T @ force == pytest.approx([2.0, 2.0, 0.5])
    assert np.linalg.norm(force) == pytest.approx(math.sqrt(8.25))


def test_ramp_stop_and_start_time():
    ramp = Patient((2.0, 1.0, 0.0), profile="ramp", start_time=1.0, ramp_time=2.0)
    assert ramp.scale(0.5) == 0.0 and ramp.scale(2.0) == pytest.approx(0.5) and ramp.scale(9.0) == 1.0
    stop = Patient((2.0, 1.0, 0.0), profile="stop", stop_time=3.0, fall_time=0.5)
    assert stop.scale(2.9) == 1.0 and stop.scale(3.25) == pytest.approx(0.5) and stop.scale(3.6) == 0.0
    abrupt = Patient((2.0, 1.0, 0.0), profile="stop", stop_time=3.0)
    assert abrupt.scale(2.999) == 1.0 and abrupt.scale(3.0) == 0.0
    assert abrupt.outputs(4.0, FRAME)["F"] == [0.0, 0.0, 0.0]


def test_inline_table_interpolates_and_holds(tmp_path):
    patient = Patient((0.0, 0.0, 0.0), profile="table", table="t, F_u, F_p; 0, 0, 0; 1, 2, -2; 3, 2, 0")
    assert patient.components(-1.0) == (0.0, 0.0, 0.0)
    assert patient.components(0.5) == pytest.approx((1.0, -1.0, 0.0))
    assert patient.components(2.0) == pytest.approx((2.0, -1.0, 0.0))
    assert patient.components(7.0) == pytest.approx((2.0, 0.0, 0.0))
    csv = tmp_path / "push.csv"
    csv.write_text("# therapist's session\ntime,F_u,F_p,F_b\n0,1,0,0\n2,3,0,1\n")
    from_file = Patient((0.0, 0.0, 0.0), profile="table", table=str(csv))
    assert from_file.components(1.0) == pytest.approx((2.0, 0.0, 0.5))


def test_inertial_frame_ignores_the_path_frame():
    patient = Patient((1.0, -2.0, 0.0), frame="inertial")
    assert patient.outputs(0.0, FRAME)["F"] == [1.0, -2.0, 0.0]


@pytest.mark.parametrize(
    "table, message",
    [
        ("", "needs a table"),
        ("0, 1, 2; 0, 1, 2", "does not increase"),
        ("0, 1; 1, 2", "expected t, F_1"),
        ("0, 1, 2; 1, x, 2", "not a number"),
        ("/no/such/file.csv", "no such file"),
    ],
)
def test_bad_tables_are_named(table, message):
    with pytest.raises(ValueError, match=message):
        parse_table(table)


def test_bad_profile_and_frame():
    with pytest.raises(ValueError, match="profile"):
        Patient((1.0, 0.0), profile="sinus")
    with pytest.raises(ValueError, match="frame"):
        Patient((1.0, 0.0), frame="body")
