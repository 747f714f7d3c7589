"""The direct path to a pythonfmu FMU: its slave object called in the master's own interpreter.

A pythonfmu FMU is a C library that starts (or joins) a Python interpreter,
imports the module named in ``resources/slavemodule.txt`` and forwards every
FMI call to a method of the slave object (``get_real``, ``do_step`` ...).
When the master itself runs in Python, that round trip (FMPy's ctypes call,
pythonfmu's C++ marshalling, the GIL dance, back into Python) costs as much as
the model arithmetic.  :class:`DirectFmuUnit` makes the same calls on the same
object, imported from the same extracted FMU (same code, same resources), in
the same order, with the same value conversions the C++ layer applies
(``PyFloat_AsDouble``, ``PyLong_AsLong``, ``PyObject_IsTrue``), so the
trajectories are bit-identical to the binary path's.

Which path a run takes is the *unit loader* (``cosim run --unit-loader``):

* ``binary``: every FMU through its binary (:class:`~cosim.units.fmu_unit.FmuUnit`);
* ``python``: every pythonfmu FMU directly (an error for any other FMU);
* ``auto`` (default): directly only for FMUs this project built, recognised by
  the build stamp ``cosim build`` writes into the archive's zip comment; the
  binary for everything else (a third-party pythonfmu FMU may expect the
  interpreter its own binary starts).
"""

from __future__ import annotations

import importlib
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..engine.component import Reader, Unit, Variable, Writer
from ..errors import InputError, SimulationError
from . import fmu_bytecode
from .fmu_unit import FmuFile, FmuUnit, FmuValueAccess
from .provenance import _SLAVE_MODULE, choose_direct, slave_module_name

# Every call into the FMU's code below catches BaseException but KeyboardInterrupt: unit code that
# raises SystemExit (or GeneratorExit, or any BaseException subclass of its own) must not end the
# master's process with its exit code and no results; it is a failed call naming the unit, as an
# exception crossing pythonfmu's C layer is.  KeyboardInterrupt passes: it is the user's Ctrl-C (a
# second signal raises it wherever the main thread is, also inside an FMU's code).


def _slave_class(fmu: FmuFile, module_name: str) -> type:
    """The Fmi2Slave subclass the FMU's entry module defines, imported as pythonfmu's binary does."""
    resources = str(Path(fmu.unzip_dir) / "resources")
    fmu_bytecode.install(resources)  # the same code, not compiled again in every run
    if resources not in sys.path:
        sys.path.insert(0, resources)  # pythonfmu's fmi2Instantiate does the same
    try:
        module = importlib.import_module(module_name)
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - any import failure of the FMU's code
        raise InputError(f"{fmu.path}: cannot import the FMU's module {module_name!r}: "
                         f"{type(exc).__name__}: {exc}") from exc
    found = [
        obj for key, obj in vars(module).items()
        if isinstance(obj, type) and not key.startswith("_")
        and any(base.__name__ == "Fmi2Slave" for base in obj.__mro__[1:])
    ]
    if len(found) != 1:
        raise InputError(f"{fmu.path}: module {module_name!r} defines {len(found)} Fmi2Slave classes "
                         "(expected one)")
    return found[0]


_GETTERS = {"Real": "get_real", "Integer": "get_integer", "Boolean": "get_boolean", "String": "get_string"}
_SETTERS = {"Real": "set_real", "Integer": "set_integer", "Boolean": "set_boolean", "String": "set_string"}


def _int32(value: Any) -> int:
    """An FMI Integer as the C layer passes it (``fmi2Integer`` is a 32-bit int)."""
    number = int(value)
    return (number + 2**31) % 2**32 - 2**31


