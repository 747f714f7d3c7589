"""The rig's safety layer: plain functions and a state machine, no I/O.

Shaped after opendbc's safety code: every check is a small pure function
(tested on its own), and :class:`SafetyMonitor` strings them together into one
latching state machine that the HIL loop feeds with what it received and asks
what it may send.  Nothing here touches a bus, a clock or a file.

One module for the rig and the simulation: ``hil/safety.py`` (the HIL loop's
import) re-exports this module, and the ``sbw_sensors`` unit (the ``sbw_bus``
instance of the ``*_rig`` systems) runs the same :class:`SafetyMonitor` on its
readings, packed into its FMU like the other ``sbw_common`` modules (standard
library only).  So a simulated rig run latches the faults the rig would.

Policy (the tolerances are :class:`SafetyLimits` fields):

* **Torque limits**: every command is clamped to +-``t1_limit`` / +-``t2_limit``
  (5 / 70 N.m, the motors of the proposed rig) and rate limited to
  ``t1_rate`` / ``t2_rate`` N.m per cycle.  A NaN or infinite controller output
  latches ``COMMAND_NOT_FINITE``; a huge finite one is clamped, and requests
  beyond a limit for more than ``max_saturated_cycles`` in a row (a diverging
  controller) latch ``COMMAND_SATURATED``.
* **Freshness**: each state frame must bring a new alive counter at least every
  ``1 + max_missed_frames`` of its periods (default: one missed frame is
  tolerated; the second missed cycle latches ``STALE_FRAME``).
* **E2E**: a frame with a bad CRC latches ``BAD_CRC`` at once; the alive
  counter must advance by 1..``1 + max_missed_frames`` (mod 16): a repeated
  (stuck) counter or a larger jump latches ``COUNTER``.
* **Encoder plausibility**: counts may change by at most
  ``max_speed * cycle_time`` per cycle elapsed (per axis); more latches
  ``ENCODER_JUMP``.
* **Bus**: a bus-off error frame (or a failed send) latches ``BUS_OFF``; more
  than ``max_error_frames`` other error frames within ``error_window_cycles``
  latch ``ERROR_FRAMES``.
* **Rig**: the e-stop (button on the rig, or :meth:`SafetyMonitor.estop`), a
  drive fault, the rig's own watchdog or a sensor fault latch their faults.
* **Loss of control** (:meth:`SafetyMonitor.observe` feeds the measured angles;
  the rig's state frames do it in :meth:`SafetyMonitor.on_frame`), checked at
  every :meth:`SafetyMonitor.command`:

  - ``TRACKING``: the road wheel falls behind, ``|theta_1 - theta_2|`` beyond
    ``max_tracking_error`` for longer than ``max_tracking_time``;
  - ``OVERSPEED``: an axis turns faster than its encoder's range
    (``speed_range_1`` / ``speed_range_2``), the angle's change over
    ``speed_window_cycles`` cycles;
  - ``DEMAND_SATURATED``: the controller's demand before its own clamp (the
    MRAC's ``T_1_demand`` / ``T_2_demand``) beyond a motor's limit for longer
    than ``max_demand_time``.

Every fault latches the safe state until :meth:`SafetyMonitor.arm` is called
explicitly (which refuses while the e-stop is pressed).  After a loss-of-control
fault (:data:`RAMPED_FAULTS`: the bus and the sensors still work) the torques
ramp linearly from where they were to zero over ``ramp_down_time`` with the
motors enabled, then both motors are disabled; after any other fault (bus, E2E,
e-stop, rig, non-finite command) the torque is zero and the motors disabled at
once.  After a re-arm, torque ramps
up from zero at the rate limits.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass, field

__all__ = [
    "CAN_ERR_ACK", "CAN_ERR_BUSERROR", "CAN_ERR_BUSOFF", "CAN_ERR_CRTL", "CAN_ERR_LOSTARB", "CAN_ERR_PROT",
    "CAN_ERR_RESTARTED", "CAN_ERR_TRX", "CAN_ERR_TX_TIMEOUT", "RAMPED_FAULTS", "Command", "Fault",
    "FaultRecord", "SafetyLimits", "SafetyMonitor", "beyond", "clamp_torque", "counter_delta", "counter_ok",
    "cycles_for", "encoder_step_ok", "error_frame_is_bus_off", "fault_bit", "fault_names", "is_stale",
    "limit_command", "persisted", "ramp_cycles", "ramp_value", "rate_limit", "tracking_error", "window_speed",
]

#: SocketCAN error frame classes (linux/can/error.h), carried in the CAN ID
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100


class Fault(enum.IntEnum):
    """Latched fault codes (also sent as RIG_CONTROL.MASTER_FAULT)."""

    NONE = 0
    E_STOP = 1
    STALE_FRAME = 2
    BAD_CRC = 3
    COUNTER = 4
    ENCODER_JUMP = 5
    BUS_OFF = 6
    ERROR_FRAMES = 7
    COMMAND_NOT_FINITE = 8
    RIG_FAULT = 9
    SENSOR_FAULT = 10
    SHUTDOWN = 11
    COMMAND_SATURATED = 12
    FOREIGN_COMMAND = 13  # a frame with one of the master's command IDs that the master did not send
    TRACKING = 14  # the road wheel fell behind the steering wheel beyond the bound, for too long
    OVERSPEED = 15  # an axis turned faster than its encoder's range
    DEMAND_SATURATED = 16  # the controller's demand (before its clamp) beyond a motor, for too long


#: faults after which the torques ramp to zero (the bus and the sensors still work): loss of control
RAMPED_FAULTS = frozenset((Fault.TRACKING, Fault.OVERSPEED, Fault.DEMAND_SATURATED))


def fault_bit(fault: Fault | int) -> int:
    """The bit of ``fault`` in a bitmask of latched faults (``1 << code``; NONE: 0)."""
    code = int(fault)
    return 1 << code if code > 0 else 0


def fault_names(mask: int) -> list[str]:
    """The names of the faults in a bitmask made with :func:`fault_bit`, in code order."""
    return [f.name for f in Fault if f != Fault.NONE and mask & fault_bit(f)]


@dataclass(frozen=True)
class SafetyLimits:
    """Limits and tolerances of the safety layer (defaults: the proposed rig at 1 kHz)."""

    t1_limit: float = 5.0  # N.m, feedback motor
    t2_limit: float = 70.0  # N.m, drive motor
    t1_rate: float = 0.5  # N.m per cycle (500 N.m/s at 1 kHz)
    t2_rate: float = 7.0  # N.m per cycle
    max_missed_frames: int = 1  # frames a state frame may miss before STALE_FRAME
    max_speed_1: float = 40.0  # rad/s, steering wheel: encoder plausibility
    max_speed_2: float = 40.0  # rad/s, drive assembly
    max_error_frames: int = 3  # non-bus-off error frames tolerated per window
    error_window_cycles: int = 1000
    cycle_time: float = 1e-3  # s
    counts_per_turn: int = 72_000  # encoders (BEI H25)
    max_saturated_cycles: int = 200  # requests beyond a limit this long: the controller diverged (0: off)
    # -- loss of control (inf: that check off) --
    max_tracking_error: float = 0.1  # rad, |theta_1 - theta_2| (1146 counts; the loop's goal: 100 counts)
    max_tracking_time: float = 0.01  # s the tracking error may stay beyond max_tracking_error
    #: rad/s, the encoders' range: BEI H25 at 18,000 lines (72,000 counts) and 100 kHz, 2*pi*1e5/18000
    speed_range_1: float = 34.9
    speed_range_2: float = 34.9
    speed_window_cycles: int = 5  # cycles the speed check averages the angle's change over
    max_demand_time: float = 0.015  # s a demand may stay beyond its motor's limit
    ramp_down_time: float = 0.05  # s: after a loss-of-control fault the torques reach 0 within this (0: cut)

    def __post_init__(self) -> None:
        positive = ("t1_limit", "t2_limit", "t1_rate", "t2_rate", "max_speed_1", "max_speed_2", "cycle_time")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"safety limit {name} must be a positive number, got {value!r}")
        for name in ("max_tracking_error", "speed_range_1", "speed_range_2"):
            value = getattr(self, name)
            if not value > 0:  # also NaN; inf turns the check off
                raise ValueError(f"safety limit {name} must be > 0 (inf: off), got {value!r}")
        for name in ("max_tracking_time", "max_demand_time", "ramp_down_time"):
            value = getattr(self, name)
            if not value >= 0:  # also NaN
                raise ValueError(f"safety limit {name} must be >= 0 s (inf: off), got {value!r}")
        if not math.isfinite(self.ramp_down_time):
            raise ValueError(f"safety limit ramp_down_time must be finite, got {self.ramp_down_time!r}")
        if int(self.speed_window_cycles) != self.speed_window_cycles or self.speed_window_cycles < 1:
            raise ValueError(f"speed_window_cycles must be a whole number >= 1, "
                             f"got {self.speed_window_cycles!r}")
        if self.counts_per_turn < 1:
            raise ValueError("counts_per_turn must be >= 1")
        if self.max_saturated_cycles < 0:
            raise ValueError("max_saturated_cycles must be >= 0")
        if self.max_missed_frames < 0 or self.max_error_frames < 0 or self.error_window_cycles < 1:
            raise ValueError("safety tolerances must be non-negative (error window >= 1 cycle)")


# -- pure checks -------------------------------------------------------------------

def clamp_torque(value: float, limit: float) -> float:
    """``value`` limited to [-limit, limit]; NaN gives 0 (the caller latches a fault)."""
    if value != value:  # NaN
        return 0.0
    if value > limit:
        return limit
    if value < -limit:
        return -limit
    return float(value)


def rate_limit(previous: float, target: float, max_step: float) -> float:
    """``target`` reached from ``previous`` by at most ``max_step`` (both finite)."""
    if target > previous + max_step:
        return previous + max_step
    if target < previous - max_step:
        return previous - max_step
    return target


def limit_command(previous: float, request: float, limit: float, max_step: float) -> tuple[float, bool]:
    """The torque to send for a controller ``request``: (value, request was finite).

    Clamped to +-``limit`` and rate limited from ``previous``; a NaN/Inf
    request gives 0 and ``False``.  The result is always within the limit.
    """
    finite = math.isfinite(request)
    target = clamp_torque(request, limit) if finite else 0.0
    previous = clamp_torque(previous, limit) if math.isfinite(previous) else 0.0
    value = rate_limit(previous, target, max_step)
    return clamp_torque(value, limit), finite


def counter_delta(previous: int, current: int, modulus: int = 16) -> int:
    """How far an alive counter advanced (0 .. modulus-1)."""
    return (current - previous) % modulus


def counter_ok(previous: int | None, current: int, max_missed: int, modulus: int = 16) -> bool:
    """Counter advanced by 1 .. 1+max_missed (a first frame, ``previous`` None, is accepted)."""
    if previous is None:
        return True
    return 1 <= counter_delta(previous, current, modulus) <= 1 + max_missed


def encoder_step_ok(previous: int | None, current: int, cycles: int, max_counts_per_cycle: float) -> bool:
    """Encoder counts moved by no more than ``cycles * max_counts_per_cycle``."""
    if previous is None:
        return True
    return abs(current - previous) <= max(1, cycles) * max_counts_per_cycle


def is_stale(cycles_since_fresh: int, period_cycles: int, max_missed: int) -> bool:
    """A periodic frame (every ``period_cycles``) missed more than ``max_missed`` times.

    ``cycles_since_fresh`` is 0 in the cycle a fresh frame arrived; ``period``
    cycles later without one, one frame is missed.
    """
    return cycles_since_fresh >= period_cycles * (1 + max_missed)


def error_frame_is_bus_off(error_class: int) -> bool:
    """The error frame reports bus-off (SocketCAN ``CAN_ERR_BUSOFF``)."""
    return bool(error_class & CAN_ERR_BUSOFF)


def cycles_for(duration: float, cycle_time: float) -> float:
    """How many whole cycles ``duration`` s lasts (inf stays inf: a check that is off)."""
    if not math.isfinite(duration):
        return math.inf
    return float(round(duration / cycle_time))


def tracking_error(theta_1: float, theta_2: float) -> float:
    """How far the road wheel is behind (or ahead of) the steering wheel, rad (>= 0)."""
    return abs(theta_1 - theta_2)


def beyond(value: float, bound: float) -> bool:
    """``|value|`` strictly beyond ``bound`` (NaN is beyond any bound: an unknown value is not safe)."""
    return not abs(value) <= bound


def persisted(cycles_beyond: int, allowed_cycles: float) -> bool:
    """A condition that held for ``cycles_beyond`` cycles in a row outlasted ``allowed_cycles``.

    ``allowed_cycles`` 0 latches on the first cycle; inf never (the check is off).
    """
    return cycles_beyond > allowed_cycles


def window_speed(angle_then: float, angle_now: float, cycles: int, cycle_time: float) -> float:
    """Mean speed between two angle readings ``cycles`` cycles apart, rad/s."""
    return (angle_now - angle_then) / (max(1, cycles) * cycle_time)


def ramp_cycles(ramp_down_time: float, cycle_time: float) -> int:
    """The cycles of the ramp to zero (0: none, the torque is cut at once)."""
    return int(cycles_for(ramp_down_time, cycle_time))


def ramp_value(start: float, cycles_done: int, cycles: int) -> float:
    """The ramp from ``start`` to 0 in ``cycles`` equal steps, after ``cycles_done`` of them:
    ``start * ((cycles - done) / cycles)``, exactly 0 from the last step on."""
    if cycles_done >= cycles:
        return 0.0
    return start * ((cycles - cycles_done) / cycles)


# -- the state machine -----------------------------------------------------------

@dataclass
class Command:
    """What the loop may put on the bus this cycle."""

    t1: float
    t2: float
    enable: bool
    fault: Fault


@dataclass
class FaultRecord:
    cycle: int
    fault: Fault
    detail: str


@dataclass
class _Watched:
    period_cycles: int
    last_counter: int | None = None
    last_fresh_cycle: int | None = None


@dataclass
class SafetyMonitor:
    """Latching safety state machine of the HIL loop (pure: the caller does I/O).

    The loop calls, per cycle ``c``: :meth:`on_frame` / :meth:`on_error_frame`
    / :meth:`on_send_failed` for what happened, :meth:`check_freshness` once,
    and :meth:`command` for the torques to send.  ``watched`` maps each state
    frame that must stay fresh to its period in cycles.
    """

    limits: SafetyLimits = field(default_factory=SafetyLimits)
    watched: dict[str, int] = field(
        default_factory=lambda: {"SW_STATE": 1, "RACK_STATE": 1, "RIG_STATUS": 10}
    )
    armed: bool = False
    fault: Fault = Fault.NONE
    history: list[FaultRecord] = field(default_factory=list)
    estop_pressed: bool = False
    #: every fault latched since the last arm, as a bitmask (:func:`fault_bit`)
    latched: int = 0

    def __post_init__(self) -> None:
        lim = self.limits
        self._frames = {name: _Watched(period) for name, period in self.watched.items()}
        self._encoder: dict[str, int | None] = {"SW_STATE": None, "RACK_STATE": None}
        self._error_cycles: list[int] = []
        self._t1 = 0.0
        self._t2 = 0.0
        self._saturated = 0
        self._cycle = 0
        counts_per_rad_cycle = lim.cycle_time / (2 * math.pi) * lim.counts_per_turn
        self._max_counts = {
            "SW_STATE": lim.max_speed_1 * counts_per_rad_cycle,
            "RACK_STATE": lim.max_speed_2 * counts_per_rad_cycle,
        }
        self._rad_per_count = 2.0 * math.pi / lim.counts_per_turn
        # loss of control: the latest measured angles, their recent history (the speed check)
        self._angles: list[float | None] = [None, None]
        self._recent: tuple[deque, deque] = (deque(maxlen=int(lim.speed_window_cycles) + 1),
                                             deque(maxlen=int(lim.speed_window_cycles) + 1))
        self._tracking_cycles = 0
        self._demand_cycles = 0
        self._tracking_allowed = cycles_for(lim.max_tracking_time, lim.cycle_time)
        self._demand_allowed = cycles_for(lim.max_demand_time, lim.cycle_time)
        self._ramp_cycles = ramp_cycles(lim.ramp_down_time, lim.cycle_time)
        self._ramp_from = (0.0, 0.0)
        self._ramp_done = 0
        self._ramping = False

    # -- state --------------------------------------------------------------
    @property
    def safe_state(self) -> bool:
        """No torque of the controller's goes out (not armed, or a fault latched): zero torque and
        the motors disabled, after the ramp down of a loss-of-control fault (:attr:`ramping`)."""
        return not self.armed or self.fault != Fault.NONE

    @property
    def ramping(self) -> bool:
        """In the safe state, the torques still ramping to zero (motors enabled until they are 0)."""
        return self._ramping

    def latch(self, fault: Fault, detail: str, cycle: int | None = None) -> None:
        """Enter the safe state with ``fault`` (the first fault is kept as the code).

        A loss-of-control fault (:data:`RAMPED_FAULTS`) as the first fault ramps the torques down
        from where they are (:meth:`command` steps the ramp); any other fault zeroes them at once,
        also during a ramp.
        """
        cycle = self._cycle if cycle is None else cycle
        if self.fault == fault and not self.armed:
            return  # already latched for this reason: keep the history short
        self.history.append(FaultRecord(cycle, fault, detail))
        self.latched |= fault_bit(fault)
        first = self.fault == Fault.NONE
        if first:
            self.fault = fault
        was_armed = self.armed
        self.armed = False
        ramp = (first and was_armed and fault in RAMPED_FAULTS and self._ramp_cycles > 0
                and (self._t1 != 0.0 or self._t2 != 0.0))
        if ramp:
            self._ramping = True
            self._ramp_from = (self._t1, self._t2)
            self._ramp_done = 0
        else:
            self._ramping = False
            self._t1 = self._t2 = 0.0

    def arm(self, cycle: int | None = None) -> bool:
        """Explicit re-arm: clears the latched fault unless the e-stop is still pressed.

        Counter and freshness expectations restart (the next frame of each
        kind is accepted as the new reference; each must then arrive on time).
        """
        if self.estop_pressed:
            return False
        cycle = self._cycle if cycle is None else cycle
        self.fault = Fault.NONE
        self.latched = 0
        self.armed = True
        self._ramping = False
        self._t1 = self._t2 = 0.0
        self._saturated = 0
        self._tracking_cycles = self._demand_cycles = 0
        for recent in self._recent:
            recent.clear()
        self._error_cycles.clear()
        for watched in self._frames.values():
            watched.last_counter = None
            watched.last_fresh_cycle = cycle
        for name in self._encoder:
            self._encoder[name] = None
        return True

    def disarm(self, reason: str = "shutdown") -> None:
        """Leave the armed state on purpose (end of run, exit, Ctrl-C): safe state."""
        if self.armed:
            self.latch(Fault.SHUTDOWN, reason)

    def estop(self, detail: str = "software e-stop") -> None:
        self.latch(Fault.E_STOP, detail)

    # -- inputs -------------------------------------------------------------
    def on_frame(self, name: str, counter: int, crc_ok: bool, signals: dict, cycle: int) -> bool:
        """Check one received rig frame; returns True if its data may be used."""
        self._cycle = cycle
        watched = self._frames.get(name)
        if not crc_ok:
            self.latch(Fault.BAD_CRC, f"{name}: E2E CRC mismatch (counter {counter})", cycle)
            return False
        if watched is not None:
            if not counter_ok(watched.last_counter, counter, self.limits.max_missed_frames):
                delta = counter_delta(watched.last_counter or 0, counter)
                what = "stuck (repeated)" if delta == 0 else f"jumped by {delta}"
                self.latch(Fault.COUNTER, f"{name}: alive counter {what}", cycle)
                watched.last_counter = counter
                return False
            elapsed = 1 if watched.last_counter is None else counter_delta(watched.last_counter, counter)
            watched.last_counter = counter
            watched.last_fresh_cycle = cycle
        else:
            elapsed = 1
        if name in self._encoder:
            counts = int(signals.get("ENCODER_COUNTS", 0))
            previous = self._encoder[name]
            self._encoder[name] = counts
            if not encoder_step_ok(previous, counts, elapsed, self._max_counts[name]):
                jump = counts - (previous or 0)
                self.latch(Fault.ENCODER_JUMP, f"{name}: encoder jumped {jump} counts", cycle)
                return False
            self._observe_axis(0 if name == "SW_STATE" else 1, counts * self._rad_per_count, cycle)
            if signals.get("SENSOR_FAULT"):
                self.latch(Fault.SENSOR_FAULT, f"{name}: sensor fault flag", cycle)
        if name == "RIG_STATUS":
            self.estop_pressed = bool(signals.get("ESTOP_PRESSED"))
            if self.estop_pressed:
                self.latch(Fault.E_STOP, "e-stop pressed on the rig", cycle)
            if signals.get("DRIVE_FAULT_FB") or signals.get("DRIVE_FAULT_DRIVE"):
                code = signals.get("RIG_FAULT_CODE")
                self.latch(Fault.RIG_FAULT, f"drive fault reported (code {code})", cycle)
            elif signals.get("RIG_WATCHDOG") and self.armed:
                self.latch(Fault.RIG_FAULT, "rig watchdog tripped", cycle)
        return True

    def observe(self, theta_1: float, theta_2: float, cycle: int) -> None:
        """The measured angles of this cycle, rad (what the state frames' counts say; the
        simulation's ``sbw_bus`` unit calls this with its readings, the rig's frames through
        :meth:`on_frame`)."""
        self._cycle = cycle
        self._observe_axis(0, float(theta_1), cycle)
        self._observe_axis(1, float(theta_2), cycle)

    def _observe_axis(self, axis: int, angle: float, cycle: int) -> None:
        self._angles[axis] = angle
        self._recent[axis].append((cycle, angle))

    def on_error_frame(self, error_class: int, cycle: int) -> None:
        self._cycle = cycle
        if error_frame_is_bus_off(error_class):
            self.latch(Fault.BUS_OFF, f"bus-off error frame (class 0x{error_class:03X})", cycle)
            return
        self._error_cycles = [c for c in self._error_cycles if cycle - c < self.limits.error_window_cycles]
        self._error_cycles.append(cycle)
        if len(self._error_cycles) > self.limits.max_error_frames:
            self.latch(Fault.ERROR_FRAMES, f"{len(self._error_cycles)} error frames within "
                       f"{self.limits.error_window_cycles} cycles (class 0x{error_class:03X})", cycle)

    def on_send_failed(self, detail: str, cycle: int) -> None:
        self.latch(Fault.BUS_OFF, f"send failed: {detail}", cycle)

    def check_freshness(self, cycle: int) -> None:
        """Latch STALE_FRAME for a watched frame without new data for too long."""
        self._cycle = cycle
        if self.safe_state:
            return
        for name, watched in self._frames.items():
            since = cycle - (watched.last_fresh_cycle if watched.last_fresh_cycle is not None else cycle)
            if is_stale(since, watched.period_cycles, self.limits.max_missed_frames):
                self.latch(Fault.STALE_FRAME, f"{name}: no fresh frame for {since} cycles", cycle)

    # -- output -------------------------------------------------------------
    def command(self, t1_request: float, t2_request: float, cycle: int,
                t1_demand: float | None = None, t2_demand: float | None = None) -> Command:
        """The torques to send for the controller's requests, within every limit.

        ``t1_demand`` / ``t2_demand``: what the controller's law asked for before its own clamp
        (the MRAC's ``T_1_demand`` / ``T_2_demand``), for the demand check; None: not known (a
        controller that does not say; the check is skipped for it).
        """
        self._cycle = cycle
        if self._ramping:
            return self._ramp_down()
        if self.safe_state:
            self._t1 = self._t2 = 0.0
            return Command(0.0, 0.0, False, self.fault)
        if self._lost_control(cycle, t1_demand, t2_demand):
            return self._ramp_down() if self._ramping else Command(0.0, 0.0, False, self.fault)
        lim = self.limits
        t1, ok1 = limit_command(self._t1, t1_request, lim.t1_limit, lim.t1_rate)
        t2, ok2 = limit_command(self._t2, t2_request, lim.t2_limit, lim.t2_rate)
        if not (ok1 and ok2):
            detail = f"controller output T_1={t1_request!r}, T_2={t2_request!r}"
            self.latch(Fault.COMMAND_NOT_FINITE, detail, cycle)
            return Command(0.0, 0.0, False, self.fault)
        if abs(t1_request) > lim.t1_limit or abs(t2_request) > lim.t2_limit:
            self._saturated += 1
            if lim.max_saturated_cycles and self._saturated > lim.max_saturated_cycles:
                detail = (f"controller requests beyond the limits for {self._saturated} cycles "
                          f"(T_1={t1_request:.4g}, T_2={t2_request:.4g} N.m)")
                self.latch(Fault.COMMAND_SATURATED, detail, cycle)
                return Command(0.0, 0.0, False, self.fault)
        else:
            self._saturated = 0
        self._t1, self._t2 = t1, t2
        return Command(t1, t2, True, Fault.NONE)

    def _ramp_down(self) -> Command:
        """One cycle of the ramp to zero; at zero the motors are disabled and the ramp ends."""
        self._ramp_done += 1
        self._t1 = ramp_value(self._ramp_from[0], self._ramp_done, self._ramp_cycles)
        self._t2 = ramp_value(self._ramp_from[1], self._ramp_done, self._ramp_cycles)
        if self._ramp_done >= self._ramp_cycles:
            self._ramping = False
            return Command(0.0, 0.0, False, self.fault)
        return Command(self._t1, self._t2, True, self.fault)

    def _lost_control(self, cycle: int, t1_demand: float | None, t2_demand: float | None) -> bool:
        """The loss-of-control checks on the latest observation; True if one latched."""
        lim = self.limits
        theta_1, theta_2 = self._angles
        if theta_1 is not None and theta_2 is not None:
            error = tracking_error(theta_1, theta_2)
            self._tracking_cycles = self._tracking_cycles + 1 if beyond(error, lim.max_tracking_error) else 0
            if persisted(self._tracking_cycles, self._tracking_allowed):
                self.latch(Fault.TRACKING, f"the road wheel is {error:.4g} rad "
                           f"({error / self._rad_per_count:.0f} counts) behind the steering wheel, beyond "
                           f"{lim.max_tracking_error:g} rad for {self._tracking_cycles} cycles "
                           f"(allowed {lim.max_tracking_time:g} s)", cycle)
                return True
        for axis, speed_range in enumerate((lim.speed_range_1, lim.speed_range_2)):
            recent = self._recent[axis]
            if len(recent) < 2:
                continue
            (then, angle_then), (now, angle_now) = recent[0], recent[-1]
            speed = window_speed(angle_then, angle_now, now - then, lim.cycle_time)
            if beyond(speed, speed_range):
                self.latch(Fault.OVERSPEED, f"theta_{axis + 1} turns at {speed:.4g} rad/s, beyond the "
                           f"encoder's range {speed_range:g} rad/s", cycle)
                return True
        if t1_demand is not None or t2_demand is not None:
            d1 = 0.0 if t1_demand is None else t1_demand
            d2 = 0.0 if t2_demand is None else t2_demand
            over = beyond(d1, lim.t1_limit) or beyond(d2, lim.t2_limit)
            self._demand_cycles = self._demand_cycles + 1 if over else 0
            if persisted(self._demand_cycles, self._demand_allowed):
                self.latch(Fault.DEMAND_SATURATED, f"the controller demands T_1={d1:.4g}, T_2={d2:.4g} N.m, "
                           f"beyond the motors' {lim.t1_limit:g} / {lim.t2_limit:g} N.m for "
                           f"{self._demand_cycles} cycles (allowed {lim.max_demand_time:g} s)", cycle)
                return True
        return False

    def safe_command(self) -> Command:
        """Zero torque, disabled: what goes out on exit, exception or Ctrl-C."""
        return Command(0.0, 0.0, False, self.fault)
