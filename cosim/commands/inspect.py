"""``cosim inspect SYSTEM|FMU``: units, variables, connections and parameter sets.

Without ``--all``: an FMU's model data, its variables (inputs, outputs, parameters,
calculated parameters; an Enumeration's start value by item name), the allowed
values of every Enumeration and the output dependencies; a system's components
with the same variable tables, connections, step order, the default parameter
values and, per named set, the values that differ from the default.

``--all`` adds: local variables; per FMU its capability flags (state
get/set/serialize, variable step size, ...), unit definitions (SI base units)
and initial unknowns with their dependencies; per component of a system its
FMU's identity (GUID, generator) and those sections; and every named parameter
set in full (every value it applies, not only the differences).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import InputError
from .parameter_options import add_parameter_options


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "inspect", help="show the units, variables, connections and parameter sets of an SSP or FMU",
        description="Show an SSP system (components, their variables, connections, parameter sets, default "
                    "experiment) or a single FMU (variables with causality, variability, unit, start, "
                    "description and output dependencies).")
    p.add_argument("target", help="SSP archive/folder, bundled system name, or .fmu file")
    p.add_argument("--all", action="store_true",
                   help="also list local variables, FMU capabilities, unit definitions, initial unknowns "
                        "and every parameter set in full")
    add_parameter_options(p, with_set=False)
    p.set_defaults(func=inspect_command)


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def value_text(var: Any, value: Any) -> str:
    """A value for display; an Enumeration's as ``circle (2)``."""
    items = getattr(var, "items", ()) if var is not None else ()
    if items and getattr(var, "type", "") == "Enumeration":
        name = var.item_name(value)
        if name is not None:
            return f"{name} ({value})"
    return _fmt(value)


def variable_table(variables: dict[str, Any], show_all: bool) -> list[str]:
    rows = [("name", "causality", "variability", "type", "unit", "start", "description")]
    for var in variables.values():
        if var.causality == "local" and not show_all:
            continue
        rows.append((var.name, var.causality, var.variability, var.type, var.unit or "",
                     value_text(var, var.start), var.description))
    widths = [max(len(r[i]) for r in rows) for i in range(6)]
    return ["  ".join(c.ljust(w) for c, w in zip(r[:6], widths, strict=True)) + "  " + r[6] for r in rows]


def enumeration_lines(variables: dict[str, Any]) -> list[str]:
    """The allowed values of every Enumeration variable (name = FMI value)."""
    found = [v for v in variables.values() if v.type == "Enumeration" and getattr(v, "items", ())]
    if not found:
        return []
    lines = ["enumerations (allowed values: item name = value; --set and SSV files take the name):"]
    for var in found:
        lines.append(f"  {var.name}: " + ", ".join(f"{n} = {v}" for n, v in var.items))
    return lines


def fmu_details(fmu: Any) -> list[str]:
    """What ``--all`` adds for one FMU: capabilities, unit definitions, initial unknowns."""
    md = fmu.model_description
    cs = md.coSimulation
    flags = ("canHandleVariableCommunicationStepSize", "canInterpolateInputs", "canGetAndSetFMUstate",
             "canSerializeFMUstate", "providesDirectionalDerivative", "needsExecutionTool",
             "canBeInstantiatedOnlyOncePerProcess", "canNotUseMemoryManagementFunctions")
    lines = ["co-simulation capabilities: " + ", ".join(
        f"{flag}={'true' if getattr(cs, flag, False) else 'false'}" for flag in flags)]
    lines.append(f"maxOutputDerivativeOrder: {getattr(cs, 'maxOutputDerivativeOrder', 0)}")
    units = list(md.unitDefinitions or [])
    lines.append(f"unit definitions ({len(units)}):")
    for unit in units:
        base = unit.baseUnit
        exps = []
        if base is not None:
            for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                if getattr(base, key, 0):
                    exps.append(f"{key}^{getattr(base, key)}")
            if getattr(base, "factor", 1.0) != 1.0:
                exps.append(f"factor {base.factor:g}")
            if getattr(base, "offset", 0.0) != 0.0:
                exps.append(f"offset {base.offset:g}")
        lines.append(f"  {unit.name}: {' '.join(exps) or '1'}")
    unknowns = list(md.initialUnknowns or [])
    lines.append(f"initial unknowns ({len(unknowns)}):")
    for u in unknowns:
        deps = u.dependencies
        text = "all variables (undeclared)" if deps is None else (", ".join(d.name for d in deps) or "(none)")
        if deps is not None and len(deps) > 6:
            text = ", ".join(d.name for d in deps[:6]) + f", ... {len(deps)} in all"
        lines.append(f"  {u.variable.name} <- {text}")
    return lines


def inspect_fmu(path: Path, show_all: bool) -> list[str]:
    from ..units.fmu_unit import FmuFile

    fmu = FmuFile(path)
    try:
        md = fmu.model_description
        lines = [f"FMU {path}",
                 f"  model: {md.modelName} (identifier {fmu.model_identifier}, FMI {md.fmiVersion})",
                 f"  description: {md.description or ''}", f"  GUID: {md.guid}",
                 f"  generated by: {md.generationTool or '?'}"]
        exp = md.defaultExperiment
        if exp is not None:
            lines.append(f"  default experiment: start {exp.startTime} stop {exp.stopTime} "
                         f"step {exp.stepSize}")
        lines.append("  variables:")
        lines += ["    " + row for row in variable_table(fmu.variables, show_all)]
        lines += ["  " + row for row in enumeration_lines(fmu.variables)]
        if show_all:
            lines += ["  " + row for row in fmu_details(fmu)]
        deps = fmu.output_dependencies
        lines.append("  output dependencies (direct feedthrough):")
        if deps is None:
            lines.append("    unknown (every output assumed to depend on every input)")
        else:
            for out in (v.name for v in fmu.variables.values() if v.causality == "output"):
                ins = deps.get(out)
                lines.append(f"    {out} <- {', '.join(ins) if ins else '(states only)'}"
                             if ins is not None else f"    {out} <- all inputs (undeclared)")
        return lines
    finally:
        fmu.cleanup()


