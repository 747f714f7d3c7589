"""Driver torque profiles ``tau_sw(t)`` for the steer-by-wire systems (spec sbw.md section 4).

Profiles (String parameter ``profile``), every number a parameter:

* ``slalom`` (thesis case 1): ``A*sin(omega*t)*(1 - exp(-r*t))``, A = 0.8 N.m, omega = 5 rad/s, r = 3 1/s;
* ``circle`` (thesis case 2): ``A*(1 - exp(-r*t))``, A = 0.9 N.m, r = 3 1/s;
* ``step``: 0 before ``step_time``, ``step_amplitude`` from then on;
* ``ramp``: 0 before ``ramp_start``, then ``ramp_rate*(t - ramp_start)``, clipped to ``+-ramp_limit``;
* ``chirp`` (frequency response): ``A*sin(phase(t))`` for ``0 <= t <= chirp_duration`` (0 after),
  the instantaneous frequency sweeping ``chirp_f0`` -> ``chirp_f1`` [Hz] linearly or exponentially
  (``chirp_sweep``);
* ``table``: a time table, linear between points and held beyond both ends, read from the CSV
  file ``table_file`` (columns time [s], torque [N.m]) or, when ``table_file`` is empty, the
  first ``table_points`` entries of the inline vectors ``table_time`` / ``table_torque`` (so an
  SSP alone can carry it).

``offset`` [N.m] is added to every profile.  The model also returns the exact time derivative
``dtau_sw`` (0 at the jump of ``step``; the segment slope of ``table``), which the reference
model can use as the slope of its input hold.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from ..sbw_common.tables import TimeTable, read_csv_table

PROFILES = ("slalom", "circle", "step", "ramp", "chirp", "table")
TABLE_SIZE = 16

DEFAULTS: dict[str, Any] = {
    "profile": "circle",
    "offset": 0.0,
    "slalom_amplitude": 0.8,
    "slalom_omega": 5.0,
    "slalom_rise_rate": 3.0,
    "circle_amplitude": 0.9,
    "circle_rise_rate": 3.0,
    "step_amplitude": 1.0,
    "step_time": 0.1,
    "ramp_rate": 0.5,
    "ramp_start": 0.0,
    "ramp_limit": 1.0,
    "chirp_amplitude": 0.5,
    "chirp_f0": 0.1,
    "chirp_f1": 10.0,
    "chirp_duration": 10.0,
    "chirp_sweep": "linear",
    "table_file": "",
    "table_points": 2,
    "table_time": [float(i) for i in range(TABLE_SIZE)],
    "table_torque": [0.0] * TABLE_SIZE,
}


class Driver:
    """A driver torque profile: ``value(t) -> (tau_sw, dtau_sw)``; stateless."""

    def __init__(self, params: dict[str, Any] | None = None) -> None:
        p = dict(DEFAULTS)
        if params:
            unknown = set(params) - set(DEFAULTS)
            if unknown:
                raise ValueError(f"driver: unknown parameters {sorted(unknown)}")
            p.update(params)
        profile = str(p["profile"]).strip().lower()
        if profile not in PROFILES:
            raise ValueError(f"driver: profile must be one of {PROFILES}, got {p['profile']!r}")
        self.profile = profile
        self.params = p
        self.offset = float(p["offset"])
        self.table: TimeTable | None = None
        if profile == "chirp":
            self._setup_chirp(p)
        elif profile == "table":
            self.table = self._load_table(p)
        self._value = getattr(self, f"_{profile}")

    # -- set-up -----------------------------------------------------------------
    def _setup_chirp(self, p: dict[str, Any]) -> None:
        f0, f1, duration = float(p["chirp_f0"]), float(p["chirp_f1"]), float(p["chirp_duration"])
        sweep = str(p["chirp_sweep"]).strip().lower()
        if not duration > 0.0:
            raise ValueError(f"driver: chirp_duration must be > 0, got {duration}")
        if sweep not in ("linear", "exponential"):
            raise ValueError(f"driver: chirp_sweep must be 'linear' or 'exponential', got {sweep!r}")
        if sweep == "exponential" and not (f0 > 0.0 and f1 > 0.0):
            raise ValueError("driver: an exponential chirp needs chirp_f0 > 0 and chirp_f1 > 0")
        if f0 < 0.0 or f1 < 0.0:
            raise ValueError("driver: chirp frequencies must be >= 0")
        self.chirp_sweep = sweep

    @staticmethod
    def _load_table(p: dict[str, Any]) -> TimeTable:
        file = str(p["table_file"]).strip()
        if file:
            times, torques = read_csv_table(Path(file).expanduser())
            return TimeTable(times, torques, f"driver table {file}")
        n = int(p["table_points"])
        times, torques = list(p["table_time"]), list(p["table_torque"])
        if not 1 <= n <= min(len(times), len(torques)):
            raise ValueError(f"driver: table_points must be in 1..{min(len(times), len(torques))}, got {n}")
        return TimeTable(times[:n], torques[:n], "driver inline table")

    # -- the profiles: each returns (tau, dtau/dt) without the offset ----------------
    def _slalom(self, t: float) -> tuple[float, float]:
        p = self.params
        a, w, r = float(p["slalom_amplitude"]), float(p["slalom_omega"]), float(p["slalom_rise_rate"])
        rise = 1.0 - math.exp(-r * t)
        s, c = math.sin(w * t), math.cos(w * t)
        return a * s * rise, a * (w * c * rise + s * r * (1.0 - rise))

    def _circle(self, t: float) -> tuple[float, float]:
        p = self.params
        a, r = float(p["circle_amplitude"]), float(p["circle_rise_rate"])
        e = math.exp(-r * t)
        return a * (1.0 - e), a * r * e

    def _step(self, t: float) -> tuple[float, float]:
        p = self.params
        return (float(p["step_amplitude"]) if t >= float(p["step_time"]) else 0.0), 0.0

    def _ramp(self, t: float) -> tuple[float, float]:
        p = self.params
        rate, start, limit = float(p["ramp_rate"]), float(p["ramp_start"]), abs(float(p["ramp_limit"]))
        if t < start:
            return 0.0, 0.0
        value = rate * (t - start)
        if value > limit:
            return limit, 0.0
        if value < -limit:
            return -limit, 0.0
        return value, rate

    def _chirp(self, t: float) -> tuple[float, float]:
        p = self.params
        a, f0, f1, T = (float(p[k]) for k in ("chirp_amplitude", "chirp_f0", "chirp_f1", "chirp_duration"))
        if t < 0.0 or t > T:
            return 0.0, 0.0
        if self.chirp_sweep == "linear":
            k = (f1 - f0) / T
            phase = 2.0 * math.pi * (f0 * t + 0.5 * k * t * t)
            freq = f0 + k * t
        else:
            ratio = f1 / f0
            if ratio == 1.0:
                phase, freq = 2.0 * math.pi * f0 * t, f0
            else:
                g = math.log(ratio) / T
                phase = 2.0 * math.pi * f0 * (math.exp(g * t) - 1.0) / g
                freq = f0 * math.exp(g * t)
        return a * math.sin(phase), a * 2.0 * math.pi * freq * math.cos(phase)

    def _table(self, t: float) -> tuple[float, float]:
        assert self.table is not None
        return self.table.value_and_slope(t)

    # -- the model interface --------------------------------------------------------
    def value(self, t: float) -> tuple[float, float]:
        """``(tau_sw, dtau_sw)`` at time ``t``."""
        tau, dtau = self._value(t)
        return tau + self.offset, dtau

    def frequency(self, t: float) -> float:
        """Instantaneous chirp frequency [Hz] at ``t`` (0 outside the sweep, or for other profiles)."""
        if self.profile != "chirp":
            return 0.0
        p = self.params
        f0, f1, T = float(p["chirp_f0"]), float(p["chirp_f1"]), float(p["chirp_duration"])
        if t < 0.0 or t > T:
            return 0.0
        if self.chirp_sweep == "linear":
            return f0 + (f1 - f0) * t / T
        return f0 * (f1 / f0) ** (t / T)

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, float]:
        tau, dtau = self.value(t)
        return {"tau_sw": tau, "dtau_sw": dtau, "chirp_frequency": self.frequency(t)}

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        """Nothing to integrate: the profile is a function of time."""
