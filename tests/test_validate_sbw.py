"""cosim validate on the real SBW FMUs: the shipped CarSim case, and a time-series case for sbw_plant
from an independent scipy solution of the plant equations (spec sbw.md section 2)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim.cli import main
from cosim.validation.case import load_case
from cosim.validation.report import summary
from cosim.validation.runner import validate

MZ1 = 62.467


# -- the shipped characteristic case on sbw_reference ------------------------------------------------
def test_shipped_case_passes_for_sbw_reference(tmp_path, capsys):
    assert main(["validate", "carsim_aligning_torque", "-o", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "verdict: PASS" in text
    assert (tmp_path / "carsim_aligning_torque_tau_road.png").stat().st_size > 5000
    assert "verdict: PASS" in (tmp_path / "summary.txt").read_text()


def test_shipped_case_fails_for_mz1_scaled_by_1_2_and_names_the_worst_point():
    result = validate(load_case("carsim_aligning_torque"), {"Mz1": 1.2 * MZ1})
    assert not result.passed
    m = result.signals[0]
    # model - data = -0.2*Mz1*theta (deg): worst at the edge of the +-7.5 deg range, in degrees
    assert 7.0 < abs(m.worst_at) <= 7.5
    assert m.worst_model - m.worst_data == pytest.approx(-0.2 * MZ1 * m.worst_at, rel=1e-9)
    assert "worst point at theta_rw = " in summary(result) and " deg" in summary(result)


def test_shipped_case_fails_when_the_angle_unit_is_radians(capsys):
    assert main(["validate", "carsim_aligning_torque", "--set", "sbw_reference.mz_angle_unit=rad",
                 "--no-plots"]) == 1
    text = capsys.readouterr().out
    assert "verdict: FAIL" in text and "violated: max_abs" in text


def test_bad_set_is_exit_2(capsys):
    assert main(["validate", "carsim_aligning_torque", "--set", "mrac.k_1=3"]) == 2
    assert main(["validate", "carsim_aligning_torque", "--set", "sbw_reference.no_such=3"]) == 2


# -- a time-series case on sbw_plant, data from an independent solution ---------------------------------
# spec table 5.1, written out here independently of fmus/sbw_plant
PLANT = dict(I1=1.16e-2, B1=0.19, K1=0.0, Tsc1=0.1, alpha1=0.1,
             I2=0.235, B2=0.6, K2=1.0, Tsc2=0.5, alpha2=1.0)
V_EPS = 1e-3


def _inputs(t: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "T_1": 0.3 * np.sin(2 * math.pi * 1.3 * t),
        "T_2": 5.0 * np.sin(2 * math.pi * 0.7 * t) + 2.0,
        "tau_sw": 0.8 * np.sin(5 * t) * (1 - np.exp(-3 * t)),
        "tau_road": -20.0 * np.sin(2 * t),
    }


def _plant_solution(t: np.ndarray, inputs: dict[str, np.ndarray], p: dict[str, float]) -> np.ndarray:
    """Radau, interval by interval with the inputs held (the data's zero-order hold)."""

    def rhs(_t: float, s: np.ndarray, u: tuple[float, float, float, float]) -> list[float]:
        th1, w1, th2, w2 = s
        t1, t2, tsw, troad = u
        f1 = p["Tsc1"] * math.tanh(w1 / V_EPS)
        f2 = p["Tsc2"] * math.tanh(w2 / V_EPS)
        a1 = (p["alpha1"] * tsw + t1 - p["B1"] * w1 - p["K1"] * th1 - f1) / p["I1"]
        a2 = (p["alpha2"] * troad + t2 - p["B2"] * w2 - p["K2"] * th2 - f2) / p["I2"]
        return [w1, a1, w2, a2]

    def jac(_t: float, s: np.ndarray, u: tuple[float, float, float, float]) -> np.ndarray:
        d1 = p["Tsc1"] * (1.0 - math.tanh(s[1] / V_EPS) ** 2) / V_EPS
        d2 = p["Tsc2"] * (1.0 - math.tanh(s[3] / V_EPS) ** 2) / V_EPS
        return np.array([[0.0, 1.0, 0.0, 0.0], [-p["K1"] / p["I1"], -(p["B1"] + d1) / p["I1"], 0.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -p["K2"] / p["I2"], -(p["B2"] + d2) / p["I2"]]])

    state = np.zeros(4)
    out = [state.copy()]
    for k in range(len(t) - 1):
        u = (inputs["T_1"][k], inputs["T_2"][k], inputs["tau_sw"][k], inputs["tau_road"][k])
        # rtol 1e-7 differs from rtol 1e-9 by 1.1e-10 rad (angles), 4.6e-10 rad/s: five orders inside
        # the case's 2e-5 rad / 1e-4 rad/s, at half the CPU
        sol = solve_ivp(rhs, (t[k], t[k + 1]), state, method="Radau", rtol=1e-7, atol=1e-10, args=(u,),
                        jac=jac)
        state = sol.y[:, -1]
        out.append(state.copy())
    return np.array(out)


@pytest.fixture(scope="module")
def plant_case(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("plant")
    t = np.round(np.arange(0.0, 2.0 + 1e-9, 0.01), 10)
    inputs = _inputs(t)
    states = _plant_solution(t, inputs, PLANT)
    header = "# sbw_plant driven by known torques; states from scipy Radau (rtol 1e-7), inputs held\n"
    header += "# units: t = s, T1 = N.m, T2 = N.m, tau_sw = N.m, tau_road = N.m, th1 = deg, w1 = rad/s, "
    header += "th2 = deg, w2 = rad/s\nt,T1,T2,tau_sw,tau_road,th1,w1,th2,w2\n"
    rows = []
    for k in range(len(t)):
        th1, w1, th2, w2 = states[k]
        values = [t[k], inputs["T_1"][k], inputs["T_2"][k], inputs["tau_sw"][k], inputs["tau_road"][k],
                  math.degrees(th1), w1, math.degrees(th2), w2]
        rows.append(",".join(repr(float(v)) for v in values))
    (folder / "plant.csv").write_text(header + "\n".join(rows) + "\n")
    limits = "[outputs.limits]\nmax_abs = 2e-5\nr2 = 0.999999\n"  # rad: TR-BDF2 at 0.1 ms vs Radau
    case = f"""
name = "plant_replay"
kind = "time_series"
data = "plant.csv"
hold = "zoh"
[unit]
unit = "sbw_plant"
[time]
column = "t"
[[inputs]]
column = "T1"
variable = "T_1"
[[inputs]]
column = "T2"
variable = "T_2"
[[inputs]]
column = "tau_sw"
variable = "tau_sw"
[[inputs]]
column = "tau_road"
variable = "tau_road"
[[outputs]]
column = "th1"
variable = "theta_1"
{limits}
[[outputs]]
column = "th2"
variable = "theta_2"
{limits}
[[outputs]]
column = "w2"
variable = "dtheta_2"
[outputs.limits]
max_abs = 1e-4
"""
    (folder / "plant.toml").write_text(case)
    return folder / "plant.toml"


def test_plant_time_series_from_an_independent_solution_passes(plant_case):
    result = validate(plant_case)
    assert result.passed, summary(result)
    theta_2 = next(m for m in result.signals if m.name == "theta_2")
    assert theta_2.points == 201 and theta_2.r2 > 0.999999


def test_plant_time_series_fails_when_a_parameter_is_off(plant_case, capsys):
    assert main(["validate", str(plant_case), "--set", "sbw_plant.B2=0.9", "--no-plots"]) == 1
    text = capsys.readouterr().out
    assert "theta_2 [rad]: FAIL" in text and "worst point at t = " in text
