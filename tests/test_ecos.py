"""Ecos (``ecospy``'s C++ SSP host, by the authors of libcosim and pythonfmu) runs every bundled SSP.

Ecos applies **no** parameter binding unless told ``--parameterSet NAME``, so without it each FMU runs
with its own start values.  docs/parameter_sets.md: the units' defaults equal the bundled systems'
defaults wherever no other bundled system needs another value, so for most systems that *is* the
system; where it cannot be (sbw_slalom's driver profile, rehab_3link's arm), the test runs
``cosim run --algorithm jacobi`` with the FMUs' start values as the reference and then Ecos with
``--parameterSet <the default set>`` against the system itself.  That set holds FMI Enumerations
(driver.profile, arm, ...), which Ecos 0.7 cannot set in any SSV encoding (it drops Enumeration
variables; test_ecos_cannot_set_an_enumeration): the named run is on the SSP whose FMUs declare them
as Integers (cosim.ssp.integer_enumerations, the binaries unchanged), and Ecos must apply every value.

Ecos's CSV (6 decimals) against our Jacobi master to 1e-6 absolute: states and outputs without direct
feedthrough row by row; Ecos logs a direct-feedthrough output after the step's exchange, with the new
inputs, i.e. one row early (its known one-step shift): an unconnected one is compared with our next
row, a connected one through the input it feeds, which both tools log with the value transferred.
(An output declared feedthrough must be one: sbw_sensors' readings once were only sampled in the
step, so Ecos logged them row for row with us, not one row early, and the unconnected counts showed it.)
A system whose feedthrough chain is as long as its unit count (rehab: 4 links, 3 units) leaves Ecos's
initialization one link short of ours and libcosim's (check_against_jacobi says how): there the start is
compared, and the first step's inputs are asserted to be the only difference.
"""

from __future__ import annotations

import csv
import os
import re
import subprocess
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from system_packages import ecos_executable

from cosim.export.systems import build_system, list_systems
from cosim.simulation import simulate
from cosim.ssp import load_ssp
from cosim.ssp.integer_enumerations import integer_enumeration_view

STOP = {"sbw": 1.0, "rehab": 0.2}  # simulated seconds: short (rehab plans its path at start)
TOL = 1e-6  # Ecos writes 6 decimals: rounding 5e-7


@pytest.fixture(scope="module")
def ecos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return ecos_executable(tmp_path_factory.mktemp("ecos"))


def _stop(system: str) -> float:
    return STOP["rehab" if system.startswith("rehab") else "sbw"]


def run_ecos(exe: Path, ssp: Path, stop: float, step: float, workdir: Path,
             parameter_set: str | None = None) -> tuple[dict[str, np.ndarray], str]:
    """(Real columns by ``instance.variable``, what Ecos logged)."""
    workdir.mkdir(parents=True, exist_ok=True)
    cmd = [str(exe), "simulate", "--path", str(Path(ssp).resolve()), "--stopTime", repr(stop),
           "--stepSize", repr(step)]
    if parameter_set:
        cmd += ["--parameterSet", parameter_set]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (result,) = workdir.glob("*.csv")
    with result.open(newline="") as f:
        rows = list(csv.reader(f))
    head = [h.strip() for h in rows[0]]
    out: dict[str, np.ndarray] = {}
    for j, h in enumerate(head):
        if not h.endswith("[REAL]"):
            continue
        inst, var = h[: -len("[REAL]")].split("::", 1)
        out[f"{inst}.{var}"] = np.array([float(r[j]) for r in rows[1:]])
    return out, proc.stdout + proc.stderr


def unapplied(log: str) -> set[str]:
    """``instance.variable`` of every parameter-set value Ecos did not apply (it warns "No variable
    named 'profile' of type int registered for instance 'driver'")."""
    return {f"{m.group(2)}.{m.group(1)}" for m in
            re.finditer(r"No variable named '([^']+)' of type \w+ registered for instance '([^']+)'", log)}


def enumeration_parameters(system: Any, set_name: str) -> set[str]:
    """The set's values that go to FMI Enumeration variables."""
    return {f"{i}.{v}" for (i, v) in system.parameter_values(set_name)
            if system.components[i].fmu.variables[v].type == "Enumeration"}


