"""The thin pythonfmu shell every unit of ``fmus/`` is built on.

A unit declares its interface once, as a tuple of :class:`Var` records, and
supplies a plain model object (the equations, importable and testable without
an FMU).  This module turns that into an FMI 2.0 co-simulation slave:

* every variable is registered with pythonfmu (vector ``q`` of size 3 becomes
  the structured scalars ``q[1]``, ``q[2]``, ``q[3]``);
* the builder (``cosim/export/fmu_build``) reads the same records to add what
  pythonfmu leaves out of ``modelDescription.xml``: units, descriptions,
  output dependencies, ``InitialUnknowns``;
* the model is (re)built from the parameter values when the first output is
  asked for or the first step is taken, so ``__init__`` stays cheap;
* outputs are computed lazily: setting an input marks them stale, and the next
  get recomputes them (direct feedthrough works in initialization mode and
  between steps, as a Gauss-Seidel master needs);
* the FMU state (``fmi2GetFMUstate``) holds the registered values *and* the
  model's hidden state, so get/set state really restores a unit.

Run-time needs: the standard library, pythonfmu (bundled into every FMU by
pythonfmu itself) and numpy at most.  Only relative imports inside ``fmus/``:
the builder bundles this package under a unique name per FMU.
"""

from __future__ import annotations

import base64
import copy
import os
import pickle
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from operator import itemgetter
from typing import Any, Protocol

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability
from pythonfmu.enums import Fmi2Initial, Fmi2Status
from pythonfmu.variables import Boolean, Integer, Real, String

# an Enumeration is an FMI Integer on the wire (fmi2Get/SetInteger): pythonfmu registers it as an
# Integer and the builder declares it in TypeDefinitions (cosim/export/model_description)
_TYPES = {"Real": Real, "Integer": Integer, "Boolean": Boolean, "String": String, "Enumeration": Integer}
_INF = float("inf")
_CAST = {"Real": float, "Integer": int, "Boolean": bool, "String": str, "Enumeration": int}


