"""Sensors and CAN path of the steer-by-wire rig: one model for the emulated rig and the ``sbw_sensors`` FMU.

What stands between the plant and the controller on the rig (spec sbw.md section 6, hil/):

* **Encoders** (BEI H25, ``counts_per_turn`` = 72,000; 0 = ideal): the angle is the nearest count,
  ``counts = round(theta / q)``, ``q = 2*pi/counts_per_turn``.
* **Velocity from counts**, exactly as the rig's master estimates it (:class:`EncoderVelocity`):
  backward difference of the counts over the cycles since the last reading, then a first-order
  low-pass (``velocity_cutoff_hz``, default 200 Hz; backward-Euler, ``a = h/(tau + h)``).
* **Torque sensors** (Methode 2000): ``tau_sw`` +-5 N.m at 0.1 N.m, ``tau_road`` +-70 N.m at 1 N.m
  (:func:`quantise_sensor`: saturated, rounded; resolution 0 = ideal).  The driver torque that the
  reference model gets is that reading through a first-order low-pass (``torque_filter_hz``, 20 Hz,
  0 = raw) with its exact slope as ``dtau_sw``.
* **Commands on the bus**: the master's safety layer (:class:`..sbw_common.safety.SafetyMonitor`,
  the very code ``cosim run --rig`` runs): clamped to the motor limits and rate limited per cycle,
  and watched for loss of control (the road wheel falling behind, an axis beyond its encoder's
  range, a demand beyond a motor for too long: the readings ``theta_1_reading`` /
  ``theta_2_reading`` and the controller's ``T_1_demand`` / ``T_2_demand``); a latched fault is the
  output ``fault`` (first code), ``faults`` (bitmask) and ``safe_state``, and the torques ramp to
  zero.  Then rounded to the CAN signal's resolution (0.001 N.m for ``T_1``, 0.01 N.m for ``T_2``,
  as ``hil/sbw_rig.dbc``).
* **Injected drive faults** (loss of control, for the safety layer's tests): the drive delivers at
  most ``drive_limit`` N.m (70: the motor), and none from ``drive_stop_time`` on (negative: never).
* **Transport delay** (:class:`TransportDelay`): ``command_delay`` cycles between the controller's
  request and the motors (1: a drive that latches a command at the SYNC after it arrived) and
  ``measurement_delay`` cycles on the readings; both 0 by default, as the lock-step emulator
  (it answers each SYNC within the cycle and applies the command that came with it).

:class:`SbwSensors` is the FMU's model; ``hil/emulator.py`` and ``hil/unit.py`` use the same
functions and classes for the emulated rig, so a ``*_rig`` system and a ``--rig`` run see the same
numbers.  Run-time deps: stdlib only.
"""

from __future__ import annotations

import math
import sys
from collections import deque
from dataclasses import dataclass, fields
from typing import Any

from ..sbw_common import safety
from ..shell import UnitStepError

#: BEI H25 incremental encoders (both axes)
COUNTS_PER_TURN = 72_000
#: Methode 2000 torque sensors: (range, resolution) in N.m
TAU_SW_SENSOR = (5.0, 0.1)
TAU_ROAD_SENSOR = (70.0, 1.0)
#: how the reference's driver torque is made from the sensor reading (SensorParameters.torque_estimator)
TORQUE_ESTIMATORS = ("crossings", "reading")
#: s, a signal that stays in one cell of its reading this long since its last crossing is held: the
#: level-crossing estimate then relaxes to the reading (LevelCrossingEstimator, issue 22)
TORQUE_HOLD_TIME = 0.25


def rad_per_count(counts_per_turn: int) -> float:
    """One encoder count in rad (0 for an ideal encoder, ``counts_per_turn = 0``)."""
    return 2.0 * math.pi / counts_per_turn if counts_per_turn else 0.0


def encoder_counts(theta: float, q: float) -> int:
    """The encoder reading of the angle ``theta`` (nearest count of ``q`` rad)."""
    return round(theta / q)


def quantise_sensor(value: float, sensor: tuple[float, float]) -> float:
    """A torque sensor's reading: saturated at its range, rounded to its resolution (0: not rounded)."""
    limit, resolution = sensor
    value = max(-limit, min(limit, value))
    if not resolution:
        return value
    return round(value / resolution) * resolution


