"""The closed loop through the rig emulator tracks like the pure co-simulation.

MRAC and reference run in the master, the plant (and the person at the wheel)
in the emulator, over CAN: in-process on python-can's virtual bus (unpaced:
:class:`UnpacedClock`, the paced run bit for bit) and across processes over
the loopback socketcand hub, in real time.  2 s of simulated
time per run (the errors are judged after 1 s, when the thesis says they have
settled).

Bounds, from the hardware table's quantisation (q = 2*pi/72000 rad, one
encoder count):

* the master measures each angle to +-q/2, so e_1 and e_2 as the controller
  sees them carry up to one count of measurement error;
* velocity from counts: one count per 1 ms cycle is 0.087 rad/s, filtered
  (hil.velocity), which the loop gains turn into torque noise of a few counts
  of tracking error;
* the torque sensor's 0.1 N.m steps (tau_sw, through a 20 Hz low-pass into the
  reference) each kick the reference's stiff steering column: in the slalom
  case, where the torque sweeps through many steps, a few counts more.

Together: |e_i| on the rig <= max |e_i| of the pure co-simulation + 8 counts
(7.0e-4 rad) after 1 s.  Measured on this machine (rig with its controller
settings vs the pure default loop, the same in-process and across processes):
over these 2 s circle +0.7 / -0.7 counts, slalom +3.6 / +5.3 counts; over the
systems' full 10 s circle +0.7 / -0.7, slalom +5.0 / +6.3 counts (e_1 / e_2;
the rig's e_2 is a whole number of counts, both angles come from encoders).
That the excess is quantisation and nothing else (timing, CAN, the safety
layer, the sampled sensor path, the rig's controller settings) is shown by the
ablation test: with a 1000x finer encoder and torque sensors (a DBC with finer
TAU_SW / TAU_ROAD scaling, the emulator quantising to match) the rig run with
the MRAC's default gains tracks like the pure co-simulation to within 15 % of
its errors.

Gains: both use the MRAC's defaults (the bundled rig configurations carry no
``[controller.set]`` any more).  The thesis's measured regressors
(``mrac.regressor = "measured"``) diverge on this rig: the velocity quantisation
noise enters r_2 and four phi2_hat regressors (B1: -dtheta_1, the T_1 entry,
B2: dtheta_2, I2: mu_2*de_2), so Y*r_2 has a sign-definite noise part and those
estimates ratchet until the sampled drive loop goes unstable, which the dead
zone on |r_2| does not stop (test below).  The default regressor of the drive
loop is built on the reference's noise-free trajectory (docs/design/rig_mrac.md).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.simulation import open_system, simulate
from hil.matrix import RAD_PER_COUNT
from hil.realtime import RealTimeClock
from hil.rig import load_config, units_for

# The rig loops across processes (1 kHz over TCP, in real time) cannot share the machine's cores:
# marked serial one by one.  The in-process emulated rig runs judge tracking, not timing, and run
# unpaced (UnpacedClock: the paced run cycle for cycle, shown by the serial identity test), so they
# share the machine in the parallel part.
SERIAL = pytest.mark.serial

STOP = 2.0
BOUND = 8 * RAD_PER_COUNT


def pure_run(system_name: str):
    return simulate(f"{system_name}.ssp", stop_time=STOP)


def rig_run(system_name: str, config: str, tmp_path):
    system, owned = open_system(f"{system_name}.ssp")
    csv = tmp_path / f"{system_name}_{config}.csv"
    cfg = load_config(config)
    # This test judges tracking, not timing: a 2-core CI machine can stall a process for
    # longer than the bundled 50 ms answer wait or the emulator's 0.2 s watchdog (both are
    # tested on their own in test_hil_faults.py), so give the lock-step generous slack here.
    slack_for_a_shared_machine(cfg)
    units = units_for(cfg, system, results_path=csv, verbose=False)
    if config == "emulated":
        unpaced(units)
    try:
        res = simulate(system, stop_time=STOP, replace_units=units, output=csv)
    finally:
        for unit in units.values():
            unit.close()
        if owned:
            system.close()
    return res, units["sbw_plant"].session


def after_settling(res, name: str) -> float:
    return float(np.max(np.abs(res[name][res.time > 1.0])))


@pytest.fixture(scope="module")
def pure():
    return {name: pure_run(name) for name in ("sbw_circle", "sbw_slalom")}


@pytest.mark.parametrize("config", ["emulated", pytest.param("crossprocess", marks=SERIAL)])
@pytest.mark.parametrize("system_name", ["sbw_circle", "sbw_slalom"])
def test_rig_tracks_like_pure_cosimulation(system_name: str, config: str, pure, tmp_path) -> None:
    res, session = rig_run(system_name, config, tmp_path)
    ref = pure[system_name]
    assert res.stats.steps == round(STOP / 1e-3)
    assert np.max(res["sbw_plant.safety_fault"]) == 0.0, session.report_lines()
    for error in ("mrac.e_1", "mrac.e_2"):
        rig_err, pure_err = after_settling(res, error), after_settling(ref, error)
        assert rig_err <= pure_err + BOUND, (
            f"{error}: rig {rig_err:.3g} rad vs pure {pure_err:.3g} + {BOUND:.3g} (8 counts)")
    # the default (noise-free) drive regressor leaves the thesis's velocity entries at 0
    for entry in (1, 2, 3, 10):
        assert np.all(res[f"mrac.phi2_hat[{entry}]"] == 0.0)
    # the plant follows the reference it is given: theta_1 within a few counts of theta_sw
    assert after_settling(res, "mrac.e_1") < 10 * RAD_PER_COUNT
    # what went on the bus stayed within the motor limits; after settling the controller's own
    # requests need no clamping (quantisation noise makes T_2 busier than in the pure loop:
    # k_2*mu_2*q = 0.8 N.m per count, k_2 * 0.087 rad/s = 5.3 N.m per count of velocity step)
    assert np.max(np.abs(res["sbw_plant.T_1_bus"])) <= 5.0
    assert np.max(np.abs(res["sbw_plant.T_2_bus"])) <= 70.0
    assert after_settling(res, "mrac.T_1") < 5.0 and after_settling(res, "mrac.T_2") < 70.0
    # the emulator's person and the pure driver agree on the torque (sensor: 0.1 N.m steps)
    assert np.max(np.abs(res["sbw_plant.tau_sw_meas"] - ref["driver.tau_sw"])) < 0.05 + 0.03
    # the CAN log beside the results file, same stem
    log = res.csv_path.with_suffix(".blf")
    assert log.is_file() and log.stat().st_size > 1000
    assert session.frames_received >= 2 * res.stats.steps


@SERIAL
def test_an_unpaced_emulated_run_is_the_paced_run(tmp_path) -> None:
    """What lets the emulated-rig tests run unpaced: the same results bit for bit (0.3 s of the
    slalom, whose person and encoders move from the first cycles)."""
    csv = {}
    for how in ("paced", "unpaced"):
        system, owned = open_system("sbw_slalom.ssp")
        csv[how] = tmp_path / f"{how}.csv"
        units = units_for(slack_for_a_shared_machine(load_config("emulated")), system, verbose=False)
        if how == "unpaced":
            unpaced(units)
        try:
            simulate(system, stop_time=0.3, replace_units=units, output=csv[how])
        finally:
            for unit in units.values():
                unit.close()
            if owned:
                system.close()
    paced = csv["paced"].read_bytes()
    assert paced == csv["unpaced"].read_bytes()
    assert paced.count(b"\n") == 1 + 301
    theta = np.loadtxt(csv["paced"], delimiter=",", skiprows=1,
                       usecols=csv["paced"].read_text().splitlines()[0].split(",").index("sbw_plant.theta_1"))
    assert np.ptp(theta) > 10 * RAD_PER_COUNT  # the run moves: the equality is not of two rests


def test_the_bring_up_takes_one_sync_however_late_its_wait() -> None:
    """A wait that finds its deadline passed returns without receiving (RealTimeClock's overrun);
    the bring-up then still takes the answer in, so the in-process emulator is up after one sync.
    (Before, a late first wait cost a second sync, which shifted the driver torque's time base:
    two paced runs of the slalom differed by 1e-16 from t = 0.25 s, the unpaced identity flaked.)"""
    class LateClock(RealTimeClock):  # every deadline already passed: a stalled process
        def wait(self, idle=None) -> int:
            self.overruns += 1
            self.index += 1
            return 0

    units = units_for(load_config("emulated"), None, verbose=False)
    plant = units["sbw_plant"]
    plant.session.clock = LateClock(1e-3)
    try:
        for unit in units.values():
            unit.setup(0.0, None)
        plant.enter_initialization()
        assert plant.session.cycle == 1 and plant.session.clock.overruns == 1
    finally:
        plant.close()


@SERIAL
def test_can_log_holds_both_directions(tmp_path) -> None:
    import can

    system, owned = open_system("sbw_circle.ssp")
    csv = tmp_path / "short.csv"
    units = units_for("emulated", system, results_path=csv, verbose=False)
    try:
        simulate(system, stop_time=0.05, replace_units=units, output=csv)
    finally:
        for unit in units.values():
            unit.close()
        system.close()
    frames = list(can.BLFReader(tmp_path / "short.blf"))
    ids_tx = {m.arbitration_id for m in frames if not m.is_rx}
    ids_rx = {m.arbitration_id for m in frames if m.is_rx}
    assert ids_tx == {0x100, 0x101, 0x102}
    assert {0x201, 0x202, 0x080} <= ids_rx
    assert math.isclose(sum(1 for m in frames if m.arbitration_id == 0x100) / 50, 1.0, abs_tol=0.2)


class UnpacedClock(RealTimeClock):
    """The rig loop's clock for runs that judge tracking, not timing: each cycle takes in what is on the
    bus and goes on at once.  The in-process emulator answers every sync inside the send (one thread,
    ``hil.emulator``) and advances its plant one cycle per sync, so such a run is the paced run cycle
    for cycle (its CSV bit for bit: :func:`test_an_unpaced_emulated_run_is_the_paced_run`) in a
    fraction of the wall time, and it can share the machine (no watchdog, no deadline)."""

    def wait(self, idle=None) -> int:
        if self.origin is None:
            self.start()
        if idle is not None:
            idle(0.0)
        self._record(self.clock(), 0.0)
        self.index += 1
        return 0


def unpaced(units: dict) -> dict:
    """The rig units of an in-process emulated rig (``mode = "in-process"``, not threaded), unpaced:
    neither the master (``real_time``) nor the rig loop waits for the wall clock."""
    session = units["sbw_plant"].session
    emulator = session.config.emulator or {}
    assert emulator.get("mode", "in-process") == "in-process" and not emulator.get("threaded"), emulator
    session.clock = UnpacedClock(session.config.cycle_time, session.config.spin_margin)
    for unit in units.values():
        unit.real_time = False
    return units


def slack_for_a_shared_machine(cfg):
    """Lock-step slack as in :func:`rig_run` (tracking tests, not timing tests)."""
    cfg.answer_timeout = max(cfg.answer_timeout, 1.0)
    cfg.emulator = dict(cfg.emulator or {})
    cfg.emulator["watchdog_timeout"] = max(float(cfg.emulator.get("watchdog_timeout", 0.05)), 2.0)
    return cfg


@pytest.mark.parametrize(("case", "dead_zone_2"), [("slalom", None), ("circle", 0.145)])
def test_thesis_regressors_on_quantised_encoders_diverge_and_the_safety_layer_stops_it(case: str,
                                                                                      dead_zone_2) -> None:
    """Why the default drive regressor is not the thesis's: with it the drive loop diverges on the rig.

    None: the MRAC's default dead zone (dead_zone_2 = 0.035 rad/s).  0.145 rad/s: a dead
    zone above the unquantised floor (0.035) plus the worst-case quantisation
    error of r_2 (hil.velocity: (alpha/h + mu_2/2) * q per encoder = 0.110
    rad/s): it only delays the ratchet.  Measured: the safety layer's demand check (the MRAC's
    T_2_demand beyond the drive's 70 N.m for 15 ms) latches DEMAND_SATURATED at 0.26 s (slalom) and
    0.96 s (circle); before the demand check it was COMMAND_SATURATED within 2 s in both cases (in
    the slalom with the 0.145 zone the rig's level-crossing torque estimate keeps r_2 inside the
    zone: no divergence within 6 s, so the circle shows it).  The pure loop with the same gains runs
    (the ``pure`` fixture).
    """
    from cosim.errors import SimulationError

    cfg = slack_for_a_shared_machine(load_config("emulated"))
    cfg.controller_set = {}
    system, owned = open_system(f"sbw_{case}.ssp")
    units = unpaced(units_for(cfg, system, verbose=False))
    # the thesis law: measured regressors, no clamp in the controller (the safety layer clamps)
    sets = {"mrac.regressor": "measured", "mrac.anti_windup": "none", "mrac.noise_factor": 0.0,
            "mrac.zone_filter_hz": 0.0, "mrac.T_1_limit": 1e12,
            "mrac.T_2_limit": 1e12, "mrac.T_1_rate": 1e12, "mrac.T_2_rate": 1e12}
    if dead_zone_2 is not None:
        sets["mrac.dead_zone_2"] = dead_zone_2
    try:
        with pytest.raises(SimulationError, match="DEMAND_SATURATED"):
            simulate(system, stop_time=2.5, set_values=sets, replace_units=units)
    finally:
        for unit in units.values():
            unit.close()
        system.close()
    session = units["sbw_plant"].session
    assert session.monitor.fault.name == "DEMAND_SATURATED"


def fine_sensor_config(tmp_path):
    """The emulated rig with 1000x finer sensors (encoder, both torque sensors), no torque filter.

    And the MRAC's default gains (no [controller.set]): the velocity-regressor
    entries need switching off only because of the quantisation noise.
    """
    from dataclasses import replace
    from pathlib import Path

    import hil

    dbc = (Path(hil.__file__).parent / "sbw_rig.dbc").read_text()
    for old, new in (("TAU_SW : 48|16@1- (0.1,0)", "TAU_SW : 48|16@1- (0.0001,0)"),
                     ("TAU_ROAD : 48|16@1- (1,0)", "TAU_ROAD : 48|16@1- (0.01,0)")):
        assert old in dbc
        dbc = dbc.replace(old, new)
    (tmp_path / "fine.dbc").write_text(dbc)
    cfg = load_config("emulated")
    cfg.dbc = tmp_path / "fine.dbc"
    cfg.limits = replace(cfg.limits, counts_per_turn=72_000_000)
    cfg.emulator = dict(cfg.emulator or {}, tau_sw_resolution=1e-4, tau_road_resolution=1e-2)
    cfg.torque_filter_hz = 0.0
    cfg.controller_set = {}
    return slack_for_a_shared_machine(cfg)


@pytest.mark.parametrize("system_name", ["sbw_circle", "sbw_slalom"])
def test_without_quantisation_the_rig_tracks_as_the_pure_loop(system_name: str, pure, tmp_path) -> None:
    system, owned = open_system(f"{system_name}.ssp")
    units = unpaced(units_for(fine_sensor_config(tmp_path), system, verbose=False))
    try:
        res = simulate(system, stop_time=STOP, replace_units=units)
    finally:
        for unit in units.values():
            unit.close()
        system.close()
    ref = pure[system_name]
    assert np.max(res["sbw_plant.safety_fault"]) == 0.0
    for error in ("mrac.e_1", "mrac.e_2"):
        rig_err, pure_err = after_settling(res, error), after_settling(ref, error)
        assert abs(rig_err - pure_err) <= 0.15 * pure_err + 1e-6, (error, rig_err, pure_err)


@SERIAL
@pytest.mark.parametrize(("kind", "fault_name"), [("bus_off", "BUS_OFF"), ("bad_crc", "BAD_CRC")])
def test_faults_across_processes_stop_the_run(kind: str, fault_name: str, tmp_path) -> None:
    """The hub carries error frames too (socketcand '< error ... >'): bus-off reaches the master."""
    from cosim.errors import SimulationError

    cfg = load_config("crossprocess")
    cfg.emulator = dict(cfg.emulator or {}, faults=[{"kind": kind, "start": 150}])
    system, owned = open_system("sbw_circle.ssp")
    units = units_for(cfg, system, results_path=tmp_path / "x.csv", verbose=False)
    try:
        with pytest.raises(SimulationError, match=fault_name):
            simulate(system, stop_time=1.0, replace_units=units)
    finally:
        for unit in units.values():
            unit.close()
        system.close()
    session = units["sbw_plant"].session
    assert session.monitor.fault.name == fault_name
    # the run stopped right there: within a few cycles of the injection (150 syncs incl. bring-up)
    assert session.monitor.history[0].cycle < 160
