"""Changing variables of a running master, and the record of every change.

One place for what may change during a run and how (a scenario's events, the live console): an
input, or a parameter the FMU declares ``variability="tunable"``; a ``fixed`` parameter, an output
or a local is refused, named.  An override or bias of an input a connection sets becomes an input
modifier of the master (the connection's value, replaced or shifted, every step until reset);
anything else is set on the unit (a bias on the value before the first change).  Every change is
logged (time, variable, action, old and new value, source) and written as the events sidecar
``<results>.events.json``, itself a scenario file that replays the run (:mod:`.scenario`).
"""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import Any

from ..errors import InputError
from .component import Unit, Variable
from .master import Master


def events_path(results: str | Path) -> Path:
    """The events sidecar of a results file: ``out.csv`` -> ``out.csv.events.json``."""
    results = Path(results)
    return results.with_name(results.name + ".events.json")


def changeable(var: Variable) -> bool:
    """Whether a run may change ``var``: an input, or a tunable parameter."""
    return var.causality == "input" or (var.causality == "parameter" and var.variability == "tunable")


class VariableChanges:
    """Applies changes to a master's units between macro steps and logs them (thread-safe log)."""

    def __init__(self, master: Master, units: dict[str, Unit], bounds: dict[tuple[str, str], tuple] | None
                 = None) -> None:
        self.master = master
        self.units = units
        #: (instance, variable) -> (min, max) from the model descriptions (None: unbounded)
        self.bounds = bounds or {}
        self.connected = master.connected_inputs()
        #: the value before the first change of a set (not connected) variable
        self.original: dict[tuple[str, str], Any] = {}
        #: the active modifier of each changed variable: (action, value)
        self.active: dict[tuple[str, str], tuple[str, Any]] = {}
        self.log: list[dict[str, Any]] = []
        self._lock = threading.Lock()

    # -- checks ---------------------------------------------------------------------
    def check(self, model: str, variable: str, action: str, value: Any, where: str) -> Any:
        """The value ``action`` would apply to ``model.variable``, cast; an :class:`InputError` naming
        ``where`` for an unknown model or variable, one that cannot change during a run, or a bad value."""
        unit = self.units.get(model)
        if unit is None:
            from ..spelling import did_you_mean

            raise InputError(f"{where}: no model {model!r} in the system{did_you_mean(model, self.units)} "
                             f"(models: {', '.join(self.units)})")
        var = unit.variables.get(variable)
        if var is None:
            from ..spelling import did_you_mean

            raise InputError(f"{where}: model {model!r} has no variable {variable!r}"
                             f"{did_you_mean(variable, unit.variables)}")
        if not changeable(var):
            what = (f"a {var.variability} parameter" if var.causality == "parameter"
                    else f"an {var.causality}" if var.causality[0] in "aeiou" else f"a {var.causality}")
            raise InputError(f"{where}: {model}.{variable} is {what}; only inputs and tunable parameters "
                             "change during a run")
        if action == "reset":
            return None
        if action not in ("override", "bias"):
            raise InputError(f"{where}: unknown action {action!r} (choose override, bias or reset)")
        if action == "bias" and var.type not in ("Real", "Integer"):
            raise InputError(f"{where}: {model}.{variable} is a {var.type}; bias needs a Real or an Integer")
        try:
            cast = var.cast(value)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"{where}: {model}.{variable} = {value!r}: {exc}") from None
        if isinstance(cast, float) and not math.isfinite(cast):
            raise InputError(f"{where}: {model}.{variable} = {value!r}: not a finite number")
        if action == "override":
            lo, hi = self.bounds.get((model, variable), (None, None))
            if (lo is not None and cast < lo) or (hi is not None and cast > hi):
                raise InputError(f"{where}: {model}.{variable} = {cast!r} is outside its bounds "
                                 f"[{_show(lo, '-inf')}, {_show(hi, 'inf')}] {var.unit or ''}".rstrip())
        return cast

    # -- applying ---------------------------------------------------------------------
    def current(self, model: str, variable: str) -> Any:
        return self.units[model].get([variable])[0]

    def apply(self, time: float, model: str, variable: str, action: str, value: Any, source: str) -> \
            dict[str, Any] | None:
        """Apply one change before the macro step at ``time``; the log entry (None: a reset of a variable
        that has no change to reset)."""
        key = (model, variable)
        cast = self.check(model, variable, action, value, f"{source} at t={time:.9g}")
        if action == "reset" and key not in self.active:
            return None
        old = self.current(model, variable)
        if key in self.connected:
            if action == "reset":
                self.master.set_input_modifier(model, variable, None)
                self.active.pop(key, None)
            else:
                self.master.set_input_modifier(model, variable, _modifier(action, cast))
                self.active[key] = (action, cast)
        else:
            if key not in self.original:
                self.original[key] = old
            base = self.original[key]
            if action == "reset":
                new_value = base
                self.active.pop(key, None)
            else:
                new_value = cast if action == "override" else base + cast
                self.active[key] = (action, cast)
            self.units[model].set({variable: new_value})
        new = self.current(model, variable)
        self.master.hold(model, variable, new)
        entry = {"time": time, "model": model, "variable": variable, "action": action}
        if action != "reset":
            entry["value"] = cast
        entry.update({"old": old, "new": new, "source": source})
        with self._lock:
            self.log.append(entry)
        return entry

    def entries(self) -> list[dict[str, Any]]:
        with self._lock:
            return list(self.log)

    def write(self, path: str | Path, stop_time: float, description: str) -> Path:
        """The events sidecar: a scenario (``end`` the run's stop time, so a replay keeps the changes to
        the end) listing every change with its old and new value and source."""
        document = {"description": description, "end": stop_time, "events": self.entries()}
        path = Path(path)
        path.write_text(json.dumps(document, indent=1, allow_nan=False, default=str) + "\n", encoding="utf-8")
        return path


