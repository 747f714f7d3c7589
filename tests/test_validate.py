"""cosim validate: data set, case files, bad data, metrics, replay and sweep on Python units."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from validate_units import AligningWheel, MassSpringDamper

from cosim.errors import InputError
from cosim.validation import aligning_torque
from cosim.validation.case import find_case, load_case, parse_set
from cosim.validation.data import check_increasing, load_data
from cosim.validation.metrics import check_limits, compare
from cosim.validation.report import summary
from cosim.validation.runner import validate

# the thesis fit, written out independently of the module under test
THESIS = {"Mz3": 0.3655, "Mz2": 0.027, "Mz1": 62.467, "Mz0": 7e-5}


def thesis_mz(theta_deg: np.ndarray) -> np.ndarray:
    t = theta_deg
    return THESIS["Mz3"] * t**3 - THESIS["Mz2"] * t**2 - THESIS["Mz1"] * t + THESIS["Mz0"]


# -- the bundled data set -------------------------------------------------------------
def test_bundled_data_set_is_the_thesis_fit_over_7_5_degrees():
    data = load_data(aligning_torque.DATA_FILE)
    theta, mz = data.columns["theta_rw"], data.columns["Mz"]
    assert theta[0] == -7.5 and theta[-1] == 7.5 and len(theta) == 61
    assert np.allclose(np.diff(theta), 0.25)
    assert np.allclose(mz, thesis_mz(theta), rtol=0, atol=1e-12)
    # shape of an aligning moment: restoring (negative slope) and about 316 N.m near 7.5 deg
    assert mz[-1] == pytest.approx(-315.83, abs=0.01)
    assert np.all(np.diff(mz) < 0)
    header = "\n".join(data.comments)
    assert "source" in header and "62.467" in header and "0.3655" in header
    assert data.units == {"theta_rw": "deg", "Mz": "N.m"}
    assert "sampling" in header and "0.25 deg" in header


def test_bundled_data_file_is_what_the_generator_writes():
    assert aligning_torque.DATA_FILE.read_text() == aligning_torque.data_set_text()


def test_bundled_case_is_found_by_name():
    case = load_case("carsim_aligning_torque")
    assert case.kind == "characteristic"
    assert case.data.resolve() == aligning_torque.DATA_FILE
    assert case.unit.instance == "sbw_reference" and case.sweep.input == "tau_sw"
    assert find_case("carsim_aligning_torque").name == "carsim_aligning_torque.toml"
    with pytest.raises(InputError, match="no bundled case"):
        find_case("no_such_case")


# -- bad data -----------------------------------------------------------------------------
def _write(tmp_path: Path, text: str, name: str = "data.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_nan_names_file_column_and_line(tmp_path):
    path = _write(tmp_path, "# units: t = s\nt,y\n0,1\n0.1,nan\n")
    with pytest.raises(InputError) as err:
        load_data(path)
    assert str(path) in str(err.value) and "line 4" in str(err.value) and "'y'" in str(err.value)


def test_empty_cell_and_text_are_not_numbers(tmp_path):
    with pytest.raises(InputError, match=r"line 3, column 'y': 'abc' is not a number"):
        load_data(_write(tmp_path, "t,y\n0,1\n1,abc\n"))
    with pytest.raises(InputError, match=r"line 2, column 'y'"):
        load_data(_write(tmp_path, "t,y\n0,\n", "b.csv"))


def test_non_monotonic_time_names_the_line(tmp_path):
    data = load_data(_write(tmp_path, "# a comment\nt,y\n0,1\n0.2,1\n0.1,1\n"))
    with pytest.raises(InputError, match=r"line 5, column 't'.*not increasing") as err:
        check_increasing(data, "t")
    # plain numbers, not numpy reprs such as np.float64(0.2)
    assert "(0.20000000000000001 then 0.10000000000000001)" in str(err.value)
    assert "np." not in str(err.value)


def test_row_length_and_missing_column(tmp_path):
    with pytest.raises(InputError, match="line 3: 1 values, the header has 2"):
        load_data(_write(tmp_path, "t,y\n0,1\n2\n"))
    data = load_data(_write(tmp_path, "t,y\n0,1\n", "ok.csv"))
    with pytest.raises(InputError, match=r"'Mz' is not a column of the data \(columns: t, y\)"):
        data.column("Mz")


def _wheel_case(tmp_path: Path, data_text: str, **changes: str) -> Path:
    parts = {
        "x_unit": 'unit = "deg"',
        "y_unit": 'unit = "N.m"',
        "y_column": 'column = "Mz"',
        "limits": "max_abs = 0.05\nr2 = 0.99999",
        "extra_sweep": "",
    }
    parts.update(changes)
    _write(tmp_path, data_text, "curve.csv")
    text = f"""
