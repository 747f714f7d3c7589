"""FMU build: staging, modelDescription completion, rebuild decisions, FMU state, many instances."""

from __future__ import annotations

import shutil
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Slave

from cosim import si_units as units
from cosim.export.fmu_build import (
    BuildError,
    build_unit,
    collect_bundle,
    discover_units,
    read_stamp,
)

UNITS = Path(__file__).parent / "units"
GAIN = UNITS / "build_gain"
INTEGRATOR = UNITS / "build_integrator"


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fmus")
    return {"gain": build_unit(GAIN, out), "integrator": build_unit(INTEGRATOR, out)}


def _md_xml(fmu: Path) -> ET.Element:
    with zipfile.ZipFile(fmu) as zf:
        return ET.fromstring(zf.read("modelDescription.xml"))


def _slave(fmu: Path, name: str, unzip: str | None = None) -> tuple[FMU2Slave, dict[str, int], str]:
    md = read_model_description(str(fmu))
    unzip = unzip or extract(str(fmu))
    slave = FMU2Slave(
        guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name
    )
    refs = {v.name: v.valueReference for v in md.modelVariables}
    return slave, refs, unzip


def test_fmu_named_after_unit_with_stamp_and_unique_package(built: dict[str, Path]) -> None:
    fmu = built["gain"]
    assert fmu.name == "build_gain.fmu"
    bundle = collect_bundle(GAIN)
    assert read_stamp(fmu) == {"hash": bundle.content_hash, "unit": "build_gain"}
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        assert zf.read("resources/slavemodule.txt").decode().strip() == bundle.entry_module
        entry = zf.read(f"resources/{bundle.entry_module}.py").decode()
    assert f"from {bundle.package}.build_gain.fmu import build_gain" in entry
    assert names == sorted(names), "members are sorted so rebuilds do not churn"
    assert "binaries/linux64/build_gain.so" in names
    assert f"resources/{bundle.package}/shell.py" in names
    assert f"resources/{bundle.package}/build_gain/model.py" in names
    assert not [n for n in names if "__pycache__" in n or n.endswith(".pyc")]
    # no other unit of fmus/ is bundled with a test unit
    for other in discover_units():
        assert not [n for n in names if n.startswith(f"resources/{bundle.package}/{other}/")]


def test_rebuild_only_when_sources_change_and_output_is_deterministic(tmp_path: Path) -> None:
    unit = tmp_path / "src" / "build_gain"
    shutil.copytree(GAIN, unit)
    out = tmp_path / "out"
    first = build_unit(unit, out)
    data = first.read_bytes()
    mtime = first.stat().st_mtime_ns
    assert build_unit(unit, out) == first
    assert first.stat().st_mtime_ns == mtime, "an up-to-date FMU is not rebuilt"
    assert build_unit(unit, out, force=True).read_bytes() == data, "a forced rebuild is byte-identical"

    old_hash = read_stamp(first)["hash"]
    (unit / "model.py").write_text((unit / "model.py").read_text() + "\n# changed\n")
    build_unit(unit, out)
    assert read_stamp(first)["hash"] != old_hash, "a changed source rebuilds the FMU"
    assert first.read_bytes() != data


def test_guid_follows_content(tmp_path: Path) -> None:
    unit = tmp_path / "src" / "build_integrator"
    shutil.copytree(INTEGRATOR, unit)
    fmu = build_unit(unit, tmp_path / "out")
    guid_before = _md_xml(fmu).get("guid")
    (unit / "fmu.py").write_text((unit / "fmu.py").read_text().replace("integration gain", "gain k"))
    guid_after = _md_xml(build_unit(unit, tmp_path / "out")).get("guid")
    assert guid_before != guid_after
    assert _md_xml(fmu).find("ModelVariables/ScalarVariable[@name='k']").get("description") == "gain k"


def test_unit_definitions_and_units_on_every_real(built: dict[str, Path]) -> None:
    root = _md_xml(built["integrator"])
    defined = {u.get("name"): u.find("BaseUnit").attrib for u in root.find("UnitDefinitions")}
    assert defined["rad/s"] == {"s": "-1", "rad": "1"}
    assert defined["rad"] == {"rad": "1"}
    assert defined["1"] == {}
    for sv in root.iter("ScalarVariable"):
        real = sv.find("Real")
        if real is not None:
            assert real.get("unit") in defined, sv.get("name")
            exps = dict(zip(units.BASE, units.parse(real.get("unit")).exponents, strict=True))
            assert {k: int(v) for k, v in defined[real.get("unit")].items()} == {
                k: e for k, e in exps.items() if e
            }
        assert sv.get("description"), f"{sv.get('name')} has a description"
    assert root.get("generationDateAndTime") is None


