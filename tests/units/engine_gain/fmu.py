"""FMU shell of the engine-test gain: an angle in, the scaled angle out (direct feedthrough)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var
from .model import Gain


class engine_gain(ShellSlave):
    description = "Static gain y = k*u on an angle in rad (engine tests)"
    DEFAULT_EXPERIMENT = (0.0, 1.0, 0.01)
    VARIABLES = (
        Var("k", "parameter", "1", "gain", start=2.0),
        Var("u", "input", "rad", "angle in", start=0.0),
        Var("y", "output", "rad", "scaled angle", depends_on=("u",)),
        Var("steps", "output", "1", "steps taken", type="Integer", start=0, depends_on=()),
    )

    def make_model(self, params: dict[str, Any]) -> Gain:
        return Gain(params["k"])
