"""Scenario files in OSP's format: events at times overriding, biasing or resetting a variable.

The format is the one libcosim's ``cosim_execution_load_scenario`` (libcosimpy's ``load_scenario``)
reads (libcosim ``src/cosim/scenario_parser.cpp``), JSON or YAML::

    {"description": "gain step",
     "defaults": {"model": "mrac", "action": "override"},
     "events": [{"time": 3.0, "variable": "k_1", "value": 6.0},
                {"time": 6.0, "model": "sbw_plant", "variable": "tau_road", "action": "bias", "value": 0.5},
                {"time": 8.0, "model": "sbw_plant", "variable": "tau_road", "action": "reset"}],
     "end": 10.0}

``time`` is seconds from the run's start; ``model``, ``variable`` and ``action`` come from the event
or from ``defaults``; ``value`` is needed except for ``reset``.  Keys libcosim does not read (the
events sidecar's ``old``, ``new``, ``source``) are ignored, so a sidecar replays as a scenario.

The run follows libcosim's scenario manager (``manipulator/scenario_manager.cpp``) exactly: before
the macro step at time t every event with ``time <= t - start`` (in integer nanoseconds) that has not
run yet runs; once every event has run and the time reaches ``end`` (no ``end``: at once, the step
after the last event), every changed variable is reset.  An override or bias of an input a connection
sets modifies the connection's value from then on; of a parameter or an unconnected input, it sets
the value (the bias on the value the variable had before its first change); reset restores that.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError

ACTIONS = ("override", "bias", "reset")
#: where bundled scenarios live (``--scenario gain_step.json`` finds ``systems/scenarios/gain_step.json``)
SCENARIOS_DIR = Path(__file__).resolve().parents[2] / "systems" / "scenarios"


@dataclass(frozen=True)
class Event:
    """One change: at ``time`` [s from the start], ``action`` on ``model.variable`` with ``value``."""

    time: float
    model: str
    variable: str
    action: str
    value: Any = None
    #: for messages: the file and the event's position in it
    where: str = ""

    @property
    def qualified(self) -> str:
        return f"{self.model}.{self.variable}"

    @property
    def nanoseconds(self) -> int:
        """The event's time as libcosim counts it (``to_time_point``: seconds to ns, truncated)."""
        return int(self.time * 1e9)


@dataclass(frozen=True)
class Scenario:
    events: tuple[Event, ...]
    end: float | None = None
    description: str = ""
    path: str = ""


def resolve_scenario(name: str | Path) -> Path:
    """A scenario file: an existing path, or a bundled one by name (``gain_step.json``, ``gain_step``)."""
    path = Path(name)
    if path.is_file():
        return path
    if str(path.parent) in ("", "."):
        for candidate in (SCENARIOS_DIR / path.name, SCENARIOS_DIR / f"{path.name}.json"):
            if candidate.is_file():
                return candidate
    bundled = sorted(p.name for p in SCENARIOS_DIR.glob("*.json")) if SCENARIOS_DIR.is_dir() else []
    raise InputError(f"--scenario {name}: no such file, and not a bundled scenario "
                     f"(bundled: {', '.join(bundled) or 'none'})")


def _text(where: str, node: dict[str, Any], key: str, defaults: dict[str, Any]) -> str:
    value = node.get(key, defaults.get(key))
    if value is None:
        raise InputError(f"{where}: no {key!r} (neither in the event nor in 'defaults')")
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{where}: {key!r} must be a non-empty string, got {value!r}")
    return value.strip()