def test_model_structure_from_depends_on(built: dict[str, Path]) -> None:
    md = read_model_description(str(built["gain"]))
    by_name = {v.name: v for v in md.modelVariables}
    outputs = {o.variable.name: sorted(d.name for d in o.dependencies) for o in md.outputs}
    assert outputs == {"y[1]": ["u[1]", "u[2]"], "y[2]": ["u[1]", "u[2]"]}
    assert all(o.dependenciesKind == ["dependent", "dependent"] for o in md.outputs)
    initial = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.initialUnknowns}
    assert initial == {n: ["k", "mode", "u[1]", "u[2]"] for n in ("y[1]", "y[2]")}
    assert by_name["mode"].type == "String" and by_name["mode"].start == "plain"
    assert by_name["k"].variability == "fixed" and by_name["k"].causality == "parameter"

    md = read_model_description(str(built["integrator"]))
    assert {o.variable.name: o.dependencies for o in md.outputs} == {"y": [], "n_steps": []}
    assert md.defaultExperiment.stopTime == "2" and md.defaultExperiment.stepSize == "0.001"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


def test_string_parameter_and_feedthrough_in_fmpy(built: dict[str, Path]) -> None:
    import numpy as np

    dtype = [("time", np.float64), ("u[1]", np.float64), ("u[2]", np.float64)]
    signal = np.array([(0.0, 1.0, -2.0), (1.0, 1.0, -2.0)], dtype=dtype)
    res = simulate_fmu(
        str(built["gain"]), start_values={"k": 1.5, "mode": "negate"}, input=signal, stop_time=1.0,
        output_interval=0.25, output=["y[1]", "y[2]"],
    )
    assert len(res) == 5
    assert np.all(res["y[1]"] == -1.5) and np.all(res["y[2]"] == 3.0)


def test_fmu_state_get_set_and_serialize_restore_hidden_state(built: dict[str, Path]) -> None:
    slave, vr, _ = _slave(built["integrator"], "state")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setReal([vr["k"], vr["y0"]], [2.0, 0.5])
    slave.exitInitializationMode()
    slave.setReal([vr["u"]], [1.0])
    t, dt = 0.0, 0.1
    for _ in range(3):
        slave.doStep(t, dt)
        t += dt
    state = slave.getFMUstate()
    blob = slave.serializeFMUstate(state)

    def run_three(u: float) -> list[float]:
        slave.setReal([vr["u"]], [u])
        tt = t
        for _ in range(3):
            slave.doStep(tt, dt)
            tt += dt
        return slave.getReal([vr["y"], vr["n_steps"]])

    first = run_three(1.0)
    assert first == pytest.approx([0.5 + 2.0 * 0.6, 6.0])
    run_three(-7.0)  # wander off
    slave.setFMUstate(state)
    assert slave.getReal([vr["y"], vr["n_steps"]]) == pytest.approx([0.5 + 2.0 * 0.3, 3.0])
    assert run_three(1.0) == first, "set state + same steps gives identical outputs"
    restored = slave.deSerializeFMUstate(blob)
    slave.setFMUstate(restored)
    assert slave.getReal([vr["y"], vr["n_steps"]]) == pytest.approx([0.5 + 2.0 * 0.3, 3.0])
    assert run_three(1.0) == first
    slave.freeFMUstate(state)
    slave.freeFMUstate(restored)
    slave.terminate()
    slave.freeInstance()


def test_many_instances_one_process(built: dict[str, Path]) -> None:
    """pythonfmu 0.7 DECREFs the entry module's dict per fmi2Instantiate: 40 must still work."""
    unzip = extract(str(built["integrator"]))
    for i in range(40):
        slave, vr, _ = _slave(built["integrator"], f"i{i}", unzip)
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr["k"]], [float(i)])
        slave.exitInitializationMode()
        slave.setReal([vr["u"]], [1.0])
        slave.doStep(0.0, 0.5)
        assert slave.getReal([vr["y"]]) == [pytest.approx(0.5 * i)]
        slave.terminate()
        slave.freeInstance()
    for _ in range(3):
        res = simulate_fmu(str(built["integrator"]), stop_time=0.01)
        assert len(res) > 1


