"""Open the unit a validation case names: an FMU file, a project unit, or a component of an SSP."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..engine.component import Unit
from ..errors import InputError
from .case import Case

REPO_DIR = Path(__file__).resolve().parent.parent.parent
BUILD_FMUS = REPO_DIR / "build" / "fmus"


def project_unit_fmu(unit: str) -> Path:
    """``build/fmus/<unit>.fmu``, (re)built from ``fmus/<unit>`` when it is missing or stale."""
    from ..export.fmu_build import FMUS_DIR, build_unit

    unit_dir = FMUS_DIR / unit
    if not (unit_dir / "fmu.py").is_file():
        raise InputError(f"unit {unit!r}: no such unit in {FMUS_DIR} (a folder with fmu.py)")
    return build_unit(unit_dir, BUILD_FMUS)


def open_case_unit(case: Case) -> tuple[Unit, dict[str, Any]]:
    """The case's unit, set up for nothing yet, and the parameter values its source brings."""
    from ..units.fmu_unit import FmuUnit

    source = case.unit
    if source.fmu is not None:
        from ..file_paths import input_file

        return FmuUnit(source.instance, input_file(source.fmu, f"{case.path}: unit.fmu", "FMU not found")), {}
    if source.unit is not None:
        return FmuUnit(source.instance, project_unit_fmu(source.unit)), {}
    assert source.ssp is not None
    return _ssp_component(case)


def _ssp_component(case: Case) -> tuple[Unit, dict[str, Any]]:
    """A component of an SSP system: its FMU, with the chosen parameter set's values for it."""
    from ..simulation import open_system

    source = case.unit
    assert source.ssp is not None
    ssp = Path(source.ssp)
    if not ssp.is_absolute() and (case.path.parent / ssp).exists():
        ssp = case.path.parent / ssp
    system, owned = open_system(ssp if ssp.exists() else source.ssp)
    component = system.components.get(source.instance)
    if component is None:
        names = ", ".join(system.components) or "none"
        if owned:
            system.close()
        raise InputError(f"{case.path}: system {source.ssp!r} has no component {source.instance!r} "
                         f"(components: {names})")
    parameters = {var: value for (inst, var), value in system.parameter_values(source.parameter_set).items()
                  if inst == source.instance}
    unit = _SystemBoundUnit(component.make_unit(), system if owned else None)
    return unit, parameters


class _SystemBoundUnit(Unit):
    """A unit that keeps its system's extraction folder alive until it is closed."""

    def __init__(self, unit: Unit, system: Any) -> None:
        self._unit, self._system = unit, system
        self.name = unit.name
        self.real_time = unit.real_time

    @property
    def variables(self) -> dict:
        return self._unit.variables

    @property
    def output_dependencies(self) -> dict[str, list[str]] | None:
        return self._unit.output_dependencies

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self._unit.setup(start_time, stop_time)

    def enter_initialization(self) -> None:
        self._unit.enter_initialization()

    def exit_initialization(self) -> None:
        self._unit.exit_initialization()

    def step(self, time: float, step_size: float) -> None:
        self._unit.step(time, step_size)

    def terminate(self) -> None:
        self._unit.terminate()

    def close(self) -> None:
        self._unit.close()
        if self._system is not None:
            self._system.close()
            self._system = None

    def get(self, names: Any) -> list[Any]:
        return self._unit.get(names)

    def set(self, values: dict[str, Any]) -> None:
        self._unit.set(values)

    def reader(self, names: Any) -> Any:
        return self._unit.reader(names)

    def writer(self, names: Any) -> Any:
        return self._unit.writer(names)
