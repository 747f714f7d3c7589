"""``cosim run SYSTEM --rig CONFIG``: configuration handling, logs, exit codes, socketcan."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import can
import pytest
from test_doc_examples import _real_time_priority

from cosim.errors import InputError
from hil.bus import open_bus, socketcan_available
from hil.matrix import CanMatrix
from hil.rig import bundled_configs, load_config


def cosim(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    # a rig run asks for SCHED_FIFO where permitted, as a rig PC runs its loop (and the doc examples'
    # rig runs do): on a machine that other jobs load, a normal-priority 1 kHz loop can stall past the
    # emulated rig's 50 ms watchdog (RIG_FAULT), the rig's right answer but not this test's subject
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd, preexec_fn=_real_time_priority if "--rig" in args else None)


def test_bundled_configurations_load() -> None:
    assert {"emulated", "crossprocess", "socketcan"} <= set(bundled_configs())
    for name in bundled_configs():
        cfg = load_config(name)
        assert cfg.cycle_time == 1e-3 and cfg.limits.t1_limit == 5.0 and cfg.limits.t2_limit == 70.0
    assert load_config("socketcan").emulator is None
    assert load_config("socketcan").bus["interface"] == "socketcan"


@pytest.mark.parametrize(("text", "message"), [
    ("replaces = ['mrac']\n[bus]\ninterface = 'virtual'\n", "replaces"),
    ("[bus]\nchannel = 'x'\n", "interface"),
    ("cycle_time = 5.0\n[bus]\ninterface = 'virtual'\n", "cycle_time"),
    ("[bus]\ninterface = 'virtual'\n[limits]\nt1_limit = -5.0\n", "t1_limit"),
    ("[bus]\ninterface = 'virtual'\n[limits]\ntorque = 1\n", r"unknown \[limits\]"),
    ("speed = 3\n[bus]\ninterface = 'virtual'\n", "unknown keys"),
    ("on_fault = 'ignore'\n[bus]\ninterface = 'virtual'\n", "on_fault"),
    ("[bus]\ninterface = 'socketcan'\n[emulator]\nmode = 'in-process'\n", "virtual"),
    ("[bus\n", "not valid TOML"),
    ("[bus]\ninterface = 'virtual'\n[controller]\ngains = 1\n", r"unknown \[controller\]"),
    ("[bus]\ninterface = 'virtual'\n[controller.set]\nk_1 = 1.0\n", "instance.variable"),
    ("[bus]\ninterface = 'virtual'\n[controller.set]\n'driver.gain' = 1.0\n", "replaced by the rig"),
    ("[bus]\ninterface = 'virtual'\n[controller.set]\n'mrac.k_1' = nan\n", "finite"),
])
def test_bad_configurations_are_named_errors(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "rig.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_config(path)


def test_controller_settings_go_below_the_command_line(tmp_path: Path) -> None:
    """[controller.set] lands in every parameter set of the system; set_values (--set) still win."""
    from cosim.simulation import open_system
    from hil.rig import apply_controller_settings

    cfg = load_config("emulated")
    # the bundled rigs run the MRAC's default gains (issue 10) with what the *_rig systems carry (issue 22)
    assert {k: cfg.controller_set[k] for k in ("mrac.phi2_hat_0[9]", "sbw_reference.wheel_torque_limit")} == \
        {"mrac.phi2_hat_0[9]": 1.0, "sbw_reference.wheel_torque_limit": 40.0}
    # ... and the projection box, element by element as sbw_circle_rig.toml binds it
    import tomllib

    rig = tomllib.loads((Path(__file__).resolve().parents[1] / "systems" / "sbw_circle_rig.toml").read_text())
    box = {f"mrac.{name}[{i}]": float(x) for name, values in rig["components"]["mrac"]["parameters"].items()
           if name.endswith(("_min", "_max")) for i, x in enumerate(values, 1)}
    # the authority-aware trajectory and the adaptation's zones too (issue 22 section 3), scalar by scalar
    scalars = {f"{unit}.{name}": float(value) for unit in ("mrac", "sbw_reference")
               for name, value in rig["components"][unit]["parameters"].items()
               if name in ("zone_filter_hz", "dead_zone_2", "max_zone_2", "speed_zone_2",
                           "acceleration_zone_1", "acceleration_zone_2", "max_acceleration", "max_jerk",
                           "max_speed", "inertia_gate_2")}
    assert len(box) == 30 and len(scalars) == 10 and len(cfg.controller_set) == 43
    assert {k: cfg.controller_set[k] for k in box} == box
    assert {k: cfg.controller_set[k] for k in scalars} == scalars
    # and the delay-aware state predictor (issue 22 section 2), as the rig system names it
    mrac = rig["components"]["mrac"]["parameters"]
    assert cfg.controller_set["mrac.predictor"] == mrac["predictor"] == "model"
    cfg.controller_set = {f"mrac.Gamma_2[{i}]": 0.0 for i in (1, 5, 6, 10)}  # a user's own rig settings
    system, owned = open_system("sbw_circle.ssp")
    try:
        before = {name: system.parameter_values(name or None) for name in system.parameter_sets}
        assert ("mrac", "Gamma_2[10]") not in before[""]  # the FMU's own default applies
        lines = apply_controller_settings(cfg, system)
        assert lines and "mrac.Gamma_2[10]=0.0" in lines[0]
        assert len(before) > 1  # the default set and named ones
        for set_name, old in before.items():
            values = system.parameter_values(set_name or None)
            added = {key: values[key] for key in set(values) - set(old)}
            assert added == {("mrac", f"Gamma_2[{i}]"): 0.0 for i in (1, 5, 6, 10)}
            assert all(values[key] == old[key] for key in old)
        cfg.controller_set = {"nosuch.k_1": 1.0}
        with pytest.raises(InputError, match="nosuch"):
            apply_controller_settings(cfg, system)
    finally:
        system.close()


def test_unknown_configuration_name() -> None:
    with pytest.raises(InputError, match="bundled"):
        load_config("no_such_rig")


def test_socketcan_path_runs_or_skips_with_the_reason() -> None:
    ok, why = socketcan_available()
    if not ok:
        with pytest.raises(InputError, match="SocketCAN|AF_CAN"):
            open_bus(load_config("socketcan").bus)
        pytest.skip(f"no SocketCAN here: {why}")
    # a kernel with SocketCAN: the same code on a virtual CAN device, if one is up
    try:
        bus = open_bus({"interface": "socketcan", "channel": "vcan0"})
    except InputError as exc:
        pytest.skip(f"SocketCAN present but no vcan0: {exc}")
    other = can.Bus(interface="socketcan", channel="vcan0")
    try:
        matrix = CanMatrix()
        bus.send(matrix.encode("FB_MOTOR_CMD", {"T_1": 1.5, "ENABLE": 1}, 3))
        msg = other.recv(timeout=1.0)
        assert msg is not None
        frame = matrix.decode(msg)
        assert frame is not None and frame.crc_ok and frame.signals["T_1"] == pytest.approx(1.5)
    finally:
        bus.shutdown()
        other.shutdown()


@pytest.mark.serial  # a real-time rig run
def test_cli_rig_run_writes_results_and_can_log(tmp_path: Path) -> None:
    out = tmp_path / "slalom.csv"
    proc = cosim("run", "sbw_slalom.ssp", "--rig", "emulated", "-o", str(out), "--stop-time", "0.3")
    assert proc.returncode == 0, proc.stderr
    assert "bit stuffing" in proc.stdout and "period median" in proc.stdout and "p99" in proc.stdout
    assert "rig safety: no fault" in proc.stdout
    # the bundled rigs' [controller.set]: the road-load estimate's start and the governor (issue 22)
    assert "rig controller settings" in proc.stdout and "wheel_torque_limit=40.0" in proc.stdout
    log = out.with_suffix(".blf")
    assert out.is_file() and log.is_file()
    frames = list(can.BLFReader(log))
    assert sum(1 for m in frames if m.arbitration_id == 0x101 and not m.is_rx) >= 300


@pytest.mark.serial  # a real-time rig run
def test_cli_rig_run_with_an_injected_fault_stops_with_exit_1(tmp_path: Path) -> None:
    config = tmp_path / "faulty.toml"
    text = (Path(__file__).parent.parent / "hil" / "configs" / "emulated.toml").read_text()
    text = text.replace('dbc = "sbw_rig.dbc"', "")
    text = text.replace('log_format = "blf"', 'log_format = "asc"')
    assert text.count("[emulator]\n") == 1
    text = text.replace("[emulator]\n", '[emulator]\nfaults = [{kind = "bad_crc", start = 120}]\n')
    config.write_text(text)
    out = tmp_path / "circle.csv"
    proc = cosim("run", "sbw_circle.ssp", "--rig", str(config), "-o", str(out), "--stop-time", "0.5")
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "BAD_CRC" in proc.stderr
    log = out.with_suffix(".asc")
    assert log.is_file()
    matrix = CanMatrix()
    tx = [matrix.decode(m) for m in can.ASCReader(log) if not m.is_rx and m.arbitration_id == 0x101]
    assert tx and all(f is not None for f in tx)
    # the run ended in the safe state: the last command frames are zero torque, disabled
    assert all(f.signals["T_1"] == 0.0 and f.signals["ENABLE"] == 0 for f in tx[-4:])
    assert any(f.signals["ENABLE"] == 1 for f in tx)


@pytest.mark.serial  # a real-time rig run
def test_ctrl_c_leaves_zero_torque_and_disarmed_rig_on_the_bus(tmp_path: Path) -> None:
    import signal
    import time

    out = tmp_path / "circle.csv"
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", "sbw_circle.ssp", "--rig", "emulated",
                             "-o", str(out), "--stop-time", "20", "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_real_time_priority)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:  # wait until the loop is running (rows in the CSV)
            if out.is_file() and out.stat().st_size > 20_000:
                break
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr
    matrix = CanMatrix()
    frames = [matrix.decode(m) for m in can.BLFReader(out.with_suffix(".blf")) if not m.is_rx]
    fb = [f for f in frames if f is not None and f.name == "FB_MOTOR_CMD"]
    control = [f for f in frames if f is not None and f.name == "RIG_CONTROL"]
    assert any(f.signals["ENABLE"] == 1 and f.signals["T_1"] != 0.0 for f in fb)  # it was running
    assert all(f.signals["T_1"] == 0.0 and f.signals["ENABLE"] == 0 for f in fb[-3:])
    assert all(f.signals["ARMED"] == 0 for f in control[-3:])
