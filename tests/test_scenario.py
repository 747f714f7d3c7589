"""Scenarios (OSP's format) and tunable parameters: ``cosim run --scenario``, checked against libcosim.

* the bundled ``gain_step.json`` changes ``mrac.k_1`` and ``mrac.Gamma_1[1]`` at 3 s and 6 s: the
  columns show the values, the events sidecar lists every change, and the sidecar replayed as a
  scenario reproduces the run bit for bit;
* the same SSP and scenario (an override, a bias and a reset of the input ``sbw_plant.tau_road``, gain
  overrides, the end-of-scenario reset) in libcosim's scenario manager and in ``--algorithm jacobi``
  give the same trajectories, to 1e-9 of each column's peak;
* a bad scenario (unknown model or variable, a fixed parameter, an output, a time outside the run) is
  exit 2 before any step, naming the event.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ssp_factory import ROOT

from cosim.engine.changes import events_path
from cosim.engine.scenario import load_scenario, parse_scenario
from cosim.errors import InputError
from cosim.simulation import Results


def cosim(*argv: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim", *argv], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def write(path: Path, document: dict) -> Path:
    path.write_text(json.dumps(document), encoding="utf-8")
    return path


def test_parse_defaults_and_actions() -> None:
    s = parse_scenario({"defaults": {"model": "mrac", "action": "override"}, "end": 4,
                        "events": [{"time": 1, "variable": "k_1", "value": 2.0},
                                   {"time": 2, "model": "sbw_plant", "variable": "tau_road", "action": "bias",
                                    "value": 0.5},
                                   {"time": 3, "model": "sbw_plant", "variable": "tau_road",
                                    "action": "reset"}]},
                       "s.json")
    assert [(e.model, e.variable, e.action, e.value) for e in s.events] == [
        ("mrac", "k_1", "override", 2.0), ("sbw_plant", "tau_road", "bias", 0.5),
        ("sbw_plant", "tau_road", "reset", None)]
    assert s.end == 4.0
    assert s.events[0].nanoseconds == 1_000_000_000


@pytest.mark.parametrize("document, message", [
    ({"events": [{"time": 1, "variable": "k_1", "value": 2}]}, "event 1: no 'model'"),
    ({"events": [{"time": 1, "model": "m", "variable": "k", "action": "scale", "value": 2}]},
     "unknown action 'scale'"),
    ({"events": [{"time": 1, "model": "m", "variable": "k", "action": "override"}]}, "needs a 'value'"),
    ({"events": [{"time": "soon", "model": "m", "variable": "k", "action": "reset"}]}, "'time' must be"),
    ({"events": {}}, "'events' must be a list"),
])
def test_parse_refuses_bad_events(document: dict, message: str) -> None:
    with pytest.raises(InputError, match=message):
        parse_scenario(document, "bad.json")


def test_bundled_scenario_is_found_by_name() -> None:
    scenario = load_scenario("gain_step.json")
    changed = {(e.model, e.variable, e.time) for e in scenario.events}
    assert changed == {("mrac", "k_1", 3.0), ("mrac", "Gamma_1[1]", 3.0), ("mrac", "k_1", 6.0),
                       ("mrac", "Gamma_1[1]", 6.0)}


@pytest.mark.parametrize("event, named", [
    ({"model": "mracc", "variable": "k_1", "value": 2.0}, "no model 'mracc'"),
    ({"model": "mrac", "variable": "k_9", "value": 2.0}, "has no variable 'k_9'"),
    ({"model": "mrac", "variable": "T_1_limit", "value": 2.0}, "mrac.T_1_limit is a fixed parameter"),
    ({"model": "mrac", "variable": "T_1", "value": 2.0}, "mrac.T_1 is an output"),
    ({"model": "mrac", "variable": "k_1", "value": 1e6}, "outside its bounds"),
    ({"time": 5.0, "model": "mrac", "variable": "k_1", "value": 2.0}, "outside the run"),
])
def test_bad_scenario_is_exit_2_naming_the_event(tmp_path: Path, event: dict, named: str) -> None:
    scenario = write(tmp_path / "bad.json", {"events": [{"time": 0.5, "model": "mrac", "variable": "k_2",
                                                          "action": "override", "value": 60.0},
                                                         {"time": 0.1, "action": "override", **event}]})
    out = tmp_path / "r.csv"
    proc = cosim("run", "sbw_circle.ssp", "--stop-time", "1", "--scenario", str(scenario), "-o", str(out),
                 "-q", "--no-metrics")
    assert proc.returncode == 2, proc.stderr
    assert named in proc.stderr and "event 2" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists() or len(out.read_text().splitlines()) <= 1  # no step was taken


def test_gain_step_is_recorded_and_replays_bit_for_bit(tmp_path: Path) -> None:
    out = tmp_path / "gs.csv"
    proc = cosim("run", "sbw_circle.ssp", "--scenario", "gain_step.json", "--stop-time", "6.5",
                 "-o", str(out), "-q", "--no-metrics")
    assert proc.returncode == 0, proc.stderr
    res = Results.from_csv(out)
    k_1, gamma = res["mrac.k_1"], res["mrac.Gamma_1[1]"]
    t = res.time
    # a change before the step at t acts on that step: the rows from t + h on show it
    np.testing.assert_array_equal(k_1[t <= 3.0], 3.0)
    np.testing.assert_array_equal(k_1[(t > 3.0) & (t <= 6.0)], 6.0)
    np.testing.assert_array_equal(k_1[t > 6.0], 1.5)
    np.testing.assert_array_equal(gamma[(t > 3.0) & (t <= 6.0)], 53.8)
    sidecar = json.loads(events_path(out).read_text())
    changes = [(e["time"], e["variable"], e["old"], e["new"]) for e in sidecar["events"]]
    assert changes == [(3.0, "k_1", 3.0, 6.0), (3.0, "Gamma_1[1]", 26.9, 53.8), (6.0, "k_1", 6.0, 1.5),
                       (6.0, "Gamma_1[1]", 53.8, 13.45)]
    assert {e["source"] for e in sidecar["events"]} == {"scenario gain_step.json"}

    # the gains act: the same run without the scenario departs at the first change, not before
    plain = tmp_path / "plain.csv"
    assert cosim("run", "sbw_circle.ssp", "--stop-time", "6.5", "-o", str(plain), "-q",
                 "--no-metrics").returncode == 0
    base = Results.from_csv(plain)
    early = t <= 3.0
    np.testing.assert_array_equal(res["mrac.T_1"][early], base["mrac.T_1"][early])
    assert np.max(np.abs(res["mrac.T_1"][~early] - base["mrac.T_1"][~early])) > 1e-3

    # the sidecar is a scenario: replaying it gives the same file
    replay = tmp_path / "replay.csv"
    proc = cosim("run", "sbw_circle.ssp", "--scenario", str(events_path(out)), "--stop-time", "6.5",
                 "-o", str(replay), "-q", "--no-metrics")
    assert proc.returncode == 0, proc.stderr
    assert replay.read_bytes() == out.read_bytes()


def test_libcosim_runs_the_same_scenario(tmp_path: Path) -> None:
    pytest.importorskip("libcosimpy")
    from cosim.export.systems import resolve_system
    from cosim.libcosim_run import run_libcosim

    scenario = write(tmp_path / "road.json", {
        "description": "road torque override, bias and reset; gain overrides",
        "defaults": {"model": "sbw_plant", "variable": "tau_road"},
        "events": [
            {"time": 0.2, "action": "override", "value": 0.3},
            {"time": 0.4, "model": "mrac", "variable": "k_1", "action": "override", "value": 6.0},
            {"time": 0.5, "action": "bias", "value": -0.2},
            {"time": 0.65, "action": "reset"},
            {"time": 0.7, "model": "mrac", "variable": "Gamma_1[1]", "action": "override", "value": 50.0},
            {"time": 0.75, "action": "bias", "value": 0.1},
        ],
        "end": 0.9,  # then libcosim resets every changed variable (k_1, Gamma_1[1], tau_road)
    })
    stop = 1.0
    ssp = Path(resolve_system("sbw_circle.ssp"))
    out = tmp_path / "ours.csv"
    proc = cosim("run", str(ssp), "--algorithm", "jacobi", "--scenario", str(scenario), "--stop-time",
                 str(stop), "-o", str(out), "-q", "--no-metrics")
    assert proc.returncode == 0, proc.stderr
    ours = Results.from_csv(out)
    extra = ("sbw_plant.tau_road", "mrac.k_1", "mrac.Gamma_1[1]")
    times, values, _ = run_libcosim(ssp, stop, scenario=scenario, record=extra)
    # the changes reached both runs
    tau = ours["sbw_plant.tau_road"]
    assert np.any(tau[(ours.time > 0.2) & (ours.time <= 0.5)] == 0.3)
    compared = 0
    for name, x in values.items():
        assert name in ours, f"{name} missing from our results"
        index = np.searchsorted(ours.time, times[name] - 1e-12)
        assert np.allclose(ours.time[index], times[name], rtol=0, atol=1e-9), name
        scale = float(np.max(np.abs(x)))
        np.testing.assert_allclose(ours[name][index], x, rtol=0, atol=max(1e-9 * scale, 1e-12), err_msg=name)
        compared += 1
    assert compared > 20 and set(extra) <= set(values)


def test_yaml_scenario_reads_as_libcosim_reads_it(tmp_path: Path) -> None:
    pytest.importorskip("yaml")
    path = tmp_path / "s.yaml"
    path.write_text("defaults:\n  model: mrac\n  action: override\nevents:\n"
                    "  - time: 1.5\n    variable: k_1\n    value: 4\nend: 3\n", encoding="utf-8")
    scenario = load_scenario(path)
    assert [(e.time, e.model, e.variable, e.action, e.value) for e in scenario.events] == [
        (1.5, "mrac", "k_1", "override", 4)]
    assert scenario.end == 3.0
