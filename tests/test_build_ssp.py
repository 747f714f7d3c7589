"""SSP writer and system sources: schema, structure, parameter sets, staleness, libcosim, bad input."""

from __future__ import annotations

import io
import shutil
import zipfile
from pathlib import Path

import fmpy
import pytest
from lxml import etree

from cosim.errors import InputError
from cosim.export.fmu_build import read_stamp
from cosim.export.systems import build_system, is_ssp_fresh, list_systems, load_system, resolve_system
from cosim.ssp import load_ssp
from cosim.ssp.writer import NS, SSD_NAME, schema_problems

HERE = Path(__file__).parent
CHAIN = HERE / "systems" / "build_chain.toml"
SSV_SCHEMA = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureParameterValues.xsd"


@pytest.fixture(scope="module")
def chain_ssp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ssp, rebuilt = build_system(CHAIN, tmp_path_factory.mktemp("build"))
    assert rebuilt
    return ssp


def _members(ssp: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(ssp) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def _ssd(ssp: Path) -> etree._Element:
    return etree.fromstring(_members(ssp)[SSD_NAME])


def _ssv_values(data: bytes) -> tuple[str, dict[str, tuple[str, str]]]:
    root = etree.fromstring(data)
    values = {}
    for p in root.iter(f"{{{NS['ssv']}}}Parameter"):
        typed = p[0]
        values[p.get("name")] = (etree.QName(typed).localname, typed.get("value"))
    return root.get("name"), values


def test_ssd_and_ssv_validate_against_the_ssp_schemas(chain_ssp: Path) -> None:
    members = _members(chain_ssp)
    assert schema_problems(members[SSD_NAME]) == []
    ssv_schema = etree.XMLSchema(etree.parse(str(SSV_SCHEMA)))
    for ssd in (n for n in members if n.endswith(".ssd")):
        assert schema_problems(members[ssd]) == [], ssd
    ssv_files = [n for n in members if n.endswith(".ssv")]
    assert len(ssv_files) == 8
    for name in ssv_files:
        assert ssv_schema.validate(etree.fromstring(members[name])), (name, ssv_schema.error_log)


def test_schema_check_catches_a_broken_ssd() -> None:
    broken = (b'<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"'
              b' version="1.0" name="x"><ssd:Bogus/></ssd:SystemStructureDescription>')
    assert schema_problems(broken)


def test_archive_layout_and_osp_annotations(chain_ssp: Path) -> None:
    members = _members(chain_ssp)
    with zipfile.ZipFile(chain_ssp) as zf:
        assert zf.namelist() == sorted(zf.namelist())
    # one FMU per unit, or per instance where two instances of a unit start differently (gain's inputs
    # start at ramp's output, gain2's at gain's: the system's FMUs carry their start values)
    assert {"resources/build_gain.gain.fmu", "resources/build_gain.gain2.fmu",
            "resources/build_integrator.ramp.fmu", "resources/build_integrator.acc.fmu"} <= set(members)
    root = _ssd(chain_ssp)
    q = {k: f"{{{v}}}" for k, v in NS.items()}
    assert root.nsmap == NS, "the exact prefixes libcosim's parser reads literally"
    system = root.find(f"{q['ssd']}System")
    assert system.get("name") == "build_chain"
    comps = {c.get("name"): c for c in system.iter(f"{q['ssd']}Component")}
    assert list(comps) == ["ramp", "gain", "gain2", "acc"]
    assert comps["gain2"].get("source") == "resources/build_gain.gain2.fmu"
    assert comps["gain"].get("type") == "application/x-fmu-sharedlibrary"
    connectors = {c.get("name"): (c.get("kind"), c[0]) for c in comps["gain"].iter(f"{q['ssd']}Connector")}
    assert connectors["u[2]"][0] == "input" and connectors["u[2]"][1].get("unit") == "rad"
    assert connectors["y[1]"][0] == "output"
    assert connectors["mode"][0] == "parameter" and connectors["mode"][1].tag == f"{q['ssc']}String"
    hint = comps["acc"].find(f"{q['ssd']}Annotations/{q['ssc']}Annotation/{q['osp']}StepSizeHint")
    assert float(hint.get("value")) == pytest.approx(0.02)
    assert comps["ramp"].find(f"{q['ssd']}Annotations") is None

    exp = root.find(f"{q['ssd']}DefaultExperiment")
    assert (float(exp.get("startTime")), float(exp.get("stopTime"))) == (0.0, 1.0)
    annotation = f"{q['ssd']}Annotations/{q['ssc']}Annotation"
    algo = exp.find(f"{annotation}/{q['osp']}Algorithm/{q['osp']}FixedStepAlgorithm")
    assert algo.getparent().getparent().get("type") == "com.opensimulationplatform"
    assert float(algo.get("baseStepSize")) == 0.01

    units = {u.get("name"): dict(u[0].attrib) for u in root.find(f"{q['ssd']}Units")}
    assert units == {"1": {}, "rad": {"rad": "1"}, "rad/s": {"rad": "1", "s": "-1"}}

    conns = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"), c)
             for c in system.iter(f"{q['ssd']}Connection")]
    ends = [(a, b, c, d) for a, b, c, d, _ in conns]
    assert ends == [("ramp", "y", "gain", "u[1]"), ("ramp", "y", "gain", "u[2]"),
                    ("gain", "y[1]", "gain2", "u[1]"), ("gain", "y[2]", "gain2", "u[2]"),
                    ("gain", "y[1]", "acc", "u")]
    lt = conns[0][4].find(f"{q['ssc']}LinearTransformation")
    assert (float(lt.get("factor")), float(lt.get("offset"))) == (0.5, 1.0)
    assert conns[1][4].find(f"{q['ssc']}LinearTransformation") is None
    assert conns[4][4].get("suppressUnitConversion") == "true"


