"""FMI 3.0 co-simulation FMUs in the master (FMPy's ``FMU3Slave``).

The master and the SSP layer speak FMI 2.0 scalar names.  An FMI 3.0 FMU is seen the same way: an
array variable ``phi1_hat`` of 5 elements is the five scalars ``phi1_hat[1]`` .. ``phi1_hat[5]``
(the names the same unit's FMI 2.0 FMU has), ``Float64`` is Real, ``Int32``/``Int64`` Integer, an
``Enumeration`` an Enumeration (``fmi3GetInt64`` on the wire).  :func:`summary3` gives
:class:`cosim.units.fmu_unit.FmuFile` those variables and the element map; :class:`Fmu3Unit` reads
and writes whole arrays and picks or replaces their elements.

Tool-coupling and standalone FMI 3.0 FMUs of other builders load the same way; clocks, model
exchange and scheduled execution are not supported (a clear error at load).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from ..engine.component import Reader, Writer
from ..errors import InputError, SimulationError
from .fmu3_summary import Element
from .fmu_unit import FmuFile, FmuValueAccess

#: the FMPy accessor per FMI 3.0 type (``get<T>``/``set<T>``)
_ACCESS = {"Float32": "Float64"}
_STATUS = {0: "fmi3OK", 1: "fmi3Warning", 2: "fmi3Discard", 3: "fmi3Error", 4: "fmi3Fatal"}


class Fmu3Unit(FmuValueAccess):
    """One instance of an FMI 3.0 co-simulation FMU in the master."""

    can_reset = True

    def __init__(self, name: str, fmu: FmuFile, logging: bool = True) -> None:
        from fmpy.fmi3 import FMU3Slave

        self.name = name
        self.fmu_file = fmu
        self._owns_file = False
        self._variables = fmu.variables
        self._elements: dict[str, Element] = fmu.elements
        self.time = 0.0
        self._messages: list[str] = []
        self._instantiated = False
        self._terminated = False
        self._fatal = False
        self._logging = logging
        self.will_reset = False
        self._start_time = 0.0
        self._stop_time: float | None = None
        fmu.complete()
        md = fmu.model_description
        try:
            self._slave = FMU3Slave(guid=md.guid, unzipDirectory=fmu.unzip_dir,
                                    modelIdentifier=fmu.model_identifier, instanceName=name)
        except Exception as exc:  # missing or broken binary
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(f"{fmu.path}: unit {name!r}: cannot load the FMU's binary ({text})") from None

    # -- errors -----------------------------------------------------------------
    call_label = staticmethod(lambda call, names: f"{call}({list(names)[:4]})")

    def _fail(self, call: str, status: int | None = None, detail: str = "") -> SimulationError:
        if status == 4:
            self._fatal = True
        what = f" returned {_STATUS.get(status, status)}" if status is not None else " failed"
        log = "; ".join(self._messages[-3:])
        text = f"unit {self.name!r}: {call}{what} at t={self.time:.9g}"
        if detail:
            text += f": {detail}"
        if log:
            text += f" (FMU log: {log})"
        return SimulationError(text)

    def _guard(self, call: str, fn: Any, *args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except SimulationError:
            raise
        except Exception as exc:
            status = getattr(exc, "status", None)
            raise self._fail(call, status, "" if status is not None else str(exc)) from exc

    # -- life cycle -------------------------------------------------------------
    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.time = self._start_time = start_time
        self._stop_time = stop_time
        if not self._instantiated:
            def log(_env: Any, status: int, category: Any, message: Any) -> None:
                text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
                self._messages.append(text)
                del self._messages[:-20]

            self._guard("fmi3InstantiateCoSimulation", self._slave.instantiate, loggingOn=self._logging,
                        logMessage=log)
            self._instantiated = True

    def enter_initialization(self) -> None:
        self._guard("fmi3EnterInitializationMode", self._slave.enterInitializationMode,
                    startTime=self._start_time, stopTime=self._stop_time)

    def exit_initialization(self) -> None:
        self._guard("fmi3ExitInitializationMode", self._slave.exitInitializationMode)

    def step(self, time: float, step_size: float) -> None:
        self.time = time
        _event, terminate, _early, _last = self._guard(
            f"fmi3DoStep(t={time:.9g}, h={step_size:.9g})", self._slave.doStep, time, step_size)
        if terminate:
            raise self._fail(f"fmi3DoStep(t={time:.9g}, h={step_size:.9g})", None,
                             "the FMU asked to terminate the simulation")
        self.time = time + step_size

    def terminate(self) -> None:
        if self._instantiated and not self._terminated and not self._fatal:
            self._terminated = True
            self._guard("fmi3Terminate", self._slave.terminate)

    def reset(self) -> None:
        if self._fatal:
            raise self._fail("fmi3Reset", 4, "the instance returned fmi3Fatal before: it cannot be reset")
        if self._instantiated:
            self.time = 0.0
            self._guard("fmi3Reset", self._slave.reset)
        self._terminated = False
        self._messages.clear()

    def close(self) -> None:
        if self._instantiated and not self._fatal:
            self._instantiated = False
            try:
                self._slave.freeInstance()
            except Exception:  # noqa: BLE001 - best effort on shutdown
                pass

    # -- values -----------------------------------------------------------------
    def _plan(self, names: Sequence[str]) -> tuple[str, list[int], int, list[int]]:
        """(FMI 3.0 accessor type, value references, number of values, position of each name in them)."""
        variables = self._lookup(names)
        elements = [self._elements[v.name] for v in variables]
        kinds = {_ACCESS.get(e.fmi3_type, "Int64" if e.fmi3_type == "Enumeration" else e.fmi3_type)
                 for e in elements}
        if len(kinds) != 1:
            raise ValueError("reader()/writer(): all names must have one type")
        vrs: list[int] = []
        offset: dict[int, int] = {}
        total = 0
        for e in elements:
            if e.vr not in offset:
                offset[e.vr] = total
                vrs.append(e.vr)
                total += max(e.size, 1)
        positions = [offset[e.vr] + max(e.index, 0) for e in elements]
        return kinds.pop(), vrs, total, positions

    def reader(self, names: Sequence[str]) -> Reader:
        kind, vrs, total, positions = self._plan(names)
        get = getattr(self._slave, f"get{kind}")
        unit = self
        label = list(names)

        def read() -> list[Any]:
            values = unit._guard(unit.call_label(f"fmi3Get{kind}", label), get, vrs, total)
            picked = [values[p] for p in positions]
            if kind == "Float64":
                bad = [n for n, x in zip(label, picked, strict=True) if not math.isfinite(x)]
                if bad:
                    raise SimulationError(f"unit {unit.name!r}: output {bad[0]!r} = "
                                          f"{picked[label.index(bad[0])]!r} at t={unit.time:.9g}")
            elif kind == "Boolean":
                picked = [bool(x) for x in picked]
            elif kind == "String":
                picked = [(x or b"").decode() if isinstance(x, bytes) else str(x) for x in picked]
            return picked

        return read

    def writer(self, names: Sequence[str]) -> Writer:
        kind, vrs, total, positions = self._plan(names)
        get = getattr(self._slave, f"get{kind}")
        put = getattr(self._slave, f"set{kind}")
        unit = self
        label = list(names)
        whole = total == len(positions) and sorted(positions) == list(range(total))

        def write(values: Sequence[Any]) -> None:
            if kind == "String":
                values = [str(v).encode() for v in values]
            elif kind in ("Int64", "Int32"):
                values = [int(v) for v in values]
            # part of an array: the others keep their values (fmi3Set writes whole arrays)
            buf = [None] * total if whole else unit._guard(unit.call_label(f"fmi3Get{kind}", label),
                                                          get, vrs, total)
            for p, v in zip(positions, values, strict=True):
                buf[p] = v
            unit._guard(unit.call_label(f"fmi3Set{kind}", label), put, vrs, buf)

        return write


def make_fmu3_unit(name: str, fmu: FmuFile) -> Fmu3Unit:
    return Fmu3Unit(name, fmu)
