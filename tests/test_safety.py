"""The safety layer on its own: pure checks and the latching state machine."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.matrix import CanMatrix
from hil.safety import (
    CAN_ERR_BUSOFF,
    CAN_ERR_CRTL,
    Fault,
    SafetyLimits,
    SafetyMonitor,
    clamp_torque,
    counter_delta,
    counter_ok,
    encoder_step_ok,
    error_frame_is_bus_off,
    is_stale,
    limit_command,
    rate_limit,
)

any_float = st.floats(allow_nan=True, allow_infinity=True, width=64)


# -- pure checks -------------------------------------------------------------------

@pytest.mark.parametrize(
    ("value", "limit", "expected"),
    [(0.3, 5.0, 0.3), (7.0, 5.0, 5.0), (-7.0, 5.0, -5.0), (5.0, 5.0, 5.0), (math.inf, 70.0, 70.0),
     (-math.inf, 70.0, -70.0), (math.nan, 5.0, 0.0), (-0.0, 5.0, 0.0), (1e308, 70.0, 70.0)],
)
def test_clamp_torque(value: float, limit: float, expected: float) -> None:
    assert clamp_torque(value, limit) == expected


def test_rate_limit_steps_at_most_max_step_and_reaches_target() -> None:
    assert rate_limit(0.0, 2.0, 0.5) == 0.5
    assert rate_limit(1.0, -2.0, 0.5) == 0.5
    assert rate_limit(1.0, 1.2, 0.5) == 1.2
    value, steps = 0.0, 0
    while value != 3.0:
        value = rate_limit(value, 3.0, 0.5)
        steps += 1
    assert steps == 6


@given(previous=any_float, request=any_float)
def test_limit_command_never_exceeds_limit(previous: float, request: float) -> None:
    value, finite = limit_command(previous, request, 5.0, 0.5)
    assert math.isfinite(value) and abs(value) <= 5.0
    assert finite == math.isfinite(request)
    if not finite:
        # a non-finite request heads for zero (the monitor latches on it anyway)
        assert abs(value) <= max(0.0, abs(clamp_torque(previous, 5.0) if math.isfinite(previous) else 0.0))


def test_counter_checks_wrap_and_tolerance() -> None:
    assert counter_delta(15, 0) == 1
    assert counter_delta(14, 1) == 3
    assert counter_ok(None, 7, 1)
    assert counter_ok(3, 4, 0)
    assert not counter_ok(3, 5, 0)  # one lost frame, no tolerance
    assert counter_ok(3, 5, 1)  # one lost frame tolerated
    assert not counter_ok(3, 6, 1)  # two lost frames
    assert not counter_ok(3, 3, 1)  # stuck counter
    assert counter_ok(15, 0, 0)


def test_encoder_plausibility_scales_with_cycles() -> None:
    assert encoder_step_ok(None, 10_000, 1, 100)
    assert encoder_step_ok(0, 100, 1, 100)
    assert not encoder_step_ok(0, 101, 1, 100)
    assert encoder_step_ok(0, 150, 2, 100)
    assert not encoder_step_ok(0, -250, 2, 100)


def test_staleness() -> None:
    assert not is_stale(1, 1, 1)
    assert is_stale(2, 1, 1)
    assert not is_stale(19, 10, 1)
    assert is_stale(20, 10, 1)
    assert is_stale(1, 1, 0)
    assert not is_stale(0, 1, 0)


def test_error_frame_classes() -> None:
    assert error_frame_is_bus_off(CAN_ERR_BUSOFF)
    assert error_frame_is_bus_off(CAN_ERR_BUSOFF | CAN_ERR_CRTL)
    assert not error_frame_is_bus_off(CAN_ERR_CRTL)


def test_limits_reject_nonsense() -> None:
    with pytest.raises(ValueError):
        SafetyLimits(t1_limit=-1.0)
    with pytest.raises(ValueError):
        SafetyLimits(t2_rate=math.nan)
    with pytest.raises(ValueError):
        SafetyLimits(max_missed_frames=-1)


# -- the state machine -----------------------------------------------------------

def state_signals(counts: int = 0, **extra: float) -> dict:
    return {"ENCODER_COUNTS": counts, "SENSOR_FAULT": 0, **extra}


class Feed:
    """Feeds a monitor well-formed frames, cycle by cycle."""

    def __init__(self, monitor: SafetyMonitor) -> None:
        self.monitor = monitor
        self.cycle = 0
        self.counters = {"SW_STATE": 0, "RACK_STATE": 0, "RIG_STATUS": 0}
        self.counts = {"SW_STATE": 0, "RACK_STATE": 0}

    def frames(self, skip: tuple[str, ...] = ()) -> None:
        for name in ("SW_STATE", "RACK_STATE"):
            self.counters[name] = (self.counters[name] + 1) % 16
            if name not in skip:
                signals = state_signals(self.counts[name])
                self.monitor.on_frame(name, self.counters[name], True, signals, self.cycle)
        if self.cycle % 10 == 0:
            self.counters["RIG_STATUS"] = (self.counters["RIG_STATUS"] + 1) % 16
            if "RIG_STATUS" not in skip:
                self.monitor.on_frame("RIG_STATUS", self.counters["RIG_STATUS"], True, {}, self.cycle)

    def cycle_end(self, t1: float = 1.0, t2: float = 10.0):
        self.monitor.check_freshness(self.cycle)
        cmd = self.monitor.command(t1, t2, self.cycle)
        self.cycle += 1
        return cmd

    def run(self, n: int, **kw):
        cmd = None
        for _ in range(n):
            self.frames()
            cmd = self.cycle_end(**kw)
        return cmd


def armed_feed(**limits) -> Feed:
    monitor = SafetyMonitor(SafetyLimits(**limits))
    feed = Feed(monitor)
    assert monitor.arm(0)
    feed.run(20)
    assert monitor.fault == Fault.NONE
    return feed


def test_unarmed_monitor_commands_zero() -> None:
    monitor = SafetyMonitor()
    cmd = monitor.command(3.0, 30.0, 0)
    assert (cmd.t1, cmd.t2, cmd.enable) == (0.0, 0.0, False)


def test_armed_monitor_ramps_to_request_and_clamps() -> None:
    feed = armed_feed()
    cmd = feed.run(30, t1=100.0, t2=-1e9)
    assert (cmd.t1, cmd.t2, cmd.enable) == (5.0, -70.0, True)


def test_rate_limit_after_arm() -> None:
    monitor = SafetyMonitor(SafetyLimits(t1_rate=0.5, t2_rate=7.0))
    monitor.arm(0)
    cmd = monitor.command(5.0, 70.0, 0)
    assert (cmd.t1, cmd.t2) == (0.5, 7.0)
    cmd = monitor.command(-5.0, -70.0, 1)
    assert (cmd.t1, cmd.t2) == (0.0, 0.0)


def assert_latched(feed: Feed, fault: Fault) -> None:
    monitor = feed.monitor
    assert monitor.fault == fault
    cmd = feed.cycle_end()
    assert (cmd.t1, cmd.t2, cmd.enable) == (0.0, 0.0, False)
    # healthy frames afterwards do not clear it: latched until re-armed
    cmd = feed.run(50)
    assert (cmd.t1, cmd.t2, cmd.enable, monitor.fault) == (0.0, 0.0, False, fault)
    assert monitor.arm(feed.cycle)
    cmd = feed.run(30)
    assert cmd.enable and monitor.fault == Fault.NONE and cmd.t1 == 1.0


def test_bad_crc_latches() -> None:
    feed = armed_feed()
    assert not feed.monitor.on_frame("SW_STATE", (feed.counters["SW_STATE"] + 1) % 16, False, {}, feed.cycle)
    assert_latched(feed, Fault.BAD_CRC)


def test_stuck_counter_latches() -> None:
    feed = armed_feed()
    feed.monitor.on_frame("RACK_STATE", feed.counters["RACK_STATE"], True, state_signals(0), feed.cycle)
    assert_latched(feed, Fault.COUNTER)


def test_counter_jump_beyond_tolerance_latches_but_one_lost_frame_does_not() -> None:
    feed = armed_feed()
    feed.counters["SW_STATE"] += 1  # one frame lost
    feed.run(3)
    assert feed.monitor.fault == Fault.NONE
    feed.counters["SW_STATE"] += 2  # two frames lost
    feed.frames()
    assert_latched(feed, Fault.COUNTER)


@pytest.mark.parametrize("frame", ["SW_STATE", "RACK_STATE"])
def test_stale_state_frame_latches_on_second_missed_cycle(frame: str) -> None:
    feed = armed_feed()
    feed.frames(skip=(frame,))
    assert feed.cycle_end().enable  # one missed frame tolerated
    feed.frames(skip=(frame,))
    cmd = feed.cycle_end()
    assert not cmd.enable and feed.monitor.fault == Fault.STALE_FRAME
    assert_latched(feed, Fault.STALE_FRAME)


def test_stale_status_frame_uses_its_own_period() -> None:
    feed = armed_feed()
    # last status frame at cycle 10; the one due at 20 goes missing (tolerated) ...
    for _ in range(10):
        feed.frames(skip=("RIG_STATUS",))
        feed.cycle_end()
    assert feed.monitor.fault == Fault.NONE  # 10-ms frame, one missed allowed
    feed.frames(skip=("RIG_STATUS",))  # ... and the one due at 30
    feed.cycle_end()
    assert feed.monitor.fault == Fault.STALE_FRAME


def test_zero_tolerance_stales_after_one_missed_cycle() -> None:
    feed = armed_feed(max_missed_frames=0)
    feed.frames(skip=("SW_STATE",))
    assert not feed.cycle_end().enable


def test_encoder_jump_latches() -> None:
    feed = armed_feed(max_speed_1=10.0)  # 10 rad/s -> 114.6 counts per ms
    feed.counts["SW_STATE"] = 110
    feed.run(1)
    assert feed.monitor.fault == Fault.NONE
    feed.counts["SW_STATE"] = 110 + 120
    feed.frames()
    assert_latched(feed, Fault.ENCODER_JUMP)


def test_sensor_fault_flag_latches() -> None:
    feed = armed_feed()
    feed.monitor.on_frame("SW_STATE", (feed.counters["SW_STATE"] + 1) % 16, True,
                          state_signals(0, SENSOR_FAULT=1), feed.cycle)
    feed.counters["SW_STATE"] += 1
    assert_latched(feed, Fault.SENSOR_FAULT)


def test_bus_off_error_frame_latches() -> None:
    feed = armed_feed()
    feed.monitor.on_error_frame(CAN_ERR_BUSOFF, feed.cycle)
    assert_latched(feed, Fault.BUS_OFF)


def test_send_failure_latches_bus_off() -> None:
    feed = armed_feed()
    feed.monitor.on_send_failed("Transmit buffer full", feed.cycle)
    assert_latched(feed, Fault.BUS_OFF)


def test_error_frames_tolerated_up_to_limit_within_window() -> None:
    feed = armed_feed(max_error_frames=3, error_window_cycles=100)
    for _ in range(3):
        feed.monitor.on_error_frame(CAN_ERR_CRTL, feed.cycle)
        feed.run(40)  # spread out: the window forgets old ones
    assert feed.monitor.fault == Fault.NONE
    for _ in range(4):
        feed.monitor.on_error_frame(CAN_ERR_CRTL, feed.cycle)
    assert_latched(feed, Fault.ERROR_FRAMES)


def test_software_estop_latches() -> None:
    feed = armed_feed()
    feed.monitor.estop()
    assert_latched(feed, Fault.E_STOP)


def test_rig_estop_blocks_rearm_while_pressed() -> None:
    feed = armed_feed()
    monitor = feed.monitor
    feed.counters["RIG_STATUS"] += 1
    monitor.on_frame("RIG_STATUS", feed.counters["RIG_STATUS"] % 16, True, {"ESTOP_PRESSED": 1}, feed.cycle)
    assert monitor.fault == Fault.E_STOP and not feed.cycle_end().enable
    assert not monitor.arm(feed.cycle)  # still pressed
    feed.counters["RIG_STATUS"] += 1
    monitor.on_frame("RIG_STATUS", feed.counters["RIG_STATUS"] % 16, True, {"ESTOP_PRESSED": 0}, feed.cycle)
    assert monitor.fault == Fault.E_STOP  # released, still latched
    assert monitor.arm(feed.cycle)


@pytest.mark.parametrize("flag", ["DRIVE_FAULT_FB", "DRIVE_FAULT_DRIVE", "RIG_WATCHDOG"])
def test_rig_reported_faults_latch(flag: str) -> None:
    feed = armed_feed()
    feed.counters["RIG_STATUS"] += 1
    feed.monitor.on_frame("RIG_STATUS", feed.counters["RIG_STATUS"] % 16, True, {flag: 1}, feed.cycle)
    assert_latched(feed, Fault.RIG_FAULT)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_controller_output_latches(bad: float) -> None:
    feed = armed_feed()
    feed.frames()
    feed.monitor.check_freshness(feed.cycle)
    cmd = feed.monitor.command(bad, 1.0, feed.cycle)
    assert (cmd.t1, cmd.t2, cmd.enable) == (0.0, 0.0, False)
    feed.cycle += 1
    assert_latched(feed, Fault.COMMAND_NOT_FINITE)


def test_first_fault_is_kept_and_history_records_all() -> None:
    feed = armed_feed()
    feed.monitor.on_error_frame(CAN_ERR_BUSOFF, feed.cycle)
    feed.monitor.estop()
    assert feed.monitor.fault == Fault.BUS_OFF
    assert [r.fault for r in feed.monitor.history] == [Fault.BUS_OFF, Fault.E_STOP]


@settings(max_examples=300, deadline=None)
@given(requests=st.lists(st.tuples(any_float, any_float), min_size=1, max_size=60))
def test_no_encoded_command_exceeds_the_limits(requests: list[tuple[float, float]]) -> None:
    """Whatever the controller asks for, the frames that would go out stay in limits."""
    matrix = CanMatrix()
    monitor = SafetyMonitor()
    monitor.arm(0)
    for cycle, (t1, t2) in enumerate(requests):
        cmd = monitor.command(t1, t2, cycle)
        if not cmd.enable and monitor.fault != Fault.NONE:
            monitor.arm(cycle)  # keep exercising the armed path
        enable = int(cmd.enable)
        fb = matrix.decode(matrix.encode("FB_MOTOR_CMD", {"T_1": cmd.t1, "ENABLE": enable}, cycle))
        drive = matrix.decode(matrix.encode("DRIVE_MOTOR_CMD", {"T_2": cmd.t2, "ENABLE": enable}, cycle))
        assert fb is not None and drive is not None and fb.crc_ok and drive.crc_ok
        assert abs(fb.signals["T_1"]) <= 5.0 + 1e-12
        assert abs(drive.signals["T_2"]) <= 70.0 + 1e-12
        if not all(math.isfinite(x) for x in (t1, t2)):
            assert fb.signals["T_1"] == 0.0 and drive.signals["T_2"] == 0.0


def test_sustained_saturation_latches_but_a_short_one_does_not() -> None:
    feed = armed_feed(max_saturated_cycles=50)
    for _ in range(50):
        feed.frames()
        assert feed.cycle_end(t1=1.0, t2=500.0).enable  # clamped to 70, tolerated for 50 cycles
    feed.frames()
    assert feed.cycle_end(t1=1.0, t2=10.0).enable  # back in range: the count restarts
    for _ in range(50):
        feed.frames()
        feed.cycle_end(t1=-9.0, t2=10.0)
    assert feed.monitor.fault == Fault.NONE
    feed.frames()
    feed.cycle_end(t1=-9.0, t2=10.0)  # the 51st cycle in a row
    assert_latched(feed, Fault.COMMAND_SATURATED)


def test_saturation_watch_can_be_off() -> None:
    feed = armed_feed(max_saturated_cycles=0)
    cmd = feed.run(500, t1=1e9, t2=-1e9)
    assert (cmd.t1, cmd.t2, cmd.enable) == (5.0, -70.0, True)