def _bindings(ssd: bytes) -> dict[str, list[str]]:
    root = etree.fromstring(ssd)
    return {c.get("name"): [b.get("source") for b in c.iter(f"{{{NS['ssd']}}}ParameterBinding")]
            for c in root.iter(f"{{{NS['ssd']}}}Component")}


def test_one_binding_per_component_and_a_variant_ssd_per_named_set(chain_ssp: Path) -> None:
    members = _members(chain_ssp)
    # the default SSD binds only the default set: one .ssv per component, whatever the reading
    assert _bindings(members[SSD_NAME]) == {
        c: [f"resources/parameters/default/{c}.ssv"] for c in ("ramp", "gain", "gain2", "acc")}
    # the named set is an SSP 1.0 variant at the root: the same system binding only its own .ssv files
    assert sorted(n for n in members if n.endswith(".ssd")) == [SSD_NAME, "fast.ssd"]
    variant = etree.fromstring(members["fast.ssd"])
    assert variant.get("name") == "build_chain.fast"  # root SSD names differ (SSP 1.0, section 3)
    assert _bindings(members["fast.ssd"]) == {
        c: [f"resources/parameters/fast/{c}.ssv"] for c in ("ramp", "gain", "gain2", "acc")}
    default_root = etree.fromstring(members[SSD_NAME])
    for tag in ("Connections", "Units", "DefaultExperiment"):  # only the bindings differ
        a, b = (etree.tostring(r.find(f".//{{{NS['ssd']}}}{tag}")) for r in (default_root, variant))
        assert a == b, tag
    assert schema_problems(members["fast.ssd"]) == []
    assert _ssv_values(members["resources/parameters/default/gain.ssv"]) == (
        "default", {"k": ("Real", "3.0"), "mode": ("String", "negate")})
    assert _ssv_values(members["resources/parameters/fast/gain.ssv"]) == (
        "fast", {"k": ("Real", "3.0"), "mode": ("String", "plain")})
    assert _ssv_values(members["resources/parameters/fast/ramp.ssv"])[1] == {
        "k": ("Real", "4.0"), "u": ("Real", "1.0")}
    # acc has no default parameters: the default set carries the FMU's start value of y0
    default_acc = members["resources/parameters/default/acc.ssv"]
    assert _ssv_values(default_acc) == ("default", {"y0": ("Real", "0.0")})
    assert _ssv_values(members["resources/parameters/fast/acc.ssv"]) == ("fast", {"y0": ("Real", "1.0")})
    # gain2 is not in 'fast': its 'fast' set repeats its defaults (a tool applying the set by name,
    # e.g. Ecos's --parameterSet fast, gets the whole system)
    assert _ssv_values(members["resources/parameters/fast/gain2.ssv"]) == ("fast", {"k": ("Real", "0.5")})


