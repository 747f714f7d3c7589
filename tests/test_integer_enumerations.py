"""``python -m cosim.ssp.integer_enumerations SSP FOLDER``: the SSP for hosts that cannot set an FMI
Enumeration (Ecos, libcosim), as a user runs it (docs/other_tools.md)."""

from __future__ import annotations

import io
import subprocess
import sys
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

from cosim.export.systems import build_system, list_systems


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim.ssp.integer_enumerations", *args],
                          capture_output=True, text=True, timeout=120)


def _variables(fmu: bytes) -> dict[str, tuple[str, str]]:
    with zipfile.ZipFile(io.BytesIO(fmu)) as archive:
        root = ET.fromstring(archive.read("modelDescription.xml"))
    return {sv.get("name", ""): (sv[0].tag, sv.get("valueReference", ""))
            for sv in root.iter("ScalarVariable")}


def test_the_view_declares_the_driver_profile_as_an_integer(tmp_path: Path) -> None:
    ssp, _ = build_system(list_systems()["sbw_slalom"])
    proc = _run(str(ssp), str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    view = Path(proc.stdout.strip())
    assert view == tmp_path / ssp.name and view.is_file()
    with zipfile.ZipFile(ssp) as a, zipfile.ZipFile(view) as b:
        assert sorted(a.namelist()) == sorted(b.namelist())
        name = next(n for n in a.namelist() if n.endswith("driver.fmu"))
        before, after = _variables(a.read(name)), _variables(b.read(name))
        for member in a.namelist():  # the parameter files and the SSDs are the bundled ones
            if not member.endswith(".fmu"):
                assert a.read(member) == b.read(member), member
    assert before["profile"][0] == "Enumeration" and after["profile"] == ("Integer", before["profile"][1])
    assert {k: v for k, v in before.items() if v[0] != "Enumeration"} == \
        {k: v for k, v in after.items() if k in before and before[k][0] != "Enumeration"}


def test_a_missing_ssp_is_one_line_and_exit_2(tmp_path: Path) -> None:
    proc = _run(str(tmp_path / "nope.ssp"), str(tmp_path / "out"))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "nope.ssp" in proc.stderr
    assert "Traceback" not in proc.stderr