@dataclass(frozen=True)
class Var:
    """One variable of a unit's interface.

    ``size`` 0 is a scalar; ``size`` n > 0 is a vector exposed as the FMI
    structured names ``name[1]`` .. ``name[n]``.  ``unit`` is a unit string
    understood by :mod:`cosim.si_units` (``"rad"``, ``"N.m"``, ``"kg.m2"``,
    ``"1"`` ...), or a tuple with one unit per vector element.
    ``depends_on`` (outputs only) names the inputs with direct feedthrough
    to this output; an empty tuple means the output depends on states only.

    ``type="Enumeration"`` is a parameter with a fixed set of choices:
    ``items`` names them, in the order of their FMI values 1, 2, ... (or
    ``(name, description)`` pairs), ``start`` is an item name, and the model
    receives the item *name* (a str) in ``make_model``'s parameters, as for a
    String parameter.  Other FMI tools see an ``Enumeration`` variable of the
    declared type ``enum_type`` (default: the name in CamelCase) and offer
    the item names.
    """

    name: str
    causality: str  # "input" | "output" | "parameter" | "local"
    unit: str | tuple[str, ...] = "1"
    description: str = ""
    start: Any = 0.0
    size: int = 0
    type: str = "Real"
    variability: str | None = None  # default: parameter -> fixed, others continuous/discrete
    depends_on: tuple[str, ...] = ()
    items: tuple[str | tuple[str, str], ...] = ()
    enum_type: str = ""
    #: FMI ``min``/``max`` of a Real (a tuple: one per vector element; None: no bound)
    minimum: float | tuple[float, ...] | None = None
    maximum: float | tuple[float, ...] | None = None
    #: a Real parameter for which +-inf is a value ("inf: no limit", "inf: off"); every other Real
    #: parameter is a physical quantity and must be finite (checked before the model is built)
    infinite: bool = False

    def __post_init__(self) -> None:
        if self.type != "Enumeration":
            if self.items:
                raise ValueError(f"variable {self.name!r}: items need type='Enumeration'")
            return
        names = self.item_names()
        if not names or len(set(names)) != len(names) or not all(n and n == n.strip() for n in names):
            raise ValueError(f"variable {self.name!r}: an Enumeration needs distinct, non-empty item names")
        if self.size or self.causality != "parameter":
            raise ValueError(f"variable {self.name!r}: an Enumeration is a scalar parameter")
        self.item_value(self.start)  # the start value must be an item

    # -- enumerations -----------------------------------------------------------
    def item_names(self) -> tuple[str, ...]:
        return tuple(i if isinstance(i, str) else i[0] for i in self.items)

    def item_descriptions(self) -> tuple[str, ...]:
        return tuple("" if isinstance(i, str) else i[1] for i in self.items)

    def type_name(self) -> str:
        """The declared type of an Enumeration (``mz_angle_unit`` -> ``MzAngleUnit``)."""
        return self.enum_type or "".join(part.capitalize() for part in self.name.split("_"))

    def item_value(self, value: Any) -> int:
        """FMI value (1 = first item) of an item name or of an item's value."""
        names = self.item_names()
        if isinstance(value, str):
            if value.strip() in names:
                return names.index(value.strip()) + 1
        elif isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= len(names):
            return value
        raise ValueError(f"{self.name} = {value!r} is not one of {self.choices()}")

    def item_name(self, value: int) -> str:
        names = self.item_names()
        if isinstance(value, int) and 1 <= value <= len(names):
            return names[value - 1]
        raise ValueError(f"{self.name} = {value!r} is not one of {self.choices()}")

    def choices(self) -> str:
        return ", ".join(f"{i} {n!r}" for i, n in enumerate(self.item_names(), start=1))

    def scalar_names(self) -> list[str]:
        if self.size == 0:
            return [self.name]
        return [f"{self.name}[{i}]" for i in range(1, self.size + 1)]

    def unit_of(self, index: int) -> str:
        """Unit of element ``index`` (0-based; 0 for a scalar)."""
        if isinstance(self.unit, tuple):
            return self.unit[index]
        return self.unit

    def bound_of(self, index: int) -> tuple[float | None, float | None]:
        """(min, max) of element ``index`` (None: unbounded)."""
        lo, hi = self.minimum, self.maximum
        return (lo[index] if isinstance(lo, tuple) else lo), (hi[index] if isinstance(hi, tuple) else hi)

    def start_of(self, index: int) -> Any:
        if isinstance(self.start, (list, tuple)):
            return self.start[index]
        return self.start

    def resolved_variability(self) -> str:
        if self.variability is not None:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


class Model(Protocol):
    """What a unit's plain model object offers the shell.

    ``inputs`` maps base names to values (a float, or a list for a vector).
    ``outputs`` returns every output (and local) by base name at time ``t``
    for the given inputs (direct feedthrough allowed); ``step`` advances the
    model's states from ``t`` to ``t + dt`` with the inputs held constant.
    """

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]: ...

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None: ...


class TunableModel(Model, Protocol):
    """A model with ``variability="tunable"`` parameters also offers ``retune``: the new values (by base
    name, tunable parameters only) take effect from the next ``outputs``/``step`` on, the states kept.
    It returns the model to use from then on (itself, changed, or a new object holding its states) and
    raises ``ValueError`` for a value the model refuses."""

    def retune(self, params: dict[str, Any]) -> Model: ...


class UnitStepError(RuntimeError):
    """Raised by a model when a step cannot be completed (bad input, blow-up)."""


class OutputsError(RuntimeError):
    """Computing the outputs after a fused step (:meth:`ShellSlave.prepare_step`) failed."""