def test_the_variant_reads_the_same_in_libcosim_and_in_both_readings(chain_ssp: Path, tmp_path: Path) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    from cosim.ssp import load_ssp

    for reading in ("ssp", "libcosim"):
        with load_ssp(chain_ssp, reading) as system:
            assert system.parameter_set_names == ["default", "fast"]
            assert system.parameter_values("fast")[("ramp", "k")] == 4.0
            assert system.parameter_values("default") == system.parameter_values()
    # libcosim knows no variants, but it takes the variant's SSD as its system
    with zipfile.ZipFile(chain_ssp) as zf:
        zf.extractall(tmp_path)
    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(tmp_path / "fast.ssd"))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    ref = {v.name.decode(): v.reference for v in execution.slave_variables(index["ramp"])}["y"]
    assert execution.simulate_until(int(0.5e9))
    assert observer.last_real_values(index["ramp"], [ref])[0] == pytest.approx(4.0 * 0.5, abs=1e-12)


def test_libcosim_runs_the_ssp_with_the_default_set(chain_ssp: Path) -> None:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_ssp_file(str(chain_ssp))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    index = {s.name.decode(): s.index for s in execution.slave_infos()}
    refs = {n: {v.name.decode(): v.reference for v in execution.slave_variables(i)} for n, i in index.items()}

    def value(instance: str, var: str) -> float:
        return observer.last_real_values(index[instance], [refs[instance][var]])[0]

    assert execution.simulate_until(int(0.5e9))
    # ramp: k = 2, u = 1 from the default set -> y = 2 t (exact integrator)
    assert value("ramp", "y") == pytest.approx(1.0, abs=1e-12)
    # gain (mode 'negate' from the String parameter, k = 3) sees ramp.y one step late (Jacobi):
    assert value("gain", "y[1]") == pytest.approx(-3.0 * (0.5 * 2.0 * 0.49 + 1.0), abs=1e-12)
    assert value("gain", "y[2]") == pytest.approx(-3.0 * 2.0 * 0.49, abs=1e-12)
    assert value("gain2", "y[2]") == pytest.approx(0.5 * -3.0 * 2.0 * 0.48, abs=1e-12)
    # acc steps every second macro step (StepSizeHint = 2 * base step)
    assert value("acc", "n_steps") == 25.0


def test_engine_reader_applies_the_named_set(chain_ssp: Path) -> None:
    simulation = pytest.importorskip("cosim.simulation")
    res = simulation.simulate(chain_ssp, algorithm="jacobi", parameter_set="fast", stop_time=0.5)
    assert res["ramp.y"][-1] == pytest.approx(4.0 * 0.5, abs=1e-12)
    assert res["acc.y"][0] == pytest.approx(1.0)
    assert res["gain.y[2]"][-1] > 0, "mode 'plain' from the named set"
    res = simulation.simulate(chain_ssp, algorithm="jacobi", stop_time=0.5)
    assert res["ramp.y"][-1] == pytest.approx(1.0, abs=1e-12)
    assert res["gain.y[2]"][-1] < 0


