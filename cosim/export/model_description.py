"""Complete the ``modelDescription.xml`` that pythonfmu writes, from a unit's ``VARIABLES``.

pythonfmu 0.7 leaves out what other FMI tools rely on.  :func:`patch_model_description`
adds, from the :class:`fmus.shell.Var` records of the unit (read from the staged class):

* ``UnitDefinitions`` with SI ``BaseUnit`` exponents (:mod:`cosim.si_units`) and a ``unit``
  on every ``Real``;
* descriptions on every variable;
* ``ModelStructure``: ``Outputs`` with ``dependencies``/``dependenciesKind`` from
  ``Var.depends_on`` (the inputs with direct feedthrough; ``dependencies=""`` means none),
  and ``InitialUnknowns`` (every output with ``initial="calculated"``, depending on its
  feedthrough inputs and on the exact parameters);
* ``DefaultExperiment`` from the class's ``DEFAULT_EXPERIMENT``;
* ``TypeDefinitions``: one ``SimpleType`` with an ``Enumeration`` of ``Item`` elements
  (values 1..n) per declared type of the unit's ``type="Enumeration"`` variables, which
  pythonfmu registers as ``Integer`` (the C API of an enumeration is ``fmi2Get/SetInteger``)
  and which become ``<Enumeration declaredType=...>`` variables here;
* a variability on every parameter, ``initial`` and ``start`` as the FMI 2.0 tables allow
  (no ``start`` on a calculated variable, none of ``initial`` on inputs);
* a GUID and no generation time stamp, so the file is a pure function of the sources.

The element order follows the FMI 2.0 schema (``fmi2ModelDescription.xsd``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from .. import si_units as unit_table

#: children of fmiModelDescription in schema order
_ROOT_ORDER = (
    "ModelExchange",
    "CoSimulation",
    "UnitDefinitions",
    "TypeDefinitions",
    "LogCategories",
    "DefaultExperiment",
    "VendorAnnotations",
    "ModelVariables",
    "ModelStructure",
)


class ModelDescriptionError(ValueError):
    """The unit's VARIABLES and the model description do not agree, or a unit is bad."""


@dataclass(frozen=True)
class ScalarRecord:
    """One FMI scalar of a unit, as the patcher needs it (from a ``Var`` element)."""

    name: str
    base: str
    causality: str
    variability: str
    type: str
    unit: str
    description: str
    depends_on: tuple[str, ...]
    #: Enumeration only: declared type name, item names (values 1..n) and item descriptions
    type_name: str = ""
    items: tuple[str, ...] = ()
    item_descriptions: tuple[str, ...] = ()
    #: FMI min / max of a Real (None: none declared)
    minimum: float | None = None
    maximum: float | None = None
    #: the unit's start value (``Var.start`` of this element)
    start: Any = None

    @property
    def xml_tag(self) -> str:
        """The element pythonfmu writes for this scalar (an Enumeration is registered as Integer)."""
        return "Integer" if self.type == "Enumeration" else self.type


def scalar_records(variables: Iterable[Any]) -> list[ScalarRecord]:
    """Expand ``Var`` records (duck-typed: staged copies are a different class) to scalars."""
    records: list[ScalarRecord] = []
    for var in variables:
        for index, scalar in enumerate(var.scalar_names()):
            unit = var.unit_of(index) if var.type == "Real" else ""
            if var.type == "Real":
                try:
                    unit_table.parse(unit)
                except unit_table.UnitError as exc:
                    raise ModelDescriptionError(f"variable {scalar!r}: {exc}") from None
            records.append(
                ScalarRecord(
                    name=scalar,
                    base=var.name,
                    causality=var.causality,
                    variability=var.resolved_variability(),
                    type=var.type,
                    unit=unit or "1",
                    description=var.description or "",
                    depends_on=tuple(var.depends_on),
                    start=var.start_of(index),
                    **_enumeration_fields(var),
                    **_bounds(var, index),
                )
            )
    return records


def _bounds(var: Any, index: int) -> dict[str, Any]:
    """min / max of element ``index`` of a Real ``Var`` (older staged copies have none)."""
    bound_of = getattr(var, "bound_of", None)
    if var.type != "Real" or bound_of is None:
        return {}
    lo, hi = bound_of(index)
    return {"minimum": None if lo is None else float(lo), "maximum": None if hi is None else float(hi)}


def _enumeration_fields(var: Any) -> dict[str, Any]:
    if var.type != "Enumeration":
        return {}
    return {"type_name": var.type_name(), "items": tuple(var.item_names()),
            "item_descriptions": tuple(var.item_descriptions())}