name = "wheel"
kind = "characteristic"
data = "curve.csv"
[unit]
fmu = "not_used.fmu"
instance = "wheel"
[sweep]
input = "tau_sw"
input_min = -15.0
input_max = 15.0
points = 21
probe = 0.5
ramp_time = 0.02
settle_time = 0.2
step_size = 1e-3
{parts["extra_sweep"]}
[sweep.x]
column = "theta"
variable = "theta_rw"
{parts["x_unit"]}
[[outputs]]
{parts["y_column"]}
variable = "tau_road"
{parts["y_unit"]}
[outputs.limits]
{parts["limits"]}
"""
    return _write(tmp_path, text, "case.toml")


def _curve_text(step: float = 0.25) -> str:
    theta = np.arange(-7.5, 7.5 + step / 2, step)
    rows = zip(theta, thesis_mz(theta), strict=True)
    return "theta,Mz\n" + "".join(f"{float(a)!r},{float(m)!r}\n" for a, m in rows)


def test_unit_that_does_not_convert_is_an_input_error(tmp_path):
    case = _wheel_case(tmp_path, _curve_text(), y_unit='unit = "N"')  # force, not torque
    with pytest.raises(InputError) as err:
        validate(case, unit=AligningWheel("wheel"))
    text = str(err.value)
    assert "curve.csv" in text and "'Mz'" in text and "does not convert" in text


def test_missing_mapped_column_is_an_input_error(tmp_path):
    case = _wheel_case(tmp_path, _curve_text(), y_column='column = "Fz"')
    with pytest.raises(InputError, match=r"curve.csv: mapped column 'Fz' is not a column"):
        validate(case, unit=AligningWheel("wheel"))


def test_unknown_variable_and_bad_case_keys(tmp_path):
    case = _wheel_case(tmp_path, _curve_text(), extra_sweep="settle = 3")
    with pytest.raises(InputError, match=r"unknown key\(s\) sweep.settle"):
        load_case(case)
    case = _wheel_case(tmp_path, _curve_text(), limits="max_abs = 1\nrms = 2")
    with pytest.raises(InputError, match="unknown limit"):
        load_case(case)
    case = _wheel_case(tmp_path, _curve_text(), limits="")
    # an output without limits would PASS whatever the model does
    with pytest.raises(InputError, match=r"case.toml: outputs\[0\] \(column 'Mz' -> 'tau_road'\) has no "
                       r"\[outputs.limits\]"):
        load_case(case)
    case = _wheel_case(tmp_path, _curve_text())
    with pytest.raises(InputError, match="'Mz9' is not a variable of unit 'wheel'"):
        validate(case, {"Mz9": 1.0}, unit=AligningWheel("wheel"))


@pytest.mark.parametrize(("extra", "message"), [
    ("probe = nan", r"'sweep.probe' must be a finite number, not nan"),
    ("input_start = inf", r"'sweep.input_start' must be a finite number, not inf"),
    ("margin = " + "9" * 400, r"'sweep.margin' = 9{20}\.\.\. is beyond the range of a double"),
    ("step_size = 1e20", r"sweep.step_size = 1e\+20 s is longer than sweep.settle_time = 0.2 s"),
    # 94 settles of 0.22 s at 1e-9 s: it would never end
    ("step_size = 1e-9", r"could take 2.07e\+10 macro steps \(94 settles of ramp_time \+ settle_time = "
                         r"0.22 s at step_size = 1e-09 s\), more than 1e\+08"),
    ("ramp_time = -1", r"sweep.ramp_time must be >= 0"),
    ("points = 1000001", r"2 <= points <= 100000"),
    ('mode = "ramp"\nsample_interval = 1e300', r"step_size <= sample_interval <= max_time, not 0.001 s, "
                                                r"1e\+300 s, 600 s"),
    ('mode = "ramp"\nsample_interval = 0.01\ninput_rate = 1e-3\nmax_time = 1e300',
     r"could take 1e\+303 macro"),
    ('mode = "input_levels"\ninput_levels = [0.0, nan]', r"sweep.input_levels\[1\] must be finite"),
    ('mode = "input_levels"\ninput_levels = {start = 0, stop = "x", count = 3}',
     r"sweep.input_levels.stop must be a number, not 'x'"),
    ('mode = "input_levels"\ninput_levels = {start = 0, stop = 1, count = 1e9}',
     r"sweep.input_levels.count must be an integer from 2 to 100000, not 1000000000.0"),
])
def test_sweep_numbers_that_cannot_work_are_refused_naming_the_key(tmp_path, extra, message):
    """Each of these made a sweep spin for hours, or fail later with a Python error."""
    lines = _wheel_case(tmp_path, _curve_text()).read_text().splitlines()
    for setting in extra.splitlines():  # a key of the template is replaced, another one added
        key = setting.split("=")[0].strip()
        at = [i for i, line in enumerate(lines) if line.split("=")[0].strip() == key]
        if at:
            lines[at[0]] = setting
        else:
            lines.insert(lines.index("[sweep]") + 1, setting)
    case = _write(tmp_path, "\n".join(lines) + "\n", "case.toml")
    with pytest.raises(InputError, match=message) as err:
        load_case(case)
    assert str(err.value).startswith(str(case))


def test_unbounded_inputs_are_still_allowed(tmp_path):
    case = _wheel_case(tmp_path, _curve_text()).read_text()
    case = case.replace("input_min = -15.0\ninput_max = 15.0", "input_min = -inf\ninput_max = inf")
    path = _write(tmp_path, case, "unbounded.toml")
    sweep = load_case(path).sweep
    assert sweep is not None and sweep.input_min == -math.inf and sweep.input_max == math.inf


def test_a_replay_whose_step_is_too_fine_is_refused(tmp_path):
    case = _msd_case(tmp_path).read_text().replace("step_size = 0.005", "step_size = 1e-12")
    path = _write(tmp_path, case, "fine.toml")
    with pytest.raises(InputError, match=r"fine.toml: step_size = 1e-12 s over the data's 5 s is "
                                         r"5e\+12 macro steps, more than 1e\+08"):
        validate(path, unit=MassSpringDamper("msd"))


def test_parse_set_checks_the_instance():
    assert parse_set(["sbw_reference.Mz1=74.9604", "sbw_reference.mz_angle_unit=rad"], "sbw_reference") == {
        "Mz1": 74.9604, "mz_angle_unit": "rad"}
    with pytest.raises(InputError, match="validates instance 'sbw_reference', not 'mrac'"):
        parse_set(["mrac.k_1=2"], "sbw_reference")
    with pytest.raises(InputError, match="expected INSTANCE.VAR=VALUE"):
        parse_set(["Mz1"], "sbw_reference")


# -- metrics ------------------------------------------------------------------------------
def test_metrics_closed_forms():
    data = np.array([0.0, 1.0, 2.0, 3.0])
    model = data + np.array([0.1, -0.1, 0.1, -0.3])
    m = compare("y", "m", model, data, abscissa=np.array([10.0, 11.0, 12.0, 13.0]))
    assert m.rmse == pytest.approx(math.sqrt((0.01 * 3 + 0.09) / 4))
    assert m.nrmse == pytest.approx(m.rmse / 3.0)
    assert m.max_abs == pytest.approx(0.3) and m.worst_at == 13.0
    assert m.r2 == pytest.approx(1 - 0.12 / 5.0)
    check_limits(m, {"max_abs": 0.25, "r2": 0.9})
    assert not m.passed and len(m.failures) == 1 and "max_abs" in m.failures[0]
    check_limits(m, {"max_abs": 0.35, "rmse": 0.2, "r2": 0.95})
    assert m.passed


# -- characteristic sweep on a Python unit -----------------------------------------------
def test_characteristic_passes_for_the_right_relation(tmp_path):
    case = _wheel_case(tmp_path, _curve_text(0.25), extra_sweep='interpolation = "cubic"')
    result = validate(case, unit=AligningWheel("wheel"))
    assert result.passed, summary(result)
    m = result.signals[0]
    assert m.max_abs < 1e-6 and m.points >= 21
    xs = result.traces["tau_road"].abscissa
    assert xs.min() < -7.0 and xs.max() > 7.0  # the sweep covered the data range (in deg)


def test_linear_interpolation_error_of_the_data_is_what_theory_says(tmp_path):
    # linear interpolation of a cubic sampled every h deg errs by at most |f''| h^2 / 8
    case = _wheel_case(tmp_path, _curve_text(1.5), limits="max_abs = 10")
    result = validate(case, unit=AligningWheel("wheel"))
    fpp_max = 6 * THESIS["Mz3"] * 7.5 + 2 * THESIS["Mz2"]
    assert 0.05 < result.signals[0].max_abs <= fpp_max * 1.5**2 / 8 + 1e-9


def test_characteristic_fails_for_scaled_mz1_and_names_the_worst_point(tmp_path):
    case = _wheel_case(tmp_path, _curve_text(), extra_sweep='interpolation = "cubic"')
    result = validate(case, {"Mz1": 1.2 * THESIS["Mz1"]}, unit=AligningWheel("wheel"))
    assert not result.passed
    m = result.signals[0]
    # the error is 0.2*Mz1*theta: largest at the edge of the range
    assert abs(m.worst_at) > 7.0
    assert m.max_abs == pytest.approx(0.2 * THESIS["Mz1"] * abs(m.worst_at), rel=1e-6)
    text = summary(result)
    assert "FAIL" in text and "worst point at theta = " in text and "max_abs" in text


def test_characteristic_fails_for_radians(tmp_path):
    case = _wheel_case(tmp_path, _curve_text())
    result = validate(case, {"mz_angle_unit": "rad"}, unit=AligningWheel("wheel"))
    assert not result.passed and result.signals[0].max_abs > 250.0


def test_input_levels_mode_and_coverage_failure(tmp_path):
    extra = 'mode = "input_levels"\ninput_levels = {start = -1.0, stop = 1.0, count = 5}'
    case = _wheel_case(tmp_path, _curve_text(), extra_sweep=extra)
    result = validate(case, unit=AligningWheel("wheel"))
    # +-1 N.m moves the wheel +-2 deg only: a quarter of the range is not a validation
    assert not result.passed and any("covered only" in f for f in result.failures)


# -- time series on a Python unit -----------------------------------------------------------
def _msd_closed_form(t: np.ndarray, force: float, m: float, c: float, k: float) -> np.ndarray:
    """Step response of m x'' + c x' + k x = F from rest (underdamped)."""
    wn = math.sqrt(k / m)
    zeta = c / (2 * math.sqrt(k * m))
    wd = wn * math.sqrt(1 - zeta**2)
    return force / k * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t)))