def quantise_signal(value: float, resolution: float) -> float:
    """A value as a CAN signal with this scale carries it (cantools: round(v/scale)*scale)."""
    if not resolution:
        return value
    return round(value / resolution) * resolution


def limit_command(previous: float, request: float, limit: float, max_step: float) -> float:
    """The request clamped to [-limit, limit] and reached from ``previous`` by at most ``max_step``
    (:func:`..sbw_common.safety.limit_command`, the safety layer's; NaN gives 0)."""
    return safety.limit_command(previous, request, limit, max_step)[0]


class EncoderVelocity:
    """Angle and filtered velocity of one encoder axis (see the module docstring).

    Delay at low frequencies: the difference is centred h/2 back and the low-pass adds
    ``tau = 1/(2*pi*cutoff_hz)``: ``h/2 + tau`` = 1.3 ms at 200 Hz and 1 kHz.  One count per cycle
    is a velocity step of ``q/h`` (0.087 rad/s at 72,000 counts and 1 kHz).
    """

    def __init__(self, cycle_time: float, cutoff_hz: float = 200.0,
                 rad_per_count: float = 2.0 * math.pi / COUNTS_PER_TURN) -> None:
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

    def peek(self, counts: int, cycles: int = 1) -> tuple[float, float]:
        """What :meth:`update` would return, without changing the state."""
        angle = counts * self.rad_per_count
        if self._counts is None:
            return angle, self.velocity
        n = max(1, cycles)
        raw = (counts - self._counts) * self.rad_per_count / (n * self.h)
        alpha = 1.0 - (1.0 - self.alpha) ** n
        return angle, self.velocity + alpha * (raw - self.velocity)

    def update(self, counts: int, cycles: int = 1) -> tuple[float, float]:
        """Feed a new reading taken ``cycles`` cycles after the previous one."""
        angle, velocity = self.peek(counts, cycles)
        self._counts = counts
        self.angle = angle
        self.velocity = velocity
        return angle, velocity


class TorqueFilter:
    """First-order low-pass of the driver-torque reading, and its exact slope ``(raw - y)/tau``."""

    def __init__(self, cutoff_hz: float) -> None:
        self.tau = 1.0 / (2.0 * math.pi * cutoff_hz) if cutoff_hz > 0.0 else 0.0
        self.value: float | None = None
        self.raw = 0.0

    def update(self, raw: float, elapsed: float) -> tuple[float, float]:
        self.raw = raw
        if self.tau == 0.0:
            self.value = raw
        elif self.value is None:
            self.value = raw
        else:
            a = elapsed / (self.tau + elapsed)
            self.value += a * (raw - self.value)
        return self.output()

    def output(self) -> tuple[float, float]:
        y = self.raw if self.value is None else self.value
        if self.tau == 0.0:
            return y, 0.0
        return y, (self.raw - y) / self.tau


class LevelCrossingEstimator:
    """The value of a smooth signal between the steps of its quantised reading (level crossings).

    A reading of resolution ``q`` changes exactly when the signal crosses the midpoint between two
    levels, so each change of the reading is an exact sample of the signal: the boundary it crossed,
    at (about) half a cycle before the reading showed it.  Between two changes the estimate goes on
    from the last crossing with the slope between the last two crossings (mirrored when the same
    boundary is crossed back: a turning point), and it never leaves the reading's cell
    ``[reading - q/2, reading + q/2]``, where the signal is known to be: the estimate is never
    further from the signal than the reading is (at most q/2), and on a smooth signal it is much
    closer.  Resolution 0 (an ideal sensor): the reading itself.

    A signal that stays in one cell for longer than ``hold_time`` since its last crossing is held
    (a person holding the wheel): the extrapolation has then run to the cell's edge, half a step
    off (a held 0.9 N.m reached the reference as 0.85), so from then on the estimate relaxes to the
    reading, the cell's centre, with the time constant ``hold_time/4`` (0: never; the signal moving
    through the cells, as in the slalom, crosses one within 0.15 s and is not touched).
    """

    def __init__(self, resolution: float, hold_time: float = TORQUE_HOLD_TIME) -> None:
        self.q = float(resolution)
        self.hold_time = float(hold_time)
        self.t = 0.0
        self.level: float | None = None
        self.boundary: float | None = None  # the last crossing: its boundary and time
        self.t_boundary = 0.0
        self.slope = 0.0
        self.estimate = 0.0

    def update(self, reading: float, elapsed: float) -> float:
        self.t += elapsed
        if not self.q:
            self.estimate = reading
            return reading
        if self.level is None:
            self.level = reading
        elif reading != self.level:
            direction = 1.0 if reading > self.level else -1.0
            boundary = reading - direction * 0.5 * self.q  # into the new cell, from the side it came
            t_cross = self.t - 0.5 * elapsed
            if self.boundary is not None:
                if boundary != self.boundary and t_cross > self.t_boundary:
                    self.slope = (boundary - self.boundary) / (t_cross - self.t_boundary)
                else:  # the same boundary crossed back: a turning point between the two crossings
                    self.slope = direction * abs(self.slope)
            self.boundary, self.t_boundary, self.level = boundary, t_cross, reading
        if self.boundary is None:
            self.estimate = reading
        else:
            since = self.t - self.t_boundary
            value = self.boundary + self.slope * since
            half = 0.5 * self.q
            value = min(reading + half, max(reading - half, value))
            hold = self.hold_time
            if hold and since > hold:  # held in this cell: towards its centre, the reading
                value = reading + (value - reading) * math.exp(-4.0 * (since - hold) / hold)
            self.estimate = value
        return self.estimate


