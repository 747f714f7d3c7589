"""FMU shell of the build-test integrator: no direct feedthrough."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var
from .model import Integrator


class build_integrator(ShellSlave):
    description = "Integrator dy/dt = k*u (build tests)"
    DEFAULT_EXPERIMENT = (0.0, 2.0, 0.001)
    VARIABLES = (
        Var("k", "parameter", "1", "integration gain", start=1.0),
        Var("y0", "parameter", "rad", "initial value of y", start=0.0),
        Var("u", "input", "rad/s", "integrand (a rate)", start=0.0),
        Var("y", "output", "rad", "integral of k*u", depends_on=()),
        Var("n_steps", "output", "1", "steps taken (hidden model state)"),
    )

    def make_model(self, params: dict[str, Any]) -> Integrator:
        return Integrator(params["k"], params["y0"])