def test_two_fmus_share_one_interpreter(built: dict[str, Path]) -> None:
    gain, gvr, _ = _slave(built["gain"], "g")
    integ, ivr, _ = _slave(built["integrator"], "i")
    for s in (gain, integ):
        s.instantiate()
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()
        s.exitInitializationMode()
    gain.setReal([gvr["u[1]"], gvr["u[2]"]], [0.25, -1.0])
    integ.setReal([ivr["u"]], gain.getReal([gvr["y[1]"]]))
    integ.doStep(0.0, 1.0)
    assert integ.getReal([ivr["y"]]) == [pytest.approx(0.5)]
    assert gain.getReal([gvr["y[2]"]]) == [pytest.approx(-2.0)]
    for s in (gain, integ):
        s.terminate()
        s.freeInstance()


def _write_unit(folder: Path, fmu_py: str, model_py: str = "") -> Path:
    folder.mkdir(parents=True)
    (folder / "__init__.py").write_text("")
    (folder / "fmu.py").write_text(fmu_py)
    if model_py:
        (folder / "model.py").write_text(model_py)
    return folder


_GOOD_SHELL = '''
from ..shell import ShellSlave, Var


class {name}(ShellSlave):
    description = "bad unit"
    VARIABLES = (
        Var("u", "input", "m", "in"),
        Var("y", "output", "{unit}", "out", depends_on=({deps})),
    )

    def make_model(self, params):
        raise NotImplementedError
'''


def test_bad_units_are_rejected_with_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(BuildError, match="no fmu.py"):
        build_unit(tmp_path, tmp_path / "out")
    absolute = _write_unit(tmp_path / "abs_import", "from fmus.shell import ShellSlave\n")
    with pytest.raises(BuildError, match="absolute import of 'fmus.shell'"):
        build_unit(absolute, tmp_path / "out")
    cosim_import = _write_unit(tmp_path / "uses_cosim", "import cosim.si_units\n")
    with pytest.raises(BuildError, match="cosim.si_units"):
        build_unit(cosim_import, tmp_path / "out")
    bad_dep = _write_unit(tmp_path / "bad_dep", _GOOD_SHELL.format(name="bad_dep", unit="m", deps='"v",'))
    with pytest.raises(BuildError, match="depends_on names 'v', which is not an input"):
        build_unit(bad_dep, tmp_path / "out")
    furlong = _GOOD_SHELL.format(name="bad_unit", unit="furlong", deps="")
    bad_unit = _write_unit(tmp_path / "bad_unit", furlong)
    with pytest.raises(BuildError, match="furlong"):
        build_unit(bad_unit, tmp_path / "out")
    wrong_class = _write_unit(tmp_path / "wrong_class", _GOOD_SHELL.format(name="other", unit="m", deps=""))
    with pytest.raises(BuildError, match="no class named 'wrong_class'"):
        build_unit(wrong_class, tmp_path / "out")
    assert not (tmp_path / "out" / "bad_dep.fmu").exists()


def test_bundle_follows_relative_imports_transitively(tmp_path: Path) -> None:
    fmus = tmp_path / "fmus"
    fmus.mkdir()
    (fmus / "__init__.py").write_text("")
    (fmus / "shell.py").write_text("X = 1\n")
    for package, body in {
        "shared_a": "from ..shared_c.core import C  # noqa\n",
        "shared_b": "",
        "shared_c": "",
    }.items():
        (fmus / package).mkdir()
        (fmus / package / "__init__.py").write_text(body)
    (fmus / "shared_c" / "core.py").write_text("C = 3\n")
    (fmus / "shared_c" / "table.csv").write_text("a,b\n1,2\n")
    _write_unit(fmus / "unit_x", "from ..shell import X\nfrom .. import shared_a  # noqa\n")
    _write_unit(fmus / "unit_y", "from ..unit_x.fmu import X  # noqa\n")

    files = collect_bundle(fmus / "unit_x", fmus).files
    assert sorted(files) == [
        "__init__.py", "shared_a/__init__.py", "shared_c/__init__.py", "shared_c/core.py",
        "shared_c/table.csv", "shell.py", "unit_x/__init__.py", "unit_x/fmu.py",
    ]
    assert "unit_x/fmu.py" in collect_bundle(fmus / "unit_y", fmus).files, "a unit it imports"

    before = collect_bundle(fmus / "unit_x", fmus).content_hash
    (fmus / "shared_b" / "__init__.py").write_text("B = 2\n")
    assert collect_bundle(fmus / "unit_x", fmus).content_hash == before, "unused code does not rebuild"
    (fmus / "shared_c" / "table.csv").write_text("a,b\n1,3\n")
    assert collect_bundle(fmus / "unit_x", fmus).content_hash != before, "used data rebuilds"


