"""Sweep files (TOML) for designs too large for the command line.

::

    system = "sbw_slalom.ssp"          # SSP path (relative to this file) or a bundled system name
    samples = 200                      # Monte Carlo draws of the random factors
    seed = 1
    stop_time = 10.0                   # optional: start_time, step_size, algorithm, parameter_set,
                                       #   parameter_bindings (ssp | libcosim)
    output = "mrac_robustness.csv"     # relative to this file
    workers = 2                        # or scheduler = "tcp://host:8786"
    trajectories = "runs"              # optional: one results CSV per run in this folder
    system_metrics = true              # the system's own end-of-run figures
    unit_loader = "auto"               # auto | binary | python, as cosim run --unit-loader
    reuse_units = true                 # keep each worker's units across runs (fmi2Reset between them)

    [vary]                             # SPEC strings as on the command line, or TOML values
    "sbw_plant.I1" = "±30%"
    "sbw_reference.boost_scale" = [0.5, 1.0, 1.5]
    "sbw_reference.Ksc" = { range = [20.0, 50.0], count = 4 }

    [set]                              # fixed values for every run
    "mrac.k_1" = 2.0

    [metrics]                          # user expressions (cosim.sweep.expressions)
    theta_sw_peak = "max(abs(sbw_reference.theta_sw))"

Command-line options override the file's values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..structured_text import read_toml

_KEYS = {"system", "samples", "seed", "stop_time", "start_time", "step_size", "algorithm", "parameter_set",
         "parameter_bindings",
         "output", "workers", "scheduler", "trajectories", "system_metrics", "vary", "set", "metrics",
         "description", "record", "unit_loader", "reuse_units"}


@dataclass
class SweepFile:
    path: Path
    system: str
    vary: dict[str, Any]
    options: dict[str, Any] = field(default_factory=dict)
    fixed: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, str] = field(default_factory=dict)


def is_sweep_file(path: str | Path) -> bool:
    path = Path(path)
    if path.suffix != ".toml" or not path.is_file():
        return False
    try:
        return "vary" in read_toml(path, "sweep file")
    except InputError:
        return False


def load_sweep_file(path: str | Path) -> SweepFile:
    path = Path(path)
    raw = read_toml(path, "sweep file", "sweep file not found")
    unknown = sorted(set(raw) - _KEYS)
    if unknown:
        raise InputError(f"{path}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(_KEYS))})")
    if "system" not in raw or not isinstance(raw["system"], str):
        raise InputError(f"{path}: 'system' (an SSP path or bundled system name) is required")
    for table in ("vary", "set", "metrics"):
        if table in raw and not isinstance(raw[table], dict):
            raise InputError(f"{path}: [{table}] must be a table")
    if "reuse_units" in raw and not isinstance(raw["reuse_units"], bool):
        raise InputError(f"{path}: reuse_units must be true or false, got {raw['reuse_units']!r}")
    if "unit_loader" in raw and raw["unit_loader"] not in ("auto", "binary", "python"):
        raise InputError(f"{path}: unit_loader {raw['unit_loader']!r}: choose from auto, binary, python")
    if not raw.get("vary"):
        raise InputError(f"{path}: [vary] names no parameter")
    system = raw["system"]
    candidate = path.parent / system
    if candidate.exists():
        system = str(candidate)
    options = {k: raw[k] for k in _KEYS - {"system", "vary", "set", "metrics", "description"} if k in raw}
    for key in ("output", "trajectories"):
        if key in options:
            options[key] = str(path.parent / options[key])
    metrics = raw.get("metrics", {})
    for name, text in metrics.items():
        if not isinstance(text, str):
            raise InputError(f"{path}: metrics.{name} must be an expression string")
    return SweepFile(path, system, dict(raw["vary"]), options, dict(raw.get("set", {})), dict(metrics))
