"""The HIL master units: the rig, seen by the co-simulation master as units.

One :class:`RigSession` owns the bus, the safety monitor, the loop clock, the
CAN log and (for a virtual rig) the emulator.  It hands out two
:class:`cosim.engine.component.Unit` objects with the variables of the instances
they replace:

* ``sbw_plant`` (:class:`RigPlantUnit`): inputs ``T_1``, ``T_2`` (the
  controller's requests: clamped, rate limited and sent by the safety layer),
  ``tau_sw`` (ignored: the person applies it), ``tau_road`` (sent as the
  bench road-load setpoint; ignored in the vehicle); outputs the measured
  ``theta_1``, ``dtheta_1``, ``theta_2``, ``dtheta_2`` (angles from encoder
  counts, velocities by :class:`hil.velocity.EncoderVelocity`),
  ``tau_sw_meas``, ``tau_road_meas``, plus what went on the bus (``T_1_bus``,
  ``T_2_bus``), the latched ``safety_fault`` code, ``safety_faults`` (every fault latched, a
  bitmask) and ``safe_state``.  Inputs ``T_1_demand`` / ``T_2_demand`` (the MRAC's demand
  before its clamp; :func:`hil.rig.units_for` connects them when the controller has them) feed
  the safety layer's demand check; its loss-of-control limits are parameters of this unit
  (``sbw_plant.max_tracking_error`` ..., start values from the configuration's ``[limits]``,
  ``--set`` overrides them).  No output has direct feedthrough: everything comes from the last
  state frames.
* ``driver`` (:class:`RigDriverUnit`): ``tau_sw`` is the torque sensor
  reading, reconstructed from its level crossings (``torque_estimator``,
  ``fmus.sbw_sensors.model.LevelCrossingEstimator``), through a first-order
  low-pass (``torque_filter_hz``, default 20 Hz; 0 = raw), ``dtau_sw`` the
  filter's exact slope, so the reference
  model sees a smooth torque: a raw 0.1 N.m sensor step kicks the
  reference's stiff steering column (ddtheta_sw of several hundred rad/s2)
  and the feedback motor, rate limited, cannot follow.  The plant unit's
  ``tau_sw_meas`` (the controller's regressor) stays the raw reading.  The
  driver's parameters (the profile) go to the emulator's person at the wheel.

One control cycle happens in ``sbw_plant.step`` (the master steps the plant
after the reference and before the controller):

1. frames that arrived late are taken in; the safety monitor turns the
   controller's last requests into the command (zero and disabled in the safe
   state) and the cycle's frames go out with live alive counters and CRCs:
   ``FB_MOTOR_CMD``, ``DRIVE_MOTOR_CMD``, ``RIG_CONTROL`` (arm + sync);
2. the loop clock waits for the cycle's absolute deadline, receiving and
   checking state frames while it waits (:class:`hil.realtime.RealTimeClock`);
   a fault detected on a frame puts zero-torque, disabled command frames on
   the bus at once.  With ``lockstep = true`` (a rig that answers each sync,
   like the emulator) a missing answer is awaited past the deadline for up to
   ``answer_timeout`` seconds (an overrun, counted) instead of running the
   controller on stale data; with free-running drives (``lockstep = false``)
   the last frames are used and only the freshness watchdog acts;
3. the freshness watchdog runs; the outputs are the measurements of the
   cycle's end.

The run's first cycle is untimed and disarmed (zero torque, ``RIG_CONTROL.RUN`` = 1: the
emulator's plant and person start): it awaits the rig's answer without a deadline, so the
master's slow first step (the first call into every unit) falls before the rig is armed; with
``auto_arm`` the adapter arms when the second cycle starts, and the loop clock and the rig's
watchdog (which runs only while armed) guard the paced cycles from there (docs/hil.md, "The loop").

Commands go out only from this loop (no periodic sending by the driver or
kernel, which would keep a torque on the bus if the process hung).  On
``close`` (end of run, exception, Ctrl-C) zero-torque disabled frames are
sent for three cycles.
"""

from __future__ import annotations

import atexit
import gc
import json
import math
import subprocess
import sys
import threading
import time
import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can

from cosim.engine.component import Unit, Variable
from cosim.errors import SimulationError

from .bus import TrafficLog, open_bus
from .config import RigConfig
from .matrix import MASTER_FRAMES, RIG_FRAMES, CanMatrix
from .realtime import RealTimeClock, restore_scheduling, try_realtime_scheduling
from .safety import RAMPED_FAULTS, Command, Fault, SafetyLimits, SafetyMonitor, clamp_torque
from .velocity import EncoderVelocity

