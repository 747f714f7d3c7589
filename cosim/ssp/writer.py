"""Write an SSP 1.0 archive from a system source (``systems/<name>.toml``, :mod:`cosim.export.systems`).

What the archive holds::

    SystemStructure.ssd                           the system with its default parameter set
    <set>.ssd                                     one variant per named parameter set
    resources/<unit>.fmu                          one per unit: the system's FMU (start values, below)
    resources/parameters/<set>/<instance>.ssv     one per parameter set and component

``SystemStructure.ssd`` (namespace prefixes ``ssd``/``ssc``/``ssv``/``osp`` exactly as libcosim's
``ssp_parser`` expects them, which reads them literally):

* one ``ssd:System`` named after the system, with ``ssd:Elements`` of
  ``ssd:Component type="application/x-fmu-sharedlibrary" source="resources/<unit>.fmu"``;
  each component lists every output and parameter of its FMU, and every input that a connection
  drives or a set binds, as an ``ssd:Connector``
  (``ssc:Real unit=...`` with the FMU's unit, ``ssc:Integer``/``ssc:Boolean``/``ssc:String``);
* ``ssd:Connections`` (vector base names expanded element-wise), with
  ``ssc:LinearTransformation factor offset`` where the source gave ``factor``/``offset`` and
  ``suppressUnitConversion="true"`` where asked; ends with different units must convert
  (:func:`cosim.si_units.conversion`), the reader converts them;
* ``ssd:Units`` (``ssc:Unit``/``ssc:BaseUnit`` SI exponents) for every unit a connector uses;
* ``ssd:DefaultExperiment startTime stopTime`` with the OSP annotation
  ``ssc:Annotation type="com.opensimulationplatform"`` / ``osp:Algorithm`` /
  ``osp:FixedStepAlgorithm baseStepSize``; a component with ``step_multiple`` n > 1 carries
  ``osp:StepSizeHint value = n * step_size`` in its own OSP annotation (libcosim and our
  reader turn it into a step multiple).

Parameter sets (docs/parameter_sets.md): every SSD means one system under any reading of SSP 1.0
``ParameterBindings`` (all bindings apply in order, later wins, as the standard says; or only the first
one, as libcosim reads them), because each component binds exactly **one** ``.ssv``:

* ``SystemStructure.ssd`` (the default variant) binds the default set, named ``default`` or what the
  source's ``default_parameter_set`` says (the ``[components.<instance>.parameters]`` of the source):
  ``ssd:ParameterBinding source="resources/parameters/<default>/<instance>.ssv"``;
* every named set (``[parameter_sets.NAME]``) is an SSP 1.0 *variant*: a root-level ``NAME.ssd``
  (``ssd:SystemStructureDescription name="<system>.NAME"``), the same system whose components bind
  ``resources/parameters/NAME/<instance>.ssv``.  ``cosim run X.ssp --parameter-set NAME`` reads it;
  libcosim, FMPy and Ecos read it as the SSD of the extracted archive;
* each ``.ssv`` is *complete* and its ``ssv:ParameterSet name`` is the set's name: the default values
  with the set's overrides applied, for every parameter that any set of that component mentions (so a
  tool that applies one set by name, as Ecos's ``--parameterSet NAME`` does, gets the whole set);
* a parameter some set mentions but the default set does not gets the FMU's start value in the
  default set.

The system's FMUs (:mod:`cosim.export.system_fmu`): ``resources/<unit>.fmu`` is the unit's FMU with the
default set's values (and ``input_starts``) as its start values, so a host that applies no binding runs
the system; a unit whose instances start differently gets ``resources/<unit>.<instance>.fmu`` each.

Values are typed by the FMU variable (``ssv:Real``/``Integer``/``Boolean``/``String``); a
vector parameter can be given as a list for its base name (``q0 = [0.1, 0.2]``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lxml import etree

from .. import si_units as unit_table
from ..errors import InputError
from ..export.system_source import ComponentSource, SystemSource

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
OSP_ANNOTATION = "com.opensimulationplatform"
FMU_TYPE = "application/x-fmu-sharedlibrary"
SSD_NAME = "SystemStructure.ssd"
_VECTOR = re.compile(r"^(.*)\[(\d+)\]$")


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _a(word: str) -> str:
    return f"an {word}" if word[:1] in "aeiou" else f"a {word}"


def _num(value: float) -> str:
    return repr(float(value))


@dataclass(frozen=True)
class FmuVariable:
    name: str
    type: str
    causality: str
    unit: str | None
    start: Any
    items: tuple[tuple[str, int], ...] = ()  # Enumeration: (name, FMI value)


class FmuInterface:
    """The variables of one built FMU that the writer needs, in model-description order."""

    def __init__(self, fmu: Path) -> None:
        from fmpy import read_model_description

        from ..engine.component import enumeration_items

        self.path = fmu
        md = read_model_description(str(fmu))
        self.unit_definitions = {u.name: u for u in md.unitDefinitions}
        self.variables: dict[str, FmuVariable] = {}
        for v in md.modelVariables:
            unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
            items = enumeration_items(v.declaredType) if v.type == "Enumeration" else ()
            self.variables[v.name] = FmuVariable(v.name, v.type, v.causality, unit, v.start, items)
        self.vectors: dict[str, list[str]] = {}
        for name in self.variables:
            match = _VECTOR.match(name)
            if match:
                self.vectors.setdefault(match.group(1), []).append(name)
        for names in self.vectors.values():
            names.sort(key=lambda n: int(_VECTOR.match(n).group(2)))  # type: ignore[union-attr]

    def expand(self, name: str) -> list[str]:
        """A scalar name -> [name]; a vector base name -> its elements; else []."""
        if name in self.variables:
            return [name]
        return list(self.vectors.get(name, []))


class _Writer:
    def __init__(self, source: SystemSource, fmus: Mapping[str, Path],
                 input_starts: Mapping[str, Mapping[str, Any]] | None = None) -> None:
        self.source = source
        #: instance -> {input scalar: value when initialization ends} (docs/other_tools.md)
        self.input_starts = {k: dict(v) for k, v in (input_starts or {}).items()}
        self.path = source.path
        missing = sorted(set(source.units) - set(fmus))
        if missing:
            raise InputError(f"{self.path}: no FMU given for unit(s) {', '.join(missing)}")
        self.fmu_files = dict(fmus)
        self.interfaces = {unit: FmuInterface(Path(fmus[unit])) for unit in source.units}
        self.units_used: dict[str, Any] = {}
        #: instance -> its FMU's archive member (set by fmu_members)
        self.fmu_member: dict[str, str] = {}

    def fail(self, where: str, message: str) -> InputError:
        return InputError(f"{self.path}: {where}: {message}")

    def interface(self, instance: str) -> FmuInterface:
        return self.interfaces[self.source.components[instance].unit]

    # -- parameters ------------------------------------------------------------
    def typed_value(self, where: str, var: FmuVariable, value: Any) -> tuple[str, str]:
        if var.causality not in ("parameter", "input"):
            raise self.fail(where, f"{var.name!r} is {_a(var.causality)} of the FMU, not a parameter")
        if var.type == "Real":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self.fail(where, f"{var.name!r} is a Real, got {value!r}")
            return "Real", _num(value)
        if var.type == "Enumeration" and var.items:
            # written as its FMI value: libcosim (0.x) aborts on ssv:Enumeration; our reader takes both
            names = {name: item for name, item in var.items}
            if isinstance(value, str) and value.strip() in names:
                return "Integer", str(names[value.strip()])
            if not isinstance(value, bool) and isinstance(value, int) and value in names.values():
                return "Integer", str(value)
            choices = ", ".join(f"{name!r} ({item})" for name, item in var.items)
            raise self.fail(where, f"{var.name!r} = {value!r} is not an item of the Enumeration; "
                                          f"allowed values: {choices}")
        if var.type in ("Integer", "Enumeration"):
            if isinstance(value, bool) or not isinstance(value, int):
                raise self.fail(where, f"{var.name!r} is {_a(var.type)}, got {value!r}")
            return "Integer", str(value)
        if var.type == "Boolean":
            if not isinstance(value, bool):
                raise self.fail(where, f"{var.name!r} is a Boolean, got {value!r}")
            return "Boolean", "true" if value else "false"
        if var.type == "String":
            if not isinstance(value, str):
                raise self.fail(where, f"{var.name!r} is a String, got {value!r}")
            return "String", value
        raise self.fail(where, f"{var.name!r} has type {var.type}, which cannot be set")

    def scalar_values(self, comp: ComponentSource, where: str, values: Mapping[str, Any]) -> dict[str, Any]:
        """{name or vector base: value or list} -> {scalar name: value}, checked against the FMU."""
        fmu = self.interface(comp.name)
        result: dict[str, Any] = {}
        for name, value in values.items():
            scalars = fmu.expand(name)
            if not scalars:
                raise self.fail(f"{where}.{name}", f"the FMU {comp.unit}.fmu has no variable {name!r}")
            if isinstance(value, list):
                if len(scalars) == 1 and scalars[0] == name:
                    raise self.fail(f"{where}.{name}", f"{name!r} is a scalar, got a list")
                if len(value) != len(scalars):
                    raise self.fail(f"{where}.{name}", f"{name!r} has {len(scalars)} elements, "
                                    f"got {len(value)} values")
                result.update(zip(scalars, value, strict=True))
            else:
                if scalars != [name]:
                    raise self.fail(f"{where}.{name}", f"{name!r} is a vector of {len(scalars)}: "
                                    "give a list or name the elements")
                result[name] = value
        for scalar, value in result.items():
            self.typed_value(f"{where}.{scalar}", fmu.variables[scalar], value)
        return result

    @staticmethod
    def start_value(var: FmuVariable) -> Any:
        """The FMU's start value (a string in the model description) as a Python value."""
        if var.start is None:
            return None
        if var.type == "Real":
            return float(var.start)
        if var.type in ("Integer", "Enumeration"):
            return int(var.start)
        if var.type == "Boolean":
            return str(var.start).lower() in ("true", "1")
        return str(var.start)

    def parameter_sets(self, comp: ComponentSource) -> dict[str, dict[str, Any]]:
        """set name -> complete {scalar: value} for this component (default first)."""
        default = self.scalar_values(comp, f"components.{comp.name}.parameters", comp.parameters)
        named: dict[str, dict[str, Any]] = {}
        for set_name, overrides in self.source.parameter_sets.items():
            mine = {var: value for (inst, var), value in overrides.items() if inst == comp.name}
            named[set_name] = self.scalar_values(comp, f"parameter_sets.{set_name}.{comp.name}", mine)
        mentioned = set(default).union(*named.values()) if named else set(default)
        if not mentioned:
            return {}
        fmu = self.interface(comp.name)
        order = {name: i for i, name in enumerate(fmu.variables)}
        base = {
            n: default[n] if n in default else self.start_value(fmu.variables[n])
            for n in sorted(mentioned, key=order.__getitem__)
        }
        sets = {self.source.default_set: base}
        for set_name, overrides in named.items():
            sets[set_name] = {**base, **overrides}
        return sets

    def ssv(self, comp: ComponentSource, set_name: str, values: Mapping[str, Any]) -> bytes:
        fmu = self.interface(comp.name)
        root = etree.Element(_q("ssv", "ParameterSet"), nsmap={"ssv": NS["ssv"]},
                             version="1.0", name=set_name)
        params = etree.SubElement(root, _q("ssv", "Parameters"))
        where = f"parameter set {set_name!r} of {comp.name}"
        for name, value in values.items():
            var = fmu.variables[name]
            if value is None:
                raise self.fail(where, f"{name!r} has no start value in the FMU and no value here")
            vtype, text = self.typed_value(f"{where}: {name}", var, value)
            p = etree.SubElement(params, _q("ssv", "Parameter"), name=name)
            etree.SubElement(p, _q("ssv", vtype), value=text)
        return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)

    # -- connectors, units ------------------------------------------------------
    def use_unit(self, unit_name: str, fmu: FmuInterface) -> None:
        if unit_name in self.units_used:
            return
        definition = fmu.unit_definitions.get(unit_name)
        if definition is not None and definition.baseUnit is not None:
            b = definition.baseUnit
            attrs = {k: str(getattr(b, k)) for k in unit_table.BASE if getattr(b, k, 0)}
            if getattr(b, "factor", 1.0) != 1.0:
                attrs["factor"] = _num(b.factor)
            if getattr(b, "offset", 0.0) != 0.0:
                attrs["offset"] = _num(b.offset)
        else:
            try:
                attrs = unit_table.parse(unit_name).base_unit_attributes()
            except unit_table.UnitError as exc:
                raise InputError(f"{fmu.path}: {exc}") from None
        self.units_used[unit_name] = attrs

    def driven_inputs(self) -> set[tuple[str, str]]:
        """(instance, input scalar) of every input a connection drives."""
        found = set()
        for conn in self.source.connections:
            (ei, ev) = conn.end
            found.update((ei, e) for e in self.interface(ei).expand(ev))
        return found

    def connectors(self, parent: etree._Element, comp: ComponentSource, bound: Iterable[str] = ()) -> None:
        """Every output and parameter of the FMU, and the inputs that a connection drives or a set binds.

        An input nothing drives is left out: FMPy's ``get_connections`` (``fmpy/ssp/ssd.py``, 0.3.32)
        wires an input connector that no connection names to the source of the input before it (its
        loop keeps the last ``start_p``), so the rig systems' bus read the torque sensor as its encoder
        angles; every host reads the variables from the FMU itself."""
        fmu = self.interface(comp.name)
        driven = self.driven_inputs()
        keep = set(bound)
        node = etree.SubElement(parent, _q("ssd", "Connectors"))
        for var in fmu.variables.values():
            if var.causality not in ("input", "output", "parameter"):
                continue
            if var.causality == "input" and (comp.name, var.name) not in driven and var.name not in keep:
                continue
            c = etree.SubElement(node, _q("ssd", "Connector"), name=var.name, kind=var.causality)
            vtype = "Integer" if var.type == "Enumeration" else var.type
            t = etree.SubElement(c, _q("ssc", vtype))
            if var.type == "Real" and var.unit:
                t.set("unit", var.unit)
                self.use_unit(var.unit, fmu)

    # -- connections -------------------------------------------------------------
    def connections(self, parent: etree._Element) -> None:
        node = etree.Element(_q("ssd", "Connections"))
        driven: dict[tuple[str, str], str] = {}
        for conn in self.source.connections:
            (si, sv), (ei, ev) = conn.start, conn.end
            sfmu, efmu = self.interface(si), self.interface(ei)
            starts, ends = sfmu.expand(sv), efmu.expand(ev)
            if not starts:
                raise self.fail(f"{conn.where}.from", f"{si} ({self.source.components[si].unit}.fmu) has no "
                                f"variable {sv!r}")
            if not ends:
                raise self.fail(f"{conn.where}.to", f"{ei} ({self.source.components[ei].unit}.fmu) has no "
                                f"variable {ev!r}")
            if len(starts) != len(ends):
                raise self.fail(conn.where, f"{si}.{sv} has {len(starts)} elements but {ei}.{ev} has "
                                f"{len(ends)}")
            for s, e in zip(starts, ends, strict=True):
                svar, evar = sfmu.variables[s], efmu.variables[e]
                label = f"{si}.{s} -> {ei}.{e}"
                if svar.causality != "output":
                    raise self.fail(conn.where, f"{label}: {si}.{s} is {_a(svar.causality)}, not an output")
                if evar.causality != "input":
                    raise self.fail(conn.where, f"{label}: {ei}.{e} is {_a(evar.causality)}, not an input")
                if svar.type != evar.type:
                    raise self.fail(conn.where, f"{label}: type {svar.type} does not match {evar.type}")
                if (ei, e) in driven:
                    raise self.fail(conn.where, f"{label}: {ei}.{e} is already driven by {driven[(ei, e)]}")
                driven[(ei, e)] = f"{si}.{s}"
                if (conn.factor is not None or conn.offset is not None) and svar.type != "Real":
                    raise self.fail(conn.where, f"{label}: factor/offset need Real ends, not {svar.type}")
                if svar.type == "Real" and not conn.suppress_unit_conversion:
                    try:
                        unit_table.conversion(svar.unit, evar.unit)
                    except unit_table.UnitError:
                        raise self.fail(conn.where, f"{label}: unit {svar.unit!r} does not convert to "
                                        f"{evar.unit!r} (set suppress_unit_conversion = true to connect "
                                        "them anyway)") from None
                c = etree.SubElement(node, _q("ssd", "Connection"), startElement=si, startConnector=s,
                                     endElement=ei, endConnector=e)
                if conn.suppress_unit_conversion:
                    c.set("suppressUnitConversion", "true")
                if conn.factor is not None or conn.offset is not None:
                    etree.SubElement(c, _q("ssc", "LinearTransformation"),
                                     factor=_num(1.0 if conn.factor is None else conn.factor),
                                     offset=_num(0.0 if conn.offset is None else conn.offset))
        if len(node):
            parent.append(node)

    # -- the system's FMUs: the unit's FMU with the system's start values ---------------------
    def start_texts(self, comp: ComponentSource, values: Mapping[str, Any]) -> dict[str, str]:
        """{scalar: start attribute text} of the default set's values and the initial inputs."""
        from ..export.model_description import _format_number

        fmu = self.interface(comp.name)
        texts: dict[str, str] = {}
        merged = {**values, **self.input_starts.get(comp.name, {})}
        for name, value in merged.items():
            var = fmu.variables.get(name)
            if var is None:
                raise self.fail(f"components.{comp.name}",
                                f"the FMU {comp.unit}.fmu has no variable {name!r}")
            if value is None:
                continue
            vtype, text = self.typed_value(f"components.{comp.name}.{name}", var, value)
            texts[name] = _format_number(float(text)) if vtype == "Real" else text
        return texts

    def fmu_members(self, sets: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> dict[str, bytes]:
        """``resources/<unit>.fmu`` per unit, its start values the system's (:mod:`cosim.export.system_fmu`);
        a unit whose instances need different start values gets ``resources/<unit>.<instance>.fmu``."""
        from ..export.system_fmu import system_fmu

        src = self.source
        by_unit: dict[str, dict[str, dict[str, str]]] = {}
        for comp in src.components.values():
            texts = self.start_texts(comp, sets[comp.name].get(src.default_set, {}))
            by_unit.setdefault(comp.unit, {})[comp.name] = texts
        members: dict[str, bytes] = {}
        for unit in sorted(by_unit):
            variants = by_unit[unit]
            shared = len({repr(sorted(t.items())) for t in variants.values()}) == 1
            for instance, texts in sorted(variants.items()):
                member = f"resources/{unit}.fmu" if shared else f"resources/{unit}.{instance}.fmu"
                self.fmu_member[instance] = member
                if member not in members:
                    members[member] = system_fmu(self.fmu_files[unit], texts,
                                                 where=f"{self.path}: components.{instance} ({unit}.fmu)")
                    _record_if_ours(Path(self.fmu_files[unit]), members[member])
        return members

    # -- the whole archive ----------------------------------------------------------
    def ssd_and_members(self) -> dict[str, bytes]:
        """``SystemStructure.ssd`` (default set), a variant SSD per named set, the FMUs and .ssv files."""
        src = self.source
        sets = {comp.name: self.parameter_sets(comp) for comp in src.components.values()}
        members: dict[str, bytes] = self.fmu_members(sets)
        for comp_name, comp_sets in sets.items():
            comp = src.components[comp_name]
            for set_name, values in comp_sets.items():
                members[ssv_member(set_name, comp_name)] = self.ssv(comp, set_name, values)
        members[SSD_NAME] = self.ssd_document(src.default_set, src.name, sets)
        for set_name in src.parameter_sets:
            members[variant_member(set_name)] = self.ssd_document(set_name, f"{src.name}.{set_name}", sets)
        return members

    def ssd_document(self, set_name: str, ssd_name: str, sets: Mapping[str, Mapping[str, Any]]) -> bytes:
        """The SSD of one variant: every component binds exactly one .ssv, its values in ``set_name``."""
        src = self.source
        root = etree.Element(_q("ssd", "SystemStructureDescription"), nsmap=NS,
                             version="1.0", name=ssd_name, generationTool="haptic-cosim build")
        system = etree.SubElement(root, _q("ssd", "System"), name=src.name)
        if src.description:
            system.set("description", src.description)
        elements = etree.SubElement(system, _q("ssd", "Elements"))
        for comp in src.components.values():
            el = etree.SubElement(elements, _q("ssd", "Component"), name=comp.name, type=FMU_TYPE,
                                  source=self.fmu_member[comp.name])
            if comp.description:
                el.set("description", comp.description)
            self.connectors(el, comp, bound=sets[comp.name].get(set_name, {}))
            if sets[comp.name]:
                bindings = etree.SubElement(el, _q("ssd", "ParameterBindings"))
                etree.SubElement(bindings, _q("ssd", "ParameterBinding"),
                                 source=ssv_member(set_name, comp.name))
            if comp.step_multiple > 1:
                anns = etree.SubElement(el, _q("ssd", "Annotations"))
                ann = etree.SubElement(anns, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
                hint = _num(comp.step_multiple * src.step_size)
                etree.SubElement(ann, _q("osp", "StepSizeHint"), value=hint)
        self.connections(system)
        if self.units_used:
            units = etree.SubElement(root, _q("ssd", "Units"))
            for name in sorted(self.units_used):
                u = etree.SubElement(units, _q("ssc", "Unit"), name=name)
                etree.SubElement(u, _q("ssc", "BaseUnit"), self.units_used[name])
        exp = etree.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=_num(src.start_time),
                               stopTime=_num(src.stop_time))
        anns = etree.SubElement(exp, _q("ssd", "Annotations"))
        ann = etree.SubElement(anns, _q("ssc", "Annotation"), type=OSP_ANNOTATION)
        algo = etree.SubElement(ann, _q("osp", "Algorithm"))
        etree.SubElement(algo, _q("osp", "FixedStepAlgorithm"), baseStepSize=_num(src.step_size))
        return etree.tostring(root, xml_declaration=True, encoding="UTF-8", pretty_print=True)


def ssv_member(set_name: str, instance: str) -> str:
    """The archive member that holds ``instance``'s values in parameter set ``set_name``."""
    return f"resources/parameters/{set_name}/{instance}.ssv"


def variant_member(set_name: str) -> str:
    """The root-level variant SSD of a named parameter set (SSP 1.0, section 3: variants)."""
    return f"{set_name}.ssd"


def schema_problems(ssd_bytes: bytes) -> list[str]:
    """Validate an SSD against the SSP 1.0 schema that fmpy ships; [] when valid."""
    import fmpy

    schema_file = Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(schema_file)))
    parser = etree.XMLParser(resolve_entities=False, no_network=True)
    doc = etree.fromstring(ssd_bytes, parser)
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def ssp_members(source: SystemSource, fmus: Mapping[str, Path],
                input_starts: Mapping[str, Mapping[str, Any]] | None = None) -> dict[str, bytes]:
    """Every member of the SSP archive of ``source`` (FMUs given per unit name; ``input_starts``:
    instance -> {input: start value} for the system's FMUs, see :func:`write_ssp`)."""
    return _Writer(source, fmus, input_starts).ssd_and_members()


