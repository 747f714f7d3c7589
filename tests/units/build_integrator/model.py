"""A first-order integrator dy/dt = k*u with a hidden step counter (build tests)."""

from __future__ import annotations

from typing import Any


class Integrator:
    """Exact for piecewise-constant u: y(t+dt) = y(t) + k*u*dt.  ``steps`` is hidden state."""

    def __init__(self, k: float, y0: float) -> None:
        self.k = k
        self.y = y0
        self.steps = 0

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"y": self.y, "n_steps": float(self.steps)}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        self.y += self.k * inputs["u"] * dt
        self.steps += 1