def _msd_case(tmp_path: Path, hold: str = "zoh") -> Path:
    t = np.linspace(0.0, 5.0, 251)
    x_mm = 1000.0 * _msd_closed_form(t, 2.0, 1.0, 0.4, 4.0)
    rows = zip(1000 * t, x_mm, strict=True)
    lines = "time_ms,force,x_mm\n" + "".join(f"{float(a)!r},2.0,{float(b)!r}\n" for a, b in rows)
    _write(tmp_path, lines, "msd.csv")
    return _write(tmp_path, f"""
kind = "time_series"
data = "msd.csv"
hold = "{hold}"
step_size = 0.005
[unit]
fmu = "x.fmu"
[time]
column = "time_ms"
unit = "ms"
[[inputs]]
column = "force"
variable = "F"
unit = "N"
[[outputs]]
column = "x_mm"
variable = "x"
unit = "mm"
[outputs.limits]
max_abs = 1e-9
""", "msd.toml")


def test_time_series_replay_matches_a_closed_form_and_fails_when_off(tmp_path):
    case = _msd_case(tmp_path)
    result = validate(case, unit=MassSpringDamper("msd"))
    assert result.passed, summary(result)
    result = validate(case, {"k": 4.4}, unit=MassSpringDamper("msd"))
    assert not result.passed
    assert result.signals[0].max_abs > 1e-3
    assert 0 < result.signals[0].worst_at <= 5000.0  # in the data's time unit (ms)


