"""The thin PythonFMU3 shell: a unit of ``fmus/`` as an FMI 3.0 co-simulation slave.

The unit's FMI 2.0 class (``fmus/<unit>/fmu.py``, on :class:`..shell.ShellSlave`) stays the one place
where its interface (``VARIABLES``) and its model (``make_model``) are declared.  This shell holds one
instance of that class and exposes its variables through PythonFMU3:

* a vector ``Var`` (``phi1_hat`` of size 5) becomes one FMI 3.0 array variable with a ``Dimension``,
  not the FMI 2.0 structured scalars ``phi1_hat[1]`` ..;
* Real is ``Float64``, Integer ``Int32``, Boolean and String as they are, an Enumeration an FMI 3.0
  ``Enumeration`` of a declared ``EnumerationType`` (items 1, 2, ..);
* every get, set, step and FMU-state call goes to the FMI 2.0 instance's own getters, setters,
  ``do_step`` and state methods, so both FMUs run the very same Python code on the same values.

The builder (``cosim/export/fmu3_build``) adds what PythonFMU3 leaves out of the model description
(unit definitions, output dependencies, a reproducible instantiation token).

This module sits in its own folder (not beside ``fmus/shell.py``): every FMI 2.0 FMU bundles the
top-level modules of ``fmus/``, and a new file there would change every FMI 2.0 FMU's content hash.
"""

from __future__ import annotations

from typing import Any

from pythonfmu3 import (
    Boolean,
    DefaultExperiment,
    Dimension,
    Enumeration,
    EnumerationType,
    Float64,
    Fmi3Causality,
    Fmi3Initial,
    Fmi3Slave,
    Fmi3Status,
    Fmi3StepResult,
    Fmi3Variability,
    Int32,
    String,
)

from ..shell import ShellSlave, Var

_TYPES = {"Real": Float64, "Integer": Int32, "Boolean": Boolean, "String": String}
#: pythonfmu (FMI 2.0) status names -> FMI 3.0 status
_STATUS = {s.name: s for s in Fmi3Status}


class _Enumeration(Enumeration):
    """PythonFMU3 0.3.4's ``get_int64``/``set_int64`` ask every Int64 or Enumeration for its dimensions and
    size; its scalar Enumeration has neither (an AttributeError at the first get)."""

    dimensions: tuple[Any, ...] = ()

    def size(self, _vars: Any) -> int:
        return 1


class Shell3Slave(Fmi3Slave):
    """Base of every FMI 3.0 unit class: set ``UNIT`` to the unit's FMI 2.0 class."""

    UNIT: type[ShellSlave]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        unit = self.UNIT
        self.unit = inner = unit(instance_name=kwargs["instance_name"], resources=kwargs.get("resources"))
        inner.log = self._inner_log  # the FMI 2.0 instance's messages reach this FMU's logger
        self.description = getattr(unit, "description", None)
        self.author = getattr(unit, "author", None)
        self.license = getattr(unit, "license", None)
        experiment = getattr(unit, "DEFAULT_EXPERIMENT", None)
        if experiment:
            start, stop, step = experiment
            self.default_experiment = DefaultExperiment(start_time=start, stop_time=stop, step_size=step)
        # FMI 3.0 asks for exactly one independent variable
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous, unit="s",
                                       description="simulation time", getter=lambda: inner._time),
                               nested=False)
        for var in unit.VARIABLES:
            self.register_variable(self._make_variable(var), nested=False, var_type=self._enum_type(var))

    def _inner_log(self, msg: str, status: Any = None, category: str | None = None,
                   debug: Any = None) -> None:
        level = _STATUS.get(getattr(status, "name", "ok"), Fmi3Status.ok)
        self.log(msg, status=level, category=category, debug=bool(debug))

    # -- registration -------------------------------------------------------------------------
    @staticmethod
    def _enum_type(var: Var) -> Any:
        if var.type != "Enumeration":
            return None
        declared = EnumerationType(var.type_name(), values=())
        for value, (name, text) in enumerate(zip(var.item_names(), var.item_descriptions(), strict=True), 1):
            declared.add_value(name=name, value=value, description=text)
        return declared

    def _make_variable(self, var: Var) -> Any:
        inner = self.unit
        getters = [inner._getter(var, i) for i in range(max(var.size, 1))]
        setters = [inner._setter(var, i) for i in range(max(var.size, 1))]
        if var.size == 0:
            getter, setter = getters[0], setters[0]
        else:
            def getter() -> list[Any]:
                return [get() for get in getters]

            def setter(values: Any) -> None:
                for set_, value in zip(setters, values, strict=True):
                    set_(value)
        kwargs: dict[str, Any] = dict(
            causality=Fmi3Causality[var.causality],
            variability=Fmi3Variability[var.resolved_variability()],
            description=var.description or None,
            getter=getter,
            setter=setter,
        )
        if var.causality in ("output", "local"):
            kwargs["initial"] = Fmi3Initial.calculated
        if var.type == "Enumeration":
            return _Enumeration(var.name, **kwargs)
        if var.size:
            kwargs["dimensions"] = [Dimension(start=str(var.size))]
        if var.type == "Real":
            units = {var.unit_of(i) for i in range(max(var.size, 1))}
            # an FMI 3.0 array has one unit: one of mixed units (phi1_hat) has none, its description
            # names its elements
            if len(units) == 1:
                kwargs["unit"] = units.pop()
        return _TYPES[var.type](var.name, **kwargs)

    # -- life cycle: the FMI 2.0 instance's ------------------------------------------------------
    def setup_experiment(self, start_time: float) -> None:
        self.unit.setup_experiment(start_time, None, None)

    def enter_initialization_mode(self) -> None:
        self.unit.enter_initialization_mode()

    def exit_initialization_mode(self) -> None:
        self.unit.exit_initialization_mode()

    def do_step(self, current_time: float, step_size: float) -> Fmi3StepResult:
        if self.unit.do_step(current_time, step_size):
            return Fmi3StepResult()
        return Fmi3StepResult(status=Fmi3Status.discard)  # as pythonfmu maps an FMI 2.0 False

    def terminate(self) -> None:
        self.unit.terminate()

    def _get_fmu_state(self) -> dict[str, Any]:
        return self.unit._get_fmu_state()

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self.unit._set_fmu_state(state)

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return ShellSlave._fmu_state_to_bytes(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return ShellSlave._fmu_state_from_bytes(state)
