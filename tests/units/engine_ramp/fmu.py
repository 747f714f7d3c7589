"""FMU shell of the engine-test ramp: an angle output in degrees (tests unit conversion, NaN)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var
from .model import Ramp


class engine_ramp(ShellSlave):
    description = "Angle ramp y = y0 + rate*t in deg; goes NaN at blow_up_at >= 0 (engine tests)"
    DEFAULT_EXPERIMENT = (0.0, 1.0, 0.01)
    VARIABLES = (
        Var("rate", "parameter", "deg/s", "ramp rate", start=90.0),
        Var("y0", "parameter", "deg", "initial angle", start=0.0),
        Var("blow_up_at", "parameter", "s", "time the output turns NaN (negative: never)", start=-1.0),
        Var("label", "parameter", "1", "free text (String parameter test)", start="ramp", type="String"),
        Var("y", "output", "deg", "angle", depends_on=()),
    )

    def make_model(self, params: dict[str, Any]) -> Ramp:
        return Ramp(params["rate"], params["y0"], params["blow_up_at"])
