"""Every injected fault: zero torque on the bus within 2 cycles, latched until re-armed.

The rig is the in-process emulator on python-can's virtual bus (bundled
``emulated`` configuration, ``on_fault = "continue"``), driven cycle by cycle
through the plant unit as the master would, in real time.  A spy bus on the
same virtual channel sees every frame, as ``candump`` would.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cosim.errors import SimulationError
from hil.matrix import CanMatrix
from hil.rig import load_config, units_for
from hil.safety import Fault

# real-time rig loops (1 kHz over CAN): they cannot share the machine's cores
pytestmark = pytest.mark.serial

H = 1e-3
MATRIX = CanMatrix()


@dataclass
class Rig:
    session: object
    plant: object
    driver: object
    spy: can.BusABC
    sync_offset: int
    t: float = 0.0

    def cycles(self, n: int, t1: float = 1.0, t2: float = 10.0) -> None:
        for _ in range(n):
            self.plant.set({"T_1": t1, "T_2": t2, "tau_road": 0.0})
            self.plant.step(self.t, H)
            self.t += H

    def frames(self) -> list[tuple[int, str, dict]]:
        """(sync index of the last RIG_CONTROL before it, frame name, signals) for every spied frame."""
        out = []
        msg = self.spy.recv(timeout=0.0)
        while msg is not None:
            frame = MATRIX.decode(msg)
            if frame is not None:
                if frame.name == "RIG_CONTROL":
                    self.sync_offset += 1
                out.append((self.sync_offset, frame.name, frame.signals))
            msg = self.spy.recv(timeout=0.0)
        return out


def open_rig(threaded: bool = False) -> Rig:
    cfg = load_config("emulated")
    cfg.on_fault = "continue"
    if threaded:  # the emulator serves the bus from its own thread: its watchdog runs on wall time
        # (0.2 s rather than the bundled 50 ms: the paced cycles around the stall under test must not
        # trip it on a loaded machine; the stalls are 3x the timeout either way)
        cfg.emulator = {**(cfg.emulator or {}), "threaded": True, "watchdog_timeout": 0.2}
        # and the adapter waits up to 50 ms (not 2) for the emulator thread's answer: on a loaded machine
        # that thread was once 2 cycles late and the paced cycles before the stall latched STALE_FRAME
        # (these tests are about the watchdog, a stall of 0.6 s; late answers have tests of their own)
        cfg.answer_timeout = 0.05
    # the requests here are constants, not a closed loop: the tracking check, which judges a loop
    # (tests/test_rig_safety.py), would latch TRACKING after a re-arm on the sensor_jump's offset
    cfg.limits = replace(cfg.limits, max_tracking_error=math.inf)
    units = units_for(cfg, None, verbose=False)
    plant, driver = units["sbw_plant"], units["driver"]
    driver.set({"profile": "step", "step_amplitude": 0.5, "step_time": 0.0})
    for unit in (plant, driver):
        unit.setup(0.0, None)
    for unit in (plant, driver):
        unit.enter_initialization()
    session = plant.session
    spy = can.Bus(interface="virtual", channel=session.bus_channel)
    offset = session.emulator.sync
    for unit in (plant, driver):
        unit.exit_initialization()
    return Rig(session, plant, driver, spy, offset)


@pytest.fixture
def rig():
    r = open_rig()
    yield r
    r.spy.shutdown()
    r.plant.close()


def commands(frames, since_sync: int):
    wanted = ("FB_MOTOR_CMD", "DRIVE_MOTOR_CMD")
    return [(s, n, sig) for s, n, sig in frames if n in wanted and s >= since_sync]


def is_zero(name: str, sig: dict) -> bool:
    torque = sig["T_1"] if name == "FB_MOTOR_CMD" else sig["T_2"]
    return torque == 0.0 and sig["ENABLE"] == 0


FAULTS = [
    ("drop", {}, Fault.STALE_FRAME),
    ("delay", {"delay_cycles": 4}, Fault.STALE_FRAME),
    ("bad_crc", {}, Fault.BAD_CRC),
    ("stuck_counter", {}, Fault.COUNTER),
    ("bus_off", {}, Fault.BUS_OFF),
    ("sensor_jump", {"jump_counts": 5000}, Fault.ENCODER_JUMP),
    ("estop", {}, Fault.E_STOP),
]


@pytest.mark.parametrize(("kind", "options", "expected"), FAULTS, ids=[f[0] for f in FAULTS])
def test_fault_zeroes_torque_within_two_cycles_and_latches(rig: Rig, kind: str, options: dict,
                                                           expected: Fault) -> None:
    rig.cycles(40)  # ramps to 1 N.m / 10 N.m (rate limits)
    before = rig.frames()
    assert rig.session.monitor.fault == Fault.NONE
    live = commands(before, 0)[-2:]
    assert [sig["ENABLE"] for _, _, sig in live] == [1, 1] and not any(is_zero(n, s) for _, n, s in live)

    fault = rig.session.emulator.inject(kind, **options)
    rig.cycles(10)
    assert rig.session.monitor.fault == expected
    frames = rig.frames()
    start = fault.start
    assert fault.applied_at == start
    after = commands(frames, start)
    first_zero = next(i for i, (_, n, s) in enumerate(after) if is_zero(n, s))
    zero_sync = after[first_zero][0]
    # the rig's answer to sync `start` is the faulty one; zero torque is on the bus before sync start+2
    assert zero_sync - start <= 1, f"zero torque only after sync {zero_sync} (fault at {start})"
    assert all(is_zero(n, s) for _, n, s in after[first_zero:])
    # both motors: the first zero FB and DRIVE frames come together
    assert {n for _, n, _ in after[first_zero:first_zero + 2]} == {"FB_MOTOR_CMD", "DRIVE_MOTOR_CMD"}
    # the emulated drives applied zero from the next sync on
    record = rig.session.emulator.record
    rows = zip(record.sync, record.T_1, record.T_2, strict=True)
    applied = [(t1, t2) for s, t1, t2 in rows if s > zero_sync + 1]
    assert applied and all(t1 == 0.0 and t2 == 0.0 for t1, t2 in applied)

    # latched: the fault goes away, the torque does not come back by itself
    rig.session.emulator.clear_faults()
    rig.cycles(30)
    frames = rig.frames()
    assert all(is_zero(n, s) for _, n, s in commands(frames, 0))
    assert rig.session.monitor.fault == expected
    # explicit re-arm: commands resume (ramping from zero at the rate limit)
    assert rig.session.arm()
    rig.cycles(40)
    frames = rig.frames()
    fb = [sig for _, n, sig in commands(frames, 0) if n == "FB_MOTOR_CMD"]
    drive = [sig for _, n, sig in commands(frames, 0) if n == "DRIVE_MOTOR_CMD"]
    assert fb[-1]["ENABLE"] == 1 and fb[-1]["T_1"] == pytest.approx(1.0, abs=1e-3)
    assert drive[-1]["ENABLE"] == 1 and drive[-1]["T_2"] == pytest.approx(10.0, abs=1e-2)
    # ... ramping up from zero at the rate limits (0.5 / 7 N.m per cycle), not jumping
    assert fb[0]["T_1"] <= 0.5 + 1e-3 and drive[0]["T_2"] <= 7.0 + 1e-2
    assert rig.session.monitor.fault == Fault.NONE


@pytest.fixture
def threaded_rig():
    r = open_rig(threaded=True)
    yield r
    r.spy.shutdown()
    r.plant.close()


def _controls(frames) -> list[dict]:
    return [sig for _, n, sig in frames if n == "RIG_CONTROL"]


def test_a_slow_first_cycle_does_not_trip_the_rig_watchdog(threaded_rig: Rig) -> None:
    """The run's first cycle goes out disarmed (zero torque, RUN=1) and untimed; the adapter arms
    only when the timed loop starts, so a master whose first step takes longer than the rig's
    watchdog (first calls into every unit) does not trip it (issue 27: RIG_FAULT at t = 0.001 s).
    Before the change this failed: RIG_FAULT "rig watchdog tripped" in the cycle after the slow step."""
    rig = threaded_rig
    watchdog = rig.session.emulator.watchdog_timeout
    rig.frames()  # the bring-up's frames
    rig.cycles(1)
    first = rig.frames()
    assert [c["ARMED"] for c in _controls(first)] == [0] and _controls(first)[0]["RUN"] == 1
    assert all(is_zero(n, s) for _, n, s in commands(first, 0))
    assert rig.session.emulator.started  # the rig's run (plant, person) started with that sync
    time.sleep(3 * watchdog)  # the master's slow first step, before the next sync
    rig.cycles(20)
    assert rig.session.monitor.fault == Fault.NONE, rig.session.monitor.history
    assert not rig.session.emulator._watchdog
    after = rig.frames()
    assert all(c["ARMED"] == 1 and c["RUN"] == 1 for c in _controls(after))
    live = commands(after, 0)[-2:]
    assert [sig["ENABLE"] for _, _, sig in live] == [1, 1] and not any(is_zero(n, s) for _, n, s in live)


def test_a_stall_after_arming_still_trips_the_rig_watchdog(threaded_rig: Rig) -> None:
    """Once armed, the watchdog guards every cycle: a stall of 3x its timeout latches RIG_FAULT in
    the first cycle after it, with zero torque on the bus."""
    rig = threaded_rig
    watchdog = rig.session.emulator.watchdog_timeout
    rig.cycles(10)
    assert rig.session.monitor.fault == Fault.NONE and rig.session.monitor.armed
    stalled_at = rig.session.cycle
    time.sleep(3 * watchdog)
    rig.cycles(2)
    monitor = rig.session.monitor
    assert monitor.fault == Fault.RIG_FAULT and "watchdog" in monitor.history[0].detail
    assert monitor.history[0].cycle <= stalled_at + 1
    assert all(is_zero(n, s) for _, n, s in commands(rig.frames(), 0)[-2:])


def test_estop_refuses_rearm_while_pressed(rig: Rig) -> None:
    rig.cycles(20)
    rig.session.emulator.inject("estop")
    rig.cycles(5)
    assert rig.session.monitor.fault == Fault.E_STOP
    assert not rig.session.arm()
    rig.session.emulator.clear_faults()
    rig.cycles(5)
    assert rig.session.arm()


def test_software_estop_and_close_put_zero_torque_on_the_bus(rig: Rig) -> None:
    rig.cycles(30)
    rig.session.monitor.estop("operator")
    rig.cycles(2)
    frames = rig.frames()
    last = commands(frames, 0)[-2:]
    assert all(is_zero(n, s) for _, n, s in last)
    assert rig.session.arm()
    rig.cycles(30)
    rig.plant.close()  # end of run: zero, disabled, disarmed frames for three cycles
    frames = rig.frames()
    tail = [f for f in frames if f[1] != "SW_STATE" and f[1] != "RACK_STATE" and f[1] != "RIG_STATUS"][-9:]
    controls = [s for _, n, s in tail if n == "RIG_CONTROL"]
    assert len(controls) == 3 and all(c["ARMED"] == 0 for c in controls)
    assert all(is_zero(n, s) for _, n, s in tail if n != "RIG_CONTROL")


def test_exception_in_the_run_leaves_zero_torque(rig: Rig) -> None:
    rig.cycles(30)
    with pytest.raises(SimulationError, match="differs from the rig cycle"):
        rig.plant.set({"T_1": 1.0, "T_2": 10.0})
        rig.plant.step(rig.t, 2 * H)  # wrong step size: the unit refuses (SimulationError)
    rig.plant.close()
    frames = rig.frames()
    assert all(is_zero(n, s) for _, n, s in commands(frames, 0)[-6:])


_SHARED: dict[str, Rig] = {}


def shared_rig() -> Rig:
    if "rig" not in _SHARED:
        _SHARED["rig"] = open_rig()
    return _SHARED["rig"]


def teardown_module() -> None:
    rig = _SHARED.pop("rig", None)
    if rig is not None:
        rig.spy.shutdown()
        rig.plant.close()


wild = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                 st.sampled_from([1e300, -1e300, 5.0001, -70.1]))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(requests=st.lists(st.tuples(wild, wild), min_size=1, max_size=25))
def test_no_frame_on_the_bus_exceeds_the_limits(requests: list[tuple[float, float]]) -> None:
    """Whatever the controller outputs, every command frame on the bus stays within +-5 / +-70 N.m."""
    rig = shared_rig()
    for t1, t2 in requests:
        if rig.session.monitor.fault != Fault.NONE:
            rig.session.arm()
        rig.cycles(1, t1, t2)
    for _, name, sig in rig.frames():
        if name == "FB_MOTOR_CMD":
            assert math.isfinite(sig["T_1"]) and abs(sig["T_1"]) <= 5.0
        elif name == "DRIVE_MOTOR_CMD":
            assert math.isfinite(sig["T_2"]) and abs(sig["T_2"]) <= 70.0
    applied = rig.session.emulator.record
    assert max(map(abs, applied.T_1), default=0.0) <= 5.0 and max(map(abs, applied.T_2), default=0.0) <= 70.0
