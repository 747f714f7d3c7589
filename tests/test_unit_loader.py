"""The unit loaders: the direct path to our pythonfmu FMUs against their binaries.

* every bundled system gives bit-identical trajectories of every output on the
  ``python`` (direct) and the ``binary`` path, and ``auto`` takes the direct path;
* ``auto`` takes the direct path only for FMUs that carry our build stamp and are
  pythonfmu FMUs; an FMU without the stamp, or unpacked into a folder, runs through
  its binary; ``python`` refuses an FMU that is no pythonfmu FMU;
* a run that fails fails the same way on both paths (the same message: the unit, the
  variable and the time).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.errors import InputError, SimulationError
from cosim.export.fmu_build import build_unit, read_stamp
from cosim.export.systems import resolve_system
from cosim.simulation import simulate
from cosim.units.direct_unit import DirectFmuUnit, choose_direct, make_fmu_unit
from cosim.units.fmu_unit import FmuFile, FmuUnit

ROOT = Path(__file__).resolve().parent.parent
SYSTEMS = sorted(p.stem for p in (ROOT / "systems").glob("*.toml"))
#: simulated time per system: long enough for every unit to leave its initial state
STOP = {"rehab_2link": 1.0, "rehab_3link": 1.0}


def _run(system: str, loader: str, tmp_path: Path):
    return simulate(resolve_system(system + ".ssp"), stop_time=STOP.get(system, 0.5),
                    output=tmp_path / f"{system}_{loader}.csv", unit_loader=loader)


@pytest.mark.parametrize("system", SYSTEMS)
def test_direct_path_is_bit_identical_to_the_binary(system: str, tmp_path: Path) -> None:
    binary = _run(system, "binary", tmp_path)
    direct = _run(system, "python", tmp_path)
    assert binary.names == direct.names and len(binary.names) > 5
    assert np.array_equal(binary.time, direct.time)
    moving = 0
    for name in binary.names:
        assert np.array_equal(binary[name], direct[name]), name
        moving += bool(np.ptp(binary[name]) > 0)
    assert moving > 3  # the comparison is of trajectories, not of constants
    # the CSVs are byte-identical too (17 significant digits)
    csv = {loader: (tmp_path / f"{system}_{loader}.csv").read_bytes() for loader in ("binary", "python")}
    assert csv["binary"] == csv["python"]


@pytest.fixture(scope="module")
def mrac_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_unit(ROOT / "fmus" / "mrac", tmp_path_factory.mktemp("fmus"))


def _rewrite(src: Path, dest: Path, *, comment: bytes | None = None, drop: str | None = None) -> Path:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dest, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if drop is not None and info.filename.endswith(drop):
                continue
            zout.writestr(info, zin.read(info))
        zout.comment = zin.comment if comment is None else comment
    return dest


def test_auto_takes_the_direct_path_only_for_stamped_pythonfmu_fmus(mrac_fmu: Path, tmp_path: Path) -> None:
    assert read_stamp(mrac_fmu) is not None
    ours = FmuFile(mrac_fmu)
    assert choose_direct(ours, "auto") and not choose_direct(ours, "binary")
    assert isinstance(make_fmu_unit("m", ours, "auto"), DirectFmuUnit)
    assert isinstance(make_fmu_unit("m", ours, "binary"), FmuUnit)

    unstamped = FmuFile(_rewrite(mrac_fmu, tmp_path / "unstamped.fmu", comment=b""))
    assert not choose_direct(unstamped, "auto")
    assert choose_direct(unstamped, "python")  # still a pythonfmu FMU: the user may insist

    folder = tmp_path / "unpacked"
    shutil.unpack_archive(str(mrac_fmu), folder, "zip")
    assert not choose_direct(FmuFile(folder), "auto")

    foreign = FmuFile(_rewrite(mrac_fmu, tmp_path / "foreign.fmu", drop="slavemodule.txt"))
    assert not choose_direct(foreign, "auto")
    with pytest.raises(InputError, match="needs a pythonfmu FMU"):
        choose_direct(foreign, "python")
    with pytest.raises(InputError, match="unknown unit loader"):
        choose_direct(ours, "fast")


def test_a_failing_unit_fails_alike_on_both_paths(tmp_path: Path) -> None:
    ssp = resolve_system("sbw_circle.ssp")
    errors = {}
    for loader in ("binary", "python"):
        with pytest.raises(SimulationError) as info:
            # a start the loop cannot survive: the plant's state near overflow
            simulate(ssp, stop_time=0.2, output=tmp_path / f"{loader}.csv", unit_loader=loader,
                     set_values={"sbw_plant.dtheta_2_0": 1e308, "sbw_plant.theta_2_0": 1e308})
        errors[loader] = str(info.value)
    # the same error, word for word: the unit, the variable and the time (an output overflowing)
    assert errors["binary"] == errors["python"]
    assert errors["binary"].startswith("unit '") and " at t=" in errors["binary"]


def test_cli_option(tmp_path: Path) -> None:
    cmd = [sys.executable, "-m", "cosim", "run", "sbw_circle.ssp", "--stop-time", "0.05", "--quiet",
           "--no-metrics", "--unit-loader"]
    ok = subprocess.run(cmd + ["binary", "-o", str(tmp_path / "b.csv")], capture_output=True, text=True,
                        cwd=ROOT)
    assert ok.returncode == 0, ok.stderr
    bad = subprocess.run(cmd + ["fast"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "invalid choice" in bad.stderr and "Traceback" not in bad.stderr
