"""The safety layer's loss-of-control checks (issue 22, section 4), in the simulation and on the rig.

* Each new check of :mod:`hil.safety` on its own, at its edges (as opendbc tests its safety
  code): the tracking bound and its time, the encoder's speed range, a demand beyond a motor for
  too long, the ramp to zero and what a later fault does to it.
* The injected losses of control (a step with the drive cut to 20 N.m, a drive that stops
  responding, 10 cycles of command delay the controller is not told about): with the checks off
  the road wheel falls behind beyond the bound; with them on a fault latches within 20 ms of the
  crossing, in the simulated rig (``sbw_circle_rig``: ``sbw_bus``) and through the emulated rig
  (``--rig emulated``), the same fault at the same cycle.
* Envelope cases without an injection that today's controller holds: no fault.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.errors import SimulationError
from cosim.simulation import open_system, simulate
from hil.safety import (
    RAMPED_FAULTS,
    Fault,
    SafetyLimits,
    SafetyMonitor,
    beyond,
    cycles_for,
    fault_bit,
    fault_names,
    persisted,
    ramp_cycles,
    ramp_value,
    tracking_error,
    window_speed,
)

H = 1e-3
Q = 2 * math.pi / 72_000  # rad per encoder count
BOUND = SafetyLimits().max_tracking_error
LATENCY = 0.020  # s: the "within 20 ms of the bound being crossed"


# -- pure checks ---------------------------------------------------------------------------

@pytest.mark.parametrize(("duration", "expected"), [
    (0.0, 0.0), (0.01, 10.0), (0.0104, 10.0), (0.0106, 11.0), (1.0, 1000.0), (math.inf, math.inf)])
def test_cycles_for(duration: float, expected: float) -> None:
    assert cycles_for(duration, H) == expected


def test_tracking_error_is_symmetric_and_exact() -> None:
    assert tracking_error(0.75, 0.25) == tracking_error(0.25, 0.75) == 0.5
    assert tracking_error(-1.0, 1.0) == 2.0
    assert tracking_error(5.0, 5.0) == 0.0


@pytest.mark.parametrize(("value", "bound", "expected"), [
    (0.1, 0.1, False), (-0.1, 0.1, False), (0.1000001, 0.1, True), (-0.1000001, 0.1, True),
    (0.0, 0.0, False), (1e300, math.inf, False), (math.inf, math.inf, False),
    (math.nan, 0.1, True), (math.nan, math.inf, True)])
def test_beyond_is_strict_and_nan_is_never_safe(value: float, bound: float, expected: bool) -> None:
    assert beyond(value, bound) is expected


@pytest.mark.parametrize(("cycles", "allowed", "expected"), [
    (0, 0.0, False), (1, 0.0, True), (10, 10.0, False), (11, 10.0, True),
    (10**9, math.inf, False)])
def test_persisted_means_longer_than_allowed(cycles: int, allowed: float, expected: bool) -> None:
    assert persisted(cycles, allowed) is expected


def test_window_speed() -> None:
    assert window_speed(0.0, 0.05, 5, H) == pytest.approx(10.0)
    assert window_speed(1.0, 0.9, 2, H) == pytest.approx(-50.0)
    assert window_speed(0.0, 0.001, 0, H) == pytest.approx(1.0)  # 0 cycles counts as one


def test_ramp_reaches_zero_in_exactly_its_cycles_and_never_overshoots() -> None:
    assert ramp_cycles(0.05, H) == 50 and ramp_cycles(0.0, H) == 0  # 0: cut at once
    for start in (70.0, -70.0, 33.3, -0.7, 1e-300, 0.0):
        values = [ramp_value(start, k, 50) for k in range(52)]
        assert values[0] == start and values[50] == values[51] == 0.0
        assert values[49] != 0.0 or start == 0.0  # zero at the 50th step, not before
        for a, b in zip(values, values[1:], strict=False):
            assert abs(b) <= abs(a) and a * b >= 0.0  # towards 0, never across it


def test_fault_bits_name_every_fault_once() -> None:
    assert fault_bit(Fault.NONE) == 0
    mask = 0
    for fault in Fault:
        if fault != Fault.NONE:
            assert fault_names(fault_bit(fault)) == [fault.name]
            mask |= fault_bit(fault)
    assert fault_names(mask) == [f.name for f in Fault if f != Fault.NONE]
    assert fault_names(fault_bit(Fault.TRACKING) | fault_bit(Fault.E_STOP)) == ["E_STOP", "TRACKING"]


@pytest.mark.parametrize("bad", [
    {"max_tracking_error": 0.0}, {"max_tracking_error": math.nan}, {"max_tracking_time": -0.001},
    {"speed_range_1": -1.0}, {"speed_range_2": 0.0}, {"speed_window_cycles": 0},
    {"speed_window_cycles": 2.5}, {"max_demand_time": math.nan}, {"ramp_down_time": -1.0},
    {"ramp_down_time": math.inf}])
def test_loss_of_control_limits_reject_nonsense(bad: dict) -> None:
    with pytest.raises(ValueError):
        SafetyLimits(**bad)


def test_loss_of_control_checks_can_be_off() -> None:
    off = SafetyLimits(max_tracking_error=math.inf, speed_range_1=math.inf, speed_range_2=math.inf,
                       max_demand_time=math.inf)
    monitor = SafetyMonitor(off, watched={})
    monitor.arm(0)
    for c in range(2000):
        monitor.observe(c * 1.0, -c * 1.0, c)  # 1000 rad/s apart, 2000 rad behind
        assert monitor.command(1.0, 10.0, c, 1e9, -1e9).enable
    assert monitor.fault == Fault.NONE


# -- the state machine: each check at its edge -----------------------------------------------

def armed(**limits) -> SafetyMonitor:
    monitor = SafetyMonitor(SafetyLimits(**limits), watched={})
    assert monitor.arm(0)
    return monitor


def run(monitor: SafetyMonitor, cycles: range, theta_1, theta_2=lambda c: 0.0, t1=1.0, t2=10.0,
        d1=None, d2=None):
    cmd = None
    for c in cycles:
        monitor.observe(theta_1(c), theta_2(c), c)
        cmd = monitor.command(t1, t2, c, d1, d2)
    return cmd


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_tracking_latches_after_exactly_the_allowed_time(sign: float) -> None:
    monitor = armed(max_tracking_error=0.1, max_tracking_time=0.01)
    run(monitor, range(0, 5), lambda c: 0.0)
    over = 0.1 + Q  # one count beyond the bound
    run(monitor, range(5, 15), lambda c: sign * over)  # 10 cycles beyond: allowed
    assert monitor.fault == Fault.NONE
    run(monitor, range(15, 16), lambda c: sign * over)  # the 11th
    assert monitor.fault == Fault.TRACKING and monitor.history[0].cycle == 15
    assert monitor.latched == fault_bit(Fault.TRACKING)


def test_tracking_at_the_bound_or_back_inside_it_restarts_the_count() -> None:
    monitor = armed(max_tracking_error=0.1, max_tracking_time=0.01)
    for start in range(0, 200, 11):
        run(monitor, range(start, start + 10), lambda c: 0.15)  # 10 beyond ...
        run(monitor, range(start + 10, start + 11), lambda c: 0.1)  # ... then exactly at the bound
    run(monitor, range(300, 400), lambda c: 0.25, lambda c: 0.15)  # 0.1 behind, not beyond
    assert monitor.fault == Fault.NONE


def test_tracking_sees_the_rig_frames_counts_as_the_simulation_sees_angles() -> None:
    """on_frame's encoder counts and observe's angles give the same check (counts * q)."""
    from test_safety import Feed, armed_feed

    bound_counts = round(0.1 / Q)
    feed: Feed = armed_feed(max_speed_1=1000.0)  # the count steps at once (no ENCODER_JUMP)
    feed.counts["SW_STATE"] = bound_counts + 1
    feed.run(10)
    assert feed.monitor.fault == Fault.NONE
    feed.run(1)
    assert feed.monitor.fault == Fault.TRACKING
    feed = armed_feed(max_speed_1=1000.0)
    feed.counts["SW_STATE"] = bound_counts - 1  # 0.09992 rad: inside
    feed.run(100)
    assert feed.monitor.fault == Fault.NONE


@pytest.mark.parametrize("axis", [1, 2])
def test_overspeed_over_the_window(axis: int) -> None:
    """Binary-exact numbers (a cycle of 2**-10 s, 8 rad/s): exactly at the range is not beyond it."""
    h = 2.0 ** -10
    limits = SafetyLimits(speed_range_1=8.0, speed_range_2=8.0, speed_window_cycles=5, cycle_time=h,
                          max_tracking_error=math.inf)
    step = 8.0 * h  # rad per cycle at exactly the range
    moving = [lambda c: 0.0, lambda c: 0.0]
    moving[axis - 1] = lambda c: c * step if c < 500 else 499 * step + (c - 499) * 1.25 * step
    monitor = SafetyMonitor(limits, watched={})
    monitor.arm(0)
    run(monitor, range(0, 500), *moving)
    assert monitor.fault == Fault.NONE  # at the range for 500 cycles: not beyond it
    run(monitor, range(500, 501), *moving)  # one cycle at 10 rad/s: the window's mean is 8.4 rad/s
    assert monitor.fault == Fault.OVERSPEED and monitor.history[0].cycle == 500
    assert f"theta_{axis}" in monitor.history[0].detail


def test_a_single_fast_cycle_inside_the_window_mean_is_not_overspeed() -> None:
    monitor = armed(speed_range_1=10.0, speed_window_cycles=5, max_tracking_error=math.inf)
    angles = {c: 0.0 for c in range(20)}
    for c in range(10, 20):
        angles[c] = 0.045  # one cycle of 45 rad/s, then still: the 5-cycle mean is 9 rad/s
    run(monitor, range(20), lambda c: angles[c])
    assert monitor.fault == Fault.NONE


def test_demand_beyond_a_motor_latches_after_the_allowed_time_and_none_is_unknown() -> None:
    for d1, d2 in ((5.0 + 1e-9, 0.0), (0.0, -70.0 - 1e-9), (math.nan, 0.0)):
        monitor = armed(max_demand_time=0.015)
        run(monitor, range(15), lambda c: 0.0, d1=d1, d2=d2)
        assert monitor.fault == Fault.NONE
        run(monitor, range(15, 16), lambda c: 0.0, d1=d1, d2=d2)
        assert monitor.fault == Fault.DEMAND_SATURATED
    monitor = armed(max_demand_time=0.015, max_saturated_cycles=0)
    run(monitor, range(1000), lambda c: 0.0, d1=5.0, d2=-70.0)  # at the limits: not beyond
    run(monitor, range(1000, 2000), lambda c: 0.0, t1=100.0, t2=1e9)  # no demands given: no check
    assert monitor.fault == Fault.NONE


def test_ramp_to_zero_then_disabled_within_the_ramp_time() -> None:
    monitor = armed(ramp_down_time=0.05, max_tracking_time=0.0)
    run(monitor, range(0, 50), lambda c: 0.0, t1=-5.0, t2=70.0)  # at the limits
    cmd = run(monitor, range(50, 51), lambda c: 1.0)  # 1 rad behind: TRACKING at once
    assert monitor.fault == Fault.TRACKING and monitor.ramping and monitor.safe_state
    assert cmd.enable and (cmd.t1, cmd.t2) == pytest.approx((-4.9, 68.6))
    seen = [(cmd.t1, cmd.t2)]
    for c in range(51, 120):
        cmd = monitor.command(-5.0, 70.0, c)  # the controller's requests are ignored
        seen.append((cmd.t1, cmd.t2))
        if not cmd.enable:
            break
    assert (cmd.t1, cmd.t2, cmd.enable) == (0.0, 0.0, False) and not monitor.ramping
    assert len(seen) <= 51  # within 50 ms
    assert all(abs(b[0]) <= abs(a[0]) and abs(b[1]) <= abs(a[1])
               for a, b in zip(seen, seen[1:], strict=False))
    cmd = monitor.command(-5.0, 70.0, 200)
    assert (cmd.t1, cmd.t2, cmd.enable, monitor.fault) == (0.0, 0.0, False, Fault.TRACKING)
    assert monitor.arm(201) and monitor.latched == 0 and monitor.fault == Fault.NONE


def test_a_bus_fault_during_the_ramp_cuts_the_torque_at_once() -> None:
    monitor = armed(max_tracking_time=0.0)
    run(monitor, range(0, 30), lambda c: 0.0, t2=50.0)
    assert run(monitor, range(30, 31), lambda c: 1.0).enable and monitor.ramping
    monitor.on_send_failed("bus gone", 31)
    cmd = monitor.command(0.0, 50.0, 31)
    assert (cmd.t1, cmd.t2, cmd.enable) == (0.0, 0.0, False) and not monitor.ramping
    assert monitor.fault == Fault.TRACKING  # the first fault stays the code ...
    assert fault_names(monitor.latched) == ["BUS_OFF", "TRACKING"]  # ... both are latched


def test_other_faults_are_not_ramped() -> None:
    assert {Fault.TRACKING, Fault.OVERSPEED, Fault.DEMAND_SATURATED} == set(RAMPED_FAULTS)
    monitor = armed()
    run(monitor, range(30), lambda c: 0.0, t2=50.0)
    monitor.estop()
    assert not monitor.ramping
    cmd = monitor.command(0.0, 50.0, 30)
    assert (cmd.t1, cmd.t2, cmd.enable) == (0.0, 0.0, False)


def test_a_ramp_time_of_zero_cuts_at_once() -> None:
    monitor = armed(ramp_down_time=0.0, max_tracking_time=0.0)
    run(monitor, range(30), lambda c: 0.0, t2=50.0)
    cmd = run(monitor, range(30, 31), lambda c: 1.0)
    assert monitor.fault == Fault.TRACKING and not monitor.ramping
    assert (cmd.t1, cmd.t2, cmd.enable) == (0.0, 0.0, False)


# -- injected losses of control: the simulated rig and the emulated rig alike ----------------

def _step(amplitude: float) -> dict:
    return {"driver.profile": "step", "driver.step_amplitude": amplitude}


#: name -> (system, stop time, the injection as the *_rig system's --set, as the emulator's options)
INJECTED = {
    # with the rig systems' reference governor (a 40 N.m road wheel), the 20 N.m drive loses the wheel
    # at 2.22 s, not within the first second as the ungoverned loop did
    "step, drive cut to 20 N.m": ("circle", 2.5, {**_step(1.5), "sbw_bus.drive_limit": 20.0},
                                  _step(1.5), {"drive_limit": 20.0}),
    "drive stops responding": ("circle", 0.65, {"sbw_bus.drive_stop_time": 0.3},
                               {}, {"drive_stop_time": 0.3}),
    # the MRAC's observers (mrac.predictor = "model") hold the untold delay longer: the road wheel passes
    # the bound at 0.391 s (0.281 s with the low-pass predictor), so the run goes on to 0.5 s
    "10 cycles of command delay": ("slalom", 0.5, {"sbw_bus.command_delay": 10},
                                   {}, {"command_delay": 10}),
}
CHECKS_OFF = {"sbw_bus.max_tracking_error": math.inf, "sbw_bus.speed_range_1": math.inf,
              "sbw_bus.speed_range_2": math.inf, "sbw_bus.max_demand_time": math.inf}


@pytest.fixture(scope="module")
def rig_systems():
    systems = {name: open_system(f"sbw_{name}_rig.ssp")[0] for name in ("circle", "slalom")}
    yield systems
    for system in systems.values():
        system.close()


def true_lag(res) -> tuple[np.ndarray, np.ndarray]:
    theta_1, theta_2 = np.asarray(res["sbw_plant.theta_1"]), np.asarray(res["sbw_plant.theta_2"])
    return np.asarray(res.time), np.abs(theta_1 - theta_2)


def first_time(time: np.ndarray, flags: np.ndarray) -> float:
    return float(time[np.argmax(flags)]) if np.any(flags) else math.inf


@pytest.fixture(scope="module")
def simulated(rig_systems):
    """Each injected case on the *_rig system: (bound crossed without the checks, fault, its time)."""
    out = {}
    for name, (system, stop, sets, _, _) in INJECTED.items():
        loose = simulate(rig_systems[system], stop_time=stop, set_values={**sets, **CHECKS_OFF}, quiet=True)
        time, lag = true_lag(loose)
        assert not np.any(loose["sbw_bus.fault"])
        crossed = first_time(time, lag > BOUND)
        res = simulate(rig_systems[system], stop_time=stop, set_values=sets, quiet=True)
        fault = np.asarray(res["sbw_bus.fault"])
        latched = first_time(np.asarray(res.time), fault != 0)
        code = int(fault[np.argmax(fault != 0)]) if np.any(fault) else 0
        out[name] = (crossed, Fault(code), latched, res)
    return out


@pytest.mark.parametrize("name", list(INJECTED))
def test_injected_loss_of_control_latches_within_20_ms_in_the_simulated_rig(name: str, simulated) -> None:
    crossed, fault, latched, res = simulated[name]
    assert crossed < math.inf, "the injection must lose control: the road wheel beyond the bound"
    assert fault in RAMPED_FAULTS
    assert latched <= crossed + LATENCY + 1e-9, (name, fault, latched, crossed)
    # the safe state: from the fault on, torques ramp to zero (at the motors after the command
    # delay) and stay there, motors disabled
    time = np.asarray(res.time)
    safe = np.asarray(res["sbw_bus.safe_state"]) != 0
    assert np.all(safe[time >= latched])
    late = INJECTED[name][2].get("sbw_bus.command_delay", 0) * H
    for motor in ("sbw_bus.T_1", "sbw_bus.T_2"):
        torque = np.abs(np.asarray(res[motor]))
        assert np.all(torque[time >= latched + late + 0.05 + 1e-9] == 0.0)
        assert np.all(np.diff(torque[time >= latched + late]) <= 1e-12)  # ramping down, never up


def rig_run(system_name: str, stop: float, set_values: dict, emulator: dict):
    """The thesis system through the emulated rig (on_fault = stop): (session, raised error)."""
    from test_hil_loop import slack_for_a_shared_machine

    from hil.rig import load_config, units_for

    cfg = slack_for_a_shared_machine(load_config("emulated"))
    cfg.emulator = {**cfg.emulator, **emulator}
    system, _ = open_system(f"sbw_{system_name}.ssp")
    units = units_for(cfg, system, verbose=False)
    error = None
    try:
        simulate(system, stop_time=stop, set_values=set_values, replace_units=units, quiet=True)
    except SimulationError as exc:
        error = exc
    finally:
        for unit in units.values():
            unit.close()
        system.close()
    return units["sbw_plant"].session, error


@pytest.mark.parametrize("name", list(INJECTED))
def test_injected_loss_of_control_latches_the_same_fault_through_the_emulated_rig(name: str,
                                                                                  simulated) -> None:
    system, stop, _, driver, emulator = INJECTED[name]
    crossed, fault, latched, _ = simulated[name]
    session, error = rig_run(system, stop, driver, emulator)
    assert error is not None and fault.name in str(error)
    assert session.fault_times, session.report_lines()
    when, record = session.fault_times[0]
    assert record.fault == fault  # exactly the fault the simulated rig latched ...
    assert when == pytest.approx(latched, abs=1e-9)  # ... in the same cycle
    assert when <= crossed + LATENCY + 1e-9
    # the rig's motors end without torque (the emulator's record of what they applied)
    rec = session.emulator.record
    assert rec.T_1[-1] == 0.0 and rec.T_2[-1] == 0.0
    late = emulator.get("command_delay", 0) * H
    after = np.asarray(rec.time) > when + late + 0.05 + 1e-9
    assert np.all(np.asarray(rec.T_1)[after] == 0.0) and np.all(np.asarray(rec.T_2)[after] == 0.0)


# -- no fault where control is kept --------------------------------------------------------------

NOMINAL = {
    "circle": ("circle", 1.5, {}),
    "slalom": ("slalom", 1.5, {}),
    "step 1.7375 N.m (the largest step today's loop holds)": ("circle", 0.6, _step(1.7375)),
    "step -1.5 N.m": ("circle", 0.6, _step(-1.5)),
    "let go from 1.4 N.m": ("circle", 1.3, {
        "driver.profile": "table", "driver.table_points": 4, "driver.table_time[1]": 0.0,
        "driver.table_torque[1]": 0.0, "driver.table_time[2]": 0.2, "driver.table_torque[2]": 1.4,
        "driver.table_time[3]": 1.0, "driver.table_torque[3]": 1.4, "driver.table_time[4]": 1.001,
        "driver.table_torque[4]": 0.0}),
    "2 cycles of delay, told": ("circle", 1.0, {"sbw_bus.command_delay": 2, "mrac.command_delay": 2}),
}


@pytest.mark.parametrize("name", list(NOMINAL))
def test_no_fault_where_the_loop_keeps_control(name: str, rig_systems) -> None:
    system, stop, sets = NOMINAL[name]
    res = simulate(rig_systems[system], stop_time=stop, set_values=sets, quiet=True)
    assert not np.any(res["sbw_bus.fault"]) and not np.any(res["sbw_bus.safe_state"])
    _, lag = true_lag(res)
    assert np.max(lag) < BOUND  # the bound is not merely out of reach of the check


def test_a_limit_set_with_set_acts_alike_on_the_simulated_and_the_emulated_rig(rig_systems) -> None:
    """``--set sbw_bus.max_tracking_error`` (simulation) and ``--set sbw_plant.max_tracking_error``
    (the rig's unit, over the configuration's [limits]): a bound of half a count latches TRACKING
    in the nominal circle, in the same cycle on both."""
    tight = 0.5 * Q
    res = simulate(rig_systems["circle"], stop_time=0.4, set_values={"sbw_bus.max_tracking_error": tight},
                   quiet=True)
    fault = np.asarray(res["sbw_bus.fault"])
    assert np.any(fault) and Fault(int(fault[np.argmax(fault != 0)])) == Fault.TRACKING
    latched = first_time(np.asarray(res.time), fault != 0)
    session, error = rig_run("circle", 0.4, {"sbw_plant.max_tracking_error": tight}, {})
    assert error is not None and "TRACKING" in str(error)
    assert session.monitor.limits.max_tracking_error == tight
    when, record = session.fault_times[0]
    assert record.fault == Fault.TRACKING and when == pytest.approx(latched, abs=1e-9)


class _Results:
    """Columns by name, as the metrics read them."""

    def __init__(self, **columns) -> None:
        self.columns = {name.replace("__", "."): np.asarray(v, dtype=float) for name, v in columns.items()}
        self.time = np.arange(len(next(iter(self.columns.values())))) * H

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: str) -> bool:
        return name in self.columns


def test_the_claim_lines_name_the_latched_faults() -> None:
    from cosim.metrics import sbw

    none = sbw.compute(_Results(sbw_bus__fault=[0, 0, 0], sbw_bus__faults=[0, 0, 0]))
    assert "  [PASS] rig safety (sbw_bus.fault): no fault" in none.lines and not none.violations
    mask = fault_bit(Fault.TRACKING) | fault_bit(Fault.BUS_OFF)
    hit = sbw.compute(_Results(sbw_bus__fault=[0, 14, 14, 14], sbw_bus__faults=[0, 16384, mask, mask]))
    line = next(x for x in hit.lines if "rig safety" in x)
    assert "TRACKING latched at t = 0.001 s" in line and "BUS_OFF" in line and line.startswith("  [FAIL]")
    assert hit.values["safety_fault"] == 14.0 and hit.violations
    # a rig run's end (SHUTDOWN) is no fault
    end = sbw.compute(_Results(sbw_plant__safety_fault=[0, 0, 11],
                               sbw_plant__safety_faults=[0, 0, fault_bit(Fault.SHUTDOWN)]))
    assert "  [PASS] rig safety (sbw_plant.safety_fault): no fault" in end.lines