_KINDS_SHELL = '''
from ..shell import ShellSlave, Var


class Kinds:
    def __init__(self, params):
        self.params = params

    def outputs(self, t, inputs):
        return {"count": int(inputs["n"]) + 1, "ok": bool(self.params["flag"]),
                "pose": [inputs["x"], 2.0 * inputs["x"]], "energy": 0.5 * inputs["x"] ** 2}

    def step(self, t, dt, inputs):
        pass


class kinds(ShellSlave):
    description = "every kind of variable the shell offers"
    VARIABLES = (
        Var("flag", "parameter", description="a Boolean parameter", start=True, type="Boolean"),
        Var("gain", "parameter", "N.m/rad", "a tunable parameter", start=1.5, variability="tunable"),
        Var("n", "input", description="an Integer input", start=0, type="Integer"),
        Var("x", "input", "m", "a Real input", start=0.0),
        Var("count", "output", description="an Integer output", type="Integer", depends_on=("n",)),
        Var("ok", "output", description="a Boolean output", type="Boolean"),
        Var("pose", "output", ("m", "deg"), "per-element units", size=2, depends_on=("x",)),
        Var("energy", "local", "J", "a local"),
    )

    def make_model(self, params):
        return Kinds(params)
'''


def test_every_variable_kind_validates(tmp_path: Path) -> None:
    unit = _write_unit(tmp_path / "kinds", _KINDS_SHELL)
    fmu = build_unit(unit, tmp_path / "out")  # build_unit runs fmpy's validation
    md = read_model_description(str(fmu))
    v = {x.name: x for x in md.modelVariables}
    assert (v["flag"].type, v["flag"].start, v["flag"].variability) == ("Boolean", "true", "fixed")
    assert v["gain"].variability == "tunable" and v["gain"].unit == "N.m/rad"
    assert (v["count"].type, v["count"].variability) == ("Integer", "discrete")
    assert (v["pose[1]"].unit, v["pose[2]"].unit) == ("m", "deg")
    assert v["energy"].causality == "local" and v["energy"].unit == "J"
    units = {u.name: u.baseUnit for u in md.unitDefinitions}
    assert units["deg"].rad == 1 and units["deg"].factor == pytest.approx(3.141592653589793 / 180)
    stiffness = units["N.m/rad"]
    assert (stiffness.kg, stiffness.m, stiffness.s, stiffness.rad) == (1, 2, -2, -1)
    deps = {o.variable.name: [d.name for d in o.dependencies] for o in md.outputs}
    assert deps == {"count": ["n"], "ok": [], "pose[1]": ["x"], "pose[2]": ["x"]}
    res = simulate_fmu(str(fmu), start_values={"x": 3.0, "n": 4}, stop_time=0.01, output=["count", "pose[2]"])
    assert res["count"][-1] == 5 and res["pose[2]"][-1] == 6.0