def parse_scenario(data: Any, source: str) -> Scenario:
    """A scenario from its parsed JSON/YAML document (``source`` names it in messages)."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: a scenario is a mapping with 'events' (got {type(data).__name__})")
    defaults = data.get("defaults") or {}
    if not isinstance(defaults, dict):
        raise InputError(f"{source}: 'defaults' must be a mapping")
    raw = data.get("events")
    if not isinstance(raw, list):
        raise InputError(f"{source}: 'events' must be a list of events")
    events = []
    for i, node in enumerate(raw, start=1):
        where = f"{source}: event {i}"
        if not isinstance(node, dict):
            raise InputError(f"{where}: an event is a mapping with 'time', 'variable', ...")
        time = node.get("time")
        if isinstance(time, bool) or not isinstance(time, int | float) or not math.isfinite(time):
            raise InputError(f"{where}: 'time' must be a finite number of seconds, got {time!r}")
        model = _text(where, node, "model", defaults)
        variable = _text(where, node, "variable", defaults)
        action = _text(where, node, "action", defaults)
        where = f"{where} ({model}.{variable} at {float(time):g} s)"
        if action not in ACTIONS:
            raise InputError(f"{where}: unknown action {action!r} (choose {', '.join(ACTIONS)})")
        value = node.get("value")
        if action != "reset" and value is None:
            raise InputError(f"{where}: {action} needs a 'value'")
        events.append(Event(float(time), model, variable, action, value, where))
    end = data.get("end")
    if end is not None and (isinstance(end, bool) or not isinstance(end, int | float)
                            or not math.isfinite(end)):
        raise InputError(f"{source}: 'end' must be a finite number of seconds, got {end!r}")
    description = data.get("description", "")
    return Scenario(tuple(events), None if end is None else float(end), str(description or ""), source)


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario file (``.json``; ``.yaml``/``.yml`` with PyYAML, as libcosim reads both)."""
    path = resolve_scenario(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read the scenario ({exc})") from None
    if path.suffix.lower() in (".yaml", ".yml"):
        try:
            import yaml
        except ImportError:
            raise InputError(f"{path}: a YAML scenario needs PyYAML (pip install pyyaml)") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise InputError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"{path}: not valid JSON ({exc})") from None
    return parse_scenario(data, str(path))


class ScenarioManager:
    """Runs a scenario's events on a running master through :class:`~cosim.engine.changes.VariableChanges`
    (libcosim's ``scenario_manager``, see the module docstring)."""

    def __init__(self, scenario: Scenario, changes: Any, start_time: float, stop_time: float) -> None:
        self.scenario = scenario
        self.changes = changes
        self.start_ns = round(start_time * 1e9)
        length = stop_time - start_time
        for event in scenario.events:
            # the last step starts before the stop time: an event at or after it would never run
            if not 0.0 <= event.time < length:
                raise InputError(f"{event.where}: time {event.time:g} s is outside the run "
                                 f"(0 <= time < {length:g} s from its start)")
            changes.check(event.model, event.variable, event.action, event.value, event.where)
        self.remaining = list(scenario.events)
        self.executed: list[Event] = []
        self.end_ns = None if scenario.end is None else int(scenario.end * 1e9)
        self.running = True
        self.source = f"scenario {Path(scenario.path).name}" if scenario.path else "scenario"

    def variables(self) -> list[tuple[str, str]]:
        """The variables the scenario changes, in the order of their first event."""
        seen: dict[tuple[str, str], None] = {}
        for event in self.scenario.events:
            seen.setdefault((event.model, event.variable), None)
        return list(seen)

    def step_commencing(self, time: float) -> None:
        if not self.running:
            return
        relative = round(time * 1e9) - self.start_ns
        if not self.remaining and (self.end_ns is None or relative >= self.end_ns):
            self.running = False
            done: dict[tuple[str, str], None] = {}
            for event in self.executed:
                done.setdefault((event.model, event.variable), None)
            for model, variable in done:
                self.changes.apply(time, model, variable, "reset", None, f"{self.source} end")
            return
        due = [e for e in self.remaining if relative >= e.nanoseconds]
        for event in due:
            self.changes.apply(time, event.model, event.variable, event.action, event.value, self.source)
            self.remaining.remove(event)
            self.executed.append(event)
