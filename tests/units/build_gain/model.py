"""A static two-channel gain whose sign is chosen by a String parameter (build tests)."""

from __future__ import annotations

from typing import Any

import numpy as np

_SIGN = {"plain": 1.0, "negate": -1.0}


class Gain:
    """y[i] = s * k * u[i] with s = +1 for mode "plain", -1 for "negate"; no state."""

    def __init__(self, k: float, mode: str) -> None:
        if mode not in _SIGN:
            raise ValueError(f"mode must be one of {sorted(_SIGN)}, not {mode!r}")
        self.scale = _SIGN[mode] * k

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, Any]:
        # numpy on purpose: proves a non-Python host's embedded interpreter can import it
        return {"y": (self.scale * np.asarray(inputs["u"], dtype=float)).tolist()}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        return None