def test_fmu_without_compiler_has_no_shim_and_is_rebuilt_once_one_exists(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cosim.export import libpython_link

    if libpython_link.c_compiler() is None or libpython_link.libpython() is None:
        pytest.skip("needs a C compiler and a shared libpython")
    with monkeypatch.context() as patch:
        patch.setattr(libpython_link, "c_compiler", lambda: None)
        with pytest.warns(RuntimeWarning, match="no C compiler"):
            fmu = build_unit(GAIN, tmp_path)
        names = zipfile.ZipFile(fmu).namelist()
        assert "binaries/linux64/libhc_pyinit.so" not in names
        assert "binaries/linux64/build_gain.so" in names
        stamp = read_stamp(fmu)
    fmu = build_unit(GAIN, tmp_path)
    assert read_stamp(fmu) != stamp, "the link signature is part of the content hash"
    assert "binaries/linux64/libhc_pyinit.so" in zipfile.ZipFile(fmu).namelist()


_STATE_SHELL = '''
from ..shell import ShellSlave, Var


class Model:
    def __init__(self):
        self.scale = lambda x: 2.0 * x  # a closure: deep-copies, but does not pickle
        self.y = 0.0

    def outputs(self, t, inputs):
        return {{"y": self.y}}

    def step(self, t, dt, inputs):
        self.y += self.scale(dt)


class {name}(ShellSlave):
    description = "state probe"
{extra}
    VARIABLES = (Var("y", "output", "1", "out"),)

    def make_model(self, params):
        return Model()
'''


def test_state_capabilities_declared_only_when_they_work(tmp_path: Path) -> None:
    probe = _write_unit(tmp_path / "closure_state", _STATE_SHELL.format(name="closure_state", extra=""))
    with pytest.warns(RuntimeWarning, match="cannot serialize the FMU state"):
        md = read_model_description(str(build_unit(probe, tmp_path / "out")))
    assert md.coSimulation.canGetAndSetFMUstate and not md.coSimulation.canSerializeFMUstate
    opt_out = _write_unit(tmp_path / "no_state", _STATE_SHELL.format(
        name="no_state", extra="    CAN_GET_AND_SET_FMU_STATE = False"))
    md = read_model_description(str(build_unit(opt_out, tmp_path / "out")))
    assert not md.coSimulation.canGetAndSetFMUstate and not md.coSimulation.canSerializeFMUstate


def test_import_scan_sees_every_import_in_ast_walk_order() -> None:
    """The up-to-date check visits statements only; it must find the imports ast.walk finds, in the
    same order (the first bad import is the one an error names), at any nesting."""
    import ast

    from cosim.export.fmu_build import FMUS_DIR, _statements

    nested = (
        "import a\n"
        "def f():\n    from . import b\n    class C:\n        import c\n"
        "try:\n    import d\nexcept ImportError:\n    import e\nelse:\n    import f\nfinally:\n    import g\n"
        "match x:\n    case 1:\n        import h\n"
        "with w:\n    for i in y:\n        import j\n    else:\n        import k\n"
        "while z:\n    import m\n"
        "if q:\n    import n\nelif r:\n    import o\n"
        "async def g():\n    async with u:\n        import p\n"
    )
    sources = [nested] + [p.read_text() for p in sorted(FMUS_DIR.rglob("*.py"))]
    found = 0
    for text in sources:
        tree = ast.parse(text)
        expected = [n for n in ast.walk(tree) if isinstance(n, ast.Import | ast.ImportFrom)]
        assert [n for n in _statements(tree) if isinstance(n, ast.Import | ast.ImportFrom)] == expected
        found += len(expected)
    assert found > 100


def test_one_interpreter_by_any_of_its_names_builds_the_same_fmus() -> None:
    """A venv's console scripts (``cosim``) run ``bin/python3``, ``.venv/bin/python -m cosim`` runs
    ``bin/python``: the same interpreter, so the same link signature (which enters every FMU's content
    hash), or switching between the two would rebuild every FMU each time."""
    import subprocess
    import sys

    code = "from cosim.export.libpython_link import link_signature; print(link_signature())"
    bindir = Path(sys.executable).parent
    names = [n for n in ("python", "python3", f"python{sys.version_info[0]}.{sys.version_info[1]}")
             if (bindir / n).exists()]
    signatures = {subprocess.run([str(bindir / n), "-c", code], capture_output=True, text=True,
                                 check=True).stdout for n in names}
    assert len(names) >= 2 and len(signatures) == 1, (names, signatures)


_BUILD_AND_SAY = """
import sys
from pathlib import Path

import cosim.export.fmu_build as fmu_build

from pythonfmu.builder import FmuBuilder

built = []

original = FmuBuilder.build_FMU
FmuBuilder.build_FMU = staticmethod(lambda *a, **k: (built.append(1), original(*a, **k))[1])
fmu_build.build_unit(Path(sys.argv[1]), Path(sys.argv[2]))
print(len(built))
"""


def test_two_processes_building_one_unit_at_once(tmp_path: Path) -> None:
    """Test workers (pytest-xdist) and parallel runs build into one folder: the builds take turns, so
    the unit is built once and the second process finds it up to date."""
    import subprocess
    import sys

    out = tmp_path / "fmus"
    argv = [sys.executable, "-c", _BUILD_AND_SAY, str(GAIN), str(out)]
    procs = [subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(2)]
    results = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [err for _, err in results]
    assert sorted(int(stdout) for stdout, _ in results) == [0, 1]  # one built it, the other waited
    assert read_model_description(str(out / "build_gain.fmu")).modelName


def test_a_stale_copy_of_the_same_unit_in_sys_modules_does_not_break_its_build(tmp_path: Path) -> None:
    """An earlier run of this unit in the process (the direct loader; fmpy's in-process host) leaves its
    package in sys.modules pointing into an extraction that is deleted since: the build imported that
    one and failed ("No module named ..."), depending on which test ran before it on the worker."""
    import sys
    import types

    from cosim.export.fmu_build import build_unit, collect_bundle

    unit_dir = Path(__file__).parent / "units" / "engine_gain"
    bundle = collect_bundle(unit_dir)
    stale = types.ModuleType(bundle.package)
    stale.__path__ = [str(tmp_path / "deleted_extraction" / bundle.package)]  # type: ignore[attr-defined]
    sys.modules[bundle.package] = stale
    try:
        built = build_unit(unit_dir, tmp_path / "fmus", validate=False)
    finally:
        sys.modules.pop(bundle.package, None)
    assert built.is_file()
