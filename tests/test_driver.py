"""Driver torque profiles (spec sbw.md section 4): closed forms, exact derivatives, tables, FMU."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fmus.driver.model import PROFILES, Driver
from fmus.sbw_common.tables import TableError

ROOT = Path(__file__).resolve().parent.parent
TIMES = [0.0, 0.013, 0.2, 0.5, 1.0, 2.7, 9.99]


def test_thesis_cases_match_the_spec_formulas() -> None:
    slalom, circle = Driver({"profile": "slalom"}), Driver({"profile": "circle"})
    for t in TIMES:
        assert slalom.value(t)[0] == pytest.approx(0.8 * math.sin(5 * t) * (1 - math.exp(-3 * t)), abs=1e-15)
        assert circle.value(t)[0] == pytest.approx(0.9 * (1 - math.exp(-3 * t)), abs=1e-15)


PROFILE_PARAMS = {
    "slalom": {"slalom_amplitude": 1.2, "slalom_omega": 3.0, "slalom_rise_rate": 2.0},
    "circle": {"circle_amplitude": -0.4, "circle_rise_rate": 5.0},
    "step": {"step_amplitude": 0.7, "step_time": 0.3},
    "ramp": {"ramp_rate": -0.4, "ramp_start": 0.1, "ramp_limit": 0.5},
    "chirp": {"chirp_f0": 0.5, "chirp_f1": 4.0, "chirp_duration": 5.0},
    "table": {"table_points": 4, "table_time": [0.0, 0.5, 1.0, 3.0] + [10.0 + i for i in range(12)],
              "table_torque": [0.0, 1.0, -1.0, 0.5] + [0.0] * 12},
}


@pytest.mark.parametrize("profile", PROFILES)
def test_dtau_sw_is_the_time_derivative(profile: str) -> None:
    driver = Driver({"profile": profile, "offset": 0.25, **PROFILE_PARAMS[profile]})
    kinks = {"step": [0.3], "ramp": [0.1, 1.35], "chirp": [5.0], "table": [0.5, 1.0, 3.0]}.get(profile, [])
    for t in np.linspace(0.001, 6.0, 157):
        if any(abs(t - k) < 1e-3 for k in kinks):
            continue
        h = 1e-6
        numeric = (driver.value(t + h)[0] - driver.value(t - h)[0]) / (2 * h)
        assert driver.value(t)[1] == pytest.approx(numeric, rel=1e-5, abs=1e-6), (profile, t)


def test_step_ramp_and_offset() -> None:
    step = Driver({"profile": "step", "step_amplitude": 0.7, "step_time": 0.3, "offset": 0.1})
    assert step.value(0.299)[0] == pytest.approx(0.1) and step.value(0.3)[0] == pytest.approx(0.8)
    ramp = Driver({"profile": "ramp", "ramp_rate": -0.4, "ramp_start": 0.1, "ramp_limit": 0.5})
    assert ramp.value(0.05) == (0.0, 0.0)
    assert ramp.value(1.1)[0] == pytest.approx(-0.4)
    assert ramp.value(5.0) == (-0.5, 0.0)  # clipped


def test_chirp_sweeps_its_frequency() -> None:
    for sweep in ("linear", "exponential"):
        d = Driver({"profile": "chirp", "chirp_f0": 0.5, "chirp_f1": 4.0, "chirp_duration": 5.0,
                    "chirp_sweep": sweep})
        assert d.frequency(0.0) == pytest.approx(0.5) and d.frequency(5.0) == pytest.approx(4.0)
        mid = 2.25 if sweep == "linear" else math.sqrt(0.5 * 4.0)
        assert d.frequency(2.5) == pytest.approx(mid)
        # zero crossings of the signal are spaced by half a period of the instantaneous frequency
        t = np.linspace(2.0, 3.0, 200001)
        tau = np.array([d.value(x)[0] for x in t])
        crossings = t[1:][np.diff(np.sign(tau)) != 0]
        spacing = np.diff(crossings)
        centre = 0.5 * (crossings[1:] + crossings[:-1])
        np.testing.assert_allclose(spacing, [0.5 / d.frequency(c) for c in centre], rtol=2e-3)
        assert d.value(5.01) == (0.0, 0.0)


def test_table_from_csv_file_and_inline(tmp_path: Path) -> None:
    csv = tmp_path / "torque.csv"
    csv.write_text("# measured driver torque\ntime_s,torque_Nm\n0.5,0.0\n1.0,2.0\n2.0,-1.0\n")
    d = Driver({"profile": "table", "table_file": str(csv)})
    assert d.value(0.0) == (0.0, 0.0)  # held before the first point
    assert d.value(0.75) == (1.0, 4.0)
    assert d.value(1.5) == (0.5, -3.0)
    assert d.value(7.0) == (-1.0, 0.0)  # held after the last point
    inline = Driver({"profile": "table", **PROFILE_PARAMS["table"]})
    assert inline.value(0.25)[0] == pytest.approx(0.5)
    assert inline.value(2.0)[0] == pytest.approx(-0.25)
    assert inline.value(100.0)[0] == pytest.approx(0.5)


@pytest.mark.parametrize(
    "params",
    [{"profile": "zigzag"}, {"profile": "table", "table_file": "/nonexistent/file.csv"},
     {"profile": "table", "table_points": 0}, {"profile": "chirp", "chirp_duration": 0.0},
     {"profile": "chirp", "chirp_sweep": "exponential", "chirp_f0": 0.0}, {"amplitude": 1.0}],
)
def test_bad_parameters_are_rejected(params: dict) -> None:
    with pytest.raises((ValueError, TableError)):
        Driver(params)


def test_table_file_with_bad_rows_is_rejected(tmp_path: Path) -> None:
    csv = tmp_path / "bad.csv"
    csv.write_text("t,tau\n0,0\n1,abc\n")
    with pytest.raises(TableError, match="not a number"):
        Driver({"profile": "table", "table_file": str(csv)})
    csv.write_text("t,tau\n0,0\n0,1\n")
    with pytest.raises(TableError, match="increasing"):
        Driver({"profile": "table", "table_file": str(csv)})


def test_fmu_outputs_the_profiles(tmp_path: Path) -> None:
    from fmpy import simulate_fmu

    from cosim.export.fmu_build import build_unit

    fmu = build_unit(ROOT / "fmus" / "driver", tmp_path)
    from fmpy import read_model_description

    declared = next(v for v in read_model_description(str(fmu)).modelVariables if v.name == "profile")
    item = {i.name: int(i.value) for i in declared.declaredType.items}  # an Enumeration: fmpy sets ints
    for profile in ("slalom", "table"):
        start: dict = {"profile": item[profile]}
        if profile == "table":
            start.update({"table_points": 3, "table_time[2]": 0.5, "table_torque[2]": 1.0,
                          "table_torque[3]": -1.0})
        res = simulate_fmu(str(fmu), stop_time=1.0, step_size=1e-3, output_interval=0.01,
                           start_values=start, output=["tau_sw", "dtau_sw"])
        params = {"profile": profile}
        if profile == "table":
            times = [0.0, 0.5, 2.0] + [float(i) for i in range(3, 16)]
            torques = [0.0, 1.0, -1.0] + [0.0] * 13
            params.update({"table_points": 3, "table_time": times, "table_torque": torques})
        plain = Driver(params)
        want = np.array([plain.value(t) for t in res["time"]])
        np.testing.assert_allclose(res["tau_sw"], want[:, 0], atol=1e-14)
        np.testing.assert_allclose(res["dtau_sw"], want[:, 1], atol=1e-12)
