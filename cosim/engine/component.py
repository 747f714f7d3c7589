"""What the master sees of a unit: the component interface.

The master never knows what a unit is.  An FMU (:class:`cosim.units.fmu_unit.FmuUnit`),
a hardware rig behind a CAN adapter (``hil/``) or a plain Python object in a
test all implement :class:`Unit`: variable metadata, the FMI-like life cycle
(setup, initialization mode, step, terminate) and value access by scalar name.

Value access is the hot path.  Besides the generic :meth:`Unit.get` and
:meth:`Unit.set`, a unit hands out *prepared accessors* for a fixed list of
names (:meth:`Unit.reader`, :meth:`Unit.writer`); the master builds them once
per connection group and calls them every macro step, so an FMU can batch one
``fmi2GetReal``/``fmi2SetReal`` over precomputed value-reference arrays.
"""

from __future__ import annotations

import abc
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from .. import number_text

#: FMI 2.0 scalar types the master moves between units
TYPES = ("Real", "Integer", "Boolean", "String")

_CAST: dict[str, Callable[[Any], Any]] = {"Real": float, "Integer": int, "Boolean": bool, "String": str}
#: FMI 2.0 fmi2Integer is a C int (32 bits): values outside would wrap silently
INT_MIN, INT_MAX = -(2**31), 2**31 - 1


@dataclass(frozen=True)
class Variable:
    """Metadata of one scalar variable of a unit (FMI 2.0 ScalarVariable)."""

    name: str
    value_reference: int
    type: str = "Real"  # Real | Integer | Boolean | String | Enumeration
    causality: str = "local"  # parameter | calculatedParameter | input | output | local | independent
    variability: str = "continuous"  # constant | fixed | tunable | discrete | continuous
    unit: str | None = None
    start: Any = None
    description: str = ""
    initial: str | None = None
    #: Enumeration: its items as (name, FMI value), from the declared type
    items: tuple[tuple[str, int], ...] = ()

    def cast(self, value: Any) -> Any:
        """``value`` converted to this variable's Python type (bool accepts 'true'/'false'; an
        Enumeration accepts an item name or an item's value, see :meth:`item_value`)."""
        if self.type == "Enumeration" and self.items:
            return self.item_value(value)
        if self.type == "Boolean" and isinstance(value, str):
            text = value.strip().lower()
            if text in ("true", "1"):
                return True
            if text in ("false", "0"):
                return False
            raise ValueError(f"not a Boolean: {value!r}")
        cast = _CAST.get(self.type, int)  # Enumeration is an integer
        if self.type in ("Integer", "Enumeration"):
            if isinstance(value, str):
                value = number_text.integer(value)  # "1e3" is an integer written as a float
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(f"not an Integer: {value!r}")
            number = int(value)
            if not INT_MIN <= number <= INT_MAX:
                raise ValueError(f"{value!r} is outside the 32-bit range of an FMI Integer")
            return number
        if self.type == "Real":
            try:
                number = number_text.real(value) if isinstance(value, str) else float(value)
            except OverflowError:  # an integer of 400 digits
                raise ValueError(f"{str(value)[:15]}... is beyond the range of a double") from None
            if math.isnan(number):  # +-inf is a value (e.g. sbw_plant.T_1_max = inf: no limit)
                raise ValueError(f"not a number: {value!r}")
            return number
        return cast(value)

    # -- enumerations -------------------------------------------------------------
    def item_value(self, value: Any) -> int:
        """The FMI value of an Enumeration item given by name (``"step"``; an exact match first,
        then a unique case-insensitive one) or by value (``3``, ``"3"``).

        Raises ``ValueError`` naming the allowed items for anything else."""
        values = [v for _, v in self.items]
        number: Any = value
        if isinstance(value, str):
            text = value.strip()
            for name, item in self.items:
                if name == text:
                    return item
            folded = [item for name, item in self.items if name.lower() == text.lower()]
            if len(folded) == 1:
                return folded[0]
            number = int(text) if text.lstrip("+-").isdigit() else None
        elif isinstance(value, float) and value.is_integer():
            number = int(value)
        if isinstance(number, int) and not isinstance(number, bool) and number in values:
            return number
        raise ValueError(f"{value!r} is not one of {self.choices()}")

    def item_name(self, value: Any) -> str | None:
        """The name of the item with FMI value ``value`` (None if there is none)."""
        for name, item in self.items:
            if item == value:
                return name
        return None

    def choices(self) -> str:
        """The items for a message: ``'slalom' (1), 'circle' (2), ...``."""
        return ", ".join(f"{name!r} ({value})" for name, value in self.items)


def enumeration_items(declared_type: Any) -> tuple[tuple[str, int], ...]:
    """(name, value) of the items of an FMPy ``SimpleType`` (empty if it has none)."""
    items = getattr(declared_type, "items", None) or []
    out = []
    for item in items:
        try:
            out.append((str(item.name), int(item.value)))
        except (TypeError, ValueError):
            continue
    return tuple(out)


Reader = Callable[[], list[Any]]
Writer = Callable[[Sequence[Any]], None]


