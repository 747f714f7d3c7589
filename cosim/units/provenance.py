"""Where an FMU comes from: the build stamp ``cosim build`` writes, and which loader path a unit takes.

The builder (:mod:`cosim.export.fmu_build`) writes the stamp; the loaders
(:mod:`cosim.units.fmu_unit`, :mod:`cosim.units.direct_unit`) read it here, so
neither loader imports the other for it and the run-time side needs nothing of
the build.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError

if TYPE_CHECKING:
    from .fmu_unit import FmuFile

#: zip comment prefix that marks an FMU/SSP written by this builder
STAMP_PREFIX = b"haptic-cosim-build "

LOADERS = ("auto", "binary", "python")

_SLAVE_MODULE = "slavemodule.txt"


def slave_module_name(fmu: FmuFile) -> str | None:
    """The module a pythonfmu FMU's binary imports, or None when ``fmu`` is no pythonfmu FMU."""
    marker = Path(fmu.unzip_dir) / "resources" / _SLAVE_MODULE
    try:
        lines = marker.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    name = lines[0].strip() if lines else ""
    return name if name.isidentifier() else None


def built_by_this_project(fmu: FmuFile) -> bool:
    """True when ``fmu`` carries the build stamp of ``cosim build`` (and is a pythonfmu FMU)."""
    if fmu.path.is_dir() or slave_module_name(fmu) is None:
        return False
    stamp = read_stamp(fmu.path)
    return bool(stamp) and "hash" in stamp and "unit" in stamp


def choose_direct(fmu: FmuFile, loader: str) -> bool:
    """Whether ``loader`` runs ``fmu`` on the direct path (InputError for an unknown loader)."""
    if loader == "binary":
        return False
    if loader == "auto":
        return built_by_this_project(fmu)
    if loader == "python":
        if slave_module_name(fmu) is None:
            raise InputError(f"{fmu.path}: --unit-loader python needs a pythonfmu FMU "
                             f"(no resources/{_SLAVE_MODULE}); use auto or binary")
        return True
    raise InputError(f"unknown unit loader {loader!r} (choose from {', '.join(LOADERS)})")


def read_stamp(archive: Path) -> dict[str, Any] | None:
    """The build stamp stored in an FMU's / SSP's zip comment, or None."""
    try:
        with zipfile.ZipFile(archive) as zf:
            comment = zf.comment
    except (OSError, zipfile.BadZipFile):
        return None
    if not comment.startswith(STAMP_PREFIX):
        return None
    try:
        return json.loads(comment[len(STAMP_PREFIX) :].decode())
    except (ValueError, UnicodeDecodeError):
        return None
