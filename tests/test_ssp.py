"""The SSP reader on hand-written SSP 1.0 files: what each supported element does to a run."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np
import pytest
from ssp_factory import (
    SSV_NS,
    component,
    connection,
    connector,
    inline_binding,
    msd_ssd,
    msd_ssp,
    parameter_set,
    ssd,
    write_ssp,
)

from cosim.errors import InputError
from cosim.simulation import simulate
from cosim.ssp import load_ssp

RAMP = [connector("y", "output", unit="deg"), connector("rate", "parameter", unit="deg/s"),
        connector("label", "parameter", "String")]
GAIN = [connector("u", "input", unit="rad"), connector("y", "output", unit="rad"),
        connector("k", "parameter")]


def ramp_gain(tmp: Path, conn: str, ramp_connectors: list[str] | None = None, stop: float = 0.1) -> Path:
    text = ssd("rg", [component("ramp", "engine_ramp", ramp_connectors or RAMP),
                      component("g", "engine_gain", GAIN)], [conn], stop=stop, step=0.01)
    return write_ssp(tmp / "rg.ssp", text, ["engine_ramp", "engine_gain"])


def test_archive_and_folder_give_the_same_run(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.5)
    folder = tmp_path / "msd_folder"
    with zipfile.ZipFile(ssp) as zf:
        zf.extractall(folder)
    a, b = simulate(ssp), simulate(folder)
    np.testing.assert_array_equal(a["mass.x"], b["mass.x"])
    c = simulate(folder / "SystemStructure.ssd")
    np.testing.assert_array_equal(a["mass.x"], c["mass.x"])


def test_default_experiment_and_osp_step(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.3, step=0.02)
    with load_ssp(ssp) as system:
        assert system.experiment.stop_time == 0.3 and system.experiment.step_size == 0.02
        assert set(system.components) == {"mass", "spring"}
        assert [str(c) for c in system.connections] == ["mass.x -> spring.x", "mass.v -> spring.v",
                                                        "spring.F -> mass.F"]
    res = simulate(ssp)
    assert len(res) == 16 and res.time[-1] == pytest.approx(0.3)


def test_linear_transformation(tmp_path: Path) -> None:
    ssp = ramp_gain(tmp_path, connection("ramp.y", "g.u", factor=2.0, offset=1.0, suppress_units=True))
    res = simulate(ssp, algorithm="jacobi")
    # g.y = k * (2 * ramp + 1), with the ramp one step behind in Jacobi
    np.testing.assert_allclose(res["g.y"][1:], 2.0 * (2.0 * res["ramp.y"][:-1] + 1.0), rtol=1e-14)


def test_unit_conversion_between_connector_units(tmp_path: Path) -> None:
    ssp = ramp_gain(tmp_path, connection("ramp.y", "g.u"))
    with load_ssp(ssp) as system:
        (conn,) = system.connections
        assert conn.factor == pytest.approx(math.pi / 180) and conn.offset == 0.0
    res = simulate(ssp)
    np.testing.assert_allclose(res["g.y"], 2.0 * np.radians(res["ramp.y"]), rtol=1e-14)


def test_linear_transformation_then_unit_conversion(tmp_path: Path) -> None:
    ssp = ramp_gain(tmp_path, connection("ramp.y", "g.u", factor=2.0, offset=10.0))
    res = simulate(ssp)
    np.testing.assert_allclose(res["g.y"], 2.0 * np.radians(2.0 * res["ramp.y"] + 10.0), rtol=1e-14)


def test_connector_unit_differing_from_fmu_unit_converts(tmp_path: Path) -> None:
    # the SSD declares the ramp output in rad although the FMU variable is in deg
    ramp = [connector("y", "output", unit="rad")]
    ssp = ramp_gain(tmp_path, connection("ramp.y", "g.u"), ramp_connectors=ramp)
    res = simulate(ssp)
    np.testing.assert_allclose(res["g.y"], 2.0 * np.radians(res["ramp.y"]), rtol=1e-14)


def test_ssd_unit_definitions_are_used(tmp_path: Path) -> None:
    units = ('<ssd:Units><ssc:Unit name="grad"><ssc:BaseUnit rad="1" factor="0.015707963267948967"/>'
             '</ssc:Unit></ssd:Units>')
    ramp = [connector("y", "output", unit="grad")]
    text = ssd("rg", [component("ramp", "engine_ramp", ramp), component("g", "engine_gain", GAIN)],
               [connection("ramp.y", "g.u")], stop=0.1, head_extra=units)
    ssp = write_ssp(tmp_path / "grad.ssp", text, ["engine_ramp", "engine_gain"])
    with load_ssp(ssp) as system:
        # FMU deg -> connector grad (x 0.9) then grad -> rad
        assert system.connections[0].factor == pytest.approx(math.pi / 180)


def test_inline_parameter_binding(tmp_path: Path) -> None:
    binding = inline_binding(parameter_set("soft", {"k": 1.0, "c": 0.0}))
    text = msd_ssd(stop=0.1, spring_bindings=binding)
    ssp = write_ssp(tmp_path / "p.ssp", text, ["engine_mass", "engine_spring"])
    res = simulate(ssp)
    assert res["spring.F"][0] == pytest.approx(-1.0)


def ssv_file(name: str, values: dict) -> str:
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + parameter_set(name, values)


def binding_to(*sources: str, prefix: str | None = None) -> str:
    attr = f' prefix="{prefix}"' if prefix else ""
    rows = "".join(f'<ssd:ParameterBinding source="{s}"{attr}/>' for s in sources)
    return f"<ssd:ParameterBindings>{rows}</ssd:ParameterBindings>"


def _two_binding_ssp(tmp_path: Path) -> Path:
    """A libcosim-style SSP: each component binds a default set, then a named alternative."""
    spring = binding_to("resources/spring_default.ssv", "resources/spring_stiff.ssv")
    mass = binding_to("resources/mass_default.ssv", "resources/mass_far.ssv")
    extra = {
        "resources/spring_default.ssv": ssv_file("default", {"k": 2.0, "c": 0.0}),
        "resources/spring_stiff.ssv": ssv_file("stiff", {"k": 20.0}),
        "resources/mass_default.ssv": ssv_file("default", {"x0": 1.0}),
        "resources/mass_far.ssv": ssv_file("far", {"x0": 3.0}),
    }
    return write_ssp(tmp_path / "sets.ssp", msd_ssd(stop=0.05, mass_bindings=mass, spring_bindings=spring),
                     ["engine_mass", "engine_spring"], extra)


def test_ssp_reading_applies_every_binding_in_order(tmp_path: Path) -> None:
    ssp = _two_binding_ssp(tmp_path)
    with load_ssp(ssp) as system:
        # SSP 1.0: both bindings apply, the later one wins: k = 20 (stiff), c = 0, x0 = 3 (far)
        assert system.parameter_values() == {("spring", "k"): 20.0, ("spring", "c"): 0.0, ("mass", "x0"): 3.0}
        assert system.parameter_set_names == []  # no variants: no named sets
    assert simulate(ssp)["spring.F"][0] == pytest.approx(-60.0)
    with pytest.raises(InputError, match=r"no parameter set 'stiff' \(available: none\)"):
        simulate(ssp, parameter_set="stiff")
    with pytest.raises(InputError, match=r"parameter_set '': name a parameter set"):
        simulate(ssp, parameter_set="")


def test_libcosim_reading_chooses_alternative_sets_by_name(tmp_path: Path) -> None:
    ssp = _two_binding_ssp(tmp_path)
    with load_ssp(ssp, "libcosim") as system:
        assert sorted(system.parameter_set_names) == ["default", "far", "stiff"]
        assert simulate(system)["spring.F"][0] == pytest.approx(-2.0)  # first bindings only
        # c comes from the default set
        assert simulate(system, parameter_set="stiff")["spring.F"][0] == pytest.approx(-20.0)
        assert simulate(system, parameter_set="far")["spring.F"][0] == pytest.approx(-6.0)
        with pytest.raises(InputError, match=r"no parameter set 'nope' \(available: default, far, stiff\)"):
            simulate(system, parameter_set="nope")
    with pytest.raises(InputError, match="parameter bindings 'osp'"):
        load_ssp(ssp, "osp")


def test_a_system_level_binding_overrides_a_component_binding(tmp_path: Path) -> None:
    # SSP 1.0 5.x: a binding at a higher level of the hierarchy takes precedence, wherever it stands
    spring = binding_to("resources/spring.ssv")
    extra = {"resources/spring.ssv": ssv_file("component", {"k": 2.0, "c": 0.0}),
             "resources/sys.ssv": ssv_file("system", {"spring.k": 5.0})}
    text = msd_ssd(stop=0.05, spring_bindings=spring).replace(
        "<ssd:Elements>", '<ssd:ParameterBindings><ssd:ParameterBinding source="resources/sys.ssv"/>'
        "</ssd:ParameterBindings><ssd:Elements>", 1)
    ssp = write_ssp(tmp_path / "levels.ssp", text, ["engine_mass", "engine_spring"], extra)
    for reading in ("ssp", "libcosim"):
        with load_ssp(ssp, reading) as system:
            assert system.parameter_values()[("spring", "k")] == (5.0 if reading == "ssp" else 2.0)


def test_root_variant_ssds_are_the_named_parameter_sets(tmp_path: Path) -> None:
    default = ssv_file("default", {"k": 2.0, "c": 0.0})
    stiff = ssv_file("stiff", {"k": 20.0, "c": 0.0})
    text = msd_ssd(stop=0.05, spring_bindings=binding_to("resources/default/spring.ssv"))
    variant = msd_ssd(stop=0.05, spring_bindings=binding_to("resources/stiff/spring.ssv"))
    other = msd_ssd(stop=0.05, spring_bindings=binding_to("resources/stiff/spring.ssv"),
                    connections=[connection("mass.x", "spring.x")])  # another system
    extra = {"resources/default/spring.ssv": default, "resources/stiff/spring.ssv": stiff,
             "stiff.ssd": variant.replace('name="msd"', 'name="msd.stiff"', 1),
             "rewired.ssd": other.replace('name="msd"', 'name="msd.rewired"', 1)}
    ssp = write_ssp(tmp_path / "variants.ssp", text, ["engine_mass", "engine_spring"], extra)
    with load_ssp(ssp) as system:
        # 'default': every binding of SystemStructure.ssd carries that set name
        assert system.parameter_set_names == ["default", "stiff"]
        assert simulate(system)["spring.F"][0] == pytest.approx(-2.0)
        assert simulate(system, parameter_set="stiff")["spring.F"][0] == pytest.approx(-20.0)
        with pytest.raises(InputError, match=r"'rewired': its variant rewired\.ssd describes another system"):
            simulate(system, parameter_set="rewired")


def test_system_level_binding_with_prefix_and_units(tmp_path: Path) -> None:
    values = ('<?xml version="1.0"?>\n'
              f'<ssv:ParameterSet version="1.0" name="sys" {SSV_NS}><ssv:Parameters>'
              '<ssv:Parameter name="cfg.ramp.rate"><ssv:Real value="1.0" unit="rad/s"/></ssv:Parameter>'
              '<ssv:Parameter name="cfg.ramp.label"><ssv:String value="hello, world"/></ssv:Parameter>'
              '<ssv:Parameter name="other.g.k"><ssv:Real value="99"/></ssv:Parameter>'
              '<ssv:Parameter name="cfg.g.k"><ssv:Real value="3"/></ssv:Parameter>'
              '</ssv:Parameters></ssv:ParameterSet>')
    binding = ('<ssd:ParameterBindings><ssd:ParameterBinding source="resources/sys.ssv" prefix="cfg."/>'
               '</ssd:ParameterBindings>')
    text = ssd("rg", [component("ramp", "engine_ramp", RAMP), component("g", "engine_gain", GAIN)],
               [connection("ramp.y", "g.u")], stop=0.1, system_extra=binding)
    ssp = write_ssp(tmp_path / "sys.ssp", text, ["engine_ramp", "engine_gain"], {"resources/sys.ssv": values})
    with load_ssp(ssp) as system:
        values_ = system.parameter_values()
        assert values_[("ramp", "rate")] == pytest.approx(180 / math.pi)  # rad/s -> the FMU's deg/s
        assert values_[("ramp", "label")] == "hello, world"
        assert values_[("g", "k")] == 3.0
    res = simulate(ssp)
    assert res["ramp.y"][-1] == pytest.approx(0.1 * 180 / math.pi)


def test_nested_system_is_flattened(tmp_path: Path) -> None:
    inner = ('<ssd:System name="sub"><ssd:Connectors>'
             + connector("a", "input", unit="rad") + connector("b", "output", unit="rad")
             + '</ssd:Connectors><ssd:Elements>' + component("g", "engine_gain", GAIN)
             + '</ssd:Elements><ssd:Connections>'
             '<ssd:Connection startConnector="a" endElement="g" endConnector="u"/>'
             '<ssd:Connection startElement="g" startConnector="y" endConnector="b"/>'
             '</ssd:Connections></ssd:System>')
    elements = [component("ramp", "engine_ramp", RAMP), inner, component("g2", "engine_gain", GAIN)]
    text = ssd("nested", elements,
               [connection("ramp.y", "sub.a"), connection("sub.b", "g2.u")], stop=0.1)
    ssp = write_ssp(tmp_path / "nested.ssp", text, ["engine_ramp", "engine_gain"])
    with load_ssp(ssp) as system:
        assert set(system.components) == {"ramp", "sub.g", "g2"}
        assert "sub.g.y -> g2.u" in [str(c) for c in system.connections]
    res = simulate(ssp, set_values={"sub.g.k": 5.0})
    np.testing.assert_allclose(res["g2.y"], 10.0 * np.radians(res["ramp.y"]), rtol=1e-14)
    assert "sub.g.y" in res


def test_osp_step_size_hint_sets_the_step_multiple(tmp_path: Path) -> None:
    hint = ('<ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">'
            '<osp:StepSizeHint value="0.04"/></ssc:Annotation></ssd:Annotations>')
    text = ssd("hint", [component("ramp", "engine_ramp", RAMP, extra=hint)], [], stop=0.1)
    ssp = write_ssp(tmp_path / "hint.ssp", text, ["engine_ramp"])
    with load_ssp(ssp) as system:
        assert system.components["ramp"].step_multiple == 4
    res = simulate(ssp)
    # the ramp output moves only when its 0.04 s step has completed
    assert list(np.round(res["ramp.y"][:9], 9)) == [0, 0, 0, 0, 3.6, 3.6, 3.6, 3.6, 7.2]


def test_string_and_integer_variables_are_recorded(tmp_path: Path) -> None:
    ssp = ramp_gain(tmp_path, connection("ramp.y", "g.u"))
    res = simulate(ssp, record=["g.steps", "ramp.label", "g.y"], output=tmp_path / "r.csv",
                   set_values={"ramp.label": "x"})
    assert list(res["g.steps"][:3]) == [0, 1, 2]
    text = (tmp_path / "r.csv").read_text().splitlines()
    assert text[0] == "time,ramp.label,g.y,g.steps"
    assert text[2].startswith("0.01,x,")


def test_value_bound_to_a_system_connector_reaches_what_it_feeds(tmp_path: Path) -> None:
    # OMSimulator style: a system-level parameter connector with a value, connected to components
    params = ('<ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>'
              + parameter_set("sys", {"gain": 4.0, "sub.inner_gain": 6.0})
              + '</ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>')
    inner = ('<ssd:System name="sub"><ssd:Connectors>' + connector("inner_gain", "parameter")
             + '</ssd:Connectors><ssd:Elements>' + component("g", "engine_gain", GAIN)
             + '</ssd:Elements><ssd:Connections>'
             '<ssd:Connection startConnector="inner_gain" endElement="g" endConnector="k"/>'
             '</ssd:Connections></ssd:System>')
    system_connectors = "<ssd:Connectors>" + connector("gain", "parameter") + "</ssd:Connectors>"
    elements = [component("ramp", "engine_ramp", RAMP), component("g2", "engine_gain", GAIN), inner]
    text = ssd("sysparam", elements,
               [connection("ramp.y", "g2.u"),
                '<ssd:Connection startConnector="gain" endElement="g2" endConnector="k">'
                '<ssc:LinearTransformation factor="0.5" offset="1"/></ssd:Connection>'],
               stop=0.1)
    head = '<ssd:System name="sysparam">'
    text = text.replace(head, head + system_connectors + params)
    ssp = write_ssp(tmp_path / "sysparam.ssp", text, ["engine_ramp", "engine_gain"])
    with load_ssp(ssp) as system:
        values = system.parameter_values()
        assert values[("g2", "k")] == pytest.approx(0.5 * 4.0 + 1.0)
        assert values[("sub.g", "k")] == pytest.approx(6.0)


def test_ssp_package_component_is_flattened(tmp_path: Path) -> None:
    # the inner SSP: a gain behind the system connectors a (in) and b (out)
    inner_ssd = ssd("inner", [component("g", "engine_gain", GAIN)], [], stop=1.0)
    inner_ssd = inner_ssd.replace(
        '<ssd:System name="inner">',
        '<ssd:System name="inner"><ssd:Connectors>' + connector("a", "input", unit="rad")
        + connector("b", "output", unit="rad") + "</ssd:Connectors>")
    inner_ssd = inner_ssd.replace(
        "<ssd:Connections>",
        '<ssd:Connections><ssd:Connection startConnector="a" endElement="g" endConnector="u"/>'
        '<ssd:Connection startElement="g" startConnector="y" endConnector="b"/>')
    inner = write_ssp(tmp_path / "inner.ssp", inner_ssd, ["engine_gain"])
    package = ('<ssd:Component name="pkg" type="application/x-ssp-package" source="resources/inner.ssp">'
               '<ssd:Connectors>' + connector("a", "input", unit="rad") + connector("b", "output", unit="rad")
               + "</ssd:Connectors></ssd:Component>")
    elements = [component("ramp", "engine_ramp", RAMP), package, component("g2", "engine_gain", GAIN)]
    outer = ssd("outer", elements, [connection("ramp.y", "pkg.a"), connection("pkg.b", "g2.u")], stop=0.1)
    ssp = write_ssp(tmp_path / "outer.ssp", outer, ["engine_ramp", "engine_gain"],
                    {"resources/inner.ssp": inner.read_bytes()})
    with load_ssp(ssp) as system:
        assert set(system.components) == {"ramp", "pkg.g", "g2"}
    res = simulate(ssp)
    np.testing.assert_allclose(res["g2.y"], 4.0 * np.radians(res["ramp.y"]), rtol=1e-14)
