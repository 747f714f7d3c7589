"""Open the unit a validation case names: an FMU file, a project unit, or a component of an SSP."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..component import Unit
from ..errors import InputError
from .case import Case

REPO_DIR = Path(__file__).resolve().parent.parent.parent
BUILD_FMUS = REPO_DIR / "build" / "fmus"


def project_unit_fmu(unit: str) -> Path:
    """``build/fmus/<unit>.fmu``, (re)built from ``fmus/<unit>`` when it is missing or stale."""
    from ..fmu_build import FMUS_DIR, build_unit

    unit_dir = FMUS_DIR / unit
    if not (unit_dir / "fmu.py").is_file():
        raise InputError(f"unit {unit!r}: no such unit in {FMUS_DIR} (a folder with fmu.py)")
    return build_unit(unit_dir, BUILD_FMUS)


def open_case_unit(case: Case) -> tuple[Unit, dict[str, Any]]:
    """The case's unit, set up for nothing yet, and the parameter values its source brings."""
    from ..fmu_unit import FmuUnit

    source = case.unit
    if source.fmu is not None:
        return FmuUnit(source.instance, source.fmu), {}
    if source.unit is not None:
        return FmuUnit(source.instance, project_unit_fmu(source.unit)), {}
    assert source.ssp is not None
    return _ssp_component(case)


def _ssp_component(case: Case) -> tuple[Unit, dict[str, Any]]:
    """A component of an SSP system: its FMU, with the chosen parameter set's values."""
    from ..fmu_unit import FmuUnit

    source = case.unit
    assert source.ssp is not None
    try:
        from ..simulation import load_system
    except ImportError as exc:  # pragma: no cover - depends on the engine version
        raise InputError(f"{case.path}: [unit] ssp needs the engine's SSP reader ({exc})") from None
    system = load_system(source.ssp, parameter_set=source.parameter_set)
    component = system.components.get(source.instance)
    if component is None:
        names = ", ".join(system.components) or "none"
        raise InputError(f"{case.path}: system {source.ssp!r} has no component {source.instance!r} "
                         f"(components: {names})")
    parameters = dict(component.parameters)
    return FmuUnit(source.instance, component.fmu_path), parameters
