"""FMU shell of the engine-test mass: force in, position and velocity out (no feedthrough)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var
from .model import Mass


class engine_mass(ShellSlave):
    description = "Point mass m x'' = F, exact over a step with F held (engine tests)"
    DEFAULT_EXPERIMENT = (0.0, 5.0, 0.01)
    VARIABLES = (
        Var("m", "parameter", "kg", "mass", start=1.0),
        Var("x0", "parameter", "m", "initial position", start=1.0),
        Var("v0", "parameter", "m/s", "initial velocity", start=0.0),
        Var("F", "input", "N", "applied force", start=0.0),
        Var("x", "output", "m", "position", depends_on=()),
        Var("v", "output", "m/s", "velocity", depends_on=()),
    )

    def make_model(self, params: dict[str, Any]) -> Mass:
        return Mass(params["m"], params["x0"], params["v0"])
