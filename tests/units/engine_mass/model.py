"""Point mass m x'' = F, integrated exactly for a force held over the step (engine tests)."""

from __future__ import annotations

from typing import Any


class Mass:
    def __init__(self, m: float, x0: float, v0: float) -> None:
        self.m = m
        self.x = x0
        self.v = v0

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        return {"x": self.x, "v": self.v}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        a = inputs["F"] / self.m
        self.x += self.v * dt + 0.5 * a * dt * dt
        self.v += a * dt
