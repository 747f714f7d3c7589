"""FMI 2.0 Enumerations for the fixed-choice parameters of our FMUs (issue 13, item 4).

* every fixed-choice String parameter is an Enumeration, the free strings (file names,
  expressions) stay String; the items are the ones the models accept;
* the model descriptions follow the FMI 2.0 rules (TypeDefinitions, declaredType, unique
  item names and values, start an item, type names unlike variable names) and are clean
  for ``fmpy validate`` and ``fmutool -check`` (fmu-manipulation-toolbox), which does see a
  broken Enumeration;
* the master sets them by item name or value (``--set``, SSV ``ssv:Enumeration`` /
  ``ssv:Integer`` / the old ``ssv:String``, TOML), a wrong item is exit 2 before any step
  naming the allowed values, a misspelled variable gets "did you mean";
* libcosim (which ignores FMI Enumeration variables) sets them by integer through its API on
  the Integer view :func:`cosim.libcosim_run.libcosim_view` hands it;
* runs with the enumerations set by name equal the runs with the old String values on main
  (``tests/data/main_*_enumerations.csv``: computed with the code of main at 499b19d, before
  the Enumerations, by ``cosim run sbw_circle.ssp --set driver.profile=step
  driver.step_time=0.1 sbw_plant.friction=sign sbw_reference.input_hold=zoh --stop-time 0.5
  --output-interval 0.01 --record ...`` and ``cosim run rehab_2link.ssp --set
  patient.profile=ramp patient.frame=inertial rehab_controller.mode=full --stop-time 0.3
  --output-interval 0.01 --record ...``).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.export.fmu_build import build_unit, discover_units
from cosim.export.systems import BUILD_DIR
from cosim.simulation import Results, simulate

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).parent / "data"

#: the fixed-choice parameters of every unit
ENUMERATIONS = {
    "arm_plant": {"arm", "integrator"},
    "driver": {"profile", "chirp_sweep"},
    "mrac": {"anti_windup", "regressor", "predictor"},
    "patient": {"profile", "frame"},
    "rehab_controller": {"arm", "mode"},
    "sbw_plant": {"friction", "tau_road_source", "mz_angle_unit"},
    "sbw_reference": {"mz_angle_unit", "input_hold"},
    "sbw_sensors": {"torque_estimator"},
}
#: the free strings (file names, expressions), which stay String
FREE_STRINGS = {
    "driver": {"table_file"},
    "patient": {"table"},
    "rehab_controller": {"contour", "path_table"},
}


@pytest.fixture(scope="module")
def fmus() -> dict[str, Path]:
    """Every unit's FMU in build/fmus (where the bundled systems' builds put them; only read here)."""
    return {name: build_unit(folder, BUILD_DIR / "fmus") for name, folder in sorted(discover_units().items())}


def _xml(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def _rewrite_xml(fmu: Path, dest: Path, edit) -> Path:
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(dest, "w") as out:
        for info in src.infolist():
            body = src.read(info)
            out.writestr(info, edit(body) if info.filename == "modelDescription.xml" else body)
    return dest


# -- declarations ----------------------------------------------------------------------------------
def test_fixed_choices_are_enumerations_and_free_strings_stay_strings(fmus: dict[str, Path]) -> None:
    from fmpy import read_model_description

    from fmus.arm_plant.model import INTEGRATORS
    from fmus.driver.model import PROFILES as DRIVER_PROFILES
    from fmus.mrac.model import ANTI_WINDUP, PREDICTORS, REGRESSORS
    from fmus.patient.model import FRAMES
    from fmus.patient.model import PROFILES as PATIENT_PROFILES
    from fmus.sbw_plant.model import FRICTION_MODELS, TAU_ROAD_SOURCES
    from fmus.sbw_reference.model import INPUT_HOLDS
    from fmus.sbw_sensors.model import TORQUE_ESTIMATORS

    expected_items = {
        ("driver", "profile"): DRIVER_PROFILES, ("patient", "profile"): PATIENT_PROFILES,
        ("patient", "frame"): FRAMES, ("sbw_plant", "friction"): FRICTION_MODELS,
        ("sbw_plant", "tau_road_source"): TAU_ROAD_SOURCES, ("sbw_reference", "input_hold"): INPUT_HOLDS,
        ("sbw_plant", "mz_angle_unit"): ("deg", "rad"), ("sbw_reference", "mz_angle_unit"): ("deg", "rad"),
        ("arm_plant", "arm"): ("2link", "3link"), ("rehab_controller", "arm"): ("2link", "3link"),
        ("arm_plant", "integrator"): tuple(name for name, _ in INTEGRATORS),
        ("rehab_controller", "mode"): ("constrained", "full"),
        ("driver", "chirp_sweep"): ("linear", "exponential"),
        ("mrac", "anti_windup"): ANTI_WINDUP, ("mrac", "regressor"): REGRESSORS,
        ("mrac", "predictor"): PREDICTORS,
        ("sbw_sensors", "torque_estimator"): TORQUE_ESTIMATORS,
    }
    for unit, path in fmus.items():
        md = read_model_description(str(path))
        params = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
        assert {n for n, v in params.items() if v.type == "Enumeration"} == ENUMERATIONS[unit], unit
        assert {n for n, v in params.items() if v.type == "String"} == FREE_STRINGS.get(unit, set()), unit
        for name in ENUMERATIONS[unit]:
            items = tuple(i.name for i in params[name].declaredType.items)
            assert items == tuple(expected_items[(unit, name)]), (unit, name)


def test_model_descriptions_follow_the_fmi2_enumeration_rules(fmus: dict[str, Path]) -> None:
    for unit, path in fmus.items():
        root = _xml(path)
        types = {st.get("name"): st for st in root.iter("SimpleType")}
        variables = {sv.get("name"): sv for sv in root.iter("ScalarVariable")}
        assert not set(types) & set(variables), f"{unit}: a type name is also a variable name"
        used = set()
        for name, sv in variables.items():
            node = sv.find("Enumeration")
            if node is None:
                continue
            declared = node.get("declaredType")
            assert declared in types, (unit, name)
            used.add(declared)
            items = types[declared].find("Enumeration").findall("Item")
            names = [i.get("name") for i in items]
            values = [int(i.get("value")) for i in items]
            assert len(set(names)) == len(names) and len(set(values)) == len(values), (unit, declared)
            assert values == list(range(1, len(values) + 1)), (unit, declared)
            assert int(node.get("start")) in values, (unit, name)
            assert sv.get("causality") == "parameter" and sv.get("initial") == "exact"
        assert used == set(types), f"{unit}: unused type definitions {set(types) - used}"
        assert bool(used) == bool(ENUMERATIONS[unit]), unit


def test_fmpy_validate_and_fmutool_check_are_clean(fmus: dict[str, Path], tmp_path: Path) -> None:
    """Every unit's FMU, Enumerations and all, is clean for ``fmpy validate``
    (test_fmpy_validate.py::test_fmpy_validate_reports_no_problem) and ``fmutool -check``
    (test_fmutool.py::test_fmutool_check_passes, which also wants no WARNING): the same FMUs, checked
    there.  Here: the checker does look at the Enumerations."""
    fmutool = shutil.which("fmutool") or str(Path(sys.executable).with_name("fmutool"))
    if not Path(fmutool).exists():
        pytest.skip("fmutool (fmu-manipulation-toolbox) not installed")
    # a variable without its declaredType is an error
    broken = _rewrite_xml(fmus["driver"], tmp_path / "broken.fmu",
                          lambda b: b.replace(b'declaredType="Profile" ', b""))
    proc = subprocess.run([fmutool, "-input", str(broken), "-check"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode != 0 and "declaredType" in proc.stdout + proc.stderr


def test_shell_rejects_bad_declarations() -> None:
    from fmus.shell import Var, enumeration_parameter

    with pytest.raises(ValueError, match="distinct"):
        enumeration_parameter("x", ("a", "a"), "dup")
    with pytest.raises(ValueError, match="not one of"):
        enumeration_parameter("x", ("a", "b"), "start not an item", "c")
    with pytest.raises(ValueError, match="items need"):
        Var("x", "parameter", type="String", items=("a",), start="a")
    var = enumeration_parameter("mz_angle_unit", ("deg", "rad"), "unit")
    assert var.type_name() == "MzAngleUnit" and var.item_value("rad") == 2 and var.item_name(1) == "deg"


# -- the master ------------------------------------------------------------------------------------
def _driver_system(fmu: Path):
    from cosim.engine.system import Component, Experiment, System

    system = System("one_driver", experiment=Experiment(0.0, 1.0, 1e-3))
    system.components["driver"] = Component("driver", source=fmu)
    return system


def test_set_by_name_equals_set_by_value_and_the_plain_model(fmus: dict[str, Path]) -> None:
    from fmus.driver.model import Driver

    runs = {}
    for key, value in (("name", "step"), ("value", 3), ("text value", "3"), ("case", "Step")):
        runs[key] = simulate(_driver_system(fmus["driver"]), stop_time=1.0,
                             set_values={"driver.profile": value, "driver.step_time": 0.25})
    plain = Driver({"profile": "step", "step_time": 0.25})
    want = np.array([plain.value(t)[0] for t in runs["name"].time])
    for key, res in runs.items():
        np.testing.assert_array_equal(res["driver.tau_sw"], want, err_msg=key)
    assert want[0] == 0.0 and want[-1] > 0.0  # the step happened: not the default circle profile


@pytest.mark.parametrize("value", ["stepp", "7", "0"])
def test_a_wrong_item_is_exit_2_before_any_step(value: str, tmp_path: Path, capsys: pytest.CaptureFixture,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """``cosim run`` (its ``main``, in this process) with a value that is no item."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "r.csv"
    code = main(["run", "sbw_circle.ssp", "--set", f"driver.profile={value}", "-o", str(out)])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    message = captured.err.strip()
    assert len(message.splitlines()) == 1 and "Traceback" not in message
    for item in ("'slalom' (1)", "'circle' (2)", "'step' (3)", "'ramp' (4)", "'chirp' (5)", "'table' (6)"):
        assert item in message
    assert "driver.profile" in message
    assert not out.exists() and "steps:" not in captured.out  # nothing ran