# -- a unit inside an SSP ---------------------------------------------------------------------------
def test_a_component_of_an_ssp_validates_with_the_system_parameters(tmp_path):
    import ssp_factory

    spring = ssp_factory.inline_binding(ssp_factory.parameter_set("p", {"k": 5.0}))
    ssp = ssp_factory.write_ssp(tmp_path / "msd.ssp", ssp_factory.msd_ssd(spring_bindings=spring),
                                ["engine_mass", "engine_spring"])
    t = np.linspace(0.0, 3.0, 61)
    x, v = np.sin(t), np.cos(t)
    force = -5.0 * x - 0.4 * v  # F = -k x - c v with the SSP's k = 5 (the FMU's own default is 4)
    rows = zip(t, x * 100.0, v, force, strict=True)
    _write(tmp_path, "t,x_cm,v,F\n" + "".join(f"{float(a)!r},{float(b)!r},{float(c)!r},{float(d)!r}\n"
                                               for a, b, c, d in rows), "spring.csv")
    case = _write(tmp_path, f"""
kind = "time_series"
data = "spring.csv"
[unit]
ssp = "{ssp}"
instance = "spring"
[time]
column = "t"
[[inputs]]
column = "x_cm"
variable = "x"
unit = "cm"
[[inputs]]
column = "v"
variable = "v"
[[outputs]]
column = "F"
variable = "F"
[outputs.limits]
max_abs = 1e-12
""", "spring.toml")
    result = validate(case)
    assert result.passed, summary(result)
    assert result.parameters == {"k": 5.0}
    assert not validate(case, {"k": 4.0}).passed
    bad = _write(tmp_path, case.read_text().replace('instance = "spring"', 'instance = "damper"'), "bad.toml")
    with pytest.raises(InputError, match="has no component 'damper'"):
        validate(bad)


