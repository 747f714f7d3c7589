"""Where an FMU comes from: the build stamp, the registry of what this checkout built, and which
loader path a unit takes.

The builder (:mod:`cosim.export.fmu_build`) writes the stamp into the zip comment and records the
SHA-256 of every FMU it writes (or finds up to date) in the *build registry*
(:func:`record_built`): one empty file per digest in ``build/built_fmus/`` of this checkout
(``HAPTIC_COSIM_BUILD_REGISTRY`` names another folder).  The loaders
(:mod:`cosim.units.fmu_unit`, :mod:`cosim.units.direct_unit`) read both here, so neither loader
imports the other for it and the run-time side needs nothing of the build.

The stamp says which unit and sources an FMU claims to be built from (it decides whether
``cosim build`` must build again), but a zip comment is text anyone can write; so the direct path
(an FMU's Python run in the master's own interpreter) is taken only for an FMU whose *content* is
what this checkout built: its archive's SHA-256 is in the registry (:func:`built_by_this_project`).
An FMU inside an SSP is stored in it unchanged, so its digest is that of the FMU ``cosim build``
wrote.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any

from ..errors import InputError

#: zip comment prefix that marks an FMU/SSP written by this builder
STAMP_PREFIX = b"haptic-cosim-build "

LOADERS = ("auto", "binary", "python")

_SLAVE_MODULE = "slavemodule.txt"


def slave_module_name(fmu: Any) -> str | None:
    """The module a pythonfmu FMU's binary imports, or None when ``fmu`` is no pythonfmu FMU."""
    marker = Path(fmu.unzip_dir) / "resources" / _SLAVE_MODULE
    try:
        lines = marker.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    name = lines[0].strip() if lines else ""
    return name if name.isidentifier() else None


#: this checkout's build registry (the folder ``cosim build`` builds into, ``build/``, holds it)
DEFAULT_REGISTRY = Path(__file__).resolve().parents[2] / "build" / "built_fmus"
_DIGEST = re.compile(r"[0-9a-f]{64}")


def registry_folder() -> Path:
    """The build registry: ``$HAPTIC_COSIM_BUILD_REGISTRY``, else ``build/built_fmus`` of this checkout."""
    named = os.environ.get("HAPTIC_COSIM_BUILD_REGISTRY")
    return Path(named) if named else DEFAULT_REGISTRY


def record_built(digest: str) -> None:
    """Record that this checkout built an FMU of SHA-256 ``digest`` (idempotent; safe for concurrent
    builds: one empty file per digest, created atomically).  A registry that cannot be written (a
    read-only checkout) records nothing: those FMUs then run through their binary."""
    if _DIGEST.fullmatch(digest) is None:
        raise ValueError(f"not a SHA-256 digest: {digest!r}")
    folder = registry_folder()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / digest).touch()
    except OSError:
        pass


def is_recorded(digest: str | None) -> bool:
    """Whether the build registry holds ``digest`` (see :func:`record_built`)."""
    if digest is None or _DIGEST.fullmatch(digest) is None:
        return False
    return (registry_folder() / digest).is_file()


def built_by_this_project(fmu: Any) -> bool:
    """True when ``fmu`` is a pythonfmu FMU whose archive is byte for byte one this checkout's
    ``cosim build`` wrote (its SHA-256 is in the build registry); the build stamp alone is not enough."""
    if fmu.path.is_dir() or slave_module_name(fmu) is None:
        return False
    return is_recorded(getattr(fmu, "digest", None))


def choose_direct(fmu: Any, loader: str) -> bool:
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
