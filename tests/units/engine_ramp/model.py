"""Angle ramp y = y0 + rate * t in degrees, a state of the unit (engine tests)."""

from __future__ import annotations

from typing import Any


class Ramp:
    def __init__(self, rate: float, y0: float, blow_up_at: float) -> None:
        self.rate = rate
        self.y = y0
        self.blow_up_at = blow_up_at

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"y": self.y}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        self.y += self.rate * dt
        if self.blow_up_at >= 0.0 and t + dt >= self.blow_up_at - 1e-12:
            self.y = float("nan")
