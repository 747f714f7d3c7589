"""The system (Debian) packages the tests need beyond what pip installs, and the command for each.

README.md's prerequisites name each with its command and ``.ci/run`` installs it
(``test_system_packages.py`` checks both).  A program that does not start because a shared
library is missing fails its test with the command that installs it, not with the loader's words.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

#: shared library -> (Debian package, what needs it)
LIBRARIES: dict[str, tuple[str, str]] = {
    "libtbb.so.12": ("libtbb12", "Ecos (ecospy's C++ `ecos` command, the cross-tool tests)"),
}

_MISSING = re.compile(r"error while loading shared libraries: ([^:\s]+): cannot open shared object file")


def install_command(package: str) -> str:
    return f"sudo apt-get install -y {package}"


def require_started(proc: subprocess.CompletedProcess[str], program: str) -> None:
    """Fail the test, naming the install command, if ``program`` could not start for a missing library."""
    if proc.returncode == 0:
        return
    found = _MISSING.search(proc.stderr or "")
    if found and found.group(1) in LIBRARIES:
        package, needed_by = LIBRARIES[found.group(1)]
        pytest.fail(f"{program} does not start: {found.group(1)} is missing; {needed_by} needs the system "
                    f"package {package}: {install_command(package)}", pytrace=False)
    if found:
        pytest.fail(f"{program} does not start: the shared library {found.group(1)} is missing",
                    pytrace=False)
    pytest.fail(f"{program} does not start (exit {proc.returncode}): {proc.stderr.strip()}", pytrace=False)


def ecos_executable(folder: Path) -> Path:
    """ecospy's ``ecos`` command, copied into ``folder`` (outside the wheel's hidden folders, executable)."""
    import importlib.util

    spec = importlib.util.find_spec("ecospy")  # not imported: its library needs libtbb12 in this process
    assert spec is not None and spec.origin, "ecospy is missing (pip install -e '.[test]')"
    exe = folder / "ecos"
    shutil.copyfile(Path(spec.origin).parent / "binaries" / "ecos", exe)
    exe.chmod(0o755)  # the wheel does not always keep the executable bit
    probe = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60)
    require_started(probe, "ecos")
    return exe