def _number(text: Any) -> float | None:
    return None if text is None else float(text)


def _show(bound: float | None, unbounded: str) -> str:
    return unbounded if bound is None else f"{bound:g}"


def _modifier(action: str, value: Any) -> Any:
    if action == "override":
        return lambda _original: value
    return lambda original: original + value


def declared_bounds(system: Any) -> dict[tuple[str, str], tuple[float | None, float | None]]:
    """(instance, variable) -> (min, max) of every Real with a declared ``min`` or ``max`` in the
    model descriptions of ``system``'s FMUs (read with FMPy; a component without an FMU has none)."""
    from fmpy import read_model_description

    bounds: dict[tuple[str, str], tuple[float | None, float | None]] = {}
    for name, comp in system.components.items():
        if comp.source is None:
            continue
        try:
            description = read_model_description(str(comp.source), validate=False)
        except Exception:  # noqa: BLE001 - no bounds rather than no run (the unit loads it again anyway)
            continue
        for sv in description.modelVariables:
            lo = getattr(sv, "min", None)
            hi = getattr(sv, "max", None)
            if sv.type == "Real" and (lo is not None or hi is not None):
                bounds[(name, sv.name)] = (_number(lo), _number(hi))
    return bounds


class ChangePlan:
    """What changes a run (``simulate(..., changes=...)``): a scenario, a live console, or both.

    ``recorded`` names the variables to record besides the usual columns (what may change), ``start``
    validates the scenario against the units (before any step) and returns the manipulators the loop
    calls before each macro step (``step_commencing(t)``: None, "resumed" after a pause, or "stop"),
    ``finish`` writes the events sidecar next to the results.
    """

    def __init__(self, scenario: Any = None, console: Any = None) -> None:
        self.scenario = scenario
        self.console = console
        self.changes: VariableChanges | None = None
        self.manager: Any = None

    def recorded(self, system: Any, units: dict[str, Unit]) -> list[tuple[str, str]]:
        names: dict[tuple[str, str], None] = {}
        if self.scenario is not None:
            for event in self.scenario.events:
                if event.model in units and event.variable in units[event.model].variables:
                    names.setdefault((event.model, event.variable), None)
        if self.console is not None:
            for inst, unit in units.items():
                for var in unit.variables.values():
                    if var.causality == "parameter" and var.variability == "tunable":
                        names.setdefault((inst, var.name), None)
        return list(names)

    def start(self, master: Master, units: dict[str, Unit], system: Any, start: float,
              stop: float) -> list[Any]:
        from .scenario import ScenarioManager

        self.changes = VariableChanges(master, units, declared_bounds(system))
        manipulators: list[Any] = []
        if self.scenario is not None:
            self.manager = ScenarioManager(self.scenario, self.changes, start, stop)
            manipulators.append(self.manager)
        if self.console is not None:
            self.console.attach(master, units, self.changes, start, stop)
            manipulators.append(self.console)
        return manipulators

    def observers(self) -> list[Any]:
        return [self.console] if self.console is not None else []

    def finish(self, results: str | Path | None, stop: float, description: str,
               failure: BaseException | None = None) -> Path | None:
        if self.console is not None:
            self.console.ended(failure)
        if self.changes is None or results is None:
            return None
        return self.changes.write(events_path(results), stop, description)