def feedthrough_outputs(system: Any) -> set[str]:
    """instance.output for every output whose FMI dependencies name an input of its FMU."""
    found = set()
    for name, comp in system.components.items():
        for out in comp.fmu.model_description.outputs:
            if any(d.causality == "input" for d in (out.dependencies or [])):
                found.add(f"{name}.{out.variable.name}")
    return found


def fmu_start_values(system: Any) -> dict[str, Any]:
    """What a host that applies no binding runs: every bound parameter at its FMU's start value."""
    return {f"{i}.{v}": system.components[i].fmu.variables[v].start for (i, v) in system.parameter_values()}


def compare(ecos_res: dict[str, np.ndarray], ours: Any, system: Any) -> tuple[int, list[str]]:
    """(columns compared, failures).  Ecos logs after the step's exchange, so inputs and the
    direct-feedthrough outputs (re-read with those inputs) are one row early; a connected one of those
    outputs is checked through the input it feeds (the value transferred, the same in both tools)."""
    shifted = feedthrough_outputs(system)
    connected = {str(c.source) for c in system.connections}
    failures, compared = [], 0
    for key, e in ecos_res.items():
        if key not in ours:
            continue
        inst, var = key.split(".", 1)
        is_input = system.components[inst].fmu.variables[var].causality == "input"
        c = np.asarray(ours[key], dtype=float)
        n = min(len(e), len(c) - 1)
        if key in shifted and key in connected:
            continue
        lead = 1 if is_input or key in shifted else 0
        error = float(np.max(np.abs(e[:n] - c[lead : n + lead])))
        compared += 1
        if not error <= TOL:
            failures.append(f"{key}: {error:.3g}")
    return compared, failures


def first_step_input_differences(ecos_res: dict[str, np.ndarray], ours: Any, system: Any) -> list[str]:
    """Inputs a unit's first step sees differently in Ecos (its row 0) and in our master (row 1)."""
    found = []
    for key, e in ecos_res.items():
        inst, var = key.split(".", 1)
        if key in ours and system.components[inst].fmu.variables[var].causality == "input":
            if abs(e[0] - float(ours[key][1])) > TOL:
                found.append(key)
    return found


def start_differences(ecos_res: dict[str, np.ndarray], ours: Any, system: Any) -> list[str]:
    """Outputs without direct feedthrough (and parameters) that differ at t = 0."""
    shifted = feedthrough_outputs(system)
    return [k for k, e in ecos_res.items() if k in ours and k not in shifted
            and system.components[k.split(".", 1)[0]].fmu.variables[k.split(".", 1)[1]].causality != "input"
            and abs(e[0] - float(ours[k][0])) > TOL]


def longest_feedthrough_chain(system: Any) -> int:
    """Connections on the longest path output -> input -> (direct feedthrough) output -> input ..."""
    feeds: dict[str, list[str]] = {}
    for name, comp in system.components.items():
        for out in comp.fmu.model_description.outputs:
            for dep in out.dependencies or []:
                if dep.causality == "input":
                    feeds.setdefault(f"{name}.{dep.name}", []).append(f"{name}.{out.variable.name}")
    targets: dict[str, list[str]] = {}
    for c in system.connections:
        targets.setdefault(str(c.source), []).append(str(c.target))
    memo: dict[str, int] = {}

    def links(output: str) -> int:
        if output not in memo:
            memo[output] = 0  # guards a (rejected anyway) algebraic loop
            memo[output] = max((1 + max((links(o) for o in feeds.get(i, [])), default=0)
                                for i in targets.get(output, [])), default=0)
        return memo[output]

    return max((links(o) for o in targets), default=0)


def check_against_jacobi(ecos_res: dict[str, np.ndarray], ours: Any, system: Any) -> None:
    compared, failures = compare(ecos_res, ours, system)
    if longest_feedthrough_chain(system) >= len(system.components):
        # Ecos's initialization propagates feedthrough chains one link less than libcosim and our
        # Jacobi master (the transfer of its last initialization round is overwritten before it is
        # set): a chain longer than that (rehab: controller.u -> patient.F -> arm.F_meas ->
        # controller.tau_q -> arm.tau_q) reaches the first step with an older value, and the runs
        # part from there.  What can be compared is the start: the same system, parameters and plan,
        # and that the first step's inputs are the only difference.
        assert first_step_input_differences(ecos_res, ours, system), "Ecos now initializes as we do"
        assert not start_differences(ecos_res, ours, system), start_differences(ecos_res, ours, system)
        assert compared > 20
        return
    assert compared > 20 and not failures, failures