def write_ssp(
    source: SystemSource,
    fmus: Mapping[str, Path],
    dest: Path | str,
    *,
    stamp: dict[str, Any] | None = None,
    validate: bool = True,
    input_starts: Mapping[str, Mapping[str, Any]] | None = None,
) -> Path:
    """Write the SSP archive of ``source`` to ``dest`` (sorted members, fixed dates, atomic).

    ``input_starts`` (instance -> {input scalar: value}): start values of driven inputs, the values
    they have when the system's initialization ends (:func:`cosim.export.systems.initial_inputs`), so
    that a host with no feedthrough pass at initialization starts where one with passes does."""
    from ..export.deterministic_zip import write_deterministic_zip

    members = ssp_members(source, fmus, input_starts)
    if validate:
        for name in [SSD_NAME] + [variant_member(s) for s in source.parameter_sets]:
            problems = schema_problems(members[name])
            if problems:
                raise InputError(f"{source.path}: the SSD written ({name}) does not validate: "
                                 + "; ".join(problems))
    dest = Path(dest)
    write_deterministic_zip(dest, members, stamp or {"system": source.name})
    return dest


def _record_if_ours(unit_fmu: Path, system_fmu_bytes: bytes) -> None:
    """A system's copy of an FMU this checkout built is this checkout's too: its digest goes into the
    build registry, so ``cosim run`` keeps the direct, in-process path for the bundled systems
    (:mod:`cosim.units.provenance`; a copy of a third-party FMU stays third-party)."""
    import hashlib

    from ..units.provenance import is_recorded, record_built

    if is_recorded(hashlib.sha256(unit_fmu.read_bytes()).hexdigest()):
        record_built(hashlib.sha256(system_fmu_bytes).hexdigest())
