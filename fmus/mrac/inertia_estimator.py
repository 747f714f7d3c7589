"""On-line estimate of an assembly's inertia from its encoder angle and the commands that acted on it: what
the MRAC's delay predictor schedules its drive model on (``inertia_gate_2``; docs/sbw_rig.md, "The drive
loop's margin under Jacobi").

Why: under Jacobi stepping the drive loop keeps 4.5 dB of gain margin at 38 Hz with the predictor's model at
the nominal inertia, and the loop gain there goes as (model inertia) / (true inertia), so a drive lighter than
0.6x nominal limit-cycles (40-60 Hz).  With the model's inertia at the true one the loop keeps 4.0-5.7 dB at
every inertia of the +-50 % box (``benchmarks/sbw_rig_drive_margin.py --stepping jacobi --scheduled``).

How: over one cycle with the command held, a rigid axis of inertia I moves as the exact zero-order hold of
the double integrator::

    theta[k] - 2*theta[k-1] + theta[k-2] = h^2 / I * (u[k-1] + u[k-2]) / 2

(``u[j]``: the command that acted from reading j to reading j+1; the loads the model does not name, the
friction, the spring, the road, are slow or in quadrature with the acceleration at the frequencies kept).
Both sides go through the same band-pass (a 2nd-order Butterworth high-pass and low-pass, ``band_hz``): it
keeps the loop's own ringing (40-60 Hz) and takes out the loads (below 30 Hz: the road torque, a chirp's
10 Hz) and the encoder's noise (above 150 Hz).  The estimate is the reverse least-squares ratio
``I = sum(u_f^2) / sum(a_f * u_f)`` (a_f the band-passed second difference over h^2): the command is known
to the bit, the acceleration from differenced counts is noisy, and the ordinary ratio
``sum(a_f*u_f) / sum(a_f^2)`` is biased low by that noise (measured on the circle rig under Jacobi: 0.17
against the true 0.235 kg.m2 in a 4.5 N.m step's transient and a 1.5 N.m chirp, where the reverse ratio gives
0.232).

When: only while the band-passed command is large, its RMS over ``window`` above ``gate`` (N.m): a drive that
rings.  A loop that tracks has almost nothing there (the slalom and circle rigs: below 1.4 N.m; a 4.5 N.m
step's transient and a 1.5 N.m chirp's fast half up to 5-6 N.m, where the estimate is the true inertia
within 1.5 %); a light drive ringing under Jacobi 2-15 N.m.  Outside the gate the estimate holds:
the inertia of a drive does not change, and a loop that no longer rings has nothing to learn it from.  The
sums forget over ``memory`` seconds of gated samples; an estimate counts after ``settle`` seconds of them.
What the MRAC does with it (``inertia_tolerance_2``, ``inertia_range_2``): ``Mrac._schedule_drive``.

Run-time deps: stdlib only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


class Biquad:
    """A 2nd-order Butterworth section (``"high"`` or ``"low"`` pass at ``hz``), bilinear with pre-warping
    (the same coefficients as ``scipy.signal.butter(2, hz, btype, fs=1/h)``), direct form I."""

    def __init__(self, kind: str, hz: float, h: float) -> None:
        if kind not in ("high", "low"):
            raise ValueError(f"Biquad: kind must be 'high' or 'low', got {kind!r}")
        if not 0.0 < hz < 0.5 / h:
            raise ValueError(f"Biquad: the corner must be within (0, {0.5 / h:g}) Hz, got {hz!r}")
        k = math.tan(math.pi * hz * h)
        norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
        if kind == "high":
            self.b = (norm, -2.0 * norm, norm)
        else:
            self.b = (k * k * norm, 2.0 * k * k * norm, k * k * norm)
        self.a = (2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm)
        self.x = [0.0, 0.0]
        self.y = [0.0, 0.0]

    def __call__(self, value: float) -> float:
        (b0, b1, b2), (a1, a2), x, y = self.b, self.a, self.x, self.y
        out = b0 * value + b1 * x[0] + b2 * x[1] - a1 * y[0] - a2 * y[1]
        x[1], x[0] = x[0], value
        y[1], y[0] = y[0], out
        return out


class BandPass:
    """High-pass then low-pass, each a 2nd-order Butterworth section."""

    def __init__(self, band_hz: Sequence[float], h: float) -> None:
        self.sections = (Biquad("high", band_hz[0], h), Biquad("low", band_hz[1], h))

    def __call__(self, value: float) -> float:
        for section in self.sections:
            value = section(value)
        return value


class InertiaEstimator:
    """One assembly's inertia from its readings and the commands that acted between them."""

    def __init__(self, gate: float, band_hz: Sequence[float] = (30.0, 150.0), window: float = 0.05,
                 memory: float = 0.2, settle: float = 0.02) -> None:
        band = [float(x) for x in band_hz]
        if len(band) != 2 or not 0.0 < band[0] < band[1]:
            raise ValueError(f"mrac: inertia_band_hz needs [low, high] with 0 < low < high, got {band}")
        for name, value in (("gate", gate), ("window", window), ("memory", memory), ("settle", settle)):
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"mrac: the inertia estimate's {name} must be finite and > 0, got {value!r}")
        self.gate = float(gate)
        self.band_hz = band
        self.window = float(window)
        self.memory = float(memory)
        #: an estimate counts from ``settle`` seconds of gated samples on (their weight 1 - lambda^n)
        self.min_weight = 1.0 - math.exp(-float(settle) / self.memory)
        self.h: float | None = None
        self._filters: tuple[BandPass, BandPass] | None = None
        self.readings: list[float] = []  # the last two angles (oldest first)
        self.last_command: float | None = None
        #: the band-passed command's mean square over ``window`` (the gate) and the gated sums
        self.power = 0.0
        self.s_uu = 0.0
        self.s_au = 0.0
        self.weight = 0.0
        #: the estimate [kg.m2] (None: not enough gated samples yet)
        self.inertia: float | None = None

    def _start(self, h: float) -> None:
        self.h = h
        self._filters = (BandPass(self.band_hz, h), BandPass(self.band_hz, h))
        self._window_gain = 1.0 - math.exp(-h / self.window)
        self._forget = math.exp(-h / self.memory)

    @property
    def gated(self) -> bool:
        """Whether the band-passed command is above the gate (the drive rings)."""
        return self.power > self.gate * self.gate

    def update(self, theta: float, applied: float, h: float) -> float | None:
        """One reading ``theta`` [rad] and the command ``applied`` [N.m] that acted from the last reading
        to it; the estimate after it (None while there is none)."""
        if self.h != h:
            self._start(h)
            self.readings = []
            self.last_command = None
        readings, last = self.readings, self.last_command
        self.last_command = applied
        readings.append(theta)
        if len(readings) < 3 or last is None:
            return self.inertia
        acceleration = (readings[2] - 2.0 * readings[1] + readings[0]) / (h * h)
        del readings[0]
        accel_filter, command_filter = self._filters
        a_f = accel_filter(acceleration)
        u_f = command_filter(0.5 * (applied + last))
        self.power += self._window_gain * (u_f * u_f - self.power)
        if self.gated:
            lam = self._forget
            self.s_uu = lam * self.s_uu + u_f * u_f
            self.s_au = lam * self.s_au + a_f * u_f
            self.weight = lam * self.weight + (1.0 - lam)
            if self.weight >= self.min_weight and self.s_au > 0.0:
                self.inertia = self.s_uu / self.s_au
        return self.inertia
