"""``cosim run`` / ``inspect`` / ``plot`` end to end, as a user calls them (separate processes)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from growing_files import wait_for_rows, wait_until_stable
from ssp_factory import ROOT, component, connector, msd_ssp, ssd, write_ssp

from cosim.cli import main


def cosim(*argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim", *argv], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def slow_ssp(tmp: Path, stop: float = 200.0) -> Path:
    """A long run of tiny steps: a few seconds of wall time, for interruption tests."""
    return msd_ssp(tmp / "long.ssp", stop=stop, step=0.001)


def test_run_writes_csv_units_and_summary(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=1.0, step=0.01)
    out = tmp_path / "res" / "msd.csv"
    proc = cosim("run", str(ssp), "-o", str(out), "--set", "spring.k=9", "--algorithm", "jacobi")
    assert proc.returncode == 0, proc.stderr
    for label in ("steps: 100", "simulated time: 1 s", "wall time:", "real-time factor:", f"results: {out}"):
        assert label in proc.stdout
    assert proc.stderr == ""  # no progress bar when stderr is not a terminal
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert data.dtype.names == ("time", "massx", "massv", "springF") or len(data.dtype.names) == 4
    header = out.read_text().splitlines()[0]
    assert header == "time,mass.x,mass.v,spring.F"
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (101, 4)
    assert table[0, 3] == pytest.approx(-9.0)  # --set reached the spring before initialization
    units = json.loads((out.parent / "msd.units.json").read_text())
    assert units == {"time": "s", "mass.x": "m", "mass.v": "m/s", "spring.F": "N"}


def test_run_quiet_record_and_output_interval(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=1.0, step=0.01)
    out = tmp_path / "o.csv"
    proc = cosim("run", str(ssp), "-o", str(out), "--record", "mass.x", "--output-interval", "0.25",
                 "--stop-time", "2", "--quiet")
    assert proc.returncode == 0 and proc.stdout == "" and proc.stderr == ""
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 0], [0, 0.25, 0.5, 0.75, 1, 1.25, 1.5, 1.75, 2.0])


def test_system_and_results_may_follow_the_multi_value_options(tmp_path: Path, capsys) -> None:
    # 'cosim run --set k=1 sys.ssp' failed with "the following arguments are required: system":
    # --set/--record/-y take several values, so argparse gave the file to the option
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.1, step=0.01)
    out = tmp_path / "o.csv"
    assert main(["run", "--set", "spring.k=9", str(ssp), "-o", str(out), "-q", "--no-metrics"]) == 0
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table[0, 3] == pytest.approx(-9.0)  # the --set value still arrived
    assert main(["run", "--record", "mass.x", str(ssp), "-o", str(out), "-q", "--no-metrics"]) == 0
    assert out.read_text().splitlines()[0] == "time,mass.x"
    png = tmp_path / "o.png"
    assert main(["plot", "-y", "mass.x", str(out), "-o", str(png)]) == 0 and png.is_file()
    capsys.readouterr()
    assert main(["run", "--set", "spring.k=9", "-q"]) == 2
    assert capsys.readouterr().err.strip() == "cosim run: error: the following arguments are required: system"


def test_output_interval_that_is_not_a_multiple_of_the_step_is_an_input_error(tmp_path: Path, capsys) -> None:
    # it used to be rounded silently (0.015 s recorded every 0.02 s)
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.1, step=0.01)
    out = tmp_path / "o.csv"
    for interval in ("0.015", "0.005"):
        assert main(["run", str(ssp), "-o", str(out), "--output-interval", interval, "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert err == (f"cosim run: error: --output-interval {interval} s is not a whole multiple of the "
                       "step size 0.01 s (e.g. 0.01 or 0.02)")
    assert main(["run", str(ssp), "-o", str(out), "--output-interval", "0.03", "--quiet"]) == 0
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    np.testing.assert_allclose(table[:, 0], [0, 0.03, 0.06, 0.09, 0.1])  # and the stop time


def test_simulation_failure_exit_1_keeps_completed_rows(tmp_path: Path) -> None:
    ramp = component("ramp", "engine_ramp", [connector("y", "output", unit="deg")])
    text = ssd("nan", [ramp], [], stop=1.0)
    ssp = write_ssp(tmp_path / "nan.ssp", text, ["engine_ramp"])
    out = tmp_path / "nan.csv"
    proc = cosim("run", str(ssp), "-o", str(out), "--set", "ramp.blow_up_at=0.5")
    assert proc.returncode == 1
    assert proc.stderr.strip() == "cosim run: error: unit 'ramp': output 'y' = nan at t=0.5"
    table = np.loadtxt(out, delimiter=",", skiprows=1)
    assert table.shape == (50, 2) and table[-1, 0] == pytest.approx(0.49)


def test_a_failed_fmu_call_names_a_few_variables_not_all_of_them() -> None:
    from cosim.units.fmu_unit import FmuUnit

    # a rehab_controller getReal failure listed all 44 outputs before the FMU's own message
    names = [f"u[{i}]" for i in range(1, 45)]
    label = FmuUnit.call_label("fmi2GetReal", names)
    assert label == "fmi2GetReal(['u[1]', 'u[2]', 'u[3]', ... 44 variables])"
    assert FmuUnit.call_label("fmi2SetReal", ["a", "b"]) == "fmi2SetReal(['a', 'b'])"


def assert_valid_csv(path: Path) -> np.ndarray:
    text = path.read_text()
    assert text.endswith("\n")  # complete rows only
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    assert table.shape[1] == 4 and not np.isnan(table).any()
    np.testing.assert_allclose(np.diff(table[:, 0]), 0.001, rtol=1e-6)  # no row missing in between
    return table


@pytest.mark.parametrize("writer", ["inline", "process"])
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT, signal.SIGHUP,
                                 signal.SIGQUIT], ids=["kill", "term", "int", "hup", "quit"])
def test_interrupted_run_leaves_a_valid_csv(tmp_path: Path, sig: signal.Signals, writer: str) -> None:
    ssp = slow_ssp(tmp_path)
    out = tmp_path / "long.csv"
    env = dict(os.environ, COSIM_CSV_WRITER=writer)
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(ssp), "-o", str(out), "-q"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        wait_for_rows(out, 500)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    wait_until_stable(out)
    table = assert_valid_csv(out)
    assert 500 <= len(table) < 200_001
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
    else:
        # Ctrl-C: 130 (128 + SIGINT); the signals a process manager or a closed terminal sends end the
        # run as SIGTERM does: 143 (128 + SIGTERM)
        assert proc.returncode == (130 if sig == signal.SIGINT else 143), err
        assert "interrupted" in err and "Traceback" not in err


def test_writer_process_writes_the_same_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from cosim.simulation import simulate

    ssp = msd_ssp(tmp_path / "msd.ssp", stop=1.0, step=0.01)
    simulate(ssp, output=tmp_path / "inline.csv", record=["*.x", "*.F", "mass.v"])
    monkeypatch.setenv("COSIM_CSV_WRITER", "process")
    simulate(ssp, output=tmp_path / "process.csv", record=["*.x", "*.F", "mass.v"])
    assert (tmp_path / "inline.csv").read_text() == (tmp_path / "process.csv").read_text()


def test_inspect_system_and_fmu(tmp_path: Path) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp")
    proc = cosim("inspect", str(ssp))
    assert proc.returncode == 0
    for text in ("system msd", "mass: engine_mass.fmu", "spring.F -> mass.F", "stiffness", "N.s/m",
                 "gauss-seidel step order: mass -> spring"):
        assert text in proc.stdout
    from ssp_factory import fmu

    proc = cosim("inspect", str(fmu("engine_gain")))
    assert proc.returncode == 0
    assert "y <- u" in proc.stdout and "steps <- (states only)" in proc.stdout
    assert cosim("inspect", str(tmp_path / "none.fmu")).returncode == 2


def test_inspect_gives_the_unit_of_every_parameter_value(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    from ssp_factory import inline_binding, parameter_set

    # the values of the parameter sets were printed as bare numbers
    bindings = inline_binding(parameter_set("soft", {"k": 1.5, "c": 0.25}))
    ssp = msd_ssp(tmp_path / "msd.ssp", spring_bindings=bindings)
    assert main(["inspect", str(ssp)]) == 0
    out = capsys.readouterr().out
    assert "    spring.k = 1.5 [N/m]\n" in out and "    spring.c = 0.25 [N.s/m]\n" in out


def test_plot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.5)
    out = tmp_path / "r.csv"
    assert main(["run", str(ssp), "-o", str(out), "-q"]) == 0
    png = tmp_path / "r.png"
    assert main(["plot", str(out), "-y", "mass.*", "-y", "spring.F", "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from cosim.commands.plot import panels
    from cosim.simulation import Results

    groups = panels(Results.from_csv(out), ["mass.*", "spring.F"])
    assert groups == [("m", ["mass.x"]), ("m/s", ["mass.v"]), ("N", ["spring.F"])]
    capsys.readouterr()
    assert main(["plot", str(out), "-y", "nothing*"]) == 2
    assert "matches no column" in capsys.readouterr().err


def test_plot_without_units_file_does_not_claim_dimensionless(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    from cosim.commands.plot import panels
    from cosim.simulation import Results

    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.1)
    out = tmp_path / "r.csv"
    assert main(["run", str(ssp), "-o", str(out), "-q"]) == 0
    (tmp_path / "r.units.json").unlink()  # e.g. a CSV mailed without its sidecar
    # the panels used to say [1] (dimensionless) for a column whose unit is simply unknown
    assert panels(Results.from_csv(out), ["mass.*"]) == [("", ["mass.x", "mass.v"])]
    capsys.readouterr()
    assert main(["plot", str(out), "-y", "mass.*", "-o", str(tmp_path / "r.png")]) == 0
    err = capsys.readouterr().err
    assert "r.units.json has no unit for some columns (or is missing)" in err


def test_plot_title_defaults_to_the_results_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.figure

    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.1)
    out = tmp_path / "run7.csv"
    assert main(["run", str(ssp), "-o", str(out), "-q"]) == 0
    titles = []

    def record(fig, path, *args, **kwargs):
        titles.append(fig._suptitle.get_text() if fig._suptitle else None)
        Path(path).write_bytes(b"")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", record)
    assert main(["plot", str(out), "-y", "mass.x"]) == 0
    assert main(["plot", str(out), "-y", "mass.x", "--title", "case 2"]) == 0
    assert titles == ["run7.csv", "case 2"]  # there was no title at all without --title


def test_results_from_csv_round_trip(tmp_path: Path) -> None:
    from cosim.simulation import Results, simulate

    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.5)
    res = simulate(ssp, output=tmp_path / "a.csv")
    back = Results.from_csv(tmp_path / "a.csv")
    np.testing.assert_array_equal(back.time, res.time)
    np.testing.assert_array_equal(back["spring.F"], res["spring.F"])  # repr round-trips bit for bit
    assert back.units["mass.v"] == "m/s"


def test_bare_system_name_resolves_a_bundled_system(tmp_path: Path) -> None:
    sources = sorted((ROOT / "systems").glob("*.toml"))
    if not sources:
        pytest.skip("no bundled systems yet")
    name = sources[0].stem + ".ssp"
    out = tmp_path / "bundled.csv"
    proc = cosim("run", name, "--stop-time", "0.01", "-o", str(out), "-q", "--no-metrics", timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert out.read_text().startswith("time,")
    proc = cosim("run", "no_such_system.ssp", "-q")
    assert proc.returncode == 2 and "no_such_system" in proc.stderr and "Traceback" not in proc.stderr


def test_progress_bar_on_a_terminal(tmp_path: Path) -> None:
    import pty

    ssp = msd_ssp(tmp_path / "msd.ssp", stop=2.0, step=0.01)
    master_fd, slave_fd = pty.openpty()
    env = dict(os.environ, COSIM_PROGRESS_DELAY="0")
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", str(ssp), "-o", str(tmp_path / "p.csv"),
                             "--real-time", "4"], cwd=ROOT, stdout=subprocess.DEVNULL, stderr=slave_fd,
                            env=env)
    os.close(slave_fd)
    chunks = []
    while True:
        try:
            data = os.read(master_fd, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=60)
    os.close(master_fd)
    text = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0
    assert "real time" in text and "%" in text and "\r[" in text


def test_metrics_registry_merges_and_reports_failures(monkeypatch: pytest.MonkeyPatch) -> None:
    import types

    import cosim.metrics as registry

    good = types.ModuleType("cosim.metrics.good_kind")
    good.applies = lambda system: "mass" in system.components
    good.compute = lambda results, system: registry.Metrics({"peak": 2.0}, ["good: peak 2"], ["too high"])
    bad = types.ModuleType("cosim.metrics.bad_kind")
    bad.applies = lambda system: True
    bad.compute = lambda results, system: 1 / 0
    other = types.ModuleType("cosim.metrics.other_kind")
    other.applies = lambda system: False
    other.compute = lambda results, system: pytest.fail("must not be computed")
    for module in (good, bad, other):
        monkeypatch.setitem(sys.modules, module.__name__, module)
    monkeypatch.setattr(registry, "kinds", lambda: ["bad_kind", "good_kind", "other_kind"])

    class FakeSystem:
        components = {"mass": None}

    merged = registry.evaluate(FakeSystem(), None)
    assert merged.values == {"good_kind.peak": 2.0}
    assert merged.lines[0].startswith("metrics bad_kind: could not be computed (ZeroDivisionError")
    assert merged.lines[1:] == ["good: peak 2"] and merged.violations == ["too high"]


def test_metrics_kinds_are_the_modules_next_to_the_registry() -> None:
    import cosim.metrics as registry

    here = {p.stem for p in Path(registry.__file__).parent.glob("*.py") if not p.stem.startswith("_")}
    assert registry.kinds() == sorted(here)


def test_rig_option_without_hil_is_a_clear_input_error(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.05)
    monkeypatch.setitem(sys.modules, "hil.rig", None)  # "import hil.rig" now raises ImportError
    code = main(["run", str(ssp), "-q", "-o", str(tmp_path / "r.csv"), "--rig", "some.toml"])
    err = capsys.readouterr().err
    assert code == 2 and "--rig needs the hil package" in err


def test_rig_option_passes_the_replacement_units(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import types

    from python_units import SpringDamper

    ssp = msd_ssp(tmp_path / "msd.ssp", stop=0.05)
    seen = {}

    def units_for(config, system, results_path=None):
        seen.update(config=config, components=sorted(system.components), results=results_path)
        return {"spring": SpringDamper("spring", k=4.0, c=0.4)}

    fake = types.ModuleType("hil.rig")
    fake.units_for = units_for
    monkeypatch.setitem(sys.modules, "hil.rig", fake)
    out = tmp_path / "r.csv"
    assert main(["run", str(ssp), "-q", "--no-metrics", "-o", str(out), "--rig", "rig.toml"]) == 0
    assert seen == {"config": "rig.toml", "components": ["mass", "spring"], "results": out}
    assert out.read_text().startswith("time,mass.x,mass.v,spring.F")
