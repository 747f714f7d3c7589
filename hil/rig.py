"""Rig configuration (TOML) and ``units_for``: what ``cosim run --rig`` calls.

A rig configuration names the SSP instances the rig replaces, the python-can
bus, the DBC file, the control cycle, the safety limits and timeouts, and
(for a virtual rig) the emulator.  Example (``hil/configs/emulated.toml``)::

    name = "emulated"
    replaces = ["sbw_plant", "driver"]
    cycle_time = 1e-3               # s
    dbc = "sbw_rig.dbc"             # relative to the config file, else to hil/
    log_format = "blf"              # CAN log beside the results: blf | asc
    on_fault = "stop"               # stop: end the run (exit 1) | continue: stay in the safe state
    startup_timeout = 2.0           # s to wait for the first state frames
    [bus]                           # can.Bus(**bus)
    interface = "virtual"
    channel = "sbw_rig"
    [limits]                        # hil.safety.SafetyLimits fields
    t1_limit = 5.0
    [velocity]
    cutoff_hz = 200.0               # encoder velocity low-pass
    torque_filter_hz = 20.0         # driver torque low-pass before the reference (0: raw)
    torque_estimator = "crossings"  # crossings: the reading's level crossings | reading: the raw reading
    [realtime]
    lockstep = true                 # the rig answers each sync: await a late answer ...
    answer_timeout = 0.002          # ... for up to this many s past the deadline
    spin_margin = 3e-4
    sched_fifo = false
    mlockall = false
    disable_gc = true               # no garbage collection while the loop runs
    [emulator]                      # absent on a real rig
    mode = "in-process"             # in-process (same bus object space) | process (loopback hub)
    road_load = "bus"               # bus | drive_angle
    watchdog_timeout = 0.05
    faults = [ {kind = "bad_crc", start = 1500} ]   # optional injections (sync index)
    plant = { I1 = 1.45e-2 }        # optional: the hardware's true sbw_plant parameters, over the
                                    # SSP's (the model's) values: a rig that differs from its model
    [controller.set]                # controller settings this rig needs (see below; optional)
    "mrac.k_2" = 40.0

``[controller.set]`` holds parameter values of the instances that stay in the
master (``"instance.variable" = value``, like ``cosim run --set``): what the
controller needs on this rig's sensors.  ``units_for`` writes them into every
parameter set of the system it is given; ``--set`` (``set_values``) still
overrides them.  Precedence: the SSP's parameter set < the rig configuration <
the command line.  The bundled configurations carry two, what the ``*_rig`` systems
carry too (issue 22, docs/sbw_rig.md): the road-load estimate starting at its nominal
1 and the reference governor; the MRAC's default gains run on the rig (its drive
regressors are built on the reference's noise-free trajectory, docs/design/rig_mrac.md).
The emulator also reads ``command_delay`` and ``measurement_delay`` (cycles, default 0) from
``[emulator]``: the transport delays of :mod:`fmus.sbw_sensors.model`.

The safety layer sees the controller's demand before its own clamp: where the instance that
drives ``sbw_plant.T_1`` / ``T_2`` has outputs ``T_1_demand`` / ``T_2_demand`` (the MRAC),
``units_for`` connects them to the rig's ``sbw_plant`` (:func:`connect_demands`), as the
``*_rig`` systems connect them to ``sbw_bus``.  The safety layer's loss-of-control limits
(``[limits]`` ``max_tracking_error`` ...) are also parameters of the rig's ``sbw_plant``:
``--set sbw_plant.max_tracking_error=0.05`` overrides the configuration.  The emulator's
``[emulator]`` keys ``drive_limit`` (N.m the drive delivers at most) and ``drive_stop_time``
(s from which it applies none) inject a weak or dead drive (loss of control).

``units_for(config, system)`` returns ``{instance: unit}`` for
:func:`cosim.simulation.simulate`'s ``replace_units``; CONFIG is a path or the
name of a bundled configuration (``emulated``, ``crossprocess``,
``socketcan``).

Module layout (one direction): ``rig`` (loading, ``units_for``) -> ``unit`` (the
master units, :class:`hil.unit.RigSession`) -> ``config`` (the :class:`RigConfig`
record both need).  ``unit`` is imported inside ``units_for`` only, so loading and
checking a configuration needs no python-can.
"""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path
from typing import Any