def step_order(system: Any) -> str:
    """The Gauss-Seidel order of the units, or why there is none."""
    from ..engine.master import Master
    from ..errors import CosimError

    units = {}
    try:
        units = {name: comp.make_unit() for name, comp in system.components.items()}
        step = system.experiment.step_size or 1e-3
        return " -> ".join(Master(system, units, step).order)
    except CosimError as exc:
        return f"none ({exc})"
    finally:
        for unit in units.values():
            unit.close()


def _variable(system: Any, instance: str, name: str) -> Any:
    fmu = getattr(system.components.get(instance), "fmu", None)
    return fmu.variables.get(name) if fmu is not None else None


def _unit_suffix(system: Any, instance: str, name: str) -> str:
    """' [unit]' of a component variable (its FMU's unit, which bound values are converted to)."""
    unit = getattr(_variable(system, instance, name), "unit", None)
    return f" [{unit}]" if unit else ""


def _value_line(system: Any, instance: str, name: str, value: Any) -> str:
    var = _variable(system, instance, name)
    return f"    {instance}.{name} = {value_text(var, value)}{_unit_suffix(system, instance, name)}"


def system_start_lines(comp: Any) -> list[str]:
    """Where a system's FMU (``resources/<unit>.fmu`` of a bundled SSP: the unit's FMU with the system's
    start values, :mod:`cosim.export.system_fmu`) differs from the unit's own ``build/fmus/<unit>.fmu``
    of the same build (the same build stamp); [] for any other FMU."""
    import zipfile

    from ..export.system_fmu import start_differences
    from ..export.systems import BUILD_DIR

    source = Path(str(comp.source))
    unit = comp.fmu.model_description.coSimulation.modelIdentifier
    unit_fmu = BUILD_DIR / "fmus" / f"{unit}.fmu"
    try:
        if not source.is_file() or not unit_fmu.is_file() or source.resolve() == unit_fmu.resolve():
            return []
        with zipfile.ZipFile(source) as a, zipfile.ZipFile(unit_fmu) as b:
            if a.comment != b.comment:  # another build of the unit
                return []
        differences = start_differences(unit_fmu.read_bytes(), source.read_bytes())
    except (OSError, zipfile.BadZipFile):
        return []
    if not differences:
        return [f"start values: those of the unit's FMU {unit_fmu}"]
    lines = [f"start values that differ from the unit's FMU {unit_fmu} ({len(differences)}: unit -> system):"]
    lines += [f"  {name}: {mine} -> {theirs}" for name, (mine, theirs) in differences.items()]
    return lines


def inspect_system(target: str, show_all: bool, bindings: str = "ssp") -> list[str]:
    from ..simulation import open_system

    system, owned = open_system(target, bindings)
    try:
        exp = system.experiment
        lines = [f"system {system.name}" + (f": {system.description}" if system.description else ""),
                 f"  source: {system.path}",
                 f"  default experiment: start {exp.start_time} stop {exp.stop_time} step {exp.step_size}",
                 f"  components ({len(system.components)}):"]
        for name, comp in system.components.items():
            source = comp.source.name if comp.source else "(python unit)"
            multiple = f", steps every {comp.step_multiple} macro steps" if comp.step_multiple > 1 else ""
            lines.append(f"    {name}: {source}{multiple}")
            if comp.fmu is not None:
                lines += ["      " + row for row in variable_table(comp.fmu.variables, show_all)]
                lines += ["      " + row for row in enumeration_lines(comp.fmu.variables)]
                lines += ["      " + row for row in system_start_lines(comp)]
                if show_all:
                    md = comp.fmu.model_description
                    lines.append(f"      FMU: {md.modelName}, GUID {md.guid}, generated by "
                                 f"{md.generationTool or '?'}")
                    lines += ["      " + row for row in fmu_details(comp.fmu)]
        lines.append(f"  connections ({len(system.connections)}):")
        lines += [f"    {c}" for c in system.connections]
        lines.append(f"  gauss-seidel step order: {step_order(system)}")
        default = system.parameter_sets.get("", {})
        lines.append(f"  default parameter values ({len(default)}):")
        lines += [_value_line(system, i, v, x) for (i, v), x in default.items()]
        for set_name in system.parameter_set_names:
            values = system.parameter_sets[set_name]
            changed = {k: v for k, v in values.items() if default.get(k) != v}
            if show_all:
                lines.append(f"  parameter set {set_name!r} ({len(values)} values, {len(changed)} differ "
                             "from the default, marked *):")
                lines += [_value_line(system, i, v, x) + (" *" if (i, v) in changed else "")
                          for (i, v), x in values.items()]
                continue
            lines.append(f"  parameter set {set_name!r} ({len(changed)} values differ from the default):")
            lines += [_value_line(system, i, v, x) for (i, v), x in changed.items()]
        for set_name, why in system.unavailable_sets.items():
            lines.append(f"  not a parameter set: {set_name!r}: {why}")
        return lines
    finally:
        if owned:
            system.close()


def inspect_command(args: argparse.Namespace) -> int:
    target = Path(args.target)
    if target.suffix.lower() == ".fmu" or (target.is_dir() and (target / "modelDescription.xml").is_file()):
        if not target.exists():
            raise InputError(f"{target}: no such FMU")
        lines = inspect_fmu(target, args.all)
    else:
        lines = inspect_system(args.target, args.all, args.parameter_bindings)
    print("\n".join(lines))
    return 0
