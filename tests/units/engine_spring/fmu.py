"""FMU shell of the engine-test spring-damper: position and velocity in, force out."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var
from .model import SpringDamper


class engine_spring(ShellSlave):
    description = "Spring-damper F = -k x - c v (engine tests)"
    DEFAULT_EXPERIMENT = (0.0, 5.0, 0.01)
    VARIABLES = (
        Var("k", "parameter", "N/m", "stiffness", start=4.0),
        Var("c", "parameter", "N.s/m", "damping", start=0.4),
        Var("x", "input", "m", "position", start=0.0),
        Var("v", "input", "m/s", "velocity", start=0.0),
        Var("F", "output", "N", "spring-damper force", depends_on=("x", "v")),
    )

    def make_model(self, params: dict[str, Any]) -> SpringDamper:
        return SpringDamper(params["k"], params["c"])