@pytest.mark.parametrize(("args", "suggestion"), [
    (["--set", "mrac.k1=2"], "did you mean `k_1`?"),
    (["--set", "mrca.k_1=2"], "did you mean `mrac`?"),
    (["--record", "mrac.k1"], "did you mean `mrac.k_1`"),
])
def test_a_misspelled_name_gets_a_suggestion(args: list[str], suggestion: str, tmp_path: Path,
                                             capsys: pytest.CaptureFixture,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    code = main(["run", "sbw_circle.ssp", *args, "-o", str(tmp_path / "r.csv"), "--stop-time", "0.01"])
    err = capsys.readouterr().err
    assert code == 2 and suggestion in err, err


def test_plot_suggests_a_column(tmp_path: Path) -> None:
    from cosim.commands.plot import panels
    from cosim.errors import InputError

    csv = tmp_path / "r.csv"
    csv.write_text("time,mrac.k_1,mrac.e_1\n0,1,2\n")
    with pytest.raises(InputError, match="did you mean `mrac.e_1`"):
        panels(Results.from_csv(csv), ["mrac.e1"])


def _ssp_with_driver_value(source: Path, dest: Path, element: str) -> Path:
    """``source`` with the default set's driver.profile written as ``element``."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(dest, "w") as out:
        for info in src.infolist():
            body = src.read(info)
            if info.filename == "resources/parameters/default/driver.ssv":
                assert b'<ssv:Integer value="2"/>' in body  # the writer writes the FMI value
                body = body.replace(b'<ssv:Integer value="2"/>', element.encode())
            out.writestr(info, body)
    return dest


@pytest.mark.parametrize(("element", "expected"), [
    ('<ssv:Enumeration value="step"/>', 3),   # SSP 1.0: the item name
    ('<ssv:String value="ramp"/>', 4),        # SSV files written when profile was a String
    ('<ssv:Integer value="5"/>', 5),          # the FMI value (what libcosim reads)
])
def test_ssv_values_of_an_enumeration(element: str, expected: int, tmp_path: Path) -> None:
    from cosim.export.systems import resolve_system
    from cosim.ssp import load_ssp

    ssp = _ssp_with_driver_value(Path(resolve_system("sbw_circle.ssp")), tmp_path / "s.ssp", element)
    with load_ssp(ssp) as system:
        assert system.parameter_values()[("driver", "profile")] == expected


def test_a_wrong_item_in_an_ssv_file_names_the_file(tmp_path: Path) -> None:
    from cosim.errors import InputError
    from cosim.export.systems import resolve_system
    from cosim.ssp import load_ssp

    ssp = _ssp_with_driver_value(Path(resolve_system("sbw_circle.ssp")), tmp_path / "s.ssp",
                                 '<ssv:String value="zigzag"/>')
    with pytest.raises(InputError, match=r"driver\.ssv.*'zigzag'.*'slalom' \(1\)"):
        load_ssp(ssp)


def test_toml_item_names_are_written_as_ssv_integers(tmp_path: Path) -> None:
    from cosim.errors import InputError
    from cosim.export.systems import build_system

    source = (ROOT / "systems" / "sbw_circle.toml").read_text()
    assert 'input_hold = "interpolate"' in source
    toml = tmp_path / "mine.toml"
    toml.write_text(source)
    ssp, _ = build_system(toml, tmp_path / "build")
    with zipfile.ZipFile(ssp) as zf:
        ssv = zf.read("resources/parameters/default/sbw_reference.ssv").decode()
    assert '<ssv:Parameter name="input_hold">' in ssv and '<ssv:Integer value="2"/>' in ssv
    toml.write_text(source.replace('input_hold = "interpolate"', 'input_hold = "cubic"'))
    with pytest.raises(InputError, match="'cubic'.*'extrapolate' \\(1\\), 'interpolate' \\(2\\)"):
        build_system(toml, tmp_path / "build")  # its FMUs up to date there: the SSP is refused


# -- against main's String parameters ---------------------------------------------------------------
#: the MRAC law, the unlimited motors and the reference model's ROS2-only integration of main
#: (where the reference CSVs were made)
MAIN_SBW_LAW = {"mrac.regressor": "measured", "mrac.anti_windup": "none", "mrac.noise_factor": 0.0,
                "mrac.zone_filter_hz": 0.0, "mrac.T_1_limit": 1e12,
                "mrac.T_2_limit": 1e12, "mrac.T_1_rate": 1e12, "mrac.T_2_rate": 1e12,
                "mrac.dead_zone_1": 0.084, "sbw_plant.T_1_max": "inf",
                "sbw_plant.T_2_max": "inf", "sbw_reference.exact_linear_steps": "false"}


@pytest.mark.parametrize(("system", "sets", "stop", "data"), [
    ("sbw_circle.ssp", {"driver.profile": "step", "driver.step_time": "0.1", "sbw_plant.friction": "sign",
                        "sbw_reference.input_hold": "zoh"}, 0.5, "main_sbw_circle_enumerations.csv"),
    ("rehab_2link.ssp", {"patient.profile": "ramp", "patient.frame": "inertial",
                         "rehab_controller.mode": "full"}, 0.3, "main_rehab_2link_enumerations.csv"),
])
def test_runs_set_by_item_name_equal_main_with_string_values(system: str, sets: dict, stop: float, data: str,
                                                             tmp_path: Path) -> None:
    reference = Results.from_csv(DATA / data)
    # main's controller and motors: the rig-grade MRAC and motor limits (issue 10) came later
    pinned = MAIN_SBW_LAW if system.startswith("sbw") else {}
    mine = simulate(system, stop_time=stop, output_interval=0.01, set_values={**pinned, **sets},
                    record=reference.names)
    default = simulate(system, stop_time=stop, output_interval=0.01, set_values=pinned,
                       record=reference.names)
    np.testing.assert_array_equal(mine.time, reference.time)
    changed = False
    for name in reference.names:
        np.testing.assert_allclose(mine[name], reference[name], rtol=1e-12, atol=1e-15, err_msg=name)
        changed |= not np.allclose(default[name], reference[name])
    assert changed, "the enumeration values did not change the run"


# -- libcosim ----------------------------------------------------------------------------------------
_LIBCOSIM_CHILD = r"""
import json, sys
from libcosimpy.CosimEnums import CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
log_output_level(CosimLogLevel.ERROR)
ssp, value, stop = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
ex = CosimExecution.from_ssp_file(ssp)
index = {i.name.decode(): i.index for i in ex.slave_infos()}
variables = {v.name.decode(): v for v in ex.slave_variables(index["driver"])}
out = {"seen": "profile" in variables}
if out["seen"]:
    out["type"] = variables["profile"].type
    out["set"] = bool(ex.integer_initial_value(index["driver"], variables["profile"].reference, value))
observer = CosimObserver.create_time_series()
ex.add_observer(observer)
observer.start_time_series(index["driver"], variables["tau_sw"].reference, CosimVariableType.REAL)
ex.simulate_until(int(round(stop * 1e9)))
t, _, x = observer.time_series_real_samples(index["driver"], variables["tau_sw"].reference, 0, 100000)
out["time"] = [ti * 1e-9 for ti in t]
out["tau_sw"] = list(x)
print(json.dumps(out))
"""


def _libcosim(ssp: Path, value: int, stop: float, tmp: Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", _LIBCOSIM_CHILD, str(ssp), str(value), repr(stop)],
                          capture_output=True, text=True, timeout=300, cwd=tmp)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_libcosim_sets_an_enumeration_by_integer_through_its_api(tmp_path: Path) -> None:
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimEnums import CosimVariableType

    from cosim.export.systems import resolve_system
    from cosim.libcosim_run import libcosim_view

    ssp = Path(resolve_system("sbw_circle.ssp"))
    # libcosim 0.x ignores FMI Enumeration variables (libcosim issue #246) ...
    assert _libcosim(ssp, 3, 0.05, tmp_path)["seen"] is False
    # ... and sets them by integer in the Integer view of the same value references
    view = libcosim_view(ssp, tmp_path)
    assert view != ssp
    got = _libcosim(view, 3, 0.5, tmp_path)
    assert got["seen"] and got["set"] and got["type"] == CosimVariableType.INTEGER.value
    ours = simulate(ssp, algorithm="jacobi", stop_time=0.5, set_values={"driver.profile": "step"},
                    record=["driver.tau_sw"])
    index = np.searchsorted(ours.time, np.asarray(got["time"]) - 1e-12)
    np.testing.assert_allclose(ours.time[index], got["time"], atol=1e-9)
    np.testing.assert_array_equal(ours["driver.tau_sw"][index], got["tau_sw"])
    circle = simulate(ssp, algorithm="jacobi", stop_time=0.5, record=["driver.tau_sw"])
    assert not np.allclose(circle["driver.tau_sw"][index], got["tau_sw"])  # the value did take effect


# -- the rig and inspect -----------------------------------------------------------------------------
def test_rig_units_pass_item_names_to_the_emulator() -> None:
    pytest.importorskip("can")
    from hil.rig import load_config
    from hil.unit import RigSession

    session = RigSession(load_config("emulated"), verbose=False)
    try:
        units = session.units()
        plant, driver = units["sbw_plant"], units["driver"]
        assert plant.variables["friction"].type == "Enumeration"
        plant.set({"friction": plant.variables["friction"].cast("sign")})
        driver.set({"profile": driver.variables["profile"].cast(4)})
        session._collect_unit_parameters()
        assert session.plant_parameters["friction"] == "sign"
        assert session.driver_parameters["profile"] == "ramp"
    finally:
        session.close()


def test_inspect_lists_the_items_and_all_shows_more(fmus: dict[str, Path],
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["inspect", str(fmus["driver"])]) == 0
    plain = capsys.readouterr().out
    assert "profile: slalom = 1, circle = 2, step = 3, ramp = 4, chirp = 5, table = 6" in plain
    assert "chirp_sweep: linear = 1, exponential = 2" in plain
    assert "circle (2)" in plain  # the start value by name
    assert main(["inspect", str(fmus["driver"]), "--all"]) == 0
    full = capsys.readouterr().out
    assert "canGetAndSetFMUstate=true" in full and "unit definitions" in full and "initial unknowns" in full
    assert set(plain.splitlines()) < set(full.splitlines())
    assert main(["inspect", "sbw_circle.ssp"]) == 0
    system = capsys.readouterr().out
    assert "sbw_reference.input_hold = interpolate (2)" in system
    assert main(["inspect", "sbw_circle.ssp", "--all"]) == 0
    system_all = capsys.readouterr().out
    assert len(system_all.splitlines()) > len(system.splitlines())
    assert "parameter set 'stiction' (" in system_all and "sbw_plant.friction = sign (2) *" in system_all


# -- a non-Python host: fmi2SetInteger from C ---------------------------------------------------------
@pytest.fixture(scope="module")
def c_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    import fmpy

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("no C compiler for the FMI host")
    out = tmp_path_factory.mktemp("c_host") / "fmi2_host"
    source = Path(__file__).parent / "c_host" / "fmi2_host.c"
    subprocess.run([compiler, "-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Werror", "-O1",
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(out), str(source), "-ldl"],
                   check=True)
    return out


def _host_run(host: Path, fmu: Path, tmp: Path, sets: list[str], gets: list[str],
              steps: int = 400) -> subprocess.CompletedProcess[str]:
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unzip = tmp / "driver_host"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzip)
    binary = unzip / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    set_arg = ",".join(s.format(**vr) for s in sets)
    argv = [str(host), str(binary), (unzip / "resources").as_uri(), md.guid, "0.001", str(steps), set_arg,
            ",".join(str(vr[n]) for n in gets)]
    return subprocess.run(argv, capture_output=True, text=True, timeout=120,
                          env={"PATH": "/usr/bin:/bin", "LANG": "C.UTF-8"})


def test_c_host_sets_an_enumeration_with_fmi2SetInteger(c_host: Path, fmus: dict[str, Path],
                                                        tmp_path: Path) -> None:
    from fmus.driver.model import Driver

    proc = _host_run(c_host, fmus["driver"], tmp_path, ["i{profile}=4", "{ramp_start}=0.1"], ["tau_sw"])
    assert proc.returncode == 0, proc.stderr
    rows = np.array([[float(x) for x in line.split()] for line in proc.stdout.splitlines()])
    plain = Driver({"profile": "ramp", "ramp_start": 0.1})
    np.testing.assert_allclose(rows[:, 1], [plain.value(t)[0] for t in rows[:, 0]], rtol=0, atol=1e-15)
    assert rows[-1, 1] > 0.0


def test_a_value_that_is_no_item_is_logged_and_stops_initialization(c_host: Path, fmus: dict[str, Path],
                                                                    tmp_path: Path) -> None:
    # fmi2SetInteger cannot return fmi2Error from a pythonfmu FMU (an exception is fmi2Fatal), so the
    # value is logged as an error when set and the unit does not initialize with it
    proc = _host_run(c_host, fmus["driver"], tmp_path, ["i{profile}=9"], ["tau_sw"], steps=2)
    assert proc.returncode == 1
    assert "profile = 9 is not one of 1 'slalom'" in proc.stderr
    assert "fmi2ExitInitializationMode" in proc.stderr or "exit_init" in proc.stderr


@pytest.mark.parametrize("form", ["archive", "folder"])
def test_libcosim_view_declares_the_same_value_references_as_integers(form: str, tmp_path: Path) -> None:
    from cosim.export.systems import resolve_system
    from cosim.libcosim_run import libcosim_view

    ssp = Path(resolve_system("sbw_circle.ssp"))
    if form == "folder":
        folder = tmp_path / "unpacked"
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(folder)
        ssp = folder
    view = libcosim_view(ssp, tmp_path / "view")
    assert view != ssp

    def driver_xml(source: Path) -> ET.Element:
        if source.is_dir():
            return _xml(source / "resources" / "driver.fmu")
        with zipfile.ZipFile(source) as zf:
            (tmp_path / "d.fmu").write_bytes(zf.read("resources/driver.fmu"))
        return _xml(tmp_path / "d.fmu")

    before, after = driver_xml(ssp), driver_xml(view)
    old = {sv.get("name"): sv for sv in before.iter("ScalarVariable")}
    new = {sv.get("name"): sv for sv in after.iter("ScalarVariable")}
    assert [(n, sv.get("valueReference")) for n, sv in old.items()] == \
        [(n, sv.get("valueReference")) for n, sv in new.items()]
    profile = new["profile"].find("Integer")
    assert profile is not None
    assert (profile.get("start"), profile.get("min"), profile.get("max")) == ("2", "1", "6")
    assert "3 = step" in new["profile"].get("description")
    assert after.find("TypeDefinitions") is None and not list(after.iter("Enumeration"))