def test_ramp_mode_covers_the_range_and_judges_the_relation(tmp_path):
    extra = ('mode = "ramp"\ninput_rate = 5.0\ninput_unit = "N.m"\nsample_interval = 0.01\n'
             'interpolation = "cubic"')
    case = _wheel_case(tmp_path, _curve_text(), extra_sweep=extra)
    result = validate(case, unit=AligningWheel("wheel"))
    assert result.passed, summary(result)
    assert "along the ramp of tau_sw (5 N.m/s)" in summary(result)  # the rate in the input's unit
    xs = result.traces["tau_road"].abscissa
    assert xs.min() < -7.3 and xs.max() > 7.3
    branches = result.signals[0].points
    assert branches > 100
    failed = validate(case, {"Mz1": 1.2 * THESIS["Mz1"]}, unit=AligningWheel("wheel"))
    assert not failed.passed and abs(failed.signals[0].worst_at) > 7.0


def test_cli_bad_data_is_exit_2_with_one_clear_message(tmp_path, capsys):
    from cosim.cli import main

    case = _msd_case(tmp_path)
    data = tmp_path / "msd.csv"
    lines = data.read_text().splitlines()
    lines[10] = lines[10].replace("2.0", "NaN", 1)
    data.write_text("\n".join(lines) + "\n")
    assert main(["validate", str(case), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "msd.csv: line 11, column 'force'" in err and "not finite" in err
