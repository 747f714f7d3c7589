"""Ecos (``ecospy``'s C++ SSP host, by the authors of libcosim and pythonfmu) runs every bundled SSP.

Ecos applies **no** parameter binding unless told ``--parameterSet NAME``, and it cannot set an FMI
Enumeration in any SSV encoding (test_ecos_cannot_set_an_enumeration).  A bundled SSP's FMUs declare
the system's values as their start values (cosim/export/system_fmu.py: the default set, Enumerations
included, and the driven inputs as initialization leaves them), so Ecos without ``--parameterSet``
runs the system the SSP names, whatever its initialization does.

Ecos's CSV (6 decimals) against our Jacobi master over 1 to 2 s (the span in which every variable
of the system moves: tests/crosstool_runs.py, whose run of ours the other cross-tool tests share), to
1e-6 absolute: states and outputs
without direct feedthrough row by row; inputs one row early (Ecos logs after the step's exchange).
A direct-feedthrough output is logged after the exchange too, from the step's new state and the next
step's inputs, a point our master never samples: it is compared through what it is computed from
(the states and the inputs it feeds).  (An output declared feedthrough must be one: sbw_sensors'
readings once were only sampled in the step, and Ecos showed it.)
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
from crosstool_runs import cross_stop, jacobi_run
from system_packages import ecos_executable

from cosim.export.systems import build_system, list_systems
from cosim.ssp import load_ssp
from cosim.ssp.integer_enumerations import integer_enumeration_view

TOL = 1e-6  # Ecos writes 6 decimals: rounding 5e-7


@pytest.fixture(scope="module")
def ecos(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return ecos_executable(tmp_path_factory.mktemp("ecos"))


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


def compare(ecos_res: dict[str, np.ndarray], ours: Any, system: Any) -> tuple[int, list[str]]:
    """(columns compared, failures).  Ecos logs after the step's exchange, so inputs and the
    direct-feedthrough outputs (re-read with those inputs) are one row early; a connected one of those
    outputs is checked through the input it feeds (the value transferred, the same in both tools)."""
    shifted = feedthrough_outputs(system)
    failures, compared = [], 0
    for key, e in ecos_res.items():
        if key not in ours:
            continue
        inst, var = key.split(".", 1)
        is_input = system.components[inst].fmu.variables[var].causality == "input"
        c = np.asarray(ours[key], dtype=float)
        n = min(len(e), len(c) - 1)
        if key in shifted:
            # logged after the exchange: the step's new state with the next step's inputs, a point our
            # master never samples (row k + 1 has the old inputs, k + 2 the next state); a connected one
            # is compared through the input it feeds, an unconnected one is only what it is computed from
            continue
        lead = 1 if is_input else 0
        error = float(np.max(np.abs(e[:n] - c[lead : n + lead])))
        compared += 1
        if not error <= TOL:
            failures.append(f"{key}: {error:.3g}")
    return compared, failures


@pytest.mark.parametrize("name", sorted(list_systems()))
def test_ecos_runs_the_bundled_ssp_without_parameter_set(name: str, ecos: Path, tmp_path: Path) -> None:
    """No binding applied: the FMUs' start values are the system's (its parameters, Enumerations
    included, and its driven inputs as initialization leaves them), so Ecos runs the system itself."""
    ssp, _ = build_system(list_systems()[name])
    with load_ssp(ssp) as system:
        step = system.experiment.step_size
        ecos_res, log = run_ecos(ecos, ssp, cross_stop(name), step, tmp_path / "plain")
        assert not unapplied(log), log[-2000:]  # no set applied, so none refused
        ours = jacobi_run(name)
        compared, failures = compare(ecos_res, ours, system)
        assert compared > 20 and not failures, failures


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
