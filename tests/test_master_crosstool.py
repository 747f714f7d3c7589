"""Cross-tool agreement: libcosim (libcosimpy) vs ``--algorithm jacobi``; FMPy vs our master.

* every SSP (the engine's test SSPs and every bundled ``systems/*.toml``, built
  on demand) loaded with ``CosimExecution.from_ssp_file`` gives the same
  trajectories of every Real output as ``simulate(..., algorithm="jacobi")``,
  to 1e-9 relative (a bundled system over its first second, compared with the
  start of the run of ours the other cross-tool tests share:
  tests/crosstool_runs.py);
* every FMU simulated alone with ``fmpy.simulate_fmu`` gives the same outputs
  as the same FMU run as a one-component system by our master.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from crosstool_runs import jacobi_run
from ssp_factory import (
    MASS_CONNECTORS,
    MSD_CONNECTIONS,
    ROOT,
    SPRING_CONNECTORS,
    component,
    connection,
    connector,
    fmu,
    inline_binding,
    parameter_set,
    ssd,
    write_ssp,
)

from cosim.engine.system import Component, Experiment, System
from cosim.libcosim_run import run_libcosim
from cosim.simulation import Results, simulate

libcosim = pytest.importorskip("libcosimpy")

SYSTEM_SOURCES = sorted((ROOT / "systems").glob("*.toml"))
#: simulated time per bundled system in the cross-tool check (keep CI short)
CROSS_STOP = 1.0
#: absolute differences below this are floating-point roundoff, not disagreement
ROUNDOFF = 1e-12


def assert_same_trajectories(ssp: Path, stop: float, ours: Results | None = None, **simulate_kw) -> int:
    """``ours``: our Jacobi run of ``ssp`` to ``stop`` or beyond, if made already (else made here)."""
    if ours is None:
        ours = simulate(ssp, algorithm="jacobi", stop_time=stop, **simulate_kw)
    times, values, _ = run_libcosim(ssp, stop)
    assert values, "libcosim observed no Real outputs"
    compared = 0
    for name, x in values.items():
        assert name in ours, f"{name} missing from our results"
        # align on time points: libcosim samples every step from t0 (its last sample may be missing)
        index = np.searchsorted(ours.time, times[name] - 1e-12)
        assert np.allclose(ours.time[index], times[name], rtol=0, atol=1e-9), name
        mine = ours[name][index]
        # 1e-9 relative to the signal's scale; below 1e-12 absolute is roundoff (numpy kernels in
        # libcosim's worker threads and in our main thread may round differently)
        scale = float(np.max(np.abs(x)))
        np.testing.assert_allclose(mine, x, rtol=1e-9, atol=max(1e-9 * scale, ROUNDOFF), err_msg=name)
        compared += len(x)
    return compared


def engine_ssps(tmp: Path) -> dict[str, Path]:
    spring_params = inline_binding(parameter_set("stiff", {"k": 9.0, "c": 0.3}))
    msd = ssd("msd", [component("mass", "engine_mass", MASS_CONNECTORS),
                      component("spring", "engine_spring", SPRING_CONNECTORS, spring_params)],
              MSD_CONNECTIONS, stop=2.0, step=0.01)
    # the mass steps every 3rd macro step (osp:StepSizeHint): libcosim's decimation semantics
    hint = ('<ssd:Annotations><ssc:Annotation type="com.opensimulationplatform">'
            '<osp:StepSizeHint value="0.03"/></ssc:Annotation></ssd:Annotations>')
    multirate = ssd("multirate", [component("mass", "engine_mass", MASS_CONNECTORS, extra=hint),
                                  component("spring", "engine_spring", SPRING_CONNECTORS)],
                    MSD_CONNECTIONS, stop=2.0, step=0.01)
    # libcosim converts no units: the deg -> rad connection suppresses our conversion
    ramp = [connector("y", "output"), connector("rate", "parameter")]
    gain = [connector("u", "input"), connector("y", "output")]
    chain = ssd("chain", [component("ramp", "engine_ramp", ramp),
                          component("g1", "engine_gain", gain), component("g2", "engine_gain", gain)],
                [connection("ramp.y", "g1.u", factor=0.5, offset=0.25, suppress_units=True),
                 connection("g1.y", "g2.u")],
                stop=1.0, step=0.01)
    return {
        "msd": write_ssp(tmp / "msd.ssp", msd, ["engine_mass", "engine_spring"]),
        "multirate": write_ssp(tmp / "multirate.ssp", multirate, ["engine_mass", "engine_spring"]),
        "chain": write_ssp(tmp / "chain.ssp", chain, ["engine_ramp", "engine_gain"]),
    }


@pytest.mark.parametrize("name", ["msd", "multirate", "chain"])
def test_libcosim_agrees_with_jacobi_on_engine_ssps(tmp_path: Path, name: str) -> None:
    ssp = engine_ssps(tmp_path)[name]
    assert assert_same_trajectories(ssp, 1.0) > 100


@pytest.mark.parametrize("source", SYSTEM_SOURCES, ids=[p.stem for p in SYSTEM_SOURCES])
def test_libcosim_agrees_with_jacobi_on_bundled_systems(source: Path) -> None:
    systems = pytest.importorskip("cosim.export.systems")
    ssp = Path(systems.resolve_system(source.stem + ".ssp"))
    assert assert_same_trajectories(ssp, CROSS_STOP, ours=jacobi_run(source.stem)) > 0


def fmu_dirs() -> list[Path]:
    units = sorted(p.parent for p in (ROOT / "fmus").glob("*/fmu.py"))
    return units + [ROOT / "tests" / "units" / u for u in ("engine_mass", "engine_ramp", "engine_gain")]


@pytest.mark.parametrize("unit_dir", fmu_dirs(), ids=[p.name for p in fmu_dirs()])
def test_fmpy_simulate_fmu_agrees_with_our_master(unit_dir: Path, tmp_path: Path) -> None:
    from fmpy import read_model_description, simulate_fmu

    from cosim.export.fmu_build import build_unit

    out = ROOT / "build" / ("fmus" if unit_dir.parent.name == "fmus" else "test_units")
    path = fmu(unit_dir.name) if unit_dir.parent.name == "units" else build_unit(unit_dir, out)
    md = read_model_description(str(path))
    exp = md.defaultExperiment
    step = float(exp.stepSize) if exp is not None and exp.stepSize else 1e-3
    stop = min(0.25, 200 * step)
    outputs = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    if not outputs:
        pytest.skip("no Real outputs")
    theirs = simulate_fmu(str(path), start_time=0.0, stop_time=stop, step_size=step, output_interval=step,
                          output=outputs, fmi_type="CoSimulation")
    system = System(name=unit_dir.name, experiment=Experiment(0.0, stop, step))
    system.components["unit"] = Component("unit", source=path)
    try:
        ours = simulate(system, record=[f"unit.{o}" for o in outputs])
    finally:
        system.close()
    n = min(len(theirs), len(ours))
    assert n >= 10
    np.testing.assert_allclose(ours.time[:n], theirs["time"][:n], atol=1e-12)
    for name in outputs:
        x = np.asarray(theirs[name][:n], dtype=float)
        scale = max(1e-12, float(np.max(np.abs(x))))
        np.testing.assert_allclose(ours[f"unit.{name}"][:n], x, rtol=1e-9, atol=1e-9 * scale, err_msg=name)