class TransportDelay:
    """A FIFO of ``cycles`` samples: :meth:`push` returns the value pushed ``cycles`` pushes ago."""

    def __init__(self, cycles: int, initial: Any) -> None:
        if cycles < 0:
            raise ValueError(f"a transport delay needs cycles >= 0, got {cycles}")
        self.cycles = cycles
        self._line: deque[Any] = deque([initial] * cycles)

    def push(self, value: Any) -> Any:
        if not self.cycles:
            return value
        self._line.append(value)
        return self._line.popleft()

    def peek(self, value: Any) -> Any:
        """What :meth:`push` would return for ``value``, without changing the line."""
        return self._line[0] if self.cycles else value

    def clear(self, value: Any) -> None:
        self._line = deque([value] * self.cycles)


@dataclass
class SensorParameters:
    """The rig's sensors and CAN path (defaults: the proposed rig, hil/configs/emulated.toml)."""

    cycle_time: float = 1e-3  # s, the rig's control cycle (= the system's macro step)
    counts_per_turn: int = COUNTS_PER_TURN  # 0: ideal angles and velocities
    velocity_cutoff_hz: float = 200.0
    tau_sw_range: float = TAU_SW_SENSOR[0]
    tau_sw_resolution: float = TAU_SW_SENSOR[1]  # 0: not rounded
    tau_road_range: float = TAU_ROAD_SENSOR[0]
    tau_road_resolution: float = TAU_ROAD_SENSOR[1]
    torque_filter_hz: float = 20.0  # driver torque to the reference (0: the raw reading)
    #: the driver torque for the reference: "crossings" (the reading's level crossings,
    #: LevelCrossingEstimator) or "reading" (the quantised reading); either through the low-pass
    torque_estimator: str = "crossings"
    #: s, the level-crossing estimate relaxes to the reading once the torque stays in one cell this
    #: long (a held torque; 0: never)
    torque_hold_time: float = TORQUE_HOLD_TIME
    T_1_limit: float = 5.0  # N.m, master's safety layer (clamp)
    T_2_limit: float = 70.0
    T_1_rate: float = 0.5  # N.m per cycle
    T_2_rate: float = 7.0
    T_1_resolution: float = 1e-3  # N.m, CAN signal scale of FB_MOTOR_CMD.T_1
    T_2_resolution: float = 1e-2  # N.m, DRIVE_MOTOR_CMD.T_2
    road_load_resolution: float = 1e-2  # N.m, RIG_CONTROL.ROAD_LOAD (clamped to +-T_2_limit)
    measurement_delay: int = 0  # cycles (on top of the sampling)
    command_delay: int = 0  # cycles between the controller's request and the motors
    # the safety layer's loss-of-control checks (SafetyLimits fields of the same names; inf: off)
    max_tracking_error: float = safety.SafetyLimits.max_tracking_error  # rad
    max_tracking_time: float = safety.SafetyLimits.max_tracking_time  # s
    speed_range_1: float = safety.SafetyLimits.speed_range_1  # rad/s
    speed_range_2: float = safety.SafetyLimits.speed_range_2  # rad/s
    speed_window_cycles: int = safety.SafetyLimits.speed_window_cycles
    max_demand_time: float = safety.SafetyLimits.max_demand_time  # s
    ramp_down_time: float = safety.SafetyLimits.ramp_down_time  # s
    max_saturated_cycles: int = safety.SafetyLimits.max_saturated_cycles
    # injected drive faults (loss of control)
    drive_limit: float = 70.0  # N.m the drive delivers at most (its motor: 70)
    drive_stop_time: float = -1.0  # s from which the drive applies no torque (negative: never)

    def safety_limits(self) -> safety.SafetyLimits:
        """The safety layer's limits (:class:`..sbw_common.safety.SafetyLimits`) of these parameters.

        The unit's clamp and rate limits take inf for "off" (a simulated bus without that limit); the
        rig's layer wants numbers, and the largest double clamps nothing either."""
        def off(value: float) -> float:
            return sys.float_info.max if value == math.inf else value

        return safety.SafetyLimits(
            t1_limit=off(self.T_1_limit), t2_limit=off(self.T_2_limit), t1_rate=off(self.T_1_rate),
            t2_rate=off(self.T_2_rate),
            cycle_time=self.cycle_time, counts_per_turn=self.counts_per_turn or COUNTS_PER_TURN,
            max_saturated_cycles=self.max_saturated_cycles, max_tracking_error=self.max_tracking_error,
            max_tracking_time=self.max_tracking_time, speed_range_1=self.speed_range_1,
            speed_range_2=self.speed_range_2, speed_window_cycles=self.speed_window_cycles,
            max_demand_time=self.max_demand_time, ramp_down_time=self.ramp_down_time)

    @classmethod
    def from_mapping(cls, values: dict[str, Any]) -> SensorParameters:
        known = {f.name for f in fields(cls)}
        params = cls(**{k: v for k, v in values.items() if k in known})
        params.validate()
        return params

    def validate(self) -> None:
        self.counts_per_turn = int(self.counts_per_turn)
        self.measurement_delay = int(self.measurement_delay)
        self.command_delay = int(self.command_delay)
        self.speed_window_cycles = int(self.speed_window_cycles)
        self.max_saturated_cycles = int(self.max_saturated_cycles)
        if not (self.drive_limit >= 0.0):
            raise ValueError(f"sbw_sensors: drive_limit must be >= 0 N.m, got {self.drive_limit!r}")
        if not math.isfinite(self.drive_stop_time):
            raise ValueError(f"sbw_sensors: drive_stop_time must be finite (negative: never), "
                             f"got {self.drive_stop_time!r}")
        if not self.cycle_time > 0.0:
            raise ValueError(f"sbw_sensors: cycle_time must be > 0, got {self.cycle_time!r}")
        if self.counts_per_turn < 0 or self.measurement_delay < 0 or self.command_delay < 0:
            raise ValueError("sbw_sensors: counts_per_turn, measurement_delay and command_delay must be >= 0")
        if not self.velocity_cutoff_hz > 0.0:
            raise ValueError(f"sbw_sensors: velocity_cutoff_hz must be > 0, got {self.velocity_cutoff_hz!r}")
        if self.torque_estimator not in TORQUE_ESTIMATORS:
            raise ValueError(f"sbw_sensors: torque_estimator must be one of {TORQUE_ESTIMATORS}, "
                             f"got {self.torque_estimator!r}")
        for name in ("tau_sw_range", "tau_road_range", "T_1_limit", "T_2_limit", "T_1_rate", "T_2_rate"):
            if not float(getattr(self, name)) > 0.0:
                raise ValueError(f"sbw_sensors: {name} must be > 0 (inf: off), got {getattr(self, name)!r}")
        for name in ("tau_sw_resolution", "tau_road_resolution", "torque_filter_hz", "T_1_resolution",
                     "T_2_resolution", "road_load_resolution", "torque_hold_time"):
            value = float(getattr(self, name))
            if not (value >= 0.0 and math.isfinite(value)):
                raise ValueError(f"sbw_sensors: {name} must be >= 0 and finite, got {getattr(self, name)!r}")
        try:
            self.safety_limits()
        except ValueError as exc:
            raise ValueError(f"sbw_sensors: {exc}") from None