PLANT_OUTPUTS = (
    ("theta_1", "rad", "steering-wheel angle from the SW_STATE encoder counts"),
    ("dtheta_1", "rad/s", "steering-wheel velocity: encoder difference + low-pass (see hil.velocity)"),
    ("theta_2", "rad", "drive-assembly angle from the RACK_STATE encoder counts"),
    ("dtheta_2", "rad/s", "drive-assembly velocity: encoder difference + low-pass"),
    ("tau_sw_meas", "N.m", "steering-wheel torque sensor (0.1 N.m steps)"),
    ("tau_road_meas", "N.m", "rack torque sensor (1 N.m steps)"),
    ("T_1_bus", "N.m", "feedback motor torque put on the bus (after the safety layer)"),
    ("T_2_bus", "N.m", "drive motor torque put on the bus (after the safety layer)"),
    ("safety_fault", "1", "latched safety fault code (hil.safety.Fault), 0 when none"),
    ("safety_faults", "1", "every safety fault latched, bit 1 << code (hil.safety.fault_bit)"),
    ("safe_state", "1", "1 in the safe state (torques ramped to zero, motors disabled)"),
)
PLANT_INPUTS = (
    ("T_1", "N.m", "feedback motor torque request"),
    ("T_2", "N.m", "drive motor torque request"),
    ("tau_sw", "N.m", "driver torque (ignored: the person at the wheel applies it)"),
    ("tau_road", "N.m", "road torque: the road-load setpoint of a bench (ignored in the vehicle)"),
    ("T_1_demand", "N.m", "controller's feedback torque demand before its clamp (the demand check)"),
    ("T_2_demand", "N.m", "controller's drive torque demand before its clamp (the demand check)"),
)
#: the safety layer's loss-of-control limits as parameters of the rig's sbw_plant unit (the
#: SafetyLimits fields of these names; the same names as the sbw_sensors unit's parameters)
SAFETY_PARAMETERS = (
    ("max_tracking_error", "Real", "rad", "|theta_1 - theta_2| beyond this for max_tracking_time: TRACKING"),
    ("max_tracking_time", "Real", "s", "how long the tracking error may stay beyond its bound"),
    ("speed_range_1", "Real", "rad/s", "the steering-wheel encoder's range (OVERSPEED beyond it)"),
    ("speed_range_2", "Real", "rad/s", "the drive encoder's range (OVERSPEED beyond it)"),
    ("speed_window_cycles", "Integer", "1", "cycles the speed check averages over"),
    ("max_demand_time", "Real", "s", "how long a demand may stay beyond its motor (DEMAND_SATURATED)"),
    ("ramp_down_time", "Real", "s", "after a loss-of-control fault the torques reach 0 within this"),
)


def _enumerations(unit: str) -> dict[str, tuple[tuple[str, int], ...]]:
    """The Enumeration parameters of an FMU of ``fmus/`` (its shell's declarations): name -> items."""
    import importlib

    shell = getattr(importlib.import_module(f"fmus.{unit}.fmu"), unit)
    return {v.name: tuple((item, i) for i, item in enumerate(v.item_names(), start=1))
            for v in shell.VARIABLES if v.type == "Enumeration"}


def _plant_parameters() -> list[tuple[str, str, Any]]:
    from dataclasses import fields

    from fmus.sbw_plant.model import PlantParameters

    enumerations = _enumerations("sbw_plant")
    out = []
    for f in fields(PlantParameters):
        value = f.default
        kind = "Enumeration" if f.name in enumerations else "String" if isinstance(value, str) else "Real"
        out.append((f.name, kind, value))
    return out


def _driver_parameters() -> list[tuple[str, str, Any]]:
    from fmus.driver.model import DEFAULTS

    enumerations = _enumerations("driver")
    out: list[tuple[str, str, Any]] = []
    for name, value in DEFAULTS.items():
        if isinstance(value, list):
            out.extend((f"{name}[{i + 1}]", "Real", v) for i, v in enumerate(value))
        elif name in enumerations:
            out.append((name, "Enumeration", value))
        elif isinstance(value, str):
            out.append((name, "String", value))
        elif isinstance(value, int) and not isinstance(value, bool):
            out.append((name, "Integer", value))
        else:
            out.append((name, "Real", float(value)))
    return out


def _collect(values: dict[str, Any]) -> dict[str, Any]:
    """``{"q[2]": x}`` style scalars back into base names with lists."""
    out: dict[str, Any] = {}
    vectors: dict[str, dict[int, Any]] = {}
    for name, value in values.items():
        if name.endswith("]") and "[" in name:
            base, _, index = name[:-1].partition("[")
            vectors.setdefault(base, {})[int(index)] = value
        else:
            out[name] = value
    for base, items in vectors.items():
        out[base] = [items[i] for i in sorted(items)]
    return out