from cosim.errors import InputError

from .config import CONFIG_DIR, HIL_DIR, REPLACEABLE, RigConfig
from .safety import SafetyLimits

__all__ = ["CONFIG_DIR", "HIL_DIR", "REPLACEABLE", "RigConfig", "apply_controller_settings",
           "bundled_configs", "connect_demands", "load_config", "resolve_config_path", "units_for"]


def bundled_configs() -> list[str]:
    return sorted(p.stem for p in CONFIG_DIR.glob("*.toml"))


def resolve_config_path(config: str | Path) -> Path:
    """A configuration file path, or the bundled configuration of that name."""
    path = Path(config)
    if path.is_file():
        return path
    bundled = CONFIG_DIR / f"{path.stem if path.suffix == '.toml' else config}.toml"
    if bundled.is_file() and path.parent == Path("."):
        return bundled
    raise InputError(f"rig configuration {config!r}: no such file and no bundled configuration of that name "
                     f"(bundled: {', '.join(bundled_configs())})")


def _expect(table: dict, key: str, kinds: tuple[type, ...], where: str, default: Any) -> Any:
    if key not in table:
        return default
    value = table[key]
    if isinstance(value, bool) and bool not in kinds:
        raise InputError(f"{where}: '{key}' must be {kinds[0].__name__}, got {value!r}")
    if not isinstance(value, kinds):
        raise InputError(f"{where}: '{key}' must be {kinds[0].__name__}, got {value!r}")
    return value