#: the inputs the readings are taken of
SENSED_INPUTS = ("theta_1", "dtheta_1", "theta_2", "dtheta_2", "tau_sw", "tau_road")


def _sensed(inputs: dict[str, Any]) -> dict[str, float]:
    return {name: float(inputs[name]) for name in SENSED_INPUTS if name in inputs}


class SbwSensors:
    """The rig between plant and controller, as a unit (``outputs(t, inputs)`` / ``step(t, dt, inputs)``).

    Inputs: the plant's ``theta_1``, ``dtheta_1``, ``theta_2``, ``dtheta_2``, ``tau_road`` (the torque
    acting on the drive), the driver's ``tau_sw``, the controller's requests ``T_1_request``,
    ``T_2_request`` and the bench's road-load request ``tau_road_request`` (output ``road_load``,
    direct feedthrough).  Outputs: the measurements ``theta_1_meas`` ... ``tau_road_meas`` (to the
    controller), ``tau_sw_filtered`` / ``dtau_sw_filtered`` (to the reference), the counts, and
    the commands ``T_1``, ``T_2`` that reach the motors.

    Timing (a Gauss-Seidel master; ``systems/sbw_*_rig.toml`` use two instances of this unit, one
    for the readings between plant and controller, one for the commands between controller and
    plant, so that neither path gains a cycle from the master's data flow): the readings are the
    plant's state at the end of the step (then ``measurement_delay`` cycles late); the commands are
    the requests read at this step (the controller's output of the previous one, which the plant
    holds over the next step, as without the unit; then ``command_delay`` cycles late).  The
    reference gets the filtered torque of the previous cycle's reading (as on the rig).

    The readings are direct feedthrough, as the model description declares: set new plant values
    after a step and the outputs are the reading that the next step will take of them (the step
    commits it); with the inputs the step was taken with (or none given), the reading it took.
    So a host that reads after its exchange (Ecos) sees the same numbers one row early, as for
    any feedthrough output.  Before the first step they are the reading of the current inputs, velocity 0: the
    plant's initial state once the host has passed it on (not whatever the inputs held at the
    host's first read, which left a non-zero initial angle as a one-cycle jump of
    angle/cycle_time in the velocity).
    """

    def __init__(self, params: SensorParameters | dict[str, Any] | None = None) -> None:
        if params is None:
            params = SensorParameters()
        elif isinstance(params, dict):
            params = SensorParameters.from_mapping(params)
        else:
            params.validate()
        self.params = p = params
        self.q = rad_per_count(p.counts_per_turn)
        self.encoders = (EncoderVelocity(p.cycle_time, p.velocity_cutoff_hz, self.q or 1.0),
                         EncoderVelocity(p.cycle_time, p.velocity_cutoff_hz, self.q or 1.0))
        self.torque = TorqueFilter(p.torque_filter_hz)
        self.torque.update(0.0, p.cycle_time)
        self.crossings = LevelCrossingEstimator(
            p.tau_sw_resolution if p.torque_estimator == "crossings" else 0.0, p.torque_hold_time)
        self.delay: TransportDelay | None = None  # made at the first reading
        self.commands = (0.0, 0.0)  # at the motors (CAN resolution, after the command delay)
        self.command_line = TransportDelay(p.command_delay, (0.0, 0.0))
        self._limited = (0.0, 0.0)  # after the safety layer, before the CAN rounding
        #: the rig's safety layer, armed from the start (as ``cosim run --rig`` arms it)
        self.monitor = safety.SafetyMonitor(p.safety_limits(), watched={})
        self.monitor.arm(0)
        self.cycle = 0
        self._measured: dict[str, float] | None = None
        self._stepped_on: dict[str, float] | None = None  # the sensed inputs of the last step

    def _sample(self, inputs: dict[str, Any], commit: bool) -> dict[str, float]:
        """This cycle's readings of the plant (before the measurement delay)."""
        p = self.params
        get = inputs.get
        out: dict[str, float] = {}
        for i, enc in enumerate(self.encoders, start=1):
            theta = float(get(f"theta_{i}", 0.0))
            if self.q:
                counts = encoder_counts(theta, self.q)
                angle, velocity = enc.update(counts) if commit else enc.peek(counts)
                out[f"counts_{i}"] = float(counts)
            else:
                angle, velocity = theta, float(get(f"dtheta_{i}", 0.0))
                out[f"counts_{i}"] = 0.0
            out[f"theta_{i}_meas"], out[f"dtheta_{i}_meas"] = angle, velocity
        out["tau_sw_meas"] = quantise_sensor(float(get("tau_sw", 0.0)), (p.tau_sw_range, p.tau_sw_resolution))
        out["tau_road_meas"] = quantise_sensor(float(get("tau_road", 0.0)),
                                               (p.tau_road_range, p.tau_road_resolution))
        return out

    def _first_reading(self, inputs: dict[str, Any]) -> None:
        """The bring-up reading: the encoders' reference counts (velocity 0), the delay line filled."""
        if self.q:
            for i, enc in enumerate(self.encoders, start=1):
                enc.reset(encoder_counts(float(inputs.get(f"theta_{i}", 0.0)), self.q))
        sample = self._sample(inputs, commit=False)
        self.delay = TransportDelay(self.params.measurement_delay, sample)
        self._measured = sample

    def outputs(self, t: float, inputs: dict[str, Any]) -> dict[str, float]:
        if self._stepped_on is None:  # initialization: the reading of the inputs as they are now
            self._first_reading(inputs)  # (the plant's initial state, once the host has passed it on)
            measured = self._measured
        else:
            sensed = {**self._stepped_on, **_sensed(inputs)}  # one not given: as at the step
            if sensed == self._stepped_on or not all(map(math.isfinite, sensed.values())):
                measured = self._measured  # the reading the step took (a bad value: the step says so)
            else:  # inputs set since the step (direct feedthrough): the reading the next step takes
                assert self.delay is not None
                measured = self.delay.peek(self._sample(sensed, commit=False))
        assert measured is not None
        tau_f, dtau_f = self.torque.output()
        monitor = self.monitor
        return {**measured, "tau_sw_filtered": tau_f, "dtau_sw_filtered": dtau_f,
                "T_1": self.commands[0], "T_2": self.commands[1], "road_load": self.road_load(inputs),
                "fault": int(monitor.fault), "faults": monitor.latched, "safe_state": int(monitor.safe_state)}

    def road_load(self, inputs: dict[str, Any]) -> float:
        """The bench's road-load setpoint as RIG_CONTROL carries it: clamped, at the signal's resolution."""
        p = self.params
        value = float(inputs.get("tau_road_request", 0.0))
        value = max(-p.T_2_limit, min(p.T_2_limit, value)) if math.isfinite(value) else 0.0
        return quantise_signal(value, p.road_load_resolution)

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        p = self.params
        if abs(dt - p.cycle_time) > 1e-9 * p.cycle_time:
            raise UnitStepError(f"step size {dt} s differs from the sensors' cycle_time {p.cycle_time} s")
        if self.delay is None:
            self._first_reading({})
        assert self.delay is not None
        self._stepped_on = {name: float(inputs.get(name, 0.0)) for name in SENSED_INPUTS}
        sample = self._sample(inputs, commit=True)
        self._measured = self.delay.push(sample)
        # the driver torque reading of this cycle reaches the reference at the next step
        self.torque.update(self.crossings.update(sample["tau_sw_meas"], dt), dt)
        # the controller's requests: limited, on the bus, applied by the drives from the next step
        t1, t2 = float(inputs.get("T_1_request", 0.0)), float(inputs.get("T_2_request", 0.0))
        if not (math.isfinite(t1) and math.isfinite(t2)):
            raise UnitStepError(f"controller output not finite at t={t}: T_1={t1}, T_2={t2}")
        monitor = self.monitor
        monitor.observe(float(inputs.get("theta_1_reading", 0.0)), float(inputs.get("theta_2_reading", 0.0)),
                        self.cycle)
        command = monitor.command(t1, t2, self.cycle, float(inputs.get("T_1_demand", 0.0)),
                                  float(inputs.get("T_2_demand", 0.0)))
        self.cycle += 1
        self._limited = (command.t1, command.t2)
        t1_bus, t2_bus = self.command_line.push((quantise_signal(self._limited[0], p.T_1_resolution),
                                                 quantise_signal(self._limited[1], p.T_2_resolution)))
        self.commands = (t1_bus, self.drive_torque(t + dt, t2_bus))

    def drive_torque(self, t: float, command: float) -> float:
        """The torque the drive applies over the step ending at ``t`` for ``command`` (the injected
        drive faults: at most ``drive_limit``, none from ``drive_stop_time`` on)."""
        p = self.params
        if 0.0 <= p.drive_stop_time <= t - 0.5 * p.cycle_time:
            return 0.0
        return max(-p.drive_limit, min(p.drive_limit, command))