class DirectFmuUnit(FmuValueAccess):
    """One instance of a pythonfmu FMU, its slave object called directly.

    Behaves as :class:`~cosim.units.fmu_unit.FmuUnit` does: the same life cycle, the
    same errors (a failed call is a :class:`SimulationError` naming the unit,
    the call and the time, with the FMU's last log messages; a NaN or Inf
    output names the variable).
    """

    def __init__(self, name: str, fmu: FmuFile, logging: bool = True) -> None:
        self.name = name
        self.fmu_file = fmu
        self._variables = fmu.variables
        module_name = slave_module_name(fmu)
        if module_name is None:
            raise InputError(f"{fmu.path}: not a pythonfmu FMU (no resources/{_SLAVE_MODULE})")
        self._cls = _slave_class(fmu, module_name)
        self._resources = str(Path(fmu.unzip_dir) / "resources")
        self._slave: Any = None
        #: set before the first setup by a caller that will reset the unit (cosim.units.unit_pool)
        self.will_reset = False
        self._fresh_state: Any = None
        #: a slave of our shell (its FMU state is complete): reset restores the state it was made with
        self._restorable = any(base.__name__ == "ShellSlave" for base in self._cls.__mro__[1:])
        self._logging = logging
        self._messages: list[str] = []
        self.time = 0.0
        self._terminated = False

    # -- calls and errors ---------------------------------------------------------
    def _drain_log(self) -> None:
        queue = self._slave.log_queue
        if queue:
            if self._logging:
                self._messages.extend(str(getattr(m, "msg", m)) for m in queue)
                del self._messages[:-20]
            queue.clear()

    def _fail(self, call: str, status: str, detail: str = "") -> SimulationError:
        if self._slave is not None:
            self._drain_log()
        text = f"unit {self.name!r}: {call} returned {status} at t={self.time:.9g}"
        if detail:
            text += f": {detail}"
        log = "; ".join(self._messages[-3:])
        if log:
            text += f" (FMU log: {log})"
        return SimulationError(text)

    def _call(self, call: str, method: Any, *args: Any) -> Any:
        try:
            result = method(*args)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001 - pythonfmu's binary turns any exception into an error
            raise self._fail(call, "Error", f"{type(exc).__name__}: {exc}") from exc
        if self._slave.log_queue:
            self._drain_log()
        return result

    # -- life cycle -------------------------------------------------------------
    def _new_slave(self, call: str) -> None:
        """A slave object from the FMU's class, as pythonfmu's fmi2Instantiate and fmi2Reset make one."""
        self._slave = None
        self._fresh_state = None
        try:
            self._slave = self._cls(instance_name=self.name, resources=self._resources, visible=False,
                                    logger=0)
            if self._restorable and self.will_reset:
                self._fresh_state = self._slave._get_fmu_state()  # the state fmi2Reset returns to
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001 - as fmi2Instantiate returning NULL
            raise self._fail(call, "NULL" if call == "fmi2Instantiate" else "Error",
                             f"{type(exc).__name__}: {exc}") from exc

    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time
        if self._slave is None:
            self._new_slave("fmi2Instantiate")
        self._call("fmi2SetupExperiment", self._slave.setup_experiment, float(start_time),
                   None if stop_time is None else float(stop_time), None)

    def enter_initialization(self) -> None:
        self._call("fmi2EnterInitializationMode", self._slave.enter_initialization_mode)

    def exit_initialization(self) -> None:
        self._call("fmi2ExitInitializationMode", self._slave.exit_initialization_mode)

    def step(self, time: float, step_size: float) -> None:
        self.time = time
        slave = self._slave
        try:
            ok = slave.do_step(time, step_size)
        except KeyboardInterrupt:
            raise
        except BaseException as exc:  # noqa: BLE001
            raise self._fail(f"fmi2DoStep(t={time:.9g}, h={step_size:.9g})", "Error",
                             f"{type(exc).__name__}: {exc}") from exc
        if slave.log_queue:
            self._drain_log()
        if not ok:
            raise self._fail(f"fmi2DoStep(t={time:.9g}, h={step_size:.9g})", "Discard")
        self.time = time + step_size

    def terminate(self) -> None:
        if self._slave is not None and not self._terminated:
            self._terminated = True
            self._call("fmi2Terminate", self._slave.terminate)

    can_reset = True

    def reset(self) -> None:
        """What pythonfmu's ``fmi2Reset`` does: the slave as a new object from the class has it (every
        variable at its start value, no model), the module and resources kept.

        A slave of our shell (``fmus/shell.py``: its FMU state holds every value *and* the model) of a
        unit told it :attr:`will_reset` before its first setup gets the state it had when it was made
        back (``_set_fmu_state``, a deep copy: a fraction of the cost of building the object and
        registering its variables again), as the binary path does (:meth:`FmuUnit.reset`); any other
        slave is made anew.
        """
        self.time = 0.0
        self._terminated = False
        self._messages.clear()
        slave, fresh = self._slave, self._fresh_state
        if slave is not None and fresh is not None:
            try:
                slave._set_fmu_state(fresh)
                slave.log_queue.clear()
                return
            except KeyboardInterrupt:
                raise
            except BaseException:  # noqa: BLE001 - a slave that cannot take the state back: a new one
                pass
        self._new_slave("fmi2Reset")

    def close(self) -> None:
        self._slave = self._fresh_state = None

    # -- values -----------------------------------------------------------------
    @staticmethod
    def _type_of(variables: Sequence[Variable], what: str) -> str:
        types = {("Integer" if v.type == "Enumeration" else v.type) for v in variables}
        if len(types) != 1:
            raise ValueError(f"{what}(): all names must have one type")
        return types.pop()

    def reader(self, names: Sequence[str]) -> Reader:
        variables = self._lookup(names)
        vtype = self._type_of(variables, "reader")
        vrs = [v.value_reference for v in variables]
        method_name = _GETTERS[vtype]
        unit = self
        label = [v.name for v in variables]

        prepared: list[Any] = [None, None]  # the slave the call was prepared for, the call

        def fetch() -> list[Any]:
            slave = unit._slave
            try:
                if prepared[0] is not slave:
                    prepared[:] = [slave, _prepared_call(slave, "prepare_get", method_name, vrs)]
                values = prepared[1]()
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # noqa: BLE001
                raise unit._fail(FmuUnit.call_label(f"fmi2Get{vtype}", label), "Error",
                                 f"{type(exc).__name__}: {exc}") from exc
            if slave.log_queue:
                unit._drain_log()
            return values

        if vtype == "Real":
            def read_real() -> list[Any]:
                values = list(map(float, fetch()))  # PyFloat_AsDouble
                total = sum(values)
                if total - total != 0.0:  # NaN or Inf somewhere
                    unit._check_finite(label, values)
                return values
            return read_real
        if vtype == "Integer":
            return lambda: [_int32(x) for x in fetch()]
        if vtype == "Boolean":
            return lambda: [bool(x) for x in fetch()]
        return lambda: [str(x) for x in fetch()]

    def _check_finite(self, label: list[str], values: list[float]) -> None:
        """A SimulationError naming the first NaN or Inf output (none: finite values whose sum overflowed)."""
        bad = [name for name, x in zip(label, values, strict=True) if not math.isfinite(x)]
        if bad:
            raise SimulationError(f"unit {self.name!r}: output {bad[0]!r} = "
                                  f"{values[label.index(bad[0])]!r} at t={self.time:.9g}")

    def fused_step(self, inputs: Sequence[str], outputs: Sequence[str]) -> Any:
        """One call per macro step for a slave of our shell: ``advance(values, t, h)`` sets ``inputs``
        to ``values`` (skipped when they are the values set last), steps from ``t`` to ``t + h`` and
        returns ``outputs``, through the shell's ``prepare_set`` and ``prepare_step`` (fmus/shell.py).

        The same model calls in the same order as the writer, :meth:`step` and the reader make, the
        same values, the same errors (the failing call named: fmi2DoStep or fmi2GetReal, with the
        time and the FMU's log; a NaN or Inf output named; setting a Real cannot fail).  None when the
        unit cannot: a slave of another class, a variable other than a Real input (``inputs``) or a
        Real output or local (``outputs``).
        """
        if not self._restorable or not hasattr(self._cls, "prepare_step"):
            return None
        in_vars = self._lookup(inputs)
        out_vars = self._lookup(outputs)
        if any(v.type != "Real" or v.causality != "input" for v in in_vars):
            return None
        if any(v.type != "Real" or v.causality not in ("output", "local") for v in out_vars):
            return None
        in_vrs = [v.value_reference for v in in_vars]
        out_vrs = [v.value_reference for v in out_vars]
        out_label = [v.name for v in out_vars]
        unit = self
        prepared: list[Any] = [None, None]  # the slave the call was prepared for, the call
        last: list[Any] = [None]  # the values set last

        def advance(values: Sequence[Any], t: float, h: float) -> list[Any]:
            slave = unit._slave
            if prepared[0] is not slave:
                prepared[:] = [slave, slave.prepare_step(out_vrs, in_vrs)]
                last[0] = None
            unit.time = t
            if values == last[0] or not in_vrs:
                given = None
            else:
                given = last[0] = values
            try:
                result = prepared[1](given, t, h)
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # noqa: BLE001
                if type(exc).__name__ == "OutputsError":  # the shell's: computing the outputs failed
                    unit.time = t + h
                    raise unit._fail(FmuUnit.call_label("fmi2GetReal", out_label), "Error",
                                     str(exc)) from exc.__cause__
                last[0] = None
                raise unit._fail(f"fmi2DoStep(t={t:.9g}, h={h:.9g})", "Error",
                                 f"{type(exc).__name__}: {exc}") from exc
            if slave.log_queue:
                unit._drain_log()
            if result is None:
                raise unit._fail(f"fmi2DoStep(t={t:.9g}, h={h:.9g})", "Discard")
            unit.time = t + h
            total = sum(result)
            if total - total != 0.0:  # NaN or Inf somewhere
                unit._check_finite(out_label, result)
            return result

        return advance

    def writer(self, names: Sequence[str]) -> Writer:
        variables = self._lookup(names)
        vtype = self._type_of(variables, "writer")
        vrs = [v.value_reference for v in variables]
        method_name = _SETTERS[vtype]
        convert: Any = {"Real": float, "Integer": _int32, "Boolean": bool, "String": str}[vtype]
        unit = self
        label = [v.name for v in variables]

        prepared: list[Any] = [None, None]

        def write(values: Sequence[Any]) -> None:
            slave = unit._slave
            try:
                if prepared[0] is not slave:
                    prepared[:] = [slave, _prepared_call(slave, "prepare_set", method_name, vrs)]
                prepared[1](list(map(convert, values)))
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # noqa: BLE001
                raise unit._fail(FmuUnit.call_label(f"fmi2Set{vtype}", label), "Error",
                                 f"{type(exc).__name__}: {exc}") from exc
            if slave.log_queue:
                unit._drain_log()

        return write


def _prepared_call(slave: Any, prepare: str, method_name: str, vrs: list[int]) -> Any:
    """The slave's prepared accessor for ``vrs`` (our shell's ``prepare_get``/``prepare_set``: the
    same values in fewer Python calls), else its plain pythonfmu method bound to ``vrs``."""
    prepared = getattr(slave, prepare, None)
    if prepared is not None:
        return prepared(vrs)
    method = getattr(slave, method_name)
    if prepare == "prepare_get":
        return lambda: method(vrs)
    return lambda values: method(vrs, values)


def make_fmu_unit(name: str, fmu: FmuFile, loader: str = "auto") -> Unit:
    """The unit for one instance of ``fmu``, on the path ``loader`` chooses (an FMI 3.0 FMU: through
    its binary, :mod:`cosim.units.fmu3_unit`)."""
    if getattr(fmu, "fmi_version", "2.0") == "3.0":
        from .fmu3_unit import Fmu3Unit

        return Fmu3Unit(name, fmu)
    if choose_direct(fmu, loader):
        return DirectFmuUnit(name, fmu)
    return FmuUnit(name, fmu)
