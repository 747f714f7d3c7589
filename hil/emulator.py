"""A virtual rig: speaks ``sbw_rig.dbc``, runs the plant and a driver, injects faults.

The emulator stands where the rig's drives and sensors would be.  In-process
the HIL loop calls :meth:`RigEmulator.poll` right after it sent a cycle's
frames (one thread, no scheduling latency between the two: the answers are
on the bus before the loop starts waiting); as a process, or with
:meth:`RigEmulator.start`, it serves the bus from its own thread.  It is
*SYNC-locked*: every ``RIG_CONTROL`` frame from the master is the sync of one
control cycle; the emulator applies the latest motor commands (rig-side
checks below), advances the ``sbw_plant`` model (:mod:`fmus.sbw_plant.model`)
by exactly one cycle, and answers with the state frames (``SW_STATE``,
``RACK_STATE``; ``RIG_STATUS`` every 10 cycles and at once on a change).
So a run through the emulator is deterministic whatever the wall-clock
jitter, as long as the answers arrive within the cycle.  Before the run
starts, a sync only gets the current state back; the run starts (the plant
advances, the driver's clock runs) at the first sync with ``RUN = 1`` or
``ARMED = 1``: the master's first control cycle, which it runs disarmed and
untimed before it arms (:mod:`hil.unit`).

The person at the wheel is :class:`fmus.driver.model.Driver` with the
system's driver parameters (the profile); the plant feels the continuous
``tau_sw(t)`` (evaluated at the midpoint of each cycle, held over it) while
the torque sensor reports it quantised.  The road torque ``tau_road`` is the
master's ``ROAD_LOAD`` setpoint (the reference model's aligning torque, as in
the pure co-simulation: a bench with a rack load motor), or
``road_load = "drive_angle"``: the plant's own aligning torque from its drive
angle (the vehicle's tires).

Sensors as the hardware table says: encoders 72,000 counts per turn (nearest
count; ``counts_per_turn`` changes it, e.g. to show what quantisation costs),
``tau_sw`` +-5 N.m at 0.1 N.m, ``tau_road`` +-70 N.m at 1 N.m.  The sensor and
bus model is :mod:`fmus.sbw_sensors.model`, the same one the ``sbw_sensors``
FMU of the ``*_rig`` systems uses; ``command_delay`` cycles of transport delay
(0: a command acts from the SYNC it came with; 1: the drives latch it at the
next SYNC) and ``measurement_delay`` (the state frames carry the reading of
that many cycles earlier) model a slower CAN path.

Rig-side safety (what real drives do on their own): torque only while the
last ``RIG_CONTROL`` is armed, carries no master fault, and the motor's own
command frame of this cycle arrived with a valid CRC, a new counter and
ENABLE=1; commands are clamped to the motor limits.  No sync for
``watchdog_timeout`` seconds of wall time while armed (the last sync had
ARMED=1) trips the rig watchdog: both motors off until the master re-arms (a
rising edge of ARMED).  While disarmed the motors are off anyway and the
watchdog does not run.

Loss of control (the safety layer's TRACKING / OVERSPEED / DEMAND_SATURATED checks must catch
it): ``drive_limit`` (N.m the drive delivers at most: a weak drive; 70, its motor, by default),
``drive_stop_time`` (s of the rig's time from which the drive applies no torque: a drive that
stops responding; negative: never) and a long ``command_delay`` (10 cycles), the same as the
``sbw_sensors`` unit's parameters of these names in the ``*_rig`` systems.

Fault injection (:meth:`RigEmulator.inject`): ``drop`` / ``delay`` frames,
``bad_crc``, ``stuck_counter``, ``bus_off`` (an error frame with
CAN_ERR_BUSOFF, then silence), ``sensor_jump`` (the encoder count jumps),
``estop`` (the e-stop button).  Each applies from a given sync (cycle) on,
for ``duration`` cycles or until cleared.

Run as a process (``python -m hil.emulator``), it serves a loopback hub
(:mod:`hil.hub`, the socketcand protocol on 127.0.0.1) and joins it itself;
the master connects with python-can's ``socketcand`` interface.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from fmus.sbw_sensors.model import TransportDelay, encoder_counts, quantise_sensor

from .matrix import (
    COUNTS_PER_TURN,
    T1_LIMIT,
    T2_LIMIT,
    TAU_ROAD_SENSOR,
    TAU_SW_SENSOR,
    CanMatrix,
)
from .safety import CAN_ERR_BUSOFF, clamp_torque, counter_ok

FAULT_KINDS = ("drop", "delay", "bad_crc", "stuck_counter", "bus_off", "sensor_jump", "estop")
STATE_FRAMES = ("SW_STATE", "RACK_STATE")


@dataclass
class FaultInjection:
    """One fault: ``kind`` from sync ``start`` for ``duration`` syncs (None: until cleared)."""

    kind: str
    start: int
    duration: int | None = None
    frames: tuple[str, ...] = STATE_FRAMES  # drop / delay / bad_crc / stuck_counter
    delay_cycles: int = 3  # delay
    jump_counts: int = 5000  # sensor_jump (on SW_STATE's encoder, or frames[0]'s)
    applied_at: int | None = None  # first sync it changed what went out
    stuck_value: int | None = None  # stuck_counter: the counter it repeats

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; known: {', '.join(FAULT_KINDS)}")

    def active(self, sync: int) -> bool:
        if sync < self.start:
            return False
        return self.duration is None or sync < self.start + self.duration


def _default_plant(params: dict[str, Any]) -> Any:
    from fmus.sbw_plant.model import SbwPlant

    return SbwPlant(dict(params))


def _default_driver(params: dict[str, Any]) -> Any:
    from fmus.driver.model import Driver

    return Driver(dict(params))


@dataclass
class EmulatorRecord:
    """What the emulated hardware did, per sync (for tests and reports)."""

    sync: list[int] = field(default_factory=list)
    time: list[float] = field(default_factory=list)
    theta_1: list[float] = field(default_factory=list)
    theta_2: list[float] = field(default_factory=list)
    T_1: list[float] = field(default_factory=list)  # torque the motors applied
    T_2: list[float] = field(default_factory=list)
    tau_sw: list[float] = field(default_factory=list)


class RigEmulator:
    """The virtual rig on a python-can bus (see the module docstring)."""

    def __init__(self, bus: can.BusABC, cycle_time: float = 1e-3, plant_parameters: dict | None = None,
                 driver_parameters: dict | None = None, road_load: str = "bus",
                 watchdog_timeout: float = 0.05, matrix: CanMatrix | None = None,
                 record: bool = True, counts_per_turn: int = COUNTS_PER_TURN,
                 tau_sw_resolution: float = TAU_SW_SENSOR[1],
                 tau_road_resolution: float = TAU_ROAD_SENSOR[1], command_delay: int = 0,
                 measurement_delay: int = 0, drive_limit: float = T2_LIMIT,
                 drive_stop_time: float = -1.0) -> None:
        if road_load not in ("bus", "drive_angle"):
            raise ValueError(f"road_load must be 'bus' or 'drive_angle', got {road_load!r}")
        self.bus = bus
        self.matrix = matrix or CanMatrix()
        self.h = float(cycle_time)
        plant_params = dict(plant_parameters or {})
        if road_load == "drive_angle":
            plant_params["tau_road_source"] = "drive_angle"
        self.plant = _default_plant(plant_params)
        self.driver = _default_driver(driver_parameters or {})
        self.road_load = road_load
        self.rad_per_count = 2.0 * math.pi / counts_per_turn
        self.tau_sw_sensor = (TAU_SW_SENSOR[0], float(tau_sw_resolution))
        self.tau_road_sensor = (TAU_ROAD_SENSOR[0], float(tau_road_resolution))
        self.watchdog_timeout = watchdog_timeout
        self.faults: list[FaultInjection] = []
        self.record = EmulatorRecord() if record else None
        self.sync = 0  # syncs received
        self.time = 0.0  # the rig's time: advances one cycle per sync once started
        self.started = False
        self.errors: list[str] = []
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._counters = {name: 0 for name in ("SW_STATE", "RACK_STATE", "RIG_STATUS")}
        self._master_counters: dict[str, int | None] = {n: None for n in ("RIG_CONTROL", "FB_MOTOR_CMD",
                                                                          "DRIVE_MOTOR_CMD")}
        self._commands: dict[str, tuple[float, bool]] = {}  # this cycle's valid commands
        self._armed = False
        self._watchdog = False
        self._last_sync_wall: float | None = None
        self._delayed: deque[tuple[int, can.Message]] = deque()
        self._encoder_offset = {"SW_STATE": 0, "RACK_STATE": 0}
        self._status_sent: tuple | None = None
        self._road_setpoint = 0.0
        self._applied = (0.0, 0.0)
        self._command_line = TransportDelay(int(command_delay), (0.0, 0.0))
        if not (drive_limit >= 0.0 and math.isfinite(drive_stop_time)):
            raise ValueError(f"drive_limit must be >= 0 N.m and drive_stop_time finite, got {drive_limit!r}, "
                             f"{drive_stop_time!r}")
        self.drive_limit = float(drive_limit)
        self.drive_stop_time = float(drive_stop_time)
        self._measurement_line: TransportDelay | None = (
            TransportDelay(int(measurement_delay), None) if measurement_delay else None)

    # -- control --------------------------------------------------------------
    def inject(self, kind: str, start: int | None = None, duration: int | None = None, **options: Any) -> \
            FaultInjection:
        """Inject a fault from sync ``start`` (default: the next sync)."""
        frames = options.pop("frames", None)
        if isinstance(frames, str):
            frames = (frames,)
        with self._lock:
            fault = FaultInjection(kind, self.sync + 1 if start is None else start, duration,
                                   tuple(frames) if frames else STATE_FRAMES, **options)
            self.faults.append(fault)
        return fault

    def clear_faults(self) -> None:
        with self._lock:
            self.faults.clear()

    def start(self) -> None:
        """Serve the bus from a background thread."""
        self._stop.clear()
        self._thread = threading.Thread(target=self.serve, name="rig-emulator", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def poll(self) -> int:
        """Handle every frame waiting on the bus now (the in-process, synchronous mode)."""
        handled = 0
        msg = self.bus.recv(timeout=0.0)
        while msg is not None:
            self.handle(msg)
            handled += 1
            msg = self.bus.recv(timeout=0.0)
        self._check_watchdog()
        return handled

    def serve(self) -> None:
        """Receive and answer frames until :meth:`stop` (or the bus closes)."""
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.01)
            except (can.CanError, OSError, ValueError) as exc:
                if not self._stop.is_set():
                    self.errors.append(f"receive failed: {exc}")
                return
            try:
                if msg is not None:
                    self.handle(msg)
                self._check_watchdog()
            except Exception as exc:  # keep serving; a test reads .errors
                self.errors.append(f"{type(exc).__name__}: {exc}")

    # -- frame handling ---------------------------------------------------------
    def _check_watchdog(self) -> None:
        last = self._last_sync_wall
        if self._armed and last is not None and not self._watchdog:
            if time.perf_counter() - last > self.watchdog_timeout:
                self._watchdog = True
                self._applied = (0.0, 0.0)
                self._send_status(force=True)

    def handle(self, msg: can.Message) -> None:
        frame = self.matrix.decode(msg)
        if frame is None:
            return
        name = frame.name
        if name not in self._master_counters:
            return
        previous = self._master_counters[name]
        fresh = frame.crc_ok and counter_ok(previous, frame.counter, 1)
        if frame.crc_ok:
            self._master_counters[name] = frame.counter
        if name == "FB_MOTOR_CMD":
            if fresh:
                self._commands["T_1"] = (float(frame.signals["T_1"]), bool(frame.signals["ENABLE"]))
        elif name == "DRIVE_MOTOR_CMD":
            if fresh:
                self._commands["T_2"] = (float(frame.signals["T_2"]), bool(frame.signals["ENABLE"]))
        elif name == "RIG_CONTROL":
            self._on_sync(frame.signals if frame.crc_ok else None)

    def _on_sync(self, control: dict | None) -> None:
        self._last_sync_wall = time.perf_counter()
        with self._lock:
            self.sync += 1
            sync = self.sync
            faults = [f for f in self.faults if f.active(sync)]
        armed = bool(control and control["ARMED"] and not control["MASTER_FAULT"]
                     and not control["ESTOP_REQUEST"])
        if armed and not self._armed:
            self._watchdog = False  # re-arm edge clears the rig watchdog
        if armed or (control is not None and control.get("RUN")):
            self.started = True
        self._armed = armed
        if control is not None:
            self._road_setpoint = float(control["ROAD_LOAD"])
        estop = any(f.kind == "estop" for f in faults)
        on = armed and not self._watchdog and not estop
        t1, en1 = self._commands.get("T_1", (0.0, False))
        t2, en2 = self._commands.get("T_2", (0.0, False))
        received = (clamp_torque(t1, T1_LIMIT) if on and en1 else 0.0,
                    clamp_torque(t2, T2_LIMIT) if on and en2 else 0.0)
        self._commands.clear()  # each cycle needs its own commands
        if on:  # the command of command_delay syncs ago
            applied = self._command_line.push(received)
            applied = (applied[0], self._drive_torque(applied[1]))
        else:  # off: zero at once, nothing left in the line
            applied = (0.0, 0.0)
            self._command_line.clear((0.0, 0.0))
        self._applied = applied
        if self.started:
            self._advance(applied)
        self._respond(sync, faults, estop)

    def _drive_torque(self, command: float) -> float:
        """What the drive applies over the next cycle (the injected weak or dead drive), as
        :meth:`fmus.sbw_sensors.model.SbwSensors.drive_torque` does in the *_rig systems."""
        if 0.0 <= self.drive_stop_time <= self.time + 0.5 * self.h:
            return 0.0
        return max(-self.drive_limit, min(self.drive_limit, command))

    def _advance(self, applied: tuple[float, float]) -> None:
        # one plant step over the cycle (the model sub-steps inside), the person's torque at the
        # cycle's end held over it: what the co-simulation's plant gets from the driver (Gauss-Seidel
        # hands it the driver's output at the step's end), so the sbw_*_rig systems match the rig
        tau_sw = self.driver.value(self.time + self.h)[0]
        inputs = {"T_1": applied[0], "T_2": applied[1], "tau_sw": tau_sw, "tau_road": self._road_setpoint}
        self.plant.step(self.time, self.h, inputs)
        self.time += self.h
        if self.record is not None:
            out = self.plant.outputs(self.time, inputs)
            rec = self.record
            rec.sync.append(self.sync)
            rec.time.append(self.time)
            rec.theta_1.append(out["theta_1"])
            rec.theta_2.append(out["theta_2"])
            rec.T_1.append(applied[0])
            rec.T_2.append(applied[1])
            rec.tau_sw.append(inputs["tau_sw"])

    # -- answers ------------------------------------------------------------------
    def _sensor_signals(self) -> dict[str, dict[str, Any]]:
        tau_sw = self.driver.value(self.time)[0] if self.started else 0.0
        out = self.plant.outputs(self.time, {"tau_sw": tau_sw, "tau_road": self._road_setpoint})
        offset = self._encoder_offset
        q = self.rad_per_count
        reading = (encoder_counts(out["theta_1"], q), encoder_counts(out["theta_2"], q),
                   quantise_sensor(tau_sw, self.tau_sw_sensor),
                   quantise_sensor(out["tau_road_meas"], self.tau_road_sensor))
        if self._measurement_line is not None and self.started:
            reading = self._measurement_line.push(reading) or reading
        return {
            "SW_STATE": {"ENCODER_COUNTS": reading[0] + offset["SW_STATE"],
                         "TAU_SW": reading[2],
                         "MOTOR_ENABLED": int(self._applied[0] != 0.0 or self._armed)},
            "RACK_STATE": {"ENCODER_COUNTS": reading[1] + offset["RACK_STATE"],
                           "TAU_ROAD": reading[3],
                           "MOTOR_ENABLED": int(self._applied[1] != 0.0 or self._armed)},
        }

    def _respond(self, sync: int, faults: list[FaultInjection], estop: bool) -> None:
        bus_off = [f for f in faults if f.kind == "bus_off"]
        if bus_off:
            if bus_off[0].applied_at is None:
                bus_off[0].applied_at = sync
                err = can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, is_extended_id=True,
                                  data=bytes(8))
                self._send(err)
            return  # bus-off: the rig's controller is silent
        for fault in faults:
            if fault.kind == "sensor_jump" and fault.applied_at is None:
                target = fault.frames[0] if fault.frames else "SW_STATE"
                self._encoder_offset[target] += fault.jump_counts
                fault.applied_at = sync
        signals = self._sensor_signals()
        for name in STATE_FRAMES:
            self._counters[name] = (self._counters[name] + 1) % 16
            counter = self._counters[name]
            for fault in faults:
                if fault.kind == "stuck_counter" and name in fault.frames:
                    if fault.stuck_value is None:
                        fault.applied_at = sync
                        fault.stuck_value = (counter - 1) % 16
                    counter = fault.stuck_value
                    self._counters[name] = counter
            msg = self.matrix.encode(name, signals[name], counter)
            self._emit(name, msg, sync, faults)
        self._send_status(estop=estop, sync=sync, faults=faults)
        self._flush_delayed(sync)

    def _emit(self, name: str, msg: can.Message, sync: int, faults: list[FaultInjection]) -> None:
        for fault in faults:
            if name not in fault.frames:
                continue
            if fault.kind == "drop":
                fault.applied_at = fault.applied_at or sync
                return
            if fault.kind == "bad_crc":
                fault.applied_at = fault.applied_at or sync
                data = bytearray(msg.data)
                data[0] ^= 0x5A
                msg.data = data
            if fault.kind == "delay":
                fault.applied_at = fault.applied_at or sync
                self._delayed.append((sync + fault.delay_cycles, msg))
                return
        self._send(msg)

    def _flush_delayed(self, sync: int) -> None:
        while self._delayed and self._delayed[0][0] <= sync:
            self._send(self._delayed.popleft()[1])

    def _send_status(self, force: bool = False, estop: bool = False, sync: int | None = None,
                     faults: list[FaultInjection] | None = None) -> None:
        status = (int(estop), int(self._watchdog), int(self._applied[0] != 0.0), int(self._applied[1] != 0.0))
        periodic = sync is not None and sync % 10 == 0
        if not (force or periodic or status != self._status_sent):
            return
        if estop and faults:
            for fault in faults:
                if fault.kind == "estop" and fault.applied_at is None:
                    fault.applied_at = sync
        self._status_sent = status
        self._counters["RIG_STATUS"] = (self._counters["RIG_STATUS"] + 1) % 16
        msg = self.matrix.encode("RIG_STATUS", {
            "ESTOP_PRESSED": status[0], "RIG_WATCHDOG": status[1], "ENABLED_FB": status[2],
            "ENABLED_DRIVE": status[3], "DRIVE_FAULT_FB": 0, "DRIVE_FAULT_DRIVE": 0, "RIG_FAULT_CODE": 0,
        }, self._counters["RIG_STATUS"])
        self._send(msg)

    def _send(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except can.CanError as exc:
            self.errors.append(f"send failed: {exc}")


# -- the emulator as its own process ---------------------------------------------

def main(argv: list[str] | None = None) -> int:
    """``python -m hil.emulator``: hub on 127.0.0.1 plus the emulator, until stdin closes."""
    from .hub import HubClientBus, LoopbackHub

    parser = argparse.ArgumentParser(description="virtual steer-by-wire rig on a loopback socketcand hub")
    parser.add_argument("--port", type=int, default=0, help="hub TCP port on 127.0.0.1 (0: any free port)")
    parser.add_argument("--channel", default="can0")
    parser.add_argument("--cycle-time", type=float, default=1e-3)
    parser.add_argument("--plant", default="{}", help="sbw_plant parameters as JSON")
    parser.add_argument("--driver", default="{}", help="driver parameters as JSON")
    parser.add_argument("--road-load", default="bus", choices=("bus", "drive_angle"))
    parser.add_argument("--faults", default="[]", help="fault injections as JSON list of objects")
    parser.add_argument("--watchdog", type=float, default=0.2, help="s without a sync: motors off")
    parser.add_argument("--counts-per-turn", type=int, default=COUNTS_PER_TURN)
    parser.add_argument("--command-delay", type=int, default=0, help="cycles of command transport delay")
    parser.add_argument("--measurement-delay", type=int, default=0, help="cycles the state frames lag")
    parser.add_argument("--drive-limit", type=float, default=T2_LIMIT, help="N.m the drive delivers at most")
    parser.add_argument("--drive-stop-time", type=float, default=-1.0,
                        help="s from which the drive applies no torque (negative: never)")
    args = parser.parse_args(argv)
    import shutil
    import tempfile

    from .hub import with_token

    hub = LoopbackHub(port=args.port)
    hub.start()
    # the session token goes to a file only this user can read (in a private 0700 folder)
    private = Path(tempfile.mkdtemp(prefix="cosim_hub_"))
    token_file = hub.write_token(private / "token")
    bus = HubClientBus(channel=with_token(args.channel, hub.token), host="127.0.0.1", port=hub.port,
                       tcp_tune=True)
    emulator = RigEmulator(bus, args.cycle_time, json.loads(args.plant), json.loads(args.driver),
                           args.road_load, watchdog_timeout=args.watchdog, record=False,
                           counts_per_turn=args.counts_per_turn, command_delay=args.command_delay,
                           measurement_delay=args.measurement_delay, drive_limit=args.drive_limit,
                           drive_stop_time=args.drive_stop_time)
    for spec in json.loads(args.faults):
        emulator.inject(**spec)
    emulator.start()
    print(f"HUB 127.0.0.1 {hub.port} {token_file}", flush=True)
    try:
        sys.stdin.read()  # the parent closes our stdin (or dies) to stop us
    except KeyboardInterrupt:
        pass
    emulator.stop()
    bus.shutdown()
    hub.stop()
    shutil.rmtree(private, ignore_errors=True)
    if hub.rejected or hub.malformed:
        print(f"emulator: hub refused {hub.rejected} connection(s), dropped {hub.malformed} malformed "
              "command(s)", file=sys.stderr)
    for error in emulator.errors:
        print(f"emulator: {error}", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