def load_config(config: str | Path | RigConfig) -> RigConfig:
    """Read and check a rig configuration (see the module docstring)."""
    if isinstance(config, RigConfig):
        return config
    path = resolve_config_path(config)
    where = str(path)
    from cosim.structured_text import read_toml

    data = read_toml(path, "rig configuration")
    known = {"name", "description", "replaces", "cycle_time", "dbc", "log_format", "on_fault", "auto_arm",
             "startup_timeout", "bus", "limits", "velocity", "realtime", "emulator", "controller"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"{where}: unknown keys {', '.join(unknown)} (known: {', '.join(sorted(known))})")
    replaces = tuple(_expect(data, "replaces", (list,), where, list(REPLACEABLE)))
    bad = [r for r in replaces if r not in REPLACEABLE]
    if bad or "sbw_plant" not in replaces:
        raise InputError(f"{where}: 'replaces' must include sbw_plant and may include driver; got {replaces}")
    cycle = float(_expect(data, "cycle_time", (float, int), where, 1e-3))
    if not 1e-4 <= cycle <= 0.1:
        raise InputError(f"{where}: cycle_time {cycle} s is outside 0.1 ms .. 100 ms")
    dbc_name = _expect(data, "dbc", (str,), where, "sbw_rig.dbc")
    dbc = Path(dbc_name)
    if not dbc.is_absolute():
        dbc = (path.parent / dbc) if (path.parent / dbc).is_file() else HIL_DIR / dbc
    if not dbc.is_file():
        raise InputError(f"{where}: DBC file {dbc_name!r} not found")
    log_format = _expect(data, "log_format", (str,), where, "blf").lower()
    if log_format not in ("blf", "asc"):
        raise InputError(f"{where}: log_format must be 'blf' or 'asc', got {log_format!r}")
    on_fault = _expect(data, "on_fault", (str,), where, "stop")
    if on_fault not in ("stop", "continue"):
        raise InputError(f"{where}: on_fault must be 'stop' or 'continue', got {on_fault!r}")
    bus = dict(_expect(data, "bus", (dict,), where, {}))
    if "interface" not in bus:
        raise InputError(f"{where}: [bus] needs 'interface'")
    limits_table = dict(_expect(data, "limits", (dict,), where, {}))
    limit_names = {f.name for f in fields(SafetyLimits)}
    unknown = sorted(set(limits_table) - limit_names)
    if unknown:
        raise InputError(f"{where}: unknown [limits] {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(limit_names))})")
    limits_table.setdefault("cycle_time", cycle)
    try:
        limits = SafetyLimits(**limits_table)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: [limits]: {exc}") from None
    velocity = dict(_expect(data, "velocity", (dict,), where, {}))
    realtime = dict(_expect(data, "realtime", (dict,), where, {}))
    emulator = _expect(data, "emulator", (dict,), where, None)
    if emulator is not None:
        mode = emulator.get("mode", "in-process")
        if mode not in ("in-process", "process"):
            raise InputError(f"{where}: [emulator] mode must be 'in-process' or 'process', got {mode!r}")
        if mode == "in-process" and bus.get("interface") != "virtual":
            raise InputError(f"{where}: an in-process emulator needs [bus] interface = 'virtual'")
        if mode == "process" and bus.get("interface") != "socketcand":
            raise InputError(f"{where}: an emulator process needs [bus] interface = 'socketcand' "
                             "(the loopback hub)")
        _check_true_plant(emulator.get("plant", {}), where)
    controller_set = _controller_set(_expect(data, "controller", (dict,), where, {}), replaces, where)
    return RigConfig(
        name=str(data.get("name", path.stem)), path=path, replaces=replaces, cycle_time=cycle, dbc=dbc,
        log_format=log_format, on_fault=on_fault, auto_arm=bool(data.get("auto_arm", True)),
        lockstep=bool(realtime.get("lockstep", False)),
        answer_timeout=float(realtime.get("answer_timeout", 0.0)),
        startup_timeout=float(data.get("startup_timeout", 2.0)), bus=bus, limits=limits,
        velocity_cutoff_hz=float(velocity.get("cutoff_hz", 200.0)),
        torque_filter_hz=float(velocity.get("torque_filter_hz", 20.0)),
        torque_estimator=_torque_estimator(velocity.get("torque_estimator", "crossings"), where),
        spin_margin=float(realtime.get("spin_margin", 3e-4)),
        sched_fifo=bool(realtime.get("sched_fifo", False)), mlockall=bool(realtime.get("mlockall", False)),
        disable_gc=bool(realtime.get("disable_gc", True)),
        emulator=dict(emulator) if emulator is not None else None,
        controller_set=controller_set,
        description=str(data.get("description", "")),
    )


def _torque_estimator(value: Any, where: str) -> str:
    from fmus.sbw_sensors.model import TORQUE_ESTIMATORS

    if value not in TORQUE_ESTIMATORS:
        raise InputError(f"{where}: [velocity] torque_estimator must be one of "
                         f"{', '.join(map(repr, TORQUE_ESTIMATORS))}, got {value!r}")
    return str(value)


def _check_true_plant(plant: Any, where: str) -> None:
    """``[emulator.plant]``: the emulated hardware's true sbw_plant parameters (numbers, known names)."""
    from fmus.sbw_plant.model import PlantParameters

    if not isinstance(plant, dict):
        raise InputError(f"{where}: [emulator.plant] must be a table of sbw_plant parameters")
    known = {f.name for f in fields(PlantParameters)}
    for name in plant:
        if name not in known:
            raise InputError(f"{where}: [emulator.plant] {name!r} is not an sbw_plant parameter")
    try:
        PlantParameters.from_mapping(dict(plant))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{where}: [emulator.plant]: {exc}") from None


def _controller_set(table: dict, replaces: tuple[str, ...], where: str) -> dict[str, Any]:
    """``[controller] set = {"instance.variable" = value}``, checked."""
    unknown = sorted(set(table) - {"set"})
    if unknown:
        raise InputError(f"{where}: unknown [controller] {', '.join(unknown)} (known: set)")
    values = _expect(table, "set", (dict,), where, {})
    checked: dict[str, Any] = {}
    for name, value in values.items():
        instance, dot, variable = name.partition(".")
        if not (dot and instance and variable):
            raise InputError(f"{where}: [controller.set] {name!r}: expected \"instance.variable\" = value")
        if instance in replaces:
            raise InputError(f"{where}: [controller.set] {name!r}: {instance} is replaced by the rig; "
                             "set only instances that stay in the master")
        if isinstance(value, dict | list) or (isinstance(value, float) and not math.isfinite(value)):
            raise InputError(f"{where}: [controller.set] {name!r}: a finite number, boolean or string, "
                             f"got {value!r}")
        checked[name] = value
    return checked


