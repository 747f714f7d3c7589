"""fmu-manipulation-toolbox's ``fmutool -check`` (FMI 2.0 schema and semantic checks) passes on every unit."""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim.export.fmu_build import build_unit, discover_units
from cosim.export.systems import BUILD_DIR

FMUTOOL = Path(sys.executable).parent / "fmutool"


def fmutool_check(fmu: Path) -> subprocess.CompletedProcess[str]:
    assert FMUTOOL.is_file(), "fmutool is missing (pip install -e '.[test]': fmu-manipulation-toolbox)"
    return subprocess.run([str(FMUTOOL), "-input", str(fmu), "-check"], capture_output=True, text=True,
                          timeout=300)


#: ``fmutool -input FMU -check`` for each FMU named, one after the other in one process: the fmutool
#: command's own function (what the ``fmutool`` script calls) with that command line, its exit status
#: and its log between markers.  One interpreter start and one import of the toolbox for every FMU
#: (0.55 CPU-s each) instead of one per FMU.
_CHECK_EACH = """
import sys
from fmu_manipulation_toolbox.cli.fmutool import fmutool
for fmu in sys.argv[1:]:
    for stream in (sys.stdout, sys.stderr):
        print("@@fmutool-begin", file=stream, flush=True)
    sys.argv = ["fmutool", "-input", fmu, "-check"]
    try:
        status = fmutool()
    except SystemExit as exc:
        status = exc.code
    status = 0 if status is None else status if isinstance(status, int) else 1
    for stream in (sys.stdout, sys.stderr):
        print(f"@@fmutool-end {status}", file=stream, flush=True)
"""


def fmutool_checks(fmus: list[Path]) -> list[tuple[int, str]]:
    """(exit status, log) of ``fmutool -input FMU -check`` for each of ``fmus``, in one process."""
    assert FMUTOOL.is_file(), "fmutool is missing (pip install -e '.[test]': fmu-manipulation-toolbox)"
    proc = subprocess.run([sys.executable, "-c", _CHECK_EACH, *map(str, fmus)], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    parts = []
    for stream in (proc.stdout, proc.stderr):
        found = re.findall(r"^@@fmutool-begin\n(.*?)^@@fmutool-end (-?\d+)$", stream,
                           re.MULTILINE | re.DOTALL)
        assert len(found) == len(fmus), stream[-2000:]
        parts.append(found)
    return [(int(out_status), out + err) for (out, out_status), (err, _) in zip(*parts, strict=True)]


@pytest.fixture(scope="module")
def unit_checks() -> dict[str, tuple[int, str]]:
    """fmutool -check of every unit's FMU (build/fmus)."""
    units = sorted(discover_units())
    fmus = [build_unit(discover_units()[unit], BUILD_DIR / "fmus") for unit in units]
    return dict(zip(units, fmutool_checks(fmus), strict=True))


@pytest.mark.parametrize("unit", sorted(discover_units()))
def test_fmutool_check_passes(unit: str, unit_checks: dict[str, tuple[int, str]]) -> None:
    status, log = unit_checks[unit]
    assert status == 0, log
    assert "compliant with FMI-2.0" in log and "No semantic error" in log, log
    assert not re.search(r"^(ERROR|WARNING)", log, re.MULTILINE), log


def test_fmutool_check_catches_a_broken_model_description(tmp_path: Path) -> None:
    """The check can fail: the same FMU without its required guid, as the fmutool command and in a
    row of checks, where it fails alone (the FMU checked before it still passes)."""
    fmu = build_unit(discover_units()["driver"], BUILD_DIR / "fmus")
    broken = tmp_path / "driver.fmu"
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "modelDescription.xml":
                data = re.sub(rb' guid="[^"]*"', b"", data, count=1)
            dst.writestr(item, data)
    proc = fmutool_check(broken)
    assert proc.returncode != 0
    assert "missing required attribute 'guid'" in proc.stdout + proc.stderr
    (good_status, good_log), (status, log) = fmutool_checks([fmu, broken])
    assert good_status == 0 and "missing required attribute" not in good_log, good_log
    assert status == proc.returncode and "missing required attribute 'guid'" in log, log


@pytest.mark.parametrize("unit", sorted(discover_units()))
def test_a_tool_coupling_fmu_says_it_needs_its_tool(unit: str) -> None:
    """It runs on the build machine's Python installation: ``needsExecutionTool="true"`` stays
    (standalone FMUs say false: tests/test_standalone_fmu.py)."""
    from fmpy import read_model_description

    fmu = build_unit(discover_units()[unit], BUILD_DIR / "fmus")
    assert read_model_description(str(fmu)).coSimulation.needsExecutionTool is True
