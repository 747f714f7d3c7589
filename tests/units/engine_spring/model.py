"""Spring-damper force F = -k x - c v (engine tests): pure direct feedthrough."""

from __future__ import annotations

from typing import Any


class SpringDamper:
    def __init__(self, k: float, c: float) -> None:
        self.k = k
        self.c = c

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"F": -self.k * inputs["x"] - self.c * inputs["v"]}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        return None