class RigSession:
    """The rig behind the units (see the module docstring)."""

    def __init__(self, config: RigConfig, results_path: str | Path | None = None,
                 verbose: bool = True) -> None:
        self.config = config
        self.verbose = verbose
        self.matrix = CanMatrix(config.dbc)
        self.monitor = SafetyMonitor(config.limits)
        h = config.cycle_time
        rad_per_count = 2.0 * math.pi / config.limits.counts_per_turn
        self.encoder_1 = EncoderVelocity(h, config.velocity_cutoff_hz, rad_per_count)
        self.encoder_2 = EncoderVelocity(h, config.velocity_cutoff_hz, rad_per_count)
        self.clock = RealTimeClock(h, config.spin_margin)
        self.log_path: Path | None = None
        if results_path is not None:
            self.log_path = Path(results_path).with_suffix(f".{config.log_format}")
        self.bus: can.BusABC | None = None
        self.log: TrafficLog | None = None
        self.emulator: Any = None
        self._process: subprocess.Popen | None = None
        self.bus_channel: str | None = None
        self.cycle = 0
        self.requests = {"T_1": 0.0, "T_2": 0.0, "tau_road": 0.0}
        #: the controller's demands before its clamp (None: not connected, the demand check is off)
        self.demands: dict[str, float | None] = {"T_1_demand": None, "T_2_demand": None}
        #: (time at the end of the step, record) of every fault latched while stepping: the time is
        #: the results' row that first shows it, as the *_rig systems' sbw_bus.fault column does
        self.fault_times: list[tuple[float, Any]] = []
        #: connections hil.rig.units_for added to the system (removed again on close)
        self.connected: tuple[list, list] | None = None
        self.plant_parameters: dict[str, Any] = {}
        self.driver_parameters: dict[str, Any] = {}
        self.measured = {"theta_1": 0.0, "dtheta_1": 0.0, "theta_2": 0.0, "dtheta_2": 0.0,
                         "tau_sw": 0.0, "tau_road": 0.0}
        self.last_command = Command(0.0, 0.0, False, Fault.NONE)
        self.foreign_frames = 0  # frames with the master's command IDs it did not send
        self._counters = {name: 0 for name in ("RIG_CONTROL", "FB_MOTOR_CMD", "DRIVE_MOTOR_CMD")}
        self._last_counter: dict[str, int] = {}
        self._open = False
        self._closed = False
        self._armed_once = False
        self._units: dict[str, Unit] = {}
        self._switch_interval: float | None = None
        self._poll_emulator: Any = None
        self._gc_disabled = False
        self._torque_filter: Any = None
        self._torque_estimator: Any = None
        self._torque_filter_cycle = -1
        self._reported = False
        self.scheduling: list[str] = []
        self.frames_received = 0
        self.waited_cycles = 0  # lock-step cycles that waited past the deadline for the answer
        self._answered: set[str] = set()
        self.late_frames = 0
        atexit.register(_close_at_exit, weakref.ref(self))

    # -- units ------------------------------------------------------------------
    def units(self) -> dict[str, Unit]:
        if not self._units:
            self._units["sbw_plant"] = RigPlantUnit(self)
            if "driver" in self.config.replaces:
                self._units["driver"] = RigDriverUnit(self)
        return dict(self._units)

    # -- bring-up -----------------------------------------------------------------
    def open(self) -> None:
        """Open the bus (start the emulator), wait for the rig's first state frames."""
        if self._open:
            return
        self._open = True
        cfg = self.config
        settings = dict(cfg.bus)
        emulator = cfg.emulator
        self._collect_unit_parameters()
        self._apply_safety_parameters()
        if emulator is not None and emulator.get("mode", "in-process") == "process":
            settings.update(self._spawn_emulator(emulator, settings))
        elif emulator is not None:
            settings["channel"] = f"{settings.get('channel', 'sbw_rig')}-{id(self):x}"
        self.bus_channel = str(settings.get("channel") or "").split("#", 1)[0] or None  # no token in messages
        self.bus = open_bus(settings, cfg.where)
        if emulator is not None and emulator.get("mode", "in-process") == "in-process":
            self._start_in_process_emulator(emulator, settings)
        if self.log_path is not None:
            self.log = TrafficLog(self.log_path)
        self.scheduling = try_realtime_scheduling(cfg.sched_fifo, lock_memory=cfg.mlockall)
        if self.verbose:
            bitrate = float(settings.get("bitrate", 1_000_000))
            for line in self.matrix.bus_load(bitrate, cfg.cycle_time).lines():
                print(line)
            for line in self.scheduling:
                print(f"rig: {line}")
        self._bring_up()

    def _apply_safety_parameters(self) -> None:
        """The safety limits as the rig's sbw_plant unit has them (``--set`` over ``[limits]``)."""
        unit = self._units.get("sbw_plant")
        if unit is None:
            return
        limits = self.config.limits
        values = {name: unit.values[name] for name, *_ in SAFETY_PARAMETERS}
        values["speed_window_cycles"] = int(values["speed_window_cycles"])
        if all(getattr(limits, name) == value for name, value in values.items()):
            return
        try:
            changed = SafetyLimits(**{**limits.__dict__, **values})
        except (TypeError, ValueError) as exc:
            raise SimulationError(f"sbw_plant (rig): {exc}") from None
        self.monitor = SafetyMonitor(changed, self.monitor.watched)

    def _collect_unit_parameters(self) -> None:
        """The replaced instances' parameter values, for the emulated plant and person."""
        safety_names = {name for name, *_ in SAFETY_PARAMETERS}
        for unit, target in ((self._units.get("sbw_plant"), self.plant_parameters),
                             (self._units.get("driver"), self.driver_parameters)):
            if unit is None:
                continue
            params = {n: unit.values[n] for n, v in unit.variables.items()
                      if v.causality == "parameter" and n not in safety_names}
            for n, v in unit.variables.items():  # the models take an Enumeration's item name
                if v.type == "Enumeration" and n in params:
                    params[n] = v.item_name(v.item_value(params[n]))
            target.update(_collect(params))

    def _true_plant(self, options: dict[str, Any]) -> dict[str, Any]:
        """The emulated plant: the SSP's sbw_plant parameters, then ``[emulator.plant]`` (the
        hardware's true values where they differ from the model's, e.g. for identification)."""
        return {**self.plant_parameters, **options.get("plant", {})}

    def _start_in_process_emulator(self, options: dict[str, Any], settings: dict[str, Any]) -> None:
        from .emulator import RigEmulator

        rig_bus = can.Bus(interface="virtual", channel=settings["channel"])
        self.emulator = RigEmulator(
            rig_bus, self.config.cycle_time, self._true_plant(options), self.driver_parameters,
            road_load=options.get("road_load", "bus"),
            watchdog_timeout=float(options.get("watchdog_timeout", 0.05)), matrix=self.matrix,
            counts_per_turn=self.config.limits.counts_per_turn,
            tau_sw_resolution=float(options.get("tau_sw_resolution", 0.1)),
            tau_road_resolution=float(options.get("tau_road_resolution", 1.0)),
            command_delay=int(options.get("command_delay", 0)),
            measurement_delay=int(options.get("measurement_delay", 0)),
            drive_limit=float(options.get("drive_limit", 70.0)),
            drive_stop_time=float(options.get("drive_stop_time", -1.0)),
        )
        for spec in options.get("faults", []):
            self.emulator.inject(**spec)
        if options.get("threaded", False):
            # the emulator thread must get the interpreter within a fraction of a cycle
            self._switch_interval = sys.getswitchinterval()
            sys.setswitchinterval(min(self._switch_interval, self.config.cycle_time / 10))
            self.emulator.start()
        else:
            self._poll_emulator = self.emulator.poll

    def _spawn_emulator(self, options: dict[str, Any], settings: dict[str, Any]) -> dict[str, Any]:
        cmd = [sys.executable, "-m", "hil.emulator", "--port", str(int(options.get("port", 0))),
               "--watchdog", repr(float(options.get("watchdog_timeout", 0.2))),
               "--counts-per-turn", str(self.config.limits.counts_per_turn),
               "--channel", str(settings.get("channel", "can0")),
               "--cycle-time", repr(self.config.cycle_time),
               "--plant", json.dumps(self._true_plant(options)),
               "--driver", json.dumps(self.driver_parameters),
               "--road-load", str(options.get("road_load", "bus")),
               "--command-delay", str(int(options.get("command_delay", 0))),
               "--measurement-delay", str(int(options.get("measurement_delay", 0))),
               "--drive-limit", repr(float(options.get("drive_limit", 70.0))),
               "--drive-stop-time", repr(float(options.get("drive_stop_time", -1.0))),
               "--faults", json.dumps(options.get("faults", []))]
        root = Path(__file__).resolve().parent.parent
        self._process = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                         cwd=root)
        line = ""
        deadline = time.monotonic() + 30.0
        assert self._process.stdout is not None
        while time.monotonic() < deadline:
            line = self._process.stdout.readline()
            if line.startswith("HUB ") or not line:
                break
        if not line.startswith("HUB "):
            self._stop_process()
            raise SimulationError(f"{self.config.where}: the emulator process did not start (got {line!r})")
        from .hub import read_token, with_token

        parts = line.split()
        if len(parts) != 4:
            self._stop_process()
            raise SimulationError(f"{self.config.where}: the emulator process announced {line!r}")
        _, host, port, token_file = parts
        channel = with_token(str(settings.get("channel", "can0")), read_token(token_file))
        return {"host": host, "port": int(port), "tcp_tune": True, "channel": channel}

    def _bring_up(self) -> None:
        """Disarmed syncs until both state frames arrived (the rig answers)."""
        self.clock.start()
        deadline = time.perf_counter() + self.config.startup_timeout
        seen: set[str] = set()
        self._seen = seen
        while time.perf_counter() < deadline:
            self._send_cycle(Command(0.0, 0.0, False, self.monitor.fault))
            self.clock.wait(self._idle)
            # an overrun wait returns at once without receiving: take in what arrived, so that a rig
            # that answers at once (the in-process emulator) is up after one sync however late the
            # wait was (the cycle count feeds the driver torque's time base: the run stays the same)
            self._idle(0.0)
            self.cycle += 1
            if {"SW_STATE", "RACK_STATE"} <= seen:
                return
        missing = sorted({"SW_STATE", "RACK_STATE"} - seen)
        self.close()
        raise SimulationError(f"{self.config.where}: the rig did not answer within "
                              f"{self.config.startup_timeout} s (no {', '.join(missing)} frames on "
                              f"{self.config.bus.get('interface')}:{self.bus_channel})")

    def arm(self) -> bool:
        """Explicit (re-)arm of the safety layer; False while the e-stop is pressed."""
        ok = self.monitor.arm(self.cycle)
        if ok:
            self._armed_once = True
            self._arm_pending = False
        return ok

    # -- the control cycle ---------------------------------------------------------
    def step(self, time_: float, step_size: float) -> None:
        if self._closed:
            raise SimulationError("sbw_plant (rig): the rig session is closed")
        h = self.config.cycle_time
        if abs(step_size - h) > 1e-9 * h:
            raise SimulationError(f"sbw_plant (rig): step size {step_size} s differs from the rig cycle "
                                  f"{h} s (run with --step-size {h})")
        if not self._open:
            self.open()
        first = not self._stepping
        if first:
            # the run's first cycle: disarmed (zero torque, motors disabled) and untimed, so that the
            # master's slow first step (first calls into every unit) falls before the rig is armed
            self._stepping = True
            self._running = True
        elif not self._timed:
            self._start_timed_loop()
        self._drain()
        monitor = self.monitor
        faults_before = len(monitor.history)
        cmd = monitor.command(self.requests["T_1"], self.requests["T_2"], self.cycle,
                              self.demands["T_1_demand"], self.demands["T_2_demand"])
        self._answered.clear()
        self._send_cycle(cmd)
        if first:
            self._await_first_answer()
        else:
            self.clock.wait(self._idle)
            if self.config.lockstep:
                self._await_answer()
        monitor.check_freshness(self.cycle)
        if monitor.safe_state and not monitor.ramping and self.last_command.enable:
            self._send_safe_commands()
        self.cycle += 1
        self._tell_driver(faults_before, time_ + step_size)
        if monitor.fault != Fault.NONE and self.config.on_fault == "stop" and not monitor.ramping:
            record = monitor.history[0] if monitor.history else None
            detail = f": {record.detail}" if record else ""
            how = ("torques ramped to zero, motors disabled" if monitor.fault in RAMPED_FAULTS
                   else "torque zeroed, motors disabled")
            raise SimulationError(f"sbw_plant (rig) at t={time_ + step_size:.6g} s: safety fault "
                                  f"{monitor.fault.name}{detail}; {how}")

    def _tell_driver(self, faults_before: int, time_: float) -> None:
        """Tell the person at the wheel (the run's console) at once what latched and what happens."""
        new = self.monitor.history[faults_before:]
        self.fault_times.extend((time_, record) for record in new)
        if not self.verbose:
            return
        for record in new:
            if record.fault == Fault.SHUTDOWN:
                continue
            if record.fault in RAMPED_FAULTS and self.monitor.ramping:
                what = (f"torques ramping to zero within {self.monitor.limits.ramp_down_time:g} s, then "
                        "both motors disabled")
            else:
                what = "torque zeroed and both motors disabled"
            print(f"rig safety: {record.fault.name} at t={time_:.6g} s (cycle {record.cycle}): "
                  f"{record.detail}; {what}. Hold the wheel; the rig stays safe until re-armed.", flush=True)

    _stepping = False  # the run's first cycle was sent
    _running = False  # RIG_CONTROL.RUN: the run's cycles (from the first, disarmed one) go out
    _timed = False  # armed (auto_arm) and the timed loop runs: from the run's second cycle
    _arm_pending = False  # auto_arm: arm when the timed loop starts

    def _start_timed_loop(self) -> None:
        """After the untimed first cycle: arm (auto_arm), stop the collector, start the loop clock."""
        self._timed = True
        if self._arm_pending:
            self._arm_pending = False
            if not self.arm():
                raise SimulationError("sbw_plant (rig): cannot arm: the e-stop is pressed")
        if self.config.disable_gc and gc.isenabled():
            # a full collection can stall the loop for tens of ms: collect now, then keep
            # the collector off while the loop runs (turned back on in close())
            gc.collect()
            gc.freeze()
            gc.disable()
            self._gc_disabled = True
        self.clock.start()  # the first timed cycle's deadline is one period from now

    def _await_first_answer(self) -> None:
        """The untimed first cycle: wait (up to ``startup_timeout``) for both state frames of its
        sync; a lock-step rig has then advanced one cycle, a free-running one sent fresh frames."""
        deadline = time.perf_counter() + self.config.startup_timeout
        while not {"SW_STATE", "RACK_STATE"} <= self._answered:
            remaining = deadline - time.perf_counter()
            if remaining <= 0.0:
                missing = sorted({"SW_STATE", "RACK_STATE"} - self._answered)
                raise SimulationError(f"sbw_plant (rig): the rig did not answer the run's first cycle within "
                                      f"{self.config.startup_timeout} s (no {', '.join(missing)} frames)")
            self._idle(min(remaining, self.config.cycle_time))

    def _await_answer(self) -> None:
        """Lock-step rig: wait past the deadline (up to ``answer_timeout``) for this cycle's answer."""
        if not {"SW_STATE", "RACK_STATE"} <= self._answered:
            self._idle(0.0)  # an overrun cycle did not wait at all: take in what is there
        if {"SW_STATE", "RACK_STATE"} <= self._answered:
            return
        limit = time.perf_counter() + self.config.answer_timeout
        self.waited_cycles += 1
        while not {"SW_STATE", "RACK_STATE"} <= self._answered:
            remaining = limit - time.perf_counter()
            if remaining <= 0.0:
                return
            self._idle(remaining)

    def _send(self, name: str, signals: dict[str, Any]) -> None:
        assert self.bus is not None
        counter = self._counters[name]
        self._counters[name] = (counter + 1) % 16
        msg = self.matrix.encode(name, signals, counter)
        msg.timestamp = time.time()
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            self.monitor.on_send_failed(str(exc), self.cycle)
            return
        if self.log is not None:
            self.log.sent(msg)

    def _send_cycle(self, cmd: Command) -> None:
        self.last_command = cmd
        self._send("FB_MOTOR_CMD", {"T_1": cmd.t1, "ENABLE": int(cmd.enable)})
        self._send("DRIVE_MOTOR_CMD", {"T_2": cmd.t2, "ENABLE": int(cmd.enable)})
        fault = self.monitor.fault
        road = self.requests["tau_road"]
        road = clamp_torque(road, self.config.limits.t2_limit) if math.isfinite(road) else 0.0
        # while the torques ramp to zero after a loss-of-control fault the drives must still take
        # them: the fault goes on the bus (MASTER_FAULT, ARMED=0) when the ramp is done
        ramping = self.monitor.ramping and cmd.enable
        self._send("RIG_CONTROL", {"ARMED": int((self.monitor.armed and fault == Fault.NONE) or ramping),
                                   "ESTOP_REQUEST": int(fault == Fault.E_STOP), "ROAD_LOAD": road,
                                   "RUN": int(self._running),
                                   "MASTER_FAULT": 0 if ramping else int(fault)})
        if self._poll_emulator is not None:
            self._poll_emulator()

    def _send_safe_commands(self) -> None:
        """Zero torque, disabled, right now (the rig's drives act on them on receipt)."""
        cmd = self.monitor.safe_command()
        self.last_command = cmd
        self._send("FB_MOTOR_CMD", {"T_1": 0.0, "ENABLE": 0})
        self._send("DRIVE_MOTOR_CMD", {"T_2": 0.0, "ENABLE": 0})
        if self._poll_emulator is not None:
            self._poll_emulator()

    # -- receiving -------------------------------------------------------------
    def _idle(self, timeout: float) -> None:
        assert self.bus is not None
        try:
            msg = self.bus.recv(timeout=timeout if timeout > 0 else 0.0)
        except (can.CanError, OSError) as exc:
            self.monitor.on_send_failed(f"receive failed: {exc}", self.cycle)
            time.sleep(max(0.0, timeout))
            return
        while msg is not None:
            self._handle(msg)
            msg = self.bus.recv(timeout=0.0)

    def _drain(self) -> None:
        assert self.bus is not None
        msg = self.bus.recv(timeout=0.0)
        while msg is not None:
            self.late_frames += 1
            self._handle(msg)
            msg = self.bus.recv(timeout=0.0)

    def _handle(self, msg: can.Message) -> None:
        if self.log is not None:
            self.log.received(msg)
        monitor = self.monitor
        was_safe = monitor.safe_state and not monitor.ramping
        if msg.is_error_frame:
            monitor.on_error_frame(msg.arbitration_id & 0x1FFFFFFF, self.cycle)
        else:
            frame = self.matrix.decode(msg)
            if frame is not None and frame.name in MASTER_FRAMES:
                # the master's own frames never come back to it (no echo on the hub or the virtual
                # bus): this one has another sender, who could be commanding the motors
                self.foreign_frames += 1
                monitor.latch(Fault.FOREIGN_COMMAND, f"a {frame.name} frame (ID 0x{msg.arbitration_id:03X}) "
                              "this master did not send: another sender uses its command IDs", self.cycle)
                if monitor.safe_state and not monitor.ramping and not was_safe:
                    self._send_safe_commands()
                return
            if frame is None or frame.name not in RIG_FRAMES:
                return
            self.frames_received += 1
            getattr(self, "_seen", set()).add(frame.name)
            previous = self._last_counter.get(frame.name)
            if monitor.on_frame(frame.name, frame.counter, frame.crc_ok, frame.signals, self.cycle):
                self._answered.add(frame.name)
                cycles = 1 if previous is None else max(1, (frame.counter - previous) % 16)
                self._last_counter[frame.name] = frame.counter
                self._measure(frame.name, frame.signals, cycles)
        if monitor.safe_state and not monitor.ramping and not was_safe:
            self._send_safe_commands()

    def _measure(self, name: str, signals: dict[str, Any], cycles: int) -> None:
        m = self.measured
        if name == "SW_STATE":
            m["theta_1"], m["dtheta_1"] = self.encoder_1.update(int(signals["ENCODER_COUNTS"]), cycles)
            m["tau_sw"] = float(signals["TAU_SW"])
        elif name == "RACK_STATE":
            m["theta_2"], m["dtheta_2"] = self.encoder_2.update(int(signals["ENCODER_COUNTS"]), cycles)
            m["tau_road"] = float(signals["TAU_ROAD"])

    def driver_torque(self) -> tuple[float, float]:
        """(tau_sw, dtau_sw) for the reference: the sensor reading's level-crossing estimate (or the
        reading itself) through the driver low-pass, the same classes as the ``sbw_sensors`` FMU."""
        if self._torque_filter is None:
            from fmus.sbw_sensors.model import LevelCrossingEstimator, TorqueFilter

            resolution = self.matrix.signal_scale("SW_STATE", "TAU_SW")
            self._torque_estimator = LevelCrossingEstimator(
                resolution if self.config.torque_estimator == "crossings" else 0.0)
            self._torque_filter = TorqueFilter(self.config.torque_filter_hz)
            self._torque_filter.update(0.0, self.config.cycle_time)
        if self._torque_filter_cycle != self.cycle:
            elapsed = self.config.cycle_time * max(1, self.cycle - self._torque_filter_cycle)
            estimate = self._torque_estimator.update(self.measured["tau_sw"], elapsed)
            self._torque_filter.update(estimate, elapsed)
            self._torque_filter_cycle = self.cycle
        return self._torque_filter.output()

    # -- shutdown -------------------------------------------------------------------
    def report_lines(self) -> list[str]:
        lines = self.clock.stats().lines() if self._stepping else []
        if self.config.lockstep and self._stepping:
            lines.append(f"lock-step: {self.waited_cycles} cycles waited past their deadline for the "
                         f"rig's answer (at most {self.config.answer_timeout * 1e3:g} ms)")
        fault = self.monitor.fault
        state = "no fault" if fault in (Fault.NONE, Fault.SHUTDOWN) else "latched " + fault.name
        if fault in RAMPED_FAULTS:
            state += (f" (torques ramped to zero within {self.monitor.limits.ramp_down_time:g} s, "
                      "motors disabled)")
        lines.append(f"rig safety: {state}"
                     + "".join(f"; cycle {r.cycle}: {r.fault.name} ({r.detail})"
                               for r in self.monitor.history[:5] if r.fault != Fault.SHUTDOWN))
        if self.log is not None:
            lines.append(f"CAN log: {self.log.path} ({self.log.frames} frames)")
        return lines

    def print_report(self) -> None:
        """Print :meth:`report_lines` once (at the end of the run, or on close after a failure)."""
        if self.verbose and not self._reported and self._open:
            self._reported = True
            for line in self.report_lines():
                print(line, flush=True)

    def close(self) -> None:
        """Zero torque and disable for three cycles, then release everything (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self.connected is not None:
            connections, added = self.connected
            connections[:] = [c for c in connections if not any(c is a for a in added)]
            self.connected = None
        self.print_report()
        try:
            if self.bus is not None:
                # a ramp to zero in progress (an exception or the end of the run during it) is finished
                limit = int(self.monitor.limits.ramp_down_time / self.config.cycle_time) + 2
                while self.monitor.ramping and limit > 0:
                    limit -= 1
                    self._send_cycle(self.monitor.command(0.0, 0.0, self.cycle))
                    self.clock.wait(self._idle)
                    self.cycle += 1
                self.monitor.disarm("end of run")
                for _ in range(3):
                    self._send_cycle(self.monitor.safe_command())
                    self.clock.wait(self._idle)
        except Exception:  # noqa: BLE001 - shutting down: keep releasing
            pass
        finally:
            if self.emulator is not None:
                self._poll_emulator = None
                self.emulator.stop()
                self.emulator.bus.shutdown()
            if self.bus is not None:
                self.bus.shutdown()
            self._stop_process()
            if self.log is not None:
                self.log.close()
            if self._switch_interval is not None:
                sys.setswitchinterval(self._switch_interval)
            if self.config.sched_fifo or self.config.mlockall:
                restore_scheduling()
            if self._gc_disabled:
                gc.enable()
                gc.unfreeze()
                self._gc_disabled = False

    def _stop_process(self) -> None:
        proc = self._process
        if proc is None:
            return
        self._process = None
        try:
            if proc.stdin:
                proc.stdin.close()
            proc.wait(timeout=3.0)
        except subprocess.TimeoutExpired:
            proc.terminate()
            proc.wait(timeout=3.0)
        if proc.stdout:
            proc.stdout.close()


def _close_at_exit(ref: weakref.ref) -> None:
    session = ref()
    if session is not None:
        session.close()


class _RigUnit(Unit):
    real_time = True

    def __init__(self, session: RigSession, name: str, specs: Sequence[tuple[str, str, str, str, Any, str]]):
        self.session = session
        self.name = name
        self._variables: dict[str, Variable] = {}
        enumerations = _enumerations(name)
        for vr, (vname, vtype, causality, unit, start, description) in enumerate(specs):
            variability = "fixed" if causality == "parameter" else ("continuous" if vtype == "Real"
                                                                     else "discrete")
            items = enumerations.get(vname, ()) if vtype == "Enumeration" else ()
            self._variables[vname] = Variable(vname, vr, vtype, causality, variability, unit, start,
                                              description, "calculated" if causality == "output" else None,
                                              items)
        self.values: dict[str, Any] = {n: v.start for n, v in self._variables.items()}
        self._lock = threading.Lock()

    @property
    def variables(self) -> dict[str, Variable]:
        return self._variables

    @property
    def output_dependencies(self) -> dict[str, list[str]]:
        return {name: [] for name, v in self._variables.items() if v.causality == "output"}

    def enter_initialization(self) -> None:
        self.session.open()
        self.refresh()

    def exit_initialization(self) -> None:
        session = self.session
        if session.config.auto_arm and not session._armed_once:
            # armed when the timed loop starts, after the run's untimed first cycle (RigSession.step)
            if session.monitor.estop_pressed:
                raise SimulationError(f"{self.name} (rig): cannot arm: the e-stop is pressed")
            session._arm_pending = True
        self.refresh()

    def refresh(self) -> None:  # pragma: no cover - overridden
        pass

    def get(self, names: Sequence[str]) -> list[Any]:
        values = self.values
        return [values[n] for n in names]

    def terminate(self) -> None:
        pass

    def close(self) -> None:
        self.session.close()


class RigPlantUnit(_RigUnit):
    """``sbw_plant`` replaced by the rig (see the module docstring)."""

    def __init__(self, session: RigSession) -> None:
        specs = [(n, "Real", "input", u, 0.0, d) for n, u, d in PLANT_INPUTS]
        specs += [(n, "Real", "output", u, 0.0, d) for n, u, d in PLANT_OUTPUTS]
        specs += [(n, kind, "parameter", "1", value, "passed to the emulated plant (ignored by a real rig)")
                  for n, kind, value in _plant_parameters()]
        limits = session.config.limits
        specs += [(n, kind, "parameter", unit, getattr(limits, n), f"safety layer: {d}")
                  for n, kind, unit, d in SAFETY_PARAMETERS]
        super().__init__(session, "sbw_plant", specs)

    def set(self, values: dict[str, Any]) -> None:
        session = self.session
        for name, value in values.items():
            var = self._variables[name]
            self.values[name] = value
            if var.causality == "input":
                if name in ("T_1", "T_2", "tau_road"):
                    session.requests[name] = float(value)
                elif name in session.demands:
                    session.demands[name] = float(value)

    def refresh(self) -> None:
        s = self.session
        m = s.measured
        v = self.values
        v["theta_1"], v["dtheta_1"] = m["theta_1"], m["dtheta_1"]
        v["theta_2"], v["dtheta_2"] = m["theta_2"], m["dtheta_2"]
        v["tau_sw_meas"], v["tau_road_meas"] = m["tau_sw"], m["tau_road"]
        v["T_1_bus"], v["T_2_bus"] = s.last_command.t1, s.last_command.t2
        v["safety_fault"] = float(int(s.monitor.fault))
        v["safety_faults"] = float(s.monitor.latched)
        v["safe_state"] = float(s.monitor.safe_state and s._armed_once)

    def step(self, time: float, step_size: float) -> None:
        try:
            self.session.step(time, step_size)
        finally:
            self.refresh()

    def terminate(self) -> None:
        self.session.print_report()


class RigDriverUnit(_RigUnit):
    """``driver`` replaced by the torque sensor at the real wheel."""

    def __init__(self, session: RigSession) -> None:
        specs = [("tau_sw", "Real", "output", "N.m", 0.0, "steering-wheel torque sensor reading (SW_STATE)"),
                 ("dtau_sw", "Real", "output", "N.m/s", 0.0, "0: the sensor reading is held over the step")]
        specs += [(n, kind, "parameter", "1", value, "the emulated person's profile (ignored by a real rig)")
                  for n, kind, value in _driver_parameters()]
        super().__init__(session, "driver", specs)

    def set(self, values: dict[str, Any]) -> None:
        for name in values:
            if name not in self._variables:
                raise KeyError(name)
        self.values.update(values)

    def refresh(self) -> None:
        self.values["tau_sw"], self.values["dtau_sw"] = self.session.driver_torque()

    def step(self, time: float, step_size: float) -> None:
        self.refresh()  # the sensor value of the last state frame
