"""Every system package a test needs is named with its install command in README.md and installed by
.ci/run; a program that misses one fails its test with that command."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from system_packages import LIBRARIES, install_command, require_started

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("library", sorted(LIBRARIES))
def test_readme_and_ci_name_each_system_package(library: str) -> None:
    package, _ = LIBRARIES[library]
    assert install_command(package) in (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    assert f"apt-get install -y -qq {package}" in ci and library.replace(".", r"\.") in ci


def test_a_missing_library_fails_with_its_install_command(tmp_path: Path, monkeypatch) -> None:
    """A real loader failure: a copy of ``true`` that needs a library nobody has."""
    patchelf = shutil.which("patchelf") or str(Path(sys.executable).with_name("patchelf"))
    program = tmp_path / "needs_it"
    shutil.copyfile(shutil.which("true") or "/bin/true", program)
    program.chmod(0o755)
    subprocess.run([patchelf, "--add-needed", "libhaptic_absent.so.1", str(program)], check=True)
    monkeypatch.setitem(LIBRARIES, "libhaptic_absent.so.1", ("haptic-absent1", "this test"))
    proc = subprocess.run([str(program)], capture_output=True, text=True)
    assert proc.returncode != 0
    with pytest.raises(pytest.fail.Exception, match=r"needs the system package haptic-absent1: "
                                                     r"sudo apt-get install -y haptic-absent1"):
        require_started(proc, "needs_it")
