"""Small pure-Python units for master tests (no FMU build needed).

Each integrates exactly over a macro step, so the only error a test sees is
the coupling error of the master algorithm.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from cosim.engine.component import PythonUnit
from cosim.engine.system import Component, Connection, Experiment, System


class Mass(PythonUnit):
    """m x'' = F; exact for a force held constant over the step. No feedthrough."""

    VARIABLES = (
        ("F", "Real", "input", "N", 0.0),
        ("x", "Real", "output", "m", 0.0),
        ("v", "Real", "output", "m/s", 0.0),
        ("m", "Real", "parameter", "kg", 1.0),
        ("x0", "Real", "parameter", "m", 1.0),
        ("v0", "Real", "parameter", "m/s", 0.0),
    )
    DEPENDENCIES = {"x": [], "v": []}

    def setup(self, start_time: float, stop_time: float | None) -> None:
        super().setup(start_time, stop_time)

    def set(self, values: dict[str, Any]) -> None:
        super().set(values)
        if "x0" in values or "v0" in values:
            self.values["x"] = self.values["x0"]
            self.values["v"] = self.values["v0"]

    def enter_initialization(self) -> None:
        self.values["x"] = self.values["x0"]
        self.values["v"] = self.values["v0"]

    def advance(self, time: float, step_size: float) -> None:
        a = self.values["F"] / self.values["m"]
        v = self.values["v"]
        self.values["x"] += v * step_size + 0.5 * a * step_size**2
        self.values["v"] = v + a * step_size


class SpringDamper(PythonUnit):
    """F = -k x - c v: direct feedthrough from x and v."""

    VARIABLES = (
        ("x", "Real", "input", "m", 0.0),
        ("v", "Real", "input", "m/s", 0.0),
        ("F", "Real", "output", "N", 0.0),
        ("k", "Real", "parameter", "N/m", 4.0),
        ("c", "Real", "parameter", "N.s/m", 0.4),
    )
    DEPENDENCIES = {"F": ["x", "v"]}

    def compute_outputs(self) -> None:
        vals = self.values
        vals["F"] = -vals["k"] * vals["x"] - vals["c"] * vals["v"]

    def advance(self, time: float, step_size: float) -> None:
        pass


class Clock(PythonUnit):
    """y = time (a state: no inputs)."""

    VARIABLES = (("y", "Real", "output", "s", 0.0),)
    DEPENDENCIES = {"y": []}

    def setup(self, start_time: float, stop_time: float | None) -> None:
        super().setup(start_time, stop_time)
        self.values["y"] = start_time

    def advance(self, time: float, step_size: float) -> None:
        self.values["y"] = time + step_size


class Gain(PythonUnit):
    """y = k u, direct feedthrough."""

    VARIABLES = (
        ("u", "Real", "input", "1", 0.0),
        ("y", "Real", "output", "1", 0.0),
        ("k", "Real", "parameter", "1", 2.0),
    )
    DEPENDENCIES = {"y": ["u"]}

    def compute_outputs(self) -> None:
        self.values["y"] = self.values["k"] * self.values["u"]

    def advance(self, time: float, step_size: float) -> None:
        pass


class StepLogger(PythonUnit):
    """Counts its steps and remembers (time, step size, input) of each."""

    VARIABLES = (("u", "Real", "input", "1", 0.0), ("n", "Real", "output", "1", 0.0))
    DEPENDENCIES = {"n": []}

    def __init__(self, name: str, **start: Any) -> None:
        super().__init__(name, **start)
        self.log: list[tuple[float, float, float]] = []

    def advance(self, time: float, step_size: float) -> None:
        self.log.append((time, step_size, self.values["u"]))
        self.values["n"] = float(len(self.log))


class Exploder(PythonUnit):
    """Output goes NaN at t >= t_bad (a parameter)."""

    VARIABLES = (("y", "Real", "output", "1", 0.0), ("t_bad", "Real", "parameter", "s", 0.05))
    DEPENDENCIES = {"y": []}

    def advance(self, time: float, step_size: float) -> None:
        self.values["y"] = float("nan") if time + step_size >= self.values["t_bad"] else 1.0


def python_system(name: str, units: dict[str, Callable[[], PythonUnit]],
                  connections: list[tuple[str, str]], stop: float = 1.0, step: float = 0.01,
                  parameters: dict[str, Any] | None = None,
                  multiples: dict[str, int] | None = None) -> System:
    """A :class:`System` of Python units: connections as ``("a.y", "b.u")`` pairs."""
    system = System(name=name, experiment=Experiment(0.0, stop, step))
    for inst, factory in units.items():
        multiple = (multiples or {}).get(inst, 1)
        system.components[inst] = Component(inst, factory=factory, step_multiple=multiple)
    for src, dst in connections:
        system.connections.append(Connection(tuple(src.split(".", 1)), tuple(dst.split(".", 1))))  # type: ignore[arg-type]
    for qualified, value in (parameters or {}).items():
        system.parameter_sets[""][tuple(qualified.split(".", 1))] = value  # type: ignore[index]
    return system