class Unit(abc.ABC):
    """A steppable unit of a co-simulation (an FMU instance, a rig, a test object).

    Life cycle, as the master drives it::

        setup(start, stop)            # instantiated: parameters and start values may be set
        set({...})                    # parameters, start values
        enter_initialization()
        set/get ...                   # output propagation through feedthrough chains
        exit_initialization()
        loop: set(inputs); step(t, dt); get(outputs)
        terminate(); close()          # or reset() (when can_reset) and setup(...) again

    ``real_time`` is True for a unit bound to the wall clock (hardware); the
    master then paces the run even without ``--real-time``.
    """

    name: str
    real_time: bool = False
    #: :meth:`reset` is available: the instance can run again (a sweep's next sample) without being made anew
    can_reset: bool = False
    #: set before the first ``setup`` when the unit will be reset (it may keep what it needs for that)
    will_reset: bool = False

    @property
    @abc.abstractmethod
    def variables(self) -> dict[str, Variable]:
        """Every scalar variable by name (vector elements as ``q[1]``)."""

    @property
    def output_dependencies(self) -> dict[str, list[str]] | None:
        """Output name -> inputs with direct feedthrough to it.

        ``None`` means unknown: the master then assumes every output depends
        on every input.  An output missing from the dict depends on all inputs.
        """
        return None

    # -- life cycle -------------------------------------------------------------
    def setup(self, start_time: float, stop_time: float | None) -> None:  # noqa: B027 - optional hook
        """Instantiate/prepare for a run from ``start_time``."""

    def enter_initialization(self) -> None:  # noqa: B027 - optional hook
        """Enter initialization mode (after parameters and start values are set)."""

    def exit_initialization(self) -> None:  # noqa: B027 - optional hook
        """Leave initialization mode; stepping starts next."""

    @abc.abstractmethod
    def step(self, time: float, step_size: float) -> None:
        """Advance from ``time`` to ``time + step_size`` with the inputs as set.

        Raises :class:`cosim.errors.SimulationError` if the step fails.
        """

    def terminate(self) -> None:  # noqa: B027 - optional hook
        """End of the run (the unit may still be read)."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release every resource (idempotent)."""

    def reset(self) -> None:
        """Back to the state just after construction, ready for the next ``setup`` (FMI 2.0 ``fmi2Reset``:
        "the FMU goes into the same state as if fmi2Instantiate would have been called"): parameters and
        start values at their start values, no state of the previous run.  Only where :attr:`can_reset`
        is True; :class:`cosim.units.unit_pool.UnitPool` makes a unit that cannot reset anew instead.
        """
        raise NotImplementedError(f"{type(self).__name__} {self.name!r} cannot be reset")

    # -- values -----------------------------------------------------------------
    @abc.abstractmethod
    def get(self, names: Sequence[str]) -> list[Any]:
        """Current values of the named variables, in order."""

    @abc.abstractmethod
    def set(self, values: dict[str, Any]) -> None:
        """Set inputs / parameters / start values by name."""

    def reader(self, names: Sequence[str]) -> Reader:
        """A prepared call returning the values of ``names`` (all of one type)."""
        names = list(names)
        return lambda: self.get(names)

    def writer(self, names: Sequence[str]) -> Writer:
        """A prepared call setting ``names`` (all of one type) from a sequence."""
        names = list(names)

        def write(values: Sequence[Any]) -> None:
            self.set(dict(zip(names, values, strict=True)))

        return write

    # -- conveniences -----------------------------------------------------------
    def names_with(self, causalities: Iterable[str]) -> list[str]:
        wanted = set(causalities)
        return [v.name for v in self.variables.values() if v.causality in wanted]

    @property
    def inputs(self) -> list[str]:
        return self.names_with(("input",))

    @property
    def outputs(self) -> list[str]:
        return self.names_with(("output",))

    def feedthrough_inputs(self, output: str) -> list[str]:
        """Inputs with direct feedthrough to ``output`` (all inputs when unknown)."""
        deps = self.output_dependencies
        if deps is None or output not in deps:
            return self.inputs
        return list(deps[output])

    def __enter__(self) -> Unit:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}>"


class PythonUnit(Unit):
    """A unit written in plain Python, for tests and light-weight stand-ins.

    Subclasses declare ``VARIABLES`` as ``(name, type, causality, unit, start)``
    tuples (or :class:`Variable` records), implement :meth:`compute_outputs`
    (outputs from ``self.values`` at ``self.time``: feedthrough allowed) and
    :meth:`advance` (states from ``time`` to ``time + step_size``).  Outputs
    are recomputed after every set and every step.
    """

    VARIABLES: tuple[Any, ...] = ()
    DEPENDENCIES: dict[str, list[str]] | None = None

    def __init__(self, name: str, **start: Any) -> None:
        self.name = name
        variables: dict[str, Variable] = {}
        for vr, spec in enumerate(self.VARIABLES):
            if isinstance(spec, Variable):
                var = spec
            else:
                vname, vtype, causality, unit, default = spec
                var = Variable(vname, vr, vtype, causality,
                               "fixed" if causality == "parameter" else "continuous", unit, default)
            variables[var.name] = var
        self._variables = variables
        self.values: dict[str, Any] = {n: v.start for n, v in variables.items()}
        self.values.update(start)
        self.time = 0.0
        self.steps = 0

    @property
    def variables(self) -> dict[str, Variable]:
        return self._variables

    @property
    def output_dependencies(self) -> dict[str, list[str]] | None:
        return self.DEPENDENCIES

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time

    def compute_outputs(self) -> None:  # pragma: no cover - default: no feedthrough
        """Update output values in ``self.values`` from states and inputs."""

    def advance(self, time: float, step_size: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def step(self, time: float, step_size: float) -> None:
        self.advance(time, step_size)
        self.time = time + step_size
        self.steps += 1
        self.compute_outputs()

    def get(self, names: Sequence[str]) -> list[Any]:
        values = self.values
        return [values[n] for n in names]

    def set(self, values: dict[str, Any]) -> None:
        self.values.update(values)
        self.compute_outputs()