def _copy_tree(tmp_path: Path) -> Path:
    """The chain's source and its units in ``tmp_path``; ``tmp_path/build/fmus`` holds the units' FMUs
    as built/ has them (the copies hash alike: up to date there, the build of a system skips them)."""
    from shared_builds import built_unit

    for unit in ("build_gain", "build_integrator"):
        shutil.copytree(HERE / "units" / unit, tmp_path / "units" / unit)
        (tmp_path / "build" / "fmus").mkdir(parents=True, exist_ok=True)
        shutil.copyfile(built_unit(HERE / "units" / unit), tmp_path / "build" / "fmus" / f"{unit}.fmu")
    (tmp_path / "systems").mkdir()
    toml = tmp_path / "systems" / "build_chain.toml"
    toml.write_text(CHAIN.read_text())
    return toml


def test_ssp_rebuilt_only_when_toml_or_fmu_changes(tmp_path: Path) -> None:
    toml = _copy_tree(tmp_path)
    build = tmp_path / "build"
    ssp, rebuilt = build_system(toml, build)
    assert rebuilt and is_ssp_fresh(toml, ssp)
    data = ssp.read_bytes()
    assert build_system(toml, build) == (ssp, False)
    assert build_system(toml, build, force=True) == (ssp, True)
    assert ssp.read_bytes() == data, "deterministic archive"

    toml.write_text(toml.read_text().replace("k = 3.0", "k = 3.5"))
    assert not is_ssp_fresh(toml, ssp)
    assert build_system(toml, build)[1]
    assert _ssv_values(_members(ssp)["resources/parameters/default/gain.ssv"])[1]["k"] == ("Real", "3.5")

    model = tmp_path / "units" / "build_gain" / "model.py"
    model.write_text(model.read_text() + "\n# touched\n")
    assert not is_ssp_fresh(toml, ssp)
    old_fmu_hash = read_stamp(build / "fmus" / "build_gain.fmu")["hash"]
    assert build_system(toml, build)[1]
    assert read_stamp(build / "fmus" / "build_gain.fmu")["hash"] != old_fmu_hash
    assert read_stamp(ssp)["fmus"]["build_gain"] == read_stamp(build / "fmus" / "build_gain.fmu")["hash"]


def test_resolve_system_names_and_paths(tmp_path: Path) -> None:
    toml = _copy_tree(tmp_path)
    build, systems = tmp_path / "build", tmp_path / "systems"
    ssp = resolve_system("build_chain.ssp", build_dir=build, systems_dir=systems)
    assert ssp == build / "ssp" / "build_chain.ssp" and ssp.is_file()
    assert resolve_system("build_chain", build_dir=build, systems_dir=systems) == ssp
    assert resolve_system(toml, build_dir=build) == ssp
    assert resolve_system(ssp, build_dir=build) == ssp, "an existing archive is taken as it is"
    unknown = r"nosuch\.ssp: no such file, and not a bundled system .*build_chain\.ssp"
    with pytest.raises(InputError, match=unknown):
        resolve_system("nosuch.ssp", build_dir=build, systems_dir=systems)


def _bad(tmp_path: Path, edit: str, append: str = "") -> Path:
    toml = _copy_tree(tmp_path)
    text = CHAIN.read_text()
    if edit:
        old, new = edit.split(" => ")
        assert old in text
        text = text.replace(old, new)
    toml.write_text(text + append)
    return toml