class ShellSlave(Fmi2Slave):
    """Base class of every unit's pythonfmu class.

    Subclasses set ``VARIABLES``, ``description`` (class attribute, becomes
    the FMU description) and implement :meth:`make_model`.
    """

    VARIABLES: tuple[Var, ...] = ()
    #: default experiment written into the model description (start, stop, step)
    DEFAULT_EXPERIMENT: tuple[float, float, float] = (0.0, 10.0, 1e-3)
    author = "haptic-cosim"
    license = "MIT"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._values: dict[str, Any] = {}
        self._by_name = {v.name: v for v in self.VARIABLES}
        self._input_names = [v.name for v in self.VARIABLES if v.causality == "input"]
        #: outputs and locals the model computes: base name -> vector size (0: scalar)
        self._computed = {v.name: v.size for v in self.VARIABLES if v.causality in ("output", "local")}
        self._model: Any = None
        self._params_changed = True
        self._outputs_stale = True
        #: outputs a fused step computed (prepare_step) but did not copy into ``_values`` yet
        self._pending: dict[str, Any] | None = None
        self._time = 0.0
        self._stepping = False
        #: base names of the tunable parameters; a set while stepping retunes the model before its next use
        self._tunable = {v.name for v in self.VARIABLES
                         if v.causality == "parameter" and v.resolved_variability() == "tunable"}
        self._retune = False
        self._retune_failure = ""
        for var in self.VARIABLES:
            cast = _CAST[var.type]
            if var.type == "Enumeration":
                self._values[var.name] = var.item_value(var.start)
            elif var.size == 0:
                self._values[var.name] = cast(var.start)
            else:
                self._values[var.name] = [cast(var.start_of(i)) for i in range(var.size)]
            for i, scalar in enumerate(var.scalar_names()):
                self.register_variable(self._make_scalar(var, i, scalar), nested=False)
        self._apply_declared_starts(kwargs.get("resources"))

        # value reference -> getter/setter by FMI type, for the batched get_*/set_* below
        self._access: dict[str, tuple[dict[int, Any], dict[int, Any]]] = {t: ({}, {}) for t in _TYPES}
        for vr, scalar_var in self.vars.items():
            getters, setters = self._access.setdefault(type(scalar_var).__name__, ({}, {}))
            getters[vr] = scalar_var.getter
            if scalar_var.setter is not None:
                setters[vr] = scalar_var.setter

    def _apply_declared_starts(self, resources: Any) -> None:
        """Start from the start values the FMU's own ``modelDescription.xml`` declares.

        FMI 2.0: after ``fmi2Instantiate`` every variable has the start value of the model description.
        A system's copy of a unit (``resources/<unit>.fmu`` of a bundled SSP) declares the system's
        values there, with the same binaries and code, so a host that applies no binding (or cannot
        set an Enumeration) runs the system.  The model description of the extracted FMU is the
        parent folder's of ``resources``; without one (the build's probe), ``VARIABLES`` stand.
        """
        for scalar, text in _declared_starts(resources).items():
            base, _, rest = scalar.partition("[")
            var = self._by_name.get(base)
            if var is None or var.causality not in ("parameter", "input"):
                continue
            try:
                value = _parse_start(var.type, text)
            except ValueError:
                continue  # the host's validation reports a broken start value
            if rest:
                self._values[base][int(rest[:-1]) - 1] = value
            else:
                self._values[base] = value

    # -- value access: pythonfmu's get_*/set_* with one dict lookup per value --------------
    # (pythonfmu looks up, type-checks and casts each value in a Python loop: as much time as a
    # small model's arithmetic.  The getters cast already; a wrong type or an unknown reference
    # falls back to pythonfmu's own loop, which raises its TypeError / KeyError.)
    def _get(self, vtype: str, vrs: Any, fallback: Any) -> list[Any]:
        getters = self._access[vtype][0]
        try:
            return [getters[vr]() for vr in vrs]
        except KeyError:
            return fallback(vrs)

    def _set(self, vtype: str, vrs: Any, values: Any, fallback: Any) -> None:
        setters = self._access[vtype][1]
        try:
            items = [(setters[vr], value) for vr, value in zip(vrs, values)]  # noqa: B905 - as pythonfmu
        except KeyError:
            fallback(vrs, values)
            return
        for setter, value in items:
            setter(value)

    def get_real(self, vrs: Any) -> list[Any]:
        return self._get("Real", vrs, super().get_real)

    def get_integer(self, vrs: Any) -> list[Any]:
        return self._get("Integer", vrs, super().get_integer)

    def get_boolean(self, vrs: Any) -> list[Any]:
        return self._get("Boolean", vrs, super().get_boolean)

    def get_string(self, vrs: Any) -> list[Any]:
        return self._get("String", vrs, super().get_string)

    def set_real(self, vrs: Any, values: Any) -> None:
        self._set("Real", vrs, values, super().set_real)

    def set_integer(self, vrs: Any, values: Any) -> None:
        self._set("Integer", vrs, values, super().set_integer)

    def set_boolean(self, vrs: Any, values: Any) -> None:
        self._set("Boolean", vrs, values, super().set_boolean)

    def set_string(self, vrs: Any, values: Any) -> None:
        self._set("String", vrs, values, super().set_string)

    # -- prepared access for a host in this interpreter (cosim's direct unit loader) ------------
    def _slots(self, vrs: Any) -> list[tuple[str, int, Any, bool, bool]]:
        """(base name, element index or -1, cast, computed, is parameter) per value reference."""
        slots = []
        for vr in vrs:
            scalar = self.vars[vr]
            base, _, rest = scalar.name.partition("[")
            var = self._by_name[base]
            slots.append((base, int(rest[:-1]) - 1 if rest else -1, _CAST[var.type],
                          var.causality in ("output", "local"), var.causality == "parameter"))
        return slots

    def prepare_get(self, vrs: Any) -> Any:
        """A call returning the values of ``vrs`` as ``get_real`` & co. would (same casts, same order)."""
        slots = self._slots(vrs)
        computed = any(s[3] for s in slots)
        plain = [(name, cast) for name, index, cast, _c, _p in slots if index < 0]
        if len(plain) == len(slots):
            def get_scalars() -> list[Any]:
                if computed and self._outputs_stale:
                    self._refresh_outputs()
                stored = self._values
                return [cast(stored[name]) for name, cast in plain]
            return get_scalars

        def get_mixed() -> list[Any]:
            if computed and self._outputs_stale:
                self._refresh_outputs()
            stored = self._values
            return [cast(stored[name]) if index < 0 else cast(stored[name][index])
                    for name, index, cast, _c, _p in slots]
        return get_mixed

    def prepare_set(self, vrs: Any) -> Any:
        """A call setting ``vrs`` as ``set_real`` & co. would (same casts; outputs marked stale once)."""
        full = self._slots(vrs)
        slots = [(name, index, cast) for name, index, cast, _c, _p in full]
        params = any(s[4] for s in full)
        tunable = any(s[0] in self._tunable for s in full)

        def set_values(values: Any) -> None:
            stored = self._values
            for (name, index, cast), value in zip(slots, values, strict=True):
                if index < 0:
                    stored[name] = cast(value)
                else:
                    stored[name][index] = cast(value)
            self._outputs_stale = True
            self._pending = None
            if params:
                self._params_changed = True
                if tunable and self._stepping:
                    self._retune = True
        return set_values

    def prepare_step(self, vrs: Any, set_vrs: Any = ()) -> Any:
        """A call doing ``set_real(set_vrs, values)``, ``do_step(t, h)`` and ``get_real(vrs)``, as a host
        making the three calls one after the other sees them: the same model calls in the same order,
        the same casts.

        For Real inputs (``set_vrs``) and Real outputs and locals (``vrs``); a ValueError otherwise.
        ``step(values, t, h)`` (``values`` None: nothing set) returns the output values, or None when
        the step failed (``do_step`` returning False, the reason logged).  An exception computing the
        outputs is raised as :class:`OutputsError` (the get's failure, not the step's).  The model's
        outputs are not copied into the stored values until something else asks for them (a get,
        the FMU state): a pending dict, not a round trip per step.  No ``vrs``: the step alone (the
        outputs are not computed, as a host that gets nothing would not compute them).

        The step repeats :meth:`do_step` inline (one Python call less per unit and macro step).
        """
        slots = self._slots(vrs)
        if any(cast is not float or not computed for _n, _i, cast, computed, _p in slots):
            raise ValueError("prepare_step: Real outputs and locals only")
        in_slots = self._slots(set_vrs)
        if any(cast is not float or computed or param for _n, _i, cast, computed, param in in_slots):
            raise ValueError("prepare_step: Real inputs only")
        names = [name for name, _i, _c, _o, _p in slots]
        elements = [(name, index) for name, index, _c, _o, _p in slots]
        pick: Any
        if any(index >= 0 for _n, index in elements):
            def pick(out: dict[str, Any]) -> list[Any]:
                return [out[n] if i < 0 else out[n][i] for n, i in elements]
        elif len(names) == 1:
            only = names[0]

            def pick(out: dict[str, Any]) -> tuple[Any, ...]:
                return (out[only],)
        elif names:
            pick = itemgetter(*names)
        fallback = self.prepare_get(vrs)
        in_names = [name for name, _i, _c, _o, _p in in_slots]
        scalar_inputs = all(index < 0 for _n, index, _c, _o, _p in in_slots)
        set_elements = self.prepare_set(set_vrs)
        input_names = self._input_names
        log = self.log
        cls_name = type(self).__name__

        def step(values: Any, t: float, h: float) -> list[float] | None:
            stored = self._values
            if values is not None:
                if scalar_inputs:
                    stored.update(zip(in_names, map(float, values), strict=True))
                else:
                    set_elements(values)
                self._outputs_stale = True
                self._pending = None
            # do_step
            model = self._model
            if model is None or self._retune or (self._params_changed and not self._stepping):
                model = self._ensure_model()
                if self._retune_failure:
                    log(f"{cls_name} at t={t}: {self._retune_failure}")
                    return None
            self._stepping = True
            inputs = {name: stored[name] for name in input_names}  # as inputs() makes it
            try:
                model.step(t, h, inputs)
            except UnitStepError as exc:
                log(f"{cls_name} at t={t}: {exc}")
                return None
            except Exception as exc:  # noqa: BLE001 - as do_step
                log(f"{cls_name} at t={t}: {type(exc).__name__}: {exc}")
                return None
            self._time = time = t + h
            self._outputs_stale = True
            if not names:
                self._pending = None
                return []
            # get_real
            try:
                out = model.outputs(time, inputs)
                self._pending = out
                try:
                    return list(map(float, pick(out)))
                except (KeyError, IndexError):  # an output the model leaves out keeps its stored value
                    return fallback()
            except Exception as exc:  # noqa: BLE001 - reported as the get's failure
                raise OutputsError(f"{type(exc).__name__}: {exc}") from exc

        return step

    # -- registration ---------------------------------------------------------
    def _make_scalar(self, var: Var, index: int, scalar: str) -> Any:
        causality = Fmi2Causality[var.causality]
        variability = Fmi2Variability[var.resolved_variability()]
        initial = None
        if var.causality == "output":
            initial = Fmi2Initial.calculated
        elif var.causality == "local":
            initial = Fmi2Initial.calculated
        kwargs: dict[str, Any] = dict(
            causality=causality,
            variability=variability,
            description=var.description or None,
            getter=self._getter(var, index),
            setter=self._setter(var, index),
        )
        if initial is not None:
            kwargs["initial"] = initial
        return _TYPES[var.type](scalar, **kwargs)

    def _getter(self, var: Var, index: int) -> Any:
        name = var.name
        cast = _CAST[var.type]
        computed = var.causality in ("output", "local")
        if var.size == 0:
            def get_scalar() -> Any:
                if computed and self._outputs_stale:
                    self._refresh_outputs()
                return cast(self._values[name])
            return get_scalar

        def get_element() -> Any:
            if computed and self._outputs_stale:
                self._refresh_outputs()
            return cast(self._values[name][index])
        return get_element

    def _setter(self, var: Var, index: int) -> Any:
        name = var.name
        cast = _CAST[var.type]
        is_param = var.causality == "parameter"
        tunable = var.name in self._tunable
        if var.type == "Enumeration":
            def set_item(value: Any) -> None:
                # an exception here would be fmi2Fatal (pythonfmu), so a value that is not an item
                # is kept and logged as an error now, and the unit fails to initialize with it
                self._values[name] = int(value)
                if not 1 <= int(value) <= len(var.items):
                    self.log(f"{type(self).__name__}: {var.name} = {int(value)} is not one of "
                             f"{var.choices()}", status=Fmi2Status.error)
                self._mark_changed(is_param, tunable)
            return set_item
        if var.size == 0:
            def set_scalar(value: Any) -> None:
                self._values[name] = cast(value)
                self._mark_changed(is_param, tunable)
            return set_scalar

        def set_element(value: Any) -> None:
            self._values[name][index] = cast(value)
            self._mark_changed(is_param, tunable)
        return set_element

    def _mark_changed(self, is_param: bool, tunable: bool = False) -> None:
        self._outputs_stale = True
        self._pending = None
        if is_param:
            self._params_changed = True
            if tunable and self._stepping:  # a tunable parameter set during the run
                self._retune = True

    # -- what a unit implements -------------------------------------------------
    def make_model(self, params: dict[str, Any]) -> Model:  # pragma: no cover - abstract
        """Build the plain model from the parameter values (by base name)."""
        raise NotImplementedError

    # -- plumbing ---------------------------------------------------------------
    def parameters(self) -> dict[str, Any]:
        """Parameter values by base name; an Enumeration's value as its item name."""
        return {
            v.name: v.item_name(self._values[v.name]) if v.type == "Enumeration"
            else copy.copy(self._values[v.name])
            for v in self.VARIABLES
            if v.causality == "parameter"
        }

    def inputs(self) -> dict[str, Any]:
        values = self._values
        return {name: values[name] for name in self._input_names}

    def _ensure_model(self) -> Any:
        # Fixed parameters are fixed once stepping starts; a tunable one set since the last step
        # reaches the model through its ``retune`` (states kept), before the next outputs or step.
        if self._model is None or (self._params_changed and not self._stepping):
            self._check_finite()
            self._model = self.make_model(self.parameters())
            self._params_changed = False
            self._retune = False
        elif self._retune:
            self._retune = False
            values = self.parameters()
            try:
                self._model = self._model.retune({name: values[name] for name in self._tunable})
            except Exception as exc:  # noqa: BLE001 - an exception escaping to pythonfmu is fmi2Fatal
                # the model keeps its values; the next step fails naming the refused value
                self._retune_failure = f"{type(self).__name__}: retune refused: {exc}"
                self.log(self._retune_failure, status=Fmi2Status.error)
        return self._model

    def _check_finite(self) -> None:
        """NaN is never a parameter value; +-inf only where the variable declares it (``infinite``)."""
        for var in self.VARIABLES:
            if var.causality != "parameter" or var.type != "Real":
                continue
            value = self._values[var.name]
            for scalar, x in zip(var.scalar_names(), [value] if var.size == 0 else value, strict=True):
                x = float(x)
                if x != x or (not var.infinite and x in (_INF, -_INF)):
                    allowed = " or inf (no limit)" if var.infinite else ""
                    raise ValueError(f"{type(self).__name__}: parameter {scalar} = {x!r}: must be a finite "
                                     f"number{allowed}")

    def _refresh_outputs(self) -> None:
        if not self._outputs_stale:
            return
        values = self._pending
        if values is None:
            model = self._ensure_model()
            self._outputs_stale = False  # set before the call: no recursion from getters
            values = model.outputs(self._time, self.inputs())
        else:  # computed by a fused step already (prepare_step)
            self._pending = None
            self._outputs_stale = False
        computed = self._computed
        stored = self._values
        for name, value in values.items():
            size = computed.get(name)
            if size is None:
                continue
            stored[name] = value if size == 0 else list(map(float, value))

    def setup_experiment(self, start_time: float, stop_time: float | None, tolerance: float | None) -> None:
        self._time = float(start_time)

    def exit_initialization_mode(self) -> None:
        self._ensure_model()
        self._stepping = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        # prepare_step's fused step makes these calls inline: keep the two alike
        model = self._ensure_model()
        if self._retune_failure:
            self.log(f"{type(self).__name__} at t={current_time}: {self._retune_failure}")
            return False
        self._stepping = True
        try:
            model.step(current_time, step_size, self.inputs())
        except UnitStepError as exc:
            self.log(f"{type(self).__name__} at t={current_time}: {exc}")
            return False
        except Exception as exc:  # noqa: BLE001 - an exception escaping to pythonfmu is fmi2Fatal,
            # after which freeing the instance corrupts the interpreter (segfault at the next GC)
            self.log(f"{type(self).__name__} at t={current_time}: {type(exc).__name__}: {exc}")
            return False
        self._time = current_time + step_size
        self._outputs_stale = True
        self._pending = None
        return True

    # -- FMU state: registered values plus the model's hidden state -------------
    def _get_fmu_state(self) -> dict[str, Any]:
        if self._pending is not None:  # the values as a get would see them
            self._refresh_outputs()
        return {
            "values": copy.deepcopy(self._values),
            "model": copy.deepcopy(self._model),
            "time": self._time,
            "stepping": self._stepping,
            "params_changed": self._params_changed,
            "retune": self._retune,
        }

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        self._values = copy.deepcopy(state["values"])
        self._model = copy.deepcopy(state["model"])
        self._time = state["time"]
        self._stepping = state["stepping"]
        self._params_changed = state["params_changed"]
        self._retune = state.get("retune", False)
        self._outputs_stale = True
        self._pending = None

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return base64.b64encode(pickle.dumps(state))

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(base64.b64decode(state))


