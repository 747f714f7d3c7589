"""The unit instances of one system kept alive across runs (sweep samples), reset between them.

Making a system's units for a run costs the loading of every FMU's binary
(FMPy binds its functions), ``fmi2Instantiate`` and, for a Python FMU, the
import of the slave class; a sweep pays it on every sample.  A
:class:`UnitPool` keeps the instances after a run that ended well and hands
them to the next run reset instead (:meth:`cosim.engine.component.Unit.reset`):

* the binary path calls ``fmi2Reset``, which FMI 2.0 defines as "the FMU goes
  into the same state as if fmi2InstantiateXXX would have been called"
  (pythonfmu's ``fmi2Reset`` builds a new slave object from the FMU's class:
  every variable back at its start value, no model of the previous run);
* for an FMU this project built (its shell's FMU state holds every value and
  the model; it declares ``canGetAndSetFMUstate``) both paths restore instead
  the FMU state taken right after instantiation (``fmi2SetFMUstate``; on the
  direct path the shell's ``_set_fmu_state``): the same state, without
  building the slave object and registering its variables again.

The run then applies its parameter set and ``--set`` values as on new
instances, so a run on reset units gives the very same numbers as one on new
units (``tests/test_unit_pool.py`` compares them bit for bit).

A run that did not end well (a unit error, a NaN output, a wall-clock limit,
an interrupt, bad input) gives its instances back as *discarded*: they are
freed and the next run gets new ones, so a failing sample never leaves a
unit in an error state for the next.  A unit that cannot reset
(:attr:`~cosim.engine.component.Unit.can_reset` False: a Python stand-in, a rig) is
made anew for every run.  Several threads may share a pool: each run takes a
whole set of instances out of it and gives it back at its end.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from ..engine.component import Unit
from ..engine.system import System


@dataclass
class PoolCounts:
    """What a pool did: units made, units reset for another run, sets discarded after a failed run."""

    created: int = 0
    reset: int = 0
    discarded: int = 0


def _close_all(units: dict[str, Unit]) -> None:
    for unit in units.values():
        try:
            unit.close()
        except Exception:  # noqa: BLE001 - freeing a unit that failed is best effort
            pass


class UnitPool:
    """Instances of every component of ``system`` for one run after another (see the module docstring).

    ``unit_loader``: auto | binary | python, as ``cosim run --unit-loader``.
    """

    def __init__(self, system: System, unit_loader: str = "auto") -> None:
        self.system = system
        self.unit_loader = unit_loader
        self.counts = PoolCounts()
        self._idle: list[dict[str, Unit]] = []
        self._lock = threading.Lock()
        self._closed = False

    def acquire(self) -> dict[str, Unit]:
        """A set of units (instance name -> unit, before ``setup``): kept ones reset, else new ones."""
        with self._lock:
            if self._closed:
                raise RuntimeError("UnitPool.acquire() after close()")
            if self._idle:
                return self._idle.pop()
        return self._make()

    def _make(self) -> dict[str, Unit]:
        units: dict[str, Unit] = {}
        try:
            for name in self.system.components:
                units[name] = self._new_unit(name)
        except BaseException:
            _close_all(units)
            raise
        return units

    def _new_unit(self, name: str) -> Unit:
        unit = self.system.components[name].make_unit(self.unit_loader)
        unit.will_reset = unit.can_reset  # an FMU keeps its state after instantiation to return to
        self.counts.created += 1
        return unit

    def prepare(self) -> None:
        """Make a set of units now (a worker's warm-up), so the first run does not pay for it."""
        with self._lock:
            if self._idle or self._closed:
                return
        units = self._make()
        with self._lock:
            self._idle.append(units)

    def release(self, units: dict[str, Unit], reusable: bool) -> None:
        """Give back the units of a run: kept (reset) when ``reusable`` (the run ended well), else freed."""
        if not units:
            return
        if not reusable or self._closed:
            self.counts.discarded += not self._closed
            _close_all(units)
            return
        try:
            for name, unit in units.items():
                if unit.can_reset:
                    unit.reset()
                    self.counts.reset += 1
                else:
                    unit.close()
                    units[name] = self._new_unit(name)
        except Exception:  # noqa: BLE001 - a unit that cannot reset: the next run gets new instances
            self.counts.discarded += 1
            _close_all(units)
            return
        with self._lock:
            if not self._closed:
                self._idle.append(units)
                return
        _close_all(units)

    def close(self) -> None:
        """Free every kept instance (idempotent); a set given back later is freed at once."""
        with self._lock:
            self._closed = True
            idle, self._idle = self._idle, []
        for units in idle:
            _close_all(units)

    def __enter__(self) -> UnitPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