@pytest.mark.parametrize("name", sorted(list_systems()))
def test_ecos_runs_the_bundled_ssp_without_parameter_set(name: str, ecos: Path, tmp_path: Path) -> None:
    ssp, _ = build_system(list_systems()[name])
    stop = _stop(name)
    with load_ssp(ssp) as system:
        step = system.experiment.step_size
        defaults = system.parameter_values()
        starts = fmu_start_values(system)
        residual = {k: v for k, v in starts.items() if defaults[tuple(k.split(".", 1))] != v}
        ecos_res, log = run_ecos(ecos, ssp, stop, step, tmp_path / "plain")
        assert not unapplied(log), log[-2000:]  # no set applied, so none refused
        ours = simulate(system, algorithm="jacobi", stop_time=stop, set_values=residual, record=["*"])
        check_against_jacobi(ecos_res, ours, system)
        if residual:  # the FMUs' own defaults cannot carry the whole system: select the set by name,
            # in the SSP whose FMUs declare their Enumerations as Integers (Ecos cannot set an FMI
            # Enumeration: test_ecos_cannot_set_an_enumeration), and every value must be applied
            set_name = next(n for n in system.parameter_set_names if system.parameter_values(n) == defaults)
            view = integer_enumeration_view(ssp, tmp_path / "view")
            ecos_res, log = run_ecos(ecos, view, stop, step, tmp_path / "named", parameter_set=set_name)
            assert not unapplied(log), sorted(unapplied(log))
            ours = simulate(system, algorithm="jacobi", stop_time=stop, record=["*"])
            check_against_jacobi(ecos_res, ours, system)


def test_ecos_cannot_set_an_enumeration(ecos: Path, tmp_path: Path) -> None:
    """Why the named sets run on the Integer view: Ecos 0.7 drops FMI 2.0 Enumeration variables
    (src/fmilibcpp/fmi2/fmi2_model_description.cpp), so it applies every value of a set but those,
    and it refuses the SSP 1.0 encoding ``ssv:Enumeration`` outright.  The day either changes, this
    fails, and the bundled SSPs can be run as they are (docs/other_tools.md, Ecos)."""
    ssp, _ = build_system(list_systems()["sbw_slalom"])
    with load_ssp(ssp) as system:
        step = system.experiment.step_size
        expected = enumeration_parameters(system, "default")
        bound = system.parameter_values()
    assert {"driver.profile", "sbw_reference.input_hold"} <= expected
    # 10 steps: Ecos 0.7.2 dies of SIGFPE (exit -8) on a run of fewer steps
    _, log = run_ecos(ecos, ssp, 10 * step, step, tmp_path / "bundled", parameter_set="default")
    assert unapplied(log) == expected, log[-2000:]
    view = integer_enumeration_view(ssp, tmp_path / "view")
    _, log = run_ecos(ecos, view, 10 * step, step, tmp_path / "view_run", parameter_set="default")
    assert not unapplied(log), log[-2000:]

    standard = tmp_path / "standard" / ssp.name  # the driver's profile as SSP 1.0 writes an Enumeration
    standard.parent.mkdir()
    with zipfile.ZipFile(ssp) as source, zipfile.ZipFile(standard, "w") as dest:
        for info in source.infolist():
            body = source.read(info)
            if info.filename == "resources/parameters/default/driver.ssv":
                assert b'<ssv:Integer value="1"/>' in body  # profile = slalom (1)
                body = body.replace(b'<ssv:Integer value="1"/>', b'<ssv:Enumeration value="slalom"/>')
            dest.writestr(info, body)
    with load_ssp(standard) as system:  # our reader takes it, as the same value
        assert system.parameter_values() == bound
    cmd = [str(ecos), "simulate", "--path", str(standard), "--stopTime", repr(10 * step),
           "--stepSize", repr(step)]
    proc = subprocess.run(cmd, cwd=standard.parent, capture_output=True, text=True, timeout=300,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert "Unknown XML node in ssv:Parameter" in proc.stdout + proc.stderr, proc.stdout[-2000:]