#: model description path -> (size, mtime_ns, {scalar: start text}): one parse per process and file
_STARTS_SEEN: dict[str, tuple[int, int, dict[str, str]]] = {}


def _declared_starts(resources: Any) -> dict[str, str]:
    """{scalar name: start text} of the parameters and inputs of the model description beside
    ``resources`` (a path or a ``file:`` URI); {} when there is none."""
    if not resources:
        return {}
    folder = str(resources)
    if folder.startswith("file:"):
        from urllib.parse import unquote, urlparse

        folder = unquote(urlparse(folder).path)
    path = os.path.join(os.path.dirname(os.path.normpath(folder)), "modelDescription.xml")
    try:
        st = os.stat(path)
    except OSError:
        return {}
    seen = _STARTS_SEEN.get(path)
    if seen is not None and seen[:2] == (st.st_size, st.st_mtime_ns):
        return seen[2]
    starts: dict[str, str] = {}
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError):
        return {}
    for sv in root.iter("ScalarVariable"):
        if sv.get("causality") not in ("parameter", "input"):
            continue
        node = next(iter(sv), None)
        if node is not None and node.get("start") is not None:
            starts[sv.get("name", "")] = node.get("start", "")
    _STARTS_SEEN[path] = (st.st_size, st.st_mtime_ns, starts)
    return starts


def _parse_start(vtype: str, text: str) -> Any:
    """A start attribute as the value the shell stores (an Enumeration's FMI value, an int)."""
    if vtype == "Real":
        return float(text)
    if vtype in ("Integer", "Enumeration"):
        return int(text)
    if vtype == "Boolean":
        if text.strip() not in ("true", "false", "1", "0"):
            raise ValueError(text)
        return text.strip() in ("true", "1")
    return text


def enumeration_parameter(name: str, items: Any, description: str, start: str | None = None) -> Var:
    """A fixed-choice parameter (FMI Enumeration): ``items`` are names or ``(name, description)``
    pairs, in the order of their FMI values 1, 2, ...; ``start`` defaults to the first item."""
    items = tuple(items)
    first = items[0] if isinstance(items[0], str) else items[0][0]
    return Var(name, "parameter", "1", description, start=first if start is None else start,
               type="Enumeration", items=items)
