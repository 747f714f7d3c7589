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


@pytest.mark.parametrize("unit", sorted(discover_units()))
def test_fmutool_check_passes(unit: str) -> None:
    fmu = build_unit(discover_units()[unit], BUILD_DIR / "fmus")
    proc = fmutool_check(fmu)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log
    assert "compliant with FMI-2.0" in log and "No semantic error" in log, log
    assert not re.search(r"^(ERROR|WARNING)", log, re.MULTILINE), log


def test_fmutool_check_catches_a_broken_model_description(tmp_path: Path) -> None:
    """The check can fail: the same FMU without its required guid."""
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


@pytest.mark.parametrize("unit", sorted(discover_units()))
def test_a_tool_coupling_fmu_says_it_needs_its_tool(unit: str) -> None:
    """It runs on the build machine's Python installation: ``needsExecutionTool="true"`` stays
    (standalone FMUs say false: tests/test_standalone_fmu.py)."""
    from fmpy import read_model_description

    fmu = build_unit(discover_units()[unit], BUILD_DIR / "fmus")
    assert read_model_description(str(fmu)).coSimulation.needsExecutionTool is True
