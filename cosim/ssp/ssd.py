"""Read an SSP 1.0 ``SystemStructure.ssd`` into a flattened :class:`cosim.engine.system.System`.

Supported (anything else gets an :class:`~cosim.errors.InputError` naming the
file and the element):

* ``ssd:Component`` of type ``application/x-fmu-sharedlibrary`` (FMI 2.0
  co-simulation), ``ssd:Connectors`` with ``ssc:Real``/``Integer``/
  ``Boolean``/``String``/``Enumeration`` types and units;
* nested ``ssd:System`` elements, flattened: instance ``inner`` of system
  ``sub`` becomes ``sub.inner``; connections through system connectors are
  followed to the component connectors on both ends; a component of type
  ``application/x-ssp-package`` (an SSP inside the SSP) is flattened the same
  way, its files resolved inside its own archive;
* ``ssd:Connection`` with an optional ``ssc:LinearTransformation``; where the
  units of the two ends differ (connector units, else the FMU variables'
  units; definitions from ``ssd:Units``, the FMU's ``UnitDefinitions`` or
  :mod:`cosim.si_units`), the value is converted, after the transformation,
  unless ``suppressUnitConversion="true"``; a connector whose unit differs
  from its FMU variable's unit converts too;
* ``ssd:ParameterBinding`` inline (``ssd:ParameterValues``) or by ``source``
  (an ``.ssv`` file inside the SSP), with ``prefix`` (only names starting with
  the prefix apply, prefix removed), on components and on systems (names
  ``instance.variable`` relative to that system);
* ``ssd:DefaultExperiment`` ``startTime``/``stopTime`` and the OSP annotation
  ``osp:FixedStepAlgorithm baseStepSize`` (or ``ssd:SimulationInformation/
  ssd:FixedStepMaster stepSize``) as the macro step; a component's
  ``osp:StepSizeHint value`` becomes its step multiple.

Parameter bindings (docs/parameter_sets.md), read one of two ways (``bindings=``):

* ``"ssp"`` (the default; SSP 1.0 section 5): *all* the ``ParameterBinding`` elements of an element
  apply, in document order, a later binding taking priority over an earlier one; where bindings on
  several levels of the hierarchy set the same parameter, the higher level (the system) wins; the
  bindings on a component that is itself an SSP apply after those of that SSP's top-level system.
  Named parameter sets are the archive's SSP 1.0 *variants*: every root-level ``NAME.ssd`` besides
  ``SystemStructure.ssd`` that describes the same system (same components, FMUs and connections)
  is the parameter set ``NAME`` (its bindings read the same way).  When every binding of the default
  SSD carries one ``ssv:ParameterSet name``, that name selects the default too;
* ``"libcosim"`` (libcosim's ``ssp_loader`` reading, for SSPs written for it): the bindings of an
  element are alternatives, each named by its ``ssv:ParameterSet name``.  Without
  ``--parameter-set`` the *first* binding of every element applies; with ``--parameter-set NAME``
  the first binding and then every binding whose set is named ``NAME`` (so a named set may carry
  only its overrides, or the full set).  Variants are offered too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote

from lxml import etree

from .. import si_units as unitlib
from ..engine.component import Variable
from ..engine.system import Component, Connection, Connector, Experiment, System
from ..errors import InputError
from .archive import SSD_NAME, SspSource
from .safe_xml import describe, local, parse_xml, q
from .ssv import ParameterSet, converted_value, finite_real, read_parameter_set, read_ssv_file, read_units

FMU_TYPE = "application/x-fmu-sharedlibrary"
SSP_TYPE = "application/x-ssp-package"
OSP_ANNOTATION = "com.opensimulationplatform"
#: SSP 1.0: every binding applies, in order (later and higher-level ones win)
BINDINGS_SSP = "ssp"
#: libcosim: the bindings of an element are named alternatives, the first is the default
BINDINGS_LIBCOSIM = "libcosim"
BINDING_READINGS = (BINDINGS_SSP, BINDINGS_LIBCOSIM)
_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration")
_OUT_KINDS = ("output", "calculatedParameter", "inout")
_IN_KINDS = ("input", "parameter", "inout")
#: a system with more connections than this is refused (resolution is polynomial; this keeps it quick)
MAX_CONNECTIONS = 100_000
#: components per system and nesting depth of ssd:System elements (beyond: refused)
MAX_COMPONENTS = 10_000
MAX_DEPTH = 64
#: elements that carry only geometry / graphics and are ignored
_IGNORED = {"ElementGeometry", "SystemGeometry", "GraphicalElements", "ConnectorGeometry",
            "ConnectionGeometry", "Annotations", "Enumerations"}


@dataclass
class _Endpoint:
    """A connector somewhere in the hierarchy: component (instance) or system (relay)."""

    path: tuple[str, ...]
    connector: str


@dataclass
class _Edge:
    start: tuple[tuple[str, ...], str]
    end: tuple[tuple[str, ...], str]
    factor: float
    offset: float
    suppress: bool
    where: str


class SsdReader:
    """One pass over an SSD; :meth:`read` returns the flattened system."""

    def __init__(self, source: SspSource, bindings: str = BINDINGS_SSP) -> None:
        if bindings not in BINDING_READINGS:
            raise InputError(f"parameter bindings {bindings!r}: expected one of "
                             f"{', '.join(BINDING_READINGS)}")
        self.source = source
        self.binding_reading = bindings
        self.ssd_label = (str(source.path) if source.path.suffix.lower() == ".ssd"
                          else f"{source.path}/{source.ssd.name}")
        self.system_paths: set[tuple[str, ...]] = set()
        self.units: dict[str, unitlib.Unit] = {}
        self.components: dict[str, Component] = {}
        self.system_connectors: dict[tuple[tuple[str, ...], str], Connector] = {}
        self.edges: list[_Edge] = []
        self.fmus: dict[Path, Any] = {}
        # element path -> list of (binding label, ParameterSet, system-level?)
        self.bindings: list[tuple[tuple[str, ...], bool, list[ParameterSet]]] = []
        self.base_step: float | None = None
        self.step_hints: dict[str, tuple[float, etree._Element]] = {}  # component -> (seconds, element)
        self.nested_sources: list[SspSource] = []  # SSP packages used as components (kept open)

    # -- helpers ----------------------------------------------------------------
    def where(self, element: etree._Element) -> str:
        return f"{self.ssd_label}: {describe(element)}"

    def fail(self, element: etree._Element, message: str) -> InputError:
        return InputError(f"{self.where(element)}: {message}")

    def attr(self, element: etree._Element, name: str) -> str:
        value = element.get(name)
        if value is None:
            raise self.fail(element, f"missing attribute {name!r}")
        return value

    def inside_root(self, element: etree._Element, relative: str) -> Path:
        if "://" in relative and not relative.startswith("file:"):
            raise self.fail(element, f"source {relative!r}: only files inside the SSP are supported")
        rel = unquote(relative[5:] if relative.startswith("file:") else relative)  # a URI reference
        if rel.startswith("/") or (len(rel) > 1 and rel[1] == ":"):
            raise self.fail(element, f"source {relative!r} must be relative to the SSP")
        path = (self.source.ssd.parent / rel).resolve()
        root = self.source.root.resolve()
        if path != root and root not in path.parents:
            raise self.fail(element, f"source {relative!r} points outside the SSP (refused)")
        return path

    # -- top level --------------------------------------------------------------
    def read(self) -> System:
        root = parse_xml(self.source.ssd, label=self.ssd_label)
        if root.tag != q("ssd", "SystemStructureDescription"):
            raise InputError(f"{self.ssd_label}: root element is {describe(root)}, "
                             "expected <ssd:SystemStructureDescription> (SSP 1.0 namespace)")
        version = root.get("version", "")
        if not version.startswith("1."):
            raise self.fail(root, f"SSP version {version!r} is not supported (1.0 only)")
        name = self.attr(root, "name")
        units_el = root.find(q("ssd", "Units"))
        if units_el is not None:
            self.units = read_units(units_el, self.ssd_label)
        experiment = self.read_experiment(root.find(q("ssd", "DefaultExperiment")))
        system_el = root.find(q("ssd", "System"))
        if system_el is None:
            raise self.fail(root, "has no <ssd:System>")
        self.read_system(system_el, ())
        if experiment.step_size is None and self.base_step is not None:
            experiment.step_size = self.base_step
        system = System(name=name, experiment=experiment, description=root.get("description") or
                        system_el.get("description") or "", path=self.source.path)
        system.components = self.components
        self.apply_step_hints(experiment.step_size)
        system.connections = self.resolve_connections()
        system.parameter_sets = self.resolve_parameter_sets()
        return system

    def read_experiment(self, element: etree._Element | None) -> Experiment:
        exp = Experiment()
        if element is None:
            return exp
        where = self.where(element)
        if element.get("startTime") is not None:
            exp.start_time = finite_real(element.get("startTime"), f"{where} startTime")
        if element.get("stopTime") is not None:
            exp.stop_time = finite_real(element.get("stopTime"), f"{where} stopTime")
        for ann in element.iterfind(f"{q('ssd', 'Annotations')}/{q('ssc', 'Annotation')}"):
            if ann.get("type") != OSP_ANNOTATION:
                continue
            for algo in ann.iter():
                if local(algo.tag) == "FixedStepAlgorithm":
                    exp.step_size = finite_real(algo.get("baseStepSize"), f"{self.where(algo)} baseStepSize")
        if exp.step_size is not None and not (exp.step_size > 0 and math.isfinite(exp.step_size)):
            raise self.fail(element, f"baseStepSize {exp.step_size!r} must be positive")
        return exp

    # -- systems and components ---------------------------------------------------
    def read_connectors(self, element: etree._Element) -> dict[str, Connector]:
        result: dict[str, Connector] = {}
        conns = element.find(q("ssd", "Connectors"))
        if conns is None:
            return result
        for c in conns:
            if local(c.tag) != "Connector":
                continue
            cname = self.attr(c, "name")
            kind = self.attr(c, "kind")
            if kind not in ("input", "output", "parameter", "calculatedParameter", "inout"):
                raise self.fail(c, f"unknown connector kind {kind!r}")
            vtype, unit = "Real", None
            for child in c:
                tag = local(child.tag)
                if tag in _TYPES:
                    vtype, unit = tag, child.get("unit")
                elif tag == "Binary":
                    raise self.fail(c, "Binary connectors are not supported")
            if cname in result:
                raise self.fail(c, f"duplicate connector {cname!r}")
            result[cname] = Connector(cname, kind, vtype, unit)
        return result

    def read_system(self, element: etree._Element, path: tuple[str, ...]) -> None:
        if len(path) > MAX_DEPTH:
            raise self.fail(element, f"systems nested deeper than {MAX_DEPTH} levels (refused)")
        for child in element:
            tag = local(child.tag)
            if tag in ("Connectors", "ParameterBindings", "Elements", "Connections") or tag in _IGNORED:
                continue
            if tag == "SimulationInformation":
                fixed = child.find(q("ssd", "FixedStepMaster"))
                if fixed is not None and fixed.get("stepSize") and self.base_step is None:
                    self.base_step = finite_real(fixed.get("stepSize"), f"{self.where(fixed)} stepSize")
                continue
            if tag == "SignalDictionaries":
                if len(child):
                    raise self.fail(child, "signal dictionaries are not supported")
                continue
            raise self.fail(child, "unsupported element")
        self.system_paths.add(path)
        for cname, conn in self.read_connectors(element).items():  # system connectors are relays
            self.system_connectors[(path, cname)] = conn
        self.read_bindings(element, path, system_level=True)
        elements = element.find(q("ssd", "Elements"))
        names: set[str] = set()
        for el in elements if elements is not None else ():
            tag = local(el.tag)
            if tag in _IGNORED or not isinstance(el.tag, str):
                continue
            ename = self.attr(el, "name")
            if ename in names:
                raise self.fail(el, f"duplicate element name {ename!r}")
            names.add(ename)
            if tag == "Component":
                self.read_component(el, path + (ename,))
            elif tag == "System":
                self.read_system(el, path + (ename,))
            else:
                raise self.fail(el, f"unsupported element <ssd:{tag}> (only Component and System)")
        self.read_connections(element, path)

    def read_component(self, element: etree._Element, path: tuple[str, ...]) -> None:
        name = ".".join(path)
        if len(self.components) >= MAX_COMPONENTS:
            raise self.fail(element, f"more than {MAX_COMPONENTS} components in the system (refused)")
        ctype = element.get("type", FMU_TYPE)
        if ctype == SSP_TYPE:
            self.read_nested_ssp(element, path)
            return
        if ctype != FMU_TYPE:
            raise self.fail(element, f"unsupported component type {ctype!r} (FMUs only)")
        impl = element.get("implementation", "any")
        if impl == "ModelExchange":
            raise self.fail(element, "ModelExchange components are not supported (co-simulation only)")
        source = self.attr(element, "source")
        fmu_path = self.inside_root(element, source)
        if not fmu_path.exists():
            raise self.fail(element, f"FMU {source!r} is missing from the SSP")
        fmu = self.fmus.get(fmu_path)
        if fmu is None:
            from ..units.fmu_unit import FmuFile

            try:
                fmu = FmuFile(fmu_path)
            except InputError as exc:
                raise self.fail(element, f"FMU {source!r}: {str(exc).split(': ', 1)[-1]}") from None
            self.fmus[fmu_path] = fmu
        connectors = self.read_connectors(element)
        for _cname, conn in connectors.items():
            self.check_connector(element, fmu, conn)
        for ann in element.iterfind(f"{q('ssd', 'Annotations')}/{q('ssc', 'Annotation')}"):
            if ann.get("type") == OSP_ANNOTATION:
                for hint in ann.iter():
                    if local(hint.tag) == "StepSizeHint":  # resolved against the base step later
                        seconds = finite_real(hint.get("value"), f"{self.where(hint)} value")
                        self.step_hints[name] = (seconds, hint)
        comp = Component(name=name, source=fmu_path, connectors=connectors, step_multiple=1,
                         description=element.get("description") or "", fmu=fmu)
        self.components[name] = comp
        self.read_bindings(element, path, system_level=False)

    def read_nested_ssp(self, element: etree._Element, path: tuple[str, ...]) -> None:
        """A component that is itself an SSP: its system is flattened under the component's name.

        The nested SSD's top-level system connectors become relays (like a nested
        ``ssd:System``); its files resolve inside its own archive; its default
        experiment is ignored.
        """
        from .archive import open_ssp

        if len(path) > 16:
            raise self.fail(element, "SSP packages nested too deep (cyclic?)")
        source = self.attr(element, "source")
        nested_path = self.inside_root(element, source)
        if not nested_path.exists():
            raise self.fail(element, f"SSP {source!r} is missing from the SSP")
        try:
            nested = open_ssp(nested_path)
        except InputError as exc:
            raise self.fail(element, f"SSP {source!r}: {str(exc).split(': ', 1)[-1]}") from None
        self.nested_sources.append(nested)
        child = SsdReader(nested)
        child.ssd_label = f"{self.ssd_label} -> {source}/{nested.ssd.name}"
        for shared in ("components", "system_connectors", "edges", "fmus", "bindings", "step_hints",
                       "system_paths", "nested_sources"):
            setattr(child, shared, getattr(self, shared))
        root = parse_xml(nested.ssd, label=child.ssd_label)
        if root.tag != q("ssd", "SystemStructureDescription"):
            raise child.fail(root, "not an SSP 1.0 system structure description")
        units_el = root.find(q("ssd", "Units"))
        if units_el is not None:
            for uname, unit in read_units(units_el, child.ssd_label).items():
                self.units.setdefault(uname, unit)
        system_el = root.find(q("ssd", "System"))
        if system_el is None:
            raise child.fail(root, "has no <ssd:System>")
        child.units = self.units
        child.read_system(system_el, path)
        # SSP 1.0: bindings on the component apply after those of the nested top-level system
        self.read_bindings(element, path, system_level=True)
        # connectors the outer SSD declares on the component must exist on the nested system
        for cname in self.read_connectors(element):
            if (path, cname) not in self.system_connectors:
                raise self.fail(element, f"connector {cname!r}: the nested SSP's system has no such "
                                "connector")

    def check_connector(self, element: etree._Element, fmu: Any, conn: Connector) -> None:
        var: Variable | None = fmu.variables.get(conn.name)
        label = f"connector {conn.name!r}"
        if var is None:
            raise self.fail(element, f"{label}: the FMU {fmu.path.name} has no variable {conn.name!r}")
        ftype = var.type
        # an FMI Enumeration travels as an Integer (fmi2Get/SetInteger): SSDs written for libcosim,
        # which aborts on ssc:Enumeration, declare its connector ssc:Integer
        if ftype != conn.type and {ftype, conn.type} != {"Integer", "Enumeration"}:
            raise self.fail(element, f"{label} is declared {conn.type} but the FMU variable is {ftype}")
        if conn.kind == "input" and var.causality not in ("input", "parameter"):
            raise self.fail(element, f"{label} is an input but the FMU variable is {var.causality}")
        if conn.kind == "output" and var.causality not in ("output", "local", "calculatedParameter"):
            raise self.fail(element, f"{label} is an output but the FMU variable is {var.causality}")
        if conn.kind == "parameter" and var.causality not in ("parameter", "input"):
            raise self.fail(element, f"{label} is a parameter but the FMU variable is {var.causality}")

    def apply_step_hints(self, base: float | None) -> None:
        for name, (hint, element) in self.step_hints.items():
            if base is None:
                raise self.fail(element, "a StepSizeHint needs a base step size (osp:FixedStepAlgorithm)")
            if not (hint > 0):
                continue
            ratio = hint / base
            if not ratio < 2**31:
                raise self.fail(element, f"StepSizeHint {hint!r} is more than 2**31 base steps ({base!r} s)")
            multiple = round(ratio) if abs(ratio - round(ratio)) < 1e-6 else math.floor(ratio)
            self.components[name].step_multiple = max(1, int(multiple))

    # -- connections ------------------------------------------------------------
    def read_connections(self, element: etree._Element, path: tuple[str, ...]) -> None:
        conns = element.find(q("ssd", "Connections"))
        if conns is None:
            return
        for c in conns:
            if local(c.tag) != "Connection":
                continue
            start_el, end_el = c.get("startElement"), c.get("endElement")
            start = (path + (start_el,) if start_el else path, self.attr(c, "startConnector"))
            end = (path + (end_el,) if end_el else path, self.attr(c, "endConnector"))
            factor, offset = 1.0, 0.0
            for child in c:
                tag = local(child.tag)
                if tag == "LinearTransformation":
                    factor = finite_real(child.get("factor", "1"), f"{self.where(child)} factor")
                    offset = finite_real(child.get("offset", "0"), f"{self.where(child)} offset")
                elif tag in ("BooleanMappingTransformation", "IntegerMappingTransformation",
                             "EnumerationMappingTransformation"):
                    raise self.fail(child, "mapping transformations are not supported")
                elif tag not in _IGNORED:
                    raise self.fail(child, "unsupported element in a connection")
            suppress = c.get("suppressUnitConversion", "false") in ("true", "1")
            for (epath, conn), side in ((start, "start"), (end, "end")):
                self.check_endpoint(c, epath, conn, side)
            self.edges.append(_Edge(start, end, factor, offset, suppress, self.where(c)))

    def endpoint_connector(self, epath: tuple[str, ...], conn: str) -> tuple[Connector | None, bool]:
        name = ".".join(epath)
        if name in self.components:
            return self.components[name].connectors.get(conn), True
        return self.system_connectors.get((epath, conn)), False

    def check_endpoint(self, element: etree._Element, epath: tuple[str, ...], conn: str, side: str) -> None:
        name = ".".join(epath)
        if name not in self.components and epath not in self.system_paths:
            raise self.fail(element, f"{side}Element {epath[-1]!r}: no such component or system")
        connector, _ = self.endpoint_connector(epath, conn)
        if connector is None:
            owner = f"component {name!r}" if name in self.components else f"system {name or '(top)'!r}"
            raise self.fail(element, f"{side}Connector {conn!r}: {owner} has no such connector")

    def unit_of(self, comp: Component | None, connector: Connector) -> str | None:
        if connector.unit:
            return connector.unit
        if comp is not None and comp.fmu is not None:
            var = comp.fmu.variables.get(connector.name)
            return var.unit if var is not None else None
        return None

    def unit_tables(self, comp: Component | None) -> tuple[unitlib.UnitTable, ...]:
        """Where a unit name is defined: the SSD's ssd:Units, then the component FMU's UnitDefinitions."""
        if comp is not None and comp.fmu is not None:
            return (self.units, comp.fmu.unit_definitions)
        return (self.units,)

    def conversion(self, from_name: str | None, from_comp: Component | None,
                   to_name: str | None, to_comp: Component | None, where: str) -> tuple[float, float]:
        return unitlib.value_conversion(from_name, to_name, where, self.unit_tables(from_comp),
                                        self.unit_tables(to_comp))

    def downstream(self, key: tuple[tuple[str, ...], str]) -> list[tuple[_Edge, float, float]]:
        """The final edges (ending at a component connector) reached from the system connector
        ``key``, each with the affine map from the value at ``key`` to the value at that edge's end.

        Memoized per connector, so resolution is polynomial in the number of connections (walking
        every path doubled with each level of duplicated relays).  A relay feeding the same
        component input twice is reported at once, which also keeps every list short.
        """
        memo = self._downstream
        if key in memo:
            found = memo[key]
            if found is None:
                raise InputError(f"{self.ssd_label}: connections through system connector "
                                 f"{'.'.join(key[0] + (key[1],))} form a cycle")
            return found
        memo[key] = None  # in progress: meeting it again is a cycle
        result: list[tuple[_Edge, float, float]] = []
        seen: dict[tuple[tuple[str, ...], str], str] = {}
        s_conn, _ = self.endpoint_connector(*key)
        for edge in self._by_start.get(key, []):
            e_conn, e_is_comp = self.endpoint_connector(*edge.end)
            assert s_conn is not None and e_conn is not None
            f, o = edge.factor, edge.offset
            if e_is_comp:
                self.check_input_kind(edge, ".".join(key[0] + (key[1],)))
            if not edge.suppress:
                s_comp = self.components.get(".".join(key[0]))
                e_comp = self.components.get(".".join(edge.end[0]))
                cf, co = self.conversion(self.unit_of(s_comp, s_conn), s_comp,
                                         self.unit_of(e_comp, e_conn), e_comp, edge.where)
                f, o = cf * f, cf * o + co
            if e_is_comp:
                items = [(edge, f, o)]
            else:
                items = [(last, f2 * f, f2 * o + o2) for last, f2, o2 in self.downstream(edge.end)]
            for last, f2, o2 in items:
                if last.end in seen:
                    comp, conn = ".".join(last.end[0]), last.end[1]
                    raise InputError(f"{last.where}: input {comp}.{conn} is already connected "
                                     f"({seen[last.end]})")
                seen[last.end] = last.where
                result.append((last, f2, o2))
        memo[key] = result
        return result

    def check_input_kind(self, edge: _Edge, origin: str) -> None:
        e_conn, _ = self.endpoint_connector(*edge.end)
        assert e_conn is not None
        if e_conn.kind not in _IN_KINDS:
            raise InputError(f"{edge.where}: connects {origin} to {'.'.join(edge.end[0])}.{e_conn.name}, "
                             f"which is an {e_conn.kind}, not an input")

    def resolve_connections(self) -> list[Connection]:
        """Follow every edge from a component output through system relays to component inputs."""
        if len(self.edges) > MAX_CONNECTIONS:
            raise InputError(f"{self.ssd_label}: {len(self.edges)} connections (more than the bound of "
                             f"{MAX_CONNECTIONS}; refused)")
        self._by_start = {}
        for e in self.edges:
            self._by_start.setdefault(e.start, []).append(e)
        self._downstream = {}
        result: list[Connection] = []
        targets: dict[tuple[str, str], str] = {}

        def comp_of(epath: tuple[str, ...]) -> Component | None:
            return self.components.get(".".join(epath))

        def deliver(edge: _Edge, origin: tuple[str, str], f: float, o: float) -> None:
            """``edge`` ends at a component connector; ``f``/``o`` map the origin's value to it."""
            e_conn, _ = self.endpoint_connector(*edge.end)
            e_comp = comp_of(edge.end[0])
            assert e_comp is not None and e_conn is not None
            if e_conn.kind not in _IN_KINDS:
                raise InputError(f"{edge.where}: connects {'.'.join(origin)} to "
                                 f"{e_comp.name}.{e_conn.name}, which is an {e_conn.kind}, not an input")
            src_conn = self.components[origin[0]].connectors[origin[1]]
            if src_conn.type != e_conn.type:
                raise InputError(f"{edge.where}: type mismatch: {'.'.join(origin)} is {src_conn.type}, "
                                 f"{e_comp.name}.{e_conn.name} is {e_conn.type}")
            key = (e_comp.name, e_conn.name)
            if key in targets:
                raise InputError(f"{edge.where}: input {e_comp.name}.{e_conn.name} is already connected "
                                 f"({targets[key]})")
            # connector unit -> FMU variable unit at the input side
            var = e_comp.fmu.variables.get(e_conn.name) if e_comp.fmu is not None else None
            if e_conn.unit and var is not None and var.unit and var.unit != e_conn.unit:
                cf, co = self.conversion(e_conn.unit, e_comp, var.unit, e_comp, edge.where)
                f, o = cf * f, cf * o + co
            targets[key] = edge.where
            if src_conn.type != "Real" and (f != 1.0 or o != 0.0):
                raise InputError(f"{edge.where}: a transformation needs Real connectors")
            if not (math.isfinite(f) and math.isfinite(o)):
                raise InputError(f"{edge.where}: the transformation from {'.'.join(origin)} is not finite "
                                 f"(factor {f!r}, offset {o!r})")
            result.append(Connection(origin, key, f, o, edge.where))

        for edge in self.edges:
            s_conn, s_is_comp = self.endpoint_connector(*edge.start)
            if not s_is_comp:
                continue  # starts at a system connector: reached through its feeding edge
            comp = comp_of(edge.start[0])
            assert comp is not None and s_conn is not None
            if s_conn.kind not in _OUT_KINDS:
                e_conn, e_is_comp = self.endpoint_connector(*edge.end)
                kind = e_conn.kind if e_conn is not None else "?"
                raise InputError(f"{edge.where}: connection starts at {comp.name}.{s_conn.name}, which is an "
                                 f"{s_conn.kind} (connected to an {kind}): a connection runs output -> input")
            f, o = 1.0, 0.0
            var = comp.fmu.variables.get(s_conn.name) if comp.fmu is not None else None
            if s_conn.unit and var is not None and var.unit and var.unit != s_conn.unit:
                f, o = self.conversion(var.unit, comp, s_conn.unit, comp, edge.where)
            origin = (comp.name, s_conn.name)
            # the first edge, then (for a relay) everything downstream of it
            e_conn, e_is_comp = self.endpoint_connector(*edge.end)
            assert e_conn is not None
            f1, o1 = f * edge.factor, o * edge.factor + edge.offset
            if e_is_comp:
                self.check_input_kind(edge, ".".join(origin))
                e_comp = comp_of(edge.end[0])
                assert e_comp is not None
                src_conn = self.components[origin[0]].connectors[origin[1]]
                if src_conn.type != e_conn.type:
                    raise InputError(f"{edge.where}: type mismatch: {'.'.join(origin)} is {src_conn.type}, "
                                     f"{e_comp.name}.{e_conn.name} is {e_conn.type}")
                if (e_comp.name, e_conn.name) in targets:
                    raise InputError(f"{edge.where}: input {e_comp.name}.{e_conn.name} is already connected "
                                     f"({targets[(e_comp.name, e_conn.name)]})")
            if not edge.suppress:
                e_comp = comp_of(edge.end[0])
                cf, co = self.conversion(self.unit_of(comp, s_conn), comp, self.unit_of(e_comp, e_conn),
                                         e_comp, edge.where)
                f1, o1 = cf * f1, cf * o1 + co
            if e_is_comp:
                deliver(edge, origin, f1, o1)
                continue
            for last, f2, o2 in self.downstream(edge.end):
                deliver(last, origin, f2 * f1, f2 * o1 + o2)
        return result

    # -- parameters ---------------------------------------------------------------
    def read_bindings(self, element: etree._Element, path: tuple[str, ...], system_level: bool) -> None:
        pbs = element.find(q("ssd", "ParameterBindings"))
        if pbs is None:
            return
        sets: list[ParameterSet] = []
        for b in pbs:
            if local(b.tag) != "ParameterBinding":
                continue
            if b.find(q("ssd", "ParameterMapping")) is not None:
                raise self.fail(b, "ParameterMapping is not supported")
            btype = b.get("type", "application/x-ssp-parameter-set")
            if btype != "application/x-ssp-parameter-set":
                raise self.fail(b, f"unsupported parameter binding type {btype!r}")
            if b.get("sourceBase", "SSD") != "SSD":
                raise self.fail(b, "sourceBase='component' is not supported")
            source = b.get("source")
            if source:
                ssv_path = self.inside_root(b, source)
                if not ssv_path.is_file():
                    raise self.fail(b, f"parameter values file {source!r} is missing from the SSP")
                pset = read_ssv_file(ssv_path, label=f"{self.source.path}/{source}")
            else:
                values = b.find(q("ssd", "ParameterValues"))
                inner = values.find(q("ssv", "ParameterSet")) if values is not None else None
                if inner is None:
                    raise self.fail(b, "neither a source nor inline <ssd:ParameterValues>")
                pset = read_parameter_set(inner, self.where(b))
            prefix = b.get("prefix")
            if prefix:
                for p in pset.parameters:
                    p.name = p.name[len(prefix):] if p.name.startswith(prefix) else "\0"
                pset.parameters = [p for p in pset.parameters if p.name != "\0"]
            sets.append(pset)
        if sets:
            self.bindings.append((path, system_level, sets))

    def relay_targets(self, key: tuple[tuple[str, ...], str]) -> list[tuple[Component, str, float, float]]:
        """Component connectors fed by the system connector ``key`` (with the affine maps on the way)."""
        if not hasattr(self, "_downstream"):
            self._by_start = {}
            for e in self.edges:
                self._by_start.setdefault(e.start, []).append(e)
            self._downstream = {}
        found = []
        for last, f, o in self.downstream(key):
            found.append((self.components[".".join(last.end[0])], last.end[1], f, o))
        return found

    def check_settable(self, comp: Component, vname: str, pname: str, pset: ParameterSet) -> Variable:
        var = comp.fmu.variables.get(vname)
        if var is None:
            from ..spelling import did_you_mean

            raise InputError(f"{pset.source}: parameter {pname!r}: component {comp.name!r} has no variable "
                             f"{vname!r}{did_you_mean(vname, comp.fmu.variables)}")
        if var.causality not in ("parameter", "input") and not (
                var.causality == "local" and var.initial in ("exact", "approx")):
            raise InputError(f"{pset.source}: parameter {pname!r}: {comp.name}.{vname} is an "
                             f"{var.causality}, it cannot be set")
        return var

    def targets_of(self, path: tuple[str, ...], system_level: bool, pname: str,
                   pset: ParameterSet) -> list[tuple[Component, Variable, float, float]]:
        """Where a parameter value goes: one component variable, or (a value bound to a system
        connector, as OMSimulator writes them) every component input/parameter that connector feeds."""
        if not system_level:
            comp = self.components[".".join(path)]
            return [(comp, self.check_settable(comp, pname, pname, pset), 1.0, 0.0)]
        scope = ".".join(path)
        full = f"{scope}.{pname}" if scope else pname
        best = None
        for inst in self.components:
            if full.startswith(inst + ".") and (best is None or len(inst) > len(best)):
                best = inst
        if best is not None:
            comp = self.components[best]
            return [(comp, self.check_settable(comp, full[len(best) + 1:], pname, pset), 1.0, 0.0)]
        *inner, conn = pname.split(".")
        key = (path + tuple(inner), conn)
        if key in self.system_connectors:
            return [(comp, self.check_settable(comp, cname, pname, pset), f, o)
                    for comp, cname, f, o in self.relay_targets(key)]
        raise InputError(f"{pset.source}: parameter {pname!r}: no component or system connector "
                         f"{pname.split('.', 1)[0]!r} in system {scope or '(top)'!r}")

    def typed_value(self, var: Variable, comp: Component, param: Any, pset: ParameterSet) -> Any:
        where = f"{pset.source}: parameter {param.name!r}"
        value = param.value
        if var.type == "Enumeration" and var.items:
            # SSP 1.0: ssv:Enumeration gives the item name; ssv:Integer (what libcosim reads and our
            # writer writes) the FMI value; ssv:String the name, as these parameters were Strings
            if param.type not in ("Enumeration", "Integer", "String"):
                raise InputError(f"{where}: a {param.type} value for {comp.name}.{var.name}, which is an "
                                 f"Enumeration of {var.choices()}")
            try:
                return var.item_value(value)
            except ValueError:
                raise InputError(f"{where}: {value!r} for {comp.name}.{var.name} is not an item of the "
                                 f"Enumeration; allowed values: "
                                 f"{var.choices()}") from None
        ptype = "Integer" if param.type == "Enumeration" else param.type
        vtype = "Integer" if var.type == "Enumeration" else var.type
        if ptype != vtype:
            if vtype == "Real" and ptype == "Integer":
                value = float(value)
            else:
                raise InputError(f"{where}: a {param.type} value for {comp.name}.{var.name}, "
                                 f"which is {var.type}")
        if vtype == "Real":
            tables = (pset.units, *self.unit_tables(comp))
            value = converted_value(value, param.unit, var.unit, where, tables, tables)
        return value

    def binding_values(self, pset: ParameterSet, path: tuple[str, ...],
                       system_level: bool) -> dict[tuple[str, str], Any]:
        """(instance, variable) -> value of one bound parameter set."""
        out: dict[tuple[str, str], Any] = {}
        for p in pset.parameters:
            for comp, var, f, o in self.targets_of(path, system_level, p.name, pset):
                value = self.typed_value(var, comp, p, pset)
                if (f != 1.0 or o != 0.0) and isinstance(value, float):
                    value = f * value + o
                out[(comp.name, var.name)] = value
        return out

    def resolve_parameter_sets(self) -> dict[str, dict[tuple[str, str], Any]]:
        if self.binding_reading == BINDINGS_LIBCOSIM:
            return self.alternative_sets()
        # SSP 1.0: deeper levels first, so that a higher level overrides them; in document order
        # within a level (the sort is stable), so that a later binding overrides an earlier one
        default: dict[tuple[str, str], Any] = {}
        for path, system_level, sets in sorted(self.bindings, key=lambda b: -len(b[0])):
            for s in sets:
                default.update(self.binding_values(s, path, system_level))
        result: dict[str, dict[tuple[str, str], Any]] = {"": default}
        names = {s.name for _, _, sets in self.bindings for s in sets}
        if len(names) == 1 and next(iter(names)):
            result[names.pop()] = dict(default)  # the default set, by the one name all its bindings carry
        return result

    def alternative_sets(self) -> dict[str, dict[tuple[str, str], Any]]:
        """libcosim's reading: first binding = default; ``NAME`` = first binding + bindings named NAME."""
        names: list[str] = []
        for _, _, sets in self.bindings:
            for s in sets:
                if s.name not in names:
                    names.append(s.name)
        default: dict[tuple[str, str], Any] = {}
        for path, system_level, sets in self.bindings:
            default.update(self.binding_values(sets[0], path, system_level))
        result: dict[str, dict[tuple[str, str], Any]] = {"": default}
        for name in names:
            merged = dict(default)
            for path, system_level, sets in self.bindings:
                for s in sets[1:]:
                    if s.name == name:
                        merged.update(self.binding_values(s, path, system_level))
            result[name] = merged
        return result


