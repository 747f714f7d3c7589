"""The rig configuration record (:class:`RigConfig`) and where configurations live.

The lowest module of ``hil``'s configuration: :mod:`hil.rig` reads TOML files into a
:class:`RigConfig`, :mod:`hil.unit` runs a rig described by one; neither imports the
other's consumer (``rig`` -> ``unit`` -> ``config``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .safety import SafetyLimits

CONFIG_DIR = Path(__file__).with_name("configs")
HIL_DIR = Path(__file__).parent
REPLACEABLE = ("sbw_plant", "driver")


@dataclass
class RigConfig:
    name: str
    path: Path | None = None
    replaces: tuple[str, ...] = REPLACEABLE
    cycle_time: float = 1e-3
    dbc: Path = HIL_DIR / "sbw_rig.dbc"
    log_format: str = "blf"
    on_fault: str = "stop"
    auto_arm: bool = True
    lockstep: bool = False
    answer_timeout: float = 0.0
    startup_timeout: float = 2.0
    bus: dict[str, Any] = field(default_factory=lambda: {"interface": "virtual", "channel": "sbw_rig"})
    limits: SafetyLimits = field(default_factory=SafetyLimits)
    velocity_cutoff_hz: float = 200.0
    torque_filter_hz: float = 20.0
    torque_estimator: str = "crossings"  # fmus.sbw_sensors.model.TORQUE_ESTIMATORS
    spin_margin: float = 3e-4
    sched_fifo: bool = False
    mlockall: bool = False
    disable_gc: bool = True
    emulator: dict[str, Any] | None = None
    controller_set: dict[str, Any] = field(default_factory=dict)
    description: str = ""

    @property
    def where(self) -> str:
        return str(self.path) if self.path else f"rig configuration {self.name!r}"
