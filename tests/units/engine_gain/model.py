"""Static gain y = k u with an integer output counter of steps (engine tests)."""

from __future__ import annotations

from typing import Any


class Gain:
    def __init__(self, k: float) -> None:
        self.k = k
        self.steps = 0

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"y": self.k * inputs["u"], "steps": self.steps}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        self.steps += 1