def apply_controller_settings(cfg: RigConfig, system: Any) -> list[str]:
    """Write ``cfg.controller_set`` into every parameter set of ``system``; lines saying so.

    The values land below ``simulate``'s ``set_values`` (the command line's
    ``--set``), which the engine applies after the parameter set.
    """
    if not cfg.controller_set:
        return []
    sets = getattr(system, "parameter_sets", None)
    if sets is None:
        raise InputError(f"{cfg.where}: [controller.set] needs a system with parameter sets, got {system!r}")
    keys = {}
    for name in cfg.controller_set:
        try:
            keys[name] = system.split_name(name)
        except InputError as exc:
            raise InputError(f"{cfg.where}: [controller.set] {exc} (remove or rename it for this system, "
                             "or use another rig configuration)") from None
    for values in sets.values():
        for name, key in keys.items():
            values[key] = cfg.controller_set[name]
    shown = ", ".join(f"{name}={value!r}" for name, value in cfg.controller_set.items())
    return [f"rig controller settings ({cfg.where} [controller.set]; --set overrides): {shown}"]


def connect_demands(system: Any) -> list[Any]:
    """Connect the controller's ``T_i_demand`` outputs to the rig's ``sbw_plant`` (the safety
    layer's demand check); the :class:`cosim.engine.system.Connection` objects added (the rig
    session removes them again when it closes, so the system runs without the rig afterwards).

    The controller is the instance whose ``T_1`` / ``T_2`` feed ``sbw_plant``; a controller
    without demand outputs is left alone (the demand check is then off).
    """
    from cosim.engine.system import Connection

    connections = getattr(system, "connections", None)
    components = getattr(system, "components", None)
    if connections is None or components is None:
        return []
    added = []
    targets = {c.end for c in connections}
    for i in (1, 2):
        if ("sbw_plant", f"T_{i}_demand") in targets:
            continue
        source = next((c.start[0] for c in connections if c.end == ("sbw_plant", f"T_{i}")), None)
        component = components.get(source) if source else None
        connector = getattr(component, "connectors", {}).get(f"T_{i}_demand") if component else None
        if connector is None or connector.kind != "output":
            continue
        connection = Connection((source, f"T_{i}_demand"), ("sbw_plant", f"T_{i}_demand"),
                                where="hil.rig.connect_demands (the safety layer's demand check)")
        connections.append(connection)
        added.append(connection)
    return added


def units_for(config: str | Path | RigConfig, system: Any, results_path: str | Path | None = None,
              verbose: bool = True) -> dict[str, Any]:
    """``{instance: unit}`` replacing the configured instances of ``system`` by the rig.

    With ``results_path`` (the run's CSV) the CAN traffic is logged beside it,
    same stem, ``.blf`` or ``.asc`` as configured.  The configuration's
    ``[controller.set]`` values are written into ``system``'s parameter sets
    (:func:`apply_controller_settings`; ``set_values`` / ``--set`` still win).
    """
    from .unit import RigSession

    cfg = load_config(config)
    components = getattr(system, "components", None)
    if components is not None:
        missing = [name for name in cfg.replaces if name not in components]
        if missing:
            raise InputError(f"{cfg.where}: the system has no instance {', '.join(missing)} to replace "
                             f"(instances: {', '.join(components)})")
    if system is not None:
        for line in apply_controller_settings(cfg, system):
            if verbose:
                print(line)
    session = RigSession(cfg, results_path, verbose)
    if system is not None:
        session.connected = (system.connections, connect_demands(system))
    return session.units()
