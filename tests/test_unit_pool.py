"""Units kept alive across the runs of a sweep (cosim.units.unit_pool), reset by fmi2Reset between runs.

* a sweep of the MRAC study's design on reused units gives the same metrics and the
  same trajectory files, byte for byte, as the same sweep on new units per run, on the
  direct and on the binary path;
* a reset unit starts from its start values: a run that sets nothing after one that set
  a parameter equals a run on new units;
* a run that fails (a unit error) leaves its instances discarded: the next run gets new
  ones and equals a run in a fresh process state;
* a unit that cannot reset (a Python stand-in) is made anew for every run;
* every unit of ``fmus/`` runs again on its reset instance as on a new one (direct path).
"""

from __future__ import annotations

import csv
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import ssp_factory
from python_units import Mass, SpringDamper

from cosim.engine.system import Component, Connection, Experiment, System
from cosim.errors import SimulationError
from cosim.simulation import simulate
from cosim.ssp import load_ssp
from cosim.sweep import prepare
from cosim.sweep.runner import run_sweep
from cosim.sweep.studies import MRAC_VARY
from cosim.units.unit_pool import UnitPool


@pytest.fixture(scope="module")
def msd_ssp(tmp_path_factory) -> Path:
    return ssp_factory.msd_ssp(tmp_path_factory.mktemp("pool") / "msd.ssp", stop=0.5, step=0.01)


def _same(a, b) -> bool:
    """Bit-for-bit equal, every column and the time axis."""
    return a.names == b.names and np.array_equal(a.time, b.time) and all(
        np.array_equal(a[n], b[n]) for n in a.names)


def _rows(path: Path) -> dict[str, dict[str, str]]:
    with path.open(newline="") as f:
        return {r["run"]: r for r in csv.DictReader(f)}


@pytest.mark.parametrize("loader", ["auto", "binary"])
def test_a_sweep_on_reused_units_equals_one_on_new_units_bit_for_bit(loader, tmp_path):
    # the MRAC study's design (8 plant parameters +-30 %, seed 1), 4 samples of 0.8 s
    runs = {}
    for reuse in (True, False):
        folder = tmp_path / f"reuse_{reuse}"
        design, settings = prepare("sbw_slalom.ssp", MRAC_VARY, samples=4, seed=1, stop_time=0.8,
                                   trajectories=folder / "runs", unit_loader=loader, reuse_units=reuse)
        summary = run_sweep(design, settings, folder / "sweep.csv", serial=True, progress=False)
        assert summary.ok == 4, summary.lines()
        runs[reuse] = folder
    reused, new = _rows(runs[True] / "sweep.csv"), _rows(runs[False] / "sweep.csv")
    assert reused.keys() == new.keys() and len(reused) == 4
    finite = 0
    for run, row in reused.items():
        for column, text in row.items():
            if column == "wall_time_s":
                continue
            assert text == new[run][column], (run, column)  # parameters, status, every metric
            if column.startswith("sbw.") and text and math.isfinite(float(text)):
                finite += 1
    assert finite >= 4 * 2  # real figures were compared, not empty cells
    for run in range(4):
        name = f"run_{run:05d}.csv"
        assert (runs[True] / "runs" / name).read_bytes() == (runs[False] / "runs" / name).read_bytes()
    # different parameters give different trajectories (the comparison can fail)
    assert (runs[True] / "runs" / "run_00000.csv").read_bytes() != (runs[True] / "runs" /
                                                                    "run_00001.csv").read_bytes()


def _without_build_stamp(system: System, folder: Path) -> None:
    """The system's FMUs as copies without our build stamp (a third-party FMU to the loaders)."""
    import zipfile

    folder.mkdir()
    for comp in system.components.values():
        copy = folder / Path(comp.source).name
        with zipfile.ZipFile(comp.source) as src, zipfile.ZipFile(copy, "w") as dst:
            for item in src.infolist():
                dst.writestr(item, src.read(item))
        comp.source, comp.fmu = copy, None


@pytest.mark.parametrize("loader, stamped", [("python", True), ("binary", True), ("binary", False)])
def test_reset_units_start_from_their_start_values(loader, stamped, msd_ssp, tmp_path):
    # our FMUs restore the FMU state taken after instantiation; another FMU gets fmi2Reset
    with load_ssp(msd_ssp) as system, UnitPool(system, loader) as pool:
        if not stamped:
            _without_build_stamp(system, tmp_path / "unstamped")
        fresh = simulate(system, unit_loader=loader)
        fresh_heavy = simulate(system, unit_loader=loader, set_values={"mass.m": 2.0, "spring.k": 9.0})
        heavy = simulate(system, unit_pool=pool, set_values={"mass.m": 2.0, "spring.k": 9.0})
        kept = pool.acquire()
        pool.release(kept, reusable=True)
        again = simulate(system, unit_pool=pool)  # m and k back at the FMUs' start values
        assert _same(heavy, fresh_heavy) and _same(again, fresh)
        assert not _same(again, heavy)
        assert pool.counts.created == 2 and pool.counts.discarded == 0  # one set of two units, reused
        assert pool.acquire() is kept  # the very same instances
        assert all((unit._fresh_state is not None) == stamped for unit in kept.values())