def _type_definitions(records: Sequence[ScalarRecord], variable_names: set[str]) -> ET.Element | None:
    """``TypeDefinitions`` for the Enumeration scalars (FMI 2.0 section 2.2.3): one ``SimpleType``
    per declared type, its ``Item`` values 1..n; a type name must differ from every variable name."""
    types: dict[str, ScalarRecord] = {}
    for r in records:
        if r.type != "Enumeration":
            continue
        seen = types.setdefault(r.type_name, r)
        if seen.items != r.items:
            raise ModelDescriptionError(f"variables {seen.name!r} and {r.name!r} declare type "
                                        f"{r.type_name!r} with different items")
        if r.type_name in variable_names:
            raise ModelDescriptionError(f"variable {r.name!r}: the type name {r.type_name!r} is also a "
                                        "variable name (FMI 2.0 forbids it)")
    if not types:
        return None
    node = ET.Element("TypeDefinitions")
    for name in sorted(types):
        r = types[name]
        simple = ET.SubElement(node, "SimpleType", {"name": name, "description": f"choices of {r.base}"})
        enumeration = ET.SubElement(simple, "Enumeration")
        for value, (item, text) in enumerate(zip(r.items, r.item_descriptions, strict=True), start=1):
            attrs = {"name": item, "value": str(value)}
            if text:
                attrs["description"] = text
            ET.SubElement(enumeration, "Item", attrs)
    return node


def _format_number(value: float) -> str:
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _unit_definitions(units_used: Sequence[str]) -> ET.Element:
    node = ET.Element("UnitDefinitions")
    for name in sorted(set(units_used)):
        unit = ET.SubElement(node, "Unit", {"name": name})
        ET.SubElement(unit, "BaseUnit", unit_table.parse(name).base_unit_attributes())
    return node


def _reorder_root(root: ET.Element) -> None:
    children = list(root)
    rank = {tag: i for i, tag in enumerate(_ROOT_ORDER)}
    children.sort(key=lambda el: rank.get(el.tag, len(rank)))
    for child in list(root):
        root.remove(child)
    root.extend(children)