def _structure(system: System) -> tuple[Any, ...]:
    """What a variant must share with the default SSD to be read as a parameter set of it."""
    comps = tuple((name, str(c.source), c.step_multiple) for name, c in system.components.items())
    conns = tuple(sorted((c.source, c.target, c.factor, c.offset) for c in system.connections))
    return comps, conns


def read_variants(source: SspSource, system: System, reader: SsdReader) -> None:
    """Add the archive's root-level variant SSDs (``NAME.ssd``) to ``system.parameter_sets``.

    A variant that describes another system (other components, FMUs or connections) or does not
    read is not a parameter set; why is kept in ``system.unavailable_sets`` for the error message.
    """
    if source.ssd.name != SSD_NAME:
        return  # a bare .ssd named by the user: no variants around it
    for ssd in sorted(source.root.glob("*.ssd")):
        name = ssd.stem
        if ssd.name == SSD_NAME or name in system.parameter_sets:
            continue
        variant = SsdReader(SspSource(source.path, source.root, ssd, None), reader.binding_reading)
        variant.ssd_label = f"{source.path}/{ssd.name}"
        variant.fmus = reader.fmus  # the same FMU files: opened once
        try:
            other = variant.read()
        except InputError as exc:
            system.unavailable_sets[name] = f"its variant {ssd.name} does not read: {exc}"
            continue
        finally:
            for nested in variant.nested_sources:
                nested.close()
        if _structure(other) != _structure(system):
            system.unavailable_sets[name] = (f"its variant {ssd.name} describes another system (other "
                                             "components or connections): open that SSD itself")
            continue
        system.parameter_sets[name] = other.parameter_sets[""]


def read_ssd(source: SspSource, bindings: str = BINDINGS_SSP) -> System:
    """Read the SSD of ``source`` into a flattened :class:`~cosim.engine.system.System`.

    ``bindings``: how ``ParameterBindings`` are read, :data:`BINDINGS_SSP` (the standard) or
    :data:`BINDINGS_LIBCOSIM` (see the module docstring).
    """
    reader = SsdReader(source, bindings)
    try:
        system = reader.read()
        read_variants(source, system, reader)
    except BaseException:
        for nested in reader.nested_sources:
            nested.close()
        raise
    system.resources.append(source)
    system.resources.extend(reader.nested_sources)
    return system