@pytest.mark.parametrize("loader", ["python", "binary"])
def test_a_failed_run_does_not_poison_the_next(loader, msd_ssp):
    with load_ssp(msd_ssp) as system, UnitPool(system, loader) as pool:
        reference = simulate(system, unit_loader=loader, set_values={"mass.m": 1.5})
        simulate(system, unit_pool=pool, set_values={"mass.m": 0.7})
        first = pool.acquire()
        pool.release(first, reusable=True)
        # m = 0: the mass's step divides by zero, its fmi2DoStep returns Discard mid-run
        with pytest.raises(SimulationError, match=r"unit 'mass': fmi2DoStep\(t=0, h=0.01\) returned Discard"):
            simulate(system, unit_pool=pool, set_values={"mass.m": 0.0})
        assert pool.counts.discarded == 1
        after = simulate(system, unit_pool=pool, set_values={"mass.m": 1.5})
        assert _same(after, reference)
        assert pool.counts.created == 4  # the failed run's two instances were made anew
        assert pool.acquire() is not first


def test_units_that_cannot_reset_are_made_anew(tmp_path):
    made: list[str] = []

    def factory(cls, name):
        def make():
            made.append(name)
            return cls(name)
        return make

    system = System("py", experiment=Experiment(0.0, 1.0, 0.01))
    system.components = {"mass": Component("mass", factory=factory(Mass, "mass")),
                         "spring": Component("spring", factory=factory(SpringDamper, "spring"))}
    system.connections = [Connection(("mass", "x"), ("spring", "x")),
                          Connection(("mass", "v"), ("spring", "v")),
                          Connection(("spring", "F"), ("mass", "F"))]
    fresh = simulate(system, set_values={"mass.m": 2.0})
    made.clear()
    with UnitPool(system) as pool:
        runs = [simulate(system, unit_pool=pool, set_values={"mass.m": 2.0}) for _ in range(3)]
        assert all(_same(r, fresh) for r in runs)
        assert pool.counts.reset == 0
    assert made.count("mass") == 4  # one per run, and the set kept for a fourth


def test_a_pool_of_another_system_is_refused(msd_ssp):
    with load_ssp(msd_ssp) as system, load_ssp(msd_ssp) as other, UnitPool(other) as pool:
        with pytest.raises(ValueError, match="unit_pool"):
            simulate(system, unit_pool=pool)
        with pytest.raises(ValueError, match="unit loader"):
            simulate(other, unit_pool=pool, unit_loader="binary")


def test_the_settings_carry_the_loader_and_reuse(msd_ssp):
    _design, settings = prepare(msd_ssp, {"spring.k": [3.0]})
    assert settings.unit_loader == "auto" and settings.reuse_units
    assert not replace(settings, reuse_units=False).reuse_units
    from cosim.errors import InputError

    with pytest.raises(InputError, match="--unit-loader 'fast'"):
        prepare(msd_ssp, {"spring.k": [3.0]}, unit_loader="fast")


def test_cli_sweep_takes_the_unit_loader_and_no_reuse(msd_ssp, tmp_path, capsys):
    import json

    from cosim.cli import main

    rows = {}
    for extra in ([], ["--no-reuse", "--unit-loader", "binary"]):
        out = tmp_path / f"cli{len(extra)}.csv"
        code = main(["sweep", str(msd_ssp), "--vary", "spring.k=3,5", "--metric", "x_end=last(mass.x)",
                     "--serial", "--quiet", "-o", str(out), *extra])
        assert code == 0, capsys.readouterr().err
        rows[len(extra)] = {r: v["x_end"] for r, v in _rows(out).items()}
        provenance = json.loads(out.with_name(out.name + ".sweep.json").read_text())
        assert (provenance["unit_loader"], provenance["reuse_units"]) == (("binary", False) if extra
                                                                         else ("auto", True))
    assert rows[0] == rows[3] and len(set(rows[0].values())) == 2
    with pytest.raises(SystemExit) as exited:  # argparse's choices: exit 2 with the allowed loaders
        main(["sweep", str(msd_ssp), "--vary", "spring.k=3,5", "--unit-loader", "fast", "--serial"])
    assert exited.value.code == 2 and "choose from 'auto', 'binary', 'python'" in capsys.readouterr().err


#: every unit of fmus/ once: the SBW units with the rig's sensors, the rehab arm, patient and controller
#: (the *_safe systems run the same units with other parameters)
SYSTEMS = ["sbw_circle_rig", "sbw_slalom", "rehab_2link"]


@pytest.mark.parametrize("name", SYSTEMS)
def test_every_unit_runs_again_on_reset_instances_as_on_new_ones(name):
    # the direct path resets a slave of our shell by restoring the FMU state it was made with: the
    # second run on the kept units (after a first one that moved every state) equals a run on new units
    from cosim.export.systems import resolve_system

    stop = 0.2
    with load_ssp(resolve_system(name + ".ssp")) as system, UnitPool(system, "python") as pool:
        simulate(system, stop_time=stop / 2, unit_pool=pool)
        again = simulate(system, stop_time=stop, unit_pool=pool)
        fresh = simulate(system, stop_time=stop, unit_loader="python")
        assert pool.counts.created == len(system.components) and pool.counts.reset > 0
    assert _same(again, fresh)
