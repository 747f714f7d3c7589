"""Velocity from encoder counts: backward difference and a first-order low-pass.

The state frames carry encoder counts only.  The HIL unit turns them into
angle and velocity:

    theta_k = counts_k * 2*pi / 72000
    v_raw   = (theta_k - theta_{k-1}) / (n * h)      n = cycles since the last frame
    v_k     = v_{k-1} + a * (v_raw - v_{k-1}),       a = h / (tau + h)

with ``tau = 1 / (2*pi*cutoff_hz)``.  Delay at low frequencies: the backward
difference is centred half a sample back (h/2) and the low-pass (backward
Euler discretisation) adds ``tau``: the estimate lags the true velocity by
``h/2 + tau`` (:meth:`EncoderVelocity.delay`), 0.5 ms + 0.8 ms = 1.3 ms at
the default 200 Hz cutoff and 1 kHz.  Quantisation: one count per cycle is
a velocity step of 2*pi/72000/h = 0.087 rad/s; the filter averages it over
about ``tau/h`` cycles (noise amplitude divided by roughly sqrt(2*tau/h)).
"""

from __future__ import annotations

import math

from .matrix import RAD_PER_COUNT


class EncoderVelocity:
    """Angle and filtered velocity of one encoder axis."""

    def __init__(self, cycle_time: float, cutoff_hz: float = 200.0,
                 rad_per_count: float = RAD_PER_COUNT) -> None:
        if not (cycle_time > 0 and cutoff_hz > 0):
            raise ValueError("cycle time and cutoff must be positive")
        self.h = float(cycle_time)
        self.tau = 1.0 / (2.0 * math.pi * cutoff_hz)
        self.alpha = self.h / (self.tau + self.h)
        self.rad_per_count = rad_per_count
        self.angle = 0.0
        self.velocity = 0.0
        self._counts: int | None = None

    @property
    def delay(self) -> float:
        """Low-frequency lag of the velocity estimate, s."""
        return 0.5 * self.h + self.tau

    def reset(self, counts: int | None = None) -> None:
        self._counts = counts
        self.angle = 0.0 if counts is None else counts * self.rad_per_count
        self.velocity = 0.0

    def update(self, counts: int, cycles: int = 1) -> tuple[float, float]:
        """Feed a new reading taken ``cycles`` cycles after the previous one."""
        angle = counts * self.rad_per_count
        if self._counts is None:
            self._counts = counts
            self.angle = angle
            return angle, self.velocity
        n = max(1, cycles)
        raw = (counts - self._counts) * self.rad_per_count / (n * self.h)
        alpha = 1.0 - (1.0 - self.alpha) ** n
        self.velocity += alpha * (raw - self.velocity)
        self._counts = counts
        self.angle = angle
        return angle, self.velocity