@pytest.mark.parametrize(
    ("edit", "append", "message"),
    [
        ('unit = "build_gain" => unit = "no_such_unit"', "",
         r"components\.gain\.unit: no unit 'no_such_unit'"),
        ('from = "ramp.y"\nto = "gain.u[2]" => from = "ramp.q"\nto = "gain.u[2]"', "",
         r"connections\[2\]\.from: ramp \(build_integrator\.fmu\) has no variable 'q'"),
        ('to = "gain.u[2]" => to = "gain2.y[1]"', "", r"gain2\.y\[1\] is an output, not an input"),
        ('to = "gain.u[2]" => to = "gain.u[1]"', "", r"gain\.u\[1\] is already driven by ramp\.y"),
        ('to = "gain.u[2]" => to = "gain.mode"', "", r"gain\.mode is a parameter, not an input"),
        ('suppress_unit_conversion = true   # rad -> rad/s on purpose => ', "",
         r"unit 'rad' does not convert to 'rad/s'"),
        ('k = 3.0 => k = "three"', "", r"components\.gain\.parameters.*'k' is a Real, got 'three'"),
        ('mode = "negate" => mode = 1', "", r"'mode' is a String, got 1"),
        ("", '"gain.u" = [1.0]\n', r"'u' has 2 elements, got 1 values"),
        ("", '"gain.u" = 2.0\n', r"'u' is a vector of 2: give a list"),
        ("", '"gain.y[1]" = 2.0\n', r"'y\[1\]' is an output of the FMU, not a parameter"),
        ("", '"gain.nope" = 2.0\n', r"has no variable 'nope'"),
        ("", '"nobody.k" = 2.0\n', r"parameter_sets\.fast\.nobody\.k: no component 'nobody'"),
        ("", "\n[parameter_sets.default]\n\"ramp.k\" = 1.0\n", r"'default' is the name of the default set"),
        ("", "\n[parameter_sets.SystemStructure]\n\"ramp.k\" = 1.0\n", r"names the default variant's SSD"),
        ("step_multiple = 2 => step_multiple = 0", "",
         r"components\.acc\.step_multiple: expected a positive"),
        ("step_size = 0.01 => step_size = -0.01", "", r"experiment\.step_size: must be positive"),
        ("[experiment] => [experimentz]", "", r"unknown key\(s\) experimentz"),
        ("factor = 0.5 => factor = 0.5 0.6", "", r"not valid TOML"),
        ('to = "gain2.u" => to = "gain2.u[1]"', "", r"gain\.y has 2 elements but gain2\.u\[1\] has 1"),
    ],
)
def test_bad_system_sources_name_file_and_key(tmp_path: Path, edit: str, append: str, message: str) -> None:
    toml = _bad(tmp_path, edit, append)
    with pytest.raises(InputError, match=message) as info:
        build_system(toml, tmp_path / "build")
    assert str(toml) in str(info.value)
    assert not (tmp_path / "build" / "ssp" / "build_chain.ssp").exists()


def test_vector_parameter_as_list(tmp_path: Path) -> None:
    toml = _bad(tmp_path, "", '"gain.u" = [0.25, -0.5]\n')
    ssp, _ = build_system(toml, tmp_path / "build")
    values = _ssv_values(_members(ssp)["resources/parameters/fast/gain.ssv"])[1]
    assert values["u[1]"] == ("Real", "0.25") and values["u[2]"] == ("Real", "-0.5")
    # the default set carries the FMU start values of what a named set mentions
    assert _ssv_values(_members(ssp)["resources/parameters/default/gain.ssv"])[1]["u[2]"] == ("Real", "0.0")


def test_load_system_reads_the_source(tmp_path: Path) -> None:
    system = load_system(CHAIN)
    assert system.name == "build_chain" and system.step_size == 0.01
    assert system.components["acc"].step_multiple == 2
    assert system.components["gain"].unit_dir == (HERE / "units" / "build_gain").resolve()
    fast = {("ramp", "k"): 4.0, ("gain", "mode"): "plain", ("acc", "y0"): 1.0}
    assert system.parameter_sets == {"fast": fast}
    with pytest.raises(InputError, match="no such system source file"):
        load_system(tmp_path / "missing.toml")


def test_default_set_can_be_named(tmp_path: Path) -> None:
    toml = _bad(tmp_path, 'name = "build_chain" => name = "build_chain"\ndefault_parameter_set = "on_path"')
    ssp, _ = build_system(toml, tmp_path / "build")
    members = _members(ssp)
    assert _ssv_values(members["resources/parameters/on_path/gain.ssv"])[0] == "on_path"
    assert "resources/parameters/default/gain.ssv" not in members
    first = _ssd(ssp).find(f".//{{{NS['ssd']}}}ParameterBinding")
    assert first.get("source") == "resources/parameters/on_path/ramp.ssv"
    clash = _bad(tmp_path / "clash", 'name = "build_chain" => default_parameter_set = "fast"')
    with pytest.raises(InputError, match="'fast' is the name of the default set"):
        load_system(clash)


