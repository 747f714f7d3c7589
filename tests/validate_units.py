"""Plain-Python units the validation tests drive (no FMU build needed)."""

from __future__ import annotations

import math

from cosim.engine.component import PythonUnit


class AligningWheel(PythonUnit):
    """A road wheel that settles (first order, exact update) to ``gain * tau_sw``.

    ``tau_road = Mz(theta_rw)`` with the CarSim-fit polynomial in degrees (or in
    radians with ``mz_angle_unit = "rad"``), the relation the bundled case checks.
    """

    VARIABLES = (
        ("tau_sw", "Real", "input", "N.m", 0.0),
        ("theta_rw", "Real", "output", "rad", 0.0),
        ("tau_road", "Real", "output", "N.m", 0.0),
        ("gain", "Real", "parameter", "rad/N.m", 0.035),
        ("time_constant", "Real", "parameter", "s", 0.02),
        ("Mz0", "Real", "parameter", "N.m", 7e-5),
        ("Mz1", "Real", "parameter", "N.m", 62.467),
        ("Mz2", "Real", "parameter", "N.m", 0.027),
        ("Mz3", "Real", "parameter", "N.m", 0.3655),
        ("mz_angle_unit", "String", "parameter", None, "deg"),
    )

    def compute_outputs(self) -> None:
        v = self.values
        theta = v["theta_rw"] * (180.0 / math.pi if v["mz_angle_unit"] == "deg" else 1.0)
        v["tau_road"] = v["Mz3"] * theta**3 - v["Mz2"] * theta**2 - v["Mz1"] * theta + v["Mz0"]

    def advance(self, time: float, step_size: float) -> None:
        v = self.values
        target = v["gain"] * v["tau_sw"]
        v["theta_rw"] = target + (v["theta_rw"] - target) * math.exp(-step_size / v["time_constant"])


class MassSpringDamper(PythonUnit):
    """m x'' + c x' + k x = F, exact zero-order-hold update (matrix exponential)."""

    VARIABLES = (
        ("F", "Real", "input", "N", 0.0),
        ("x", "Real", "output", "m", 0.0),
        ("v", "Real", "output", "m/s", 0.0),
        ("m", "Real", "parameter", "kg", 1.0),
        ("c", "Real", "parameter", "N.s/m", 0.4),
        ("k", "Real", "parameter", "N/m", 4.0),
    )

    _transitions: dict[tuple[float, ...], object] = {}

    def advance(self, time: float, step_size: float) -> None:
        import numpy as np
        from scipy.linalg import expm

        v = self.values
        key = (step_size, v["m"], v["c"], v["k"], v["F"])
        phi = self._transitions.get(key)
        if phi is None:
            m = v["m"]
            a = np.array([[0.0, 1.0, 0.0], [-v["k"] / m, -v["c"] / m, v["F"] / m], [0.0, 0.0, 0.0]])
            phi = self._transitions[key] = expm(a * step_size)
        state = phi @ np.array([v["x"], v["v"], 1.0])
        v["x"], v["v"] = float(state[0]), float(state[1])