def patch_model_description(
    xml_text: bytes | str,
    variables: Iterable[Any],
    *,
    guid: str,
    default_experiment: tuple[float, float, float] | None,
    description: str | None = None,
    generation_tool: str | None = None,
    cosimulation_options: dict[str, bool] | None = None,
) -> bytes:
    """Return the completed ``modelDescription.xml`` (UTF-8 bytes, indented, deterministic)."""
    root = ET.fromstring(xml_text)
    if root.tag != "fmiModelDescription" or root.get("fmiVersion") != "2.0":
        raise ModelDescriptionError("not an FMI 2.0 model description")
    records = scalar_records(variables)
    by_name = {r.name: r for r in records}

    # -- root attributes -----------------------------------------------------
    root.set("guid", guid)
    root.attrib.pop("generationDateAndTime", None)
    if generation_tool:
        root.set("generationTool", generation_tool)
    if description:
        root.set("description", description)

    cosim_node = root.find("CoSimulation")
    if cosim_node is None:
        raise ModelDescriptionError("no CoSimulation element")
    for option, value in (cosimulation_options or {}).items():
        cosim_node.set(option, "true" if value else "false")

    # -- model variables -----------------------------------------------------
    model_variables = root.find("ModelVariables")
    if model_variables is None:
        raise ModelDescriptionError("no ModelVariables element")
    index_of: dict[str, int] = {}
    units_used: list[str] = []
    for index, sv in enumerate(model_variables.findall("ScalarVariable"), start=1):
        name = sv.get("name", "")
        index_of[name] = index
        record = by_name.get(name)
        if record is None:
            raise ModelDescriptionError(f"variable {name!r} is registered but not in VARIABLES")
        type_node = next(iter(sv), None)
        if type_node is None or type_node.tag != record.xml_tag:
            raise ModelDescriptionError(f"variable {name!r}: type in XML differs from VARIABLES")
        if record.type == "Enumeration":
            type_node.tag = "Enumeration"
            start = type_node.attrib.pop("start", None)
            type_node.attrib.clear()
            type_node.set("declaredType", record.type_name)
            if start is not None:
                type_node.set("start", start)
        if record.description:
            sv.set("description", record.description)
        sv.set("causality", record.causality)
        sv.set("variability", record.variability)
        if record.causality == "parameter":
            sv.set("initial", "exact")
        elif record.causality == "input":
            sv.attrib.pop("initial", None)
        if sv.get("initial") == "calculated":
            type_node.attrib.pop("start", None)
        elif record.causality in ("input", "parameter") and type_node.get("start") is None:
            raise ModelDescriptionError(f"variable {name!r} needs a start value")
        if record.type == "Real":
            type_node.set("unit", record.unit)
            units_used.append(record.unit)
            if record.minimum is not None:
                type_node.set("min", _format_number(record.minimum))
            if record.maximum is not None:
                type_node.set("max", _format_number(record.maximum))
            if type_node.get("start") is not None and isinstance(record.start, (int, float)):
                # pythonfmu writes 16 digits; the shell starts from this text (FMI 2.0: the start value
                # is the value after instantiation), so it is the exact double
                type_node.set("start", _format_number(record.start))
    missing = sorted(set(by_name) - set(index_of))
    if missing:
        raise ModelDescriptionError(f"variables in VARIABLES but not registered: {', '.join(missing)}")

    # -- unit and type definitions, default experiment -------------------------
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    if units_used:
        root.append(_unit_definitions(units_used))
    for old in root.findall("TypeDefinitions"):
        root.remove(old)
    type_definitions = _type_definitions(records, set(index_of))
    if type_definitions is not None:
        root.append(type_definitions)
    for old in root.findall("DefaultExperiment"):
        root.remove(old)
    if default_experiment is not None:
        start, stop, step = default_experiment
        root.append(
            ET.Element(
                "DefaultExperiment",
                {
                    "startTime": _format_number(start),
                    "stopTime": _format_number(stop),
                    "stepSize": _format_number(step),
                },
            )
        )

    # -- model structure -----------------------------------------------------
    inputs_by_base: dict[str, list[str]] = {}
    for r in records:
        if r.causality == "input":
            inputs_by_base.setdefault(r.base, []).append(r.name)
    exact_parameters = [r.name for r in records if r.causality == "parameter"]
    structure = root.find("ModelStructure")
    if structure is not None:
        root.remove(structure)
    structure = ET.Element("ModelStructure")
    outputs = [r for r in records if r.causality == "output"]
    initial_unknowns: list[tuple[ScalarRecord, list[str]]] = []
    if outputs:
        outputs_node = ET.SubElement(structure, "Outputs")
        for r in sorted(outputs, key=lambda r: index_of[r.name]):
            feedthrough: list[str] = []
            for base in r.depends_on:
                if base not in inputs_by_base:
                    raise ModelDescriptionError(
                        f"output {r.name!r}: depends_on names {base!r}, which is not an input"
                    )
                feedthrough.extend(inputs_by_base[base])
            deps = sorted({index_of[n] for n in feedthrough})
            attrs = {"index": str(index_of[r.name]), "dependencies": " ".join(map(str, deps))}
            if deps:
                attrs["dependenciesKind"] = " ".join("dependent" for _ in deps)
            ET.SubElement(outputs_node, "Unknown", attrs)
            sv_initial = model_variables[index_of[r.name] - 1].get("initial")
            if sv_initial in ("calculated", "approx"):
                initial_unknowns.append((r, feedthrough))
    if initial_unknowns:
        node = ET.SubElement(structure, "InitialUnknowns")
        for r, feedthrough in initial_unknowns:
            deps = sorted({index_of[n] for n in feedthrough + exact_parameters})
            attrs = {"index": str(index_of[r.name]), "dependencies": " ".join(map(str, deps))}
            if deps:
                attrs["dependenciesKind"] = " ".join("dependent" for _ in deps)
            ET.SubElement(node, "Unknown", attrs)
    root.append(structure)

    _reorder_root(root)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def enumerations_as_integers(xml_text: bytes | str) -> bytes:
    """The model description with every ``Enumeration`` variable declared as an ``Integer`` of the
    same value reference, start and range (``min``/``max`` from the items), and no longer needed
    ``TypeDefinitions`` entries removed; the item names go into the variable's description.

    For FMI hosts that ignore Enumeration variables (libcosim 0.x, its issue #246): the C calls
    of an enumeration are ``fmi2Get/SetInteger`` on the same value reference, so the binary is
    unchanged and such a host then sets the variables by their integer value.
    """
    root = ET.fromstring(xml_text)
    types = root.find("TypeDefinitions")
    items: dict[str, list[tuple[str, int]]] = {}
    if types is not None:
        for simple in types.findall("SimpleType"):
            enumeration = simple.find("Enumeration")
            if enumeration is not None:
                items[simple.get("name", "")] = [(i.get("name", ""), int(i.get("value", "0")))
                                                 for i in enumeration.findall("Item")]
    model_variables = root.find("ModelVariables")
    used: set[str] = set()
    for sv in model_variables.findall("ScalarVariable") if model_variables is not None else []:
        node = sv.find("Enumeration")
        if node is None:
            continue
        declared = node.get("declaredType", "")
        choices = items.get(declared, [])
        node.tag = "Integer"
        node.attrib.pop("declaredType", None)
        node.attrib.pop("quantity", None)
        if choices:
            values = [v for _, v in choices]
            node.set("min", node.get("min", str(min(values))))
            node.set("max", node.get("max", str(max(values))))
            listing = ", ".join(f"{v} = {n}" for n, v in choices)
            text = sv.get("description", "")
            sv.set("description", f"{text} ({listing})" if text else listing)
        used.add(declared)
    if types is not None:
        for simple in list(types.findall("SimpleType")):
            if simple.find("Enumeration") is not None:
                types.remove(simple)
        if not len(types):
            root.remove(types)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