@pytest.mark.parametrize("system", sorted(list_systems()))
def test_bundled_system_builds_to_a_valid_ssp(system: str) -> None:
    ssp, _ = build_system(list_systems()[system])  # build/ssp/<system>.ssp, shared with other tests
    members = _members(ssp)
    source = load_system(list_systems()[system])
    assert sorted(n for n in members if n.endswith(".ssd")) == sorted(
        [SSD_NAME] + [f"{s}.ssd" for s in source.parameter_sets])
    for ssd in (n for n in members if n.endswith(".ssd")):
        assert schema_problems(members[ssd]) == [], ssd
    ssv_schema = etree.XMLSchema(etree.parse(str(SSV_SCHEMA)))
    for name in (n for n in members if n.endswith(".ssv")):
        assert ssv_schema.validate(etree.fromstring(members[name])), (name, ssv_schema.error_log)
    with load_ssp(ssp) as loaded:  # every component's FMU is in the archive (one per unit and start values)
        sources = {Path(str(comp.source)).name for comp in loaded.components.values()}
    assert sources <= {Path(n).name for n in members if n.startswith("resources/") and n.endswith(".fmu")}
    assert {n.split("/")[1].split(".")[0] for n in members if n.endswith(".fmu")} == set(source.units)
    assert is_ssp_fresh(list_systems()[system], ssp)


def _rewritten(fmu: Path, model_description: bytes) -> bytes:
    """The archive rewritten by zipfile itself, every member inflated and deflated again (system_fmu's
    way before it copied the compressed bytes)."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(fmu) as source, zipfile.ZipFile(buffer, "w") as dest:
        for info in source.infolist():
            body = model_description if info.filename == "modelDescription.xml" else source.read(info)
            dest.writestr(info, body, compress_type=info.compress_type)
        dest.comment = source.comment
    return buffer.getvalue()


def test_a_systems_fmu_is_the_archive_zipfile_writes_with_the_compressed_bytes_copied(tmp_path: Path) -> None:
    """system_fmu copies every member but the model description as its compressed bytes (a standalone
    FMU's runtime is 60 MB to deflate): the result is, byte for byte, the archive zipfile writes when it
    compresses each member again, for a built FMU and for stored and deflated members of any name."""
    from ssp_factory import fmu

    from cosim.export.deterministic_zip import write_deterministic_zip
    from cosim.export.system_fmu import declared_starts, system_fmu, with_start_values

    md = (b'<?xml version="1.0"?>\n<fmiModelDescription fmiVersion="2.0" modelName="m" guid="{1}">'
          b'<ModelVariables><ScalarVariable name="k" valueReference="0" causality="parameter" '
          b'variability="fixed" initial="exact"><Real start="1.0"/></ScalarVariable></ModelVariables>'
          b"</fmiModelDescription>")
    made = tmp_path / "made.fmu"  # write_deterministic_zip stores an ".fmu" member, deflates the rest
    write_deterministic_zip(made, {"modelDescription.xml": md, "resources/inner.fmu": bytes(range(256)) * 40,
                                   "resources/empty.txt": b"", "binaries/linux64/m.so": b"\x7fELF" * 5000},
                            {"hash": "x"})
    for source, starts in ((fmu("engine_gain"), {"k": "2.5"}), (made, {"k": "0.25"})):
        got = system_fmu(source, starts)
        with zipfile.ZipFile(source) as zf:
            new_md = with_start_values(zf.read("modelDescription.xml"), starts)
            kinds = {info.compress_type for info in zf.infolist()}
        assert got == _rewritten(source, new_md), source.name
        with zipfile.ZipFile(io.BytesIO(got)) as back, zipfile.ZipFile(source) as zf:
            assert back.testzip() is None  # every CRC checks
            assert declared_starts(back.read("modelDescription.xml"))["k"] == starts["k"]
            assert all(back.read(n) == zf.read(n) for n in zf.namelist() if n != "modelDescription.xml")
    assert kinds == {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED}
