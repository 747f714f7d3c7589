"""FMU shell of the build-test gain: direct feedthrough from ``u`` to ``y``."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var
from .model import Gain


class build_gain(ShellSlave):
    description = "Two-channel static gain y = +-k*u (build tests)"
    DEFAULT_EXPERIMENT = (0.0, 1.0, 0.01)
    VARIABLES = (
        Var("k", "parameter", "1", "gain factor", start=2.0),
        Var("mode", "parameter", "1", "'plain': y = k*u, 'negate': y = -k*u", start="plain", type="String"),
        Var("u", "input", "rad", "input angles", start=0.0, size=2),
        Var("y", "output", "rad", "scaled angles", size=2, depends_on=("u",)),
    )

    def make_model(self, params: dict[str, Any]) -> Gain:
        return Gain(params["k"], params["mode"])
