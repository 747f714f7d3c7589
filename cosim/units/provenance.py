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
from collections.abc import Iterable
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


def built_by_this_project(fmu: FmuFile) -> bool:
    """True when ``fmu`` is a pythonfmu FMU whose archive is byte for byte one this checkout's
    ``cosim build`` wrote (its SHA-256 is in the build registry); the build stamp alone is not enough."""
    if fmu.path.is_dir() or slave_module_name(fmu) is None:
        return False
    return is_recorded(getattr(fmu, "digest", None))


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


def isolated_instances(system: Any, isolate: str | Iterable[str] | None,
                       replaced: Iterable[str] = ()) -> set[str]:
    """The instances of ``system`` whose FMUs run out of process under ``isolate`` (never one of
    ``replaced``: a rig or stand-in takes its place).

    ``isolate``: None or ``"auto"`` (every FMU this checkout did not build: a third-party FMU),
    ``"all"``, ``"none"``, ``"A,B"`` or a collection of instance names (an unknown name is an
    :class:`~cosim.errors.InputError` naming the components).  Components without an FMU (a Python
    stand-in) always run in-process.
    """
    from .fmu_unit import FmuFile

    skip = set(replaced)
    fmu_components = {name: comp for name, comp in system.components.items()
                      if comp.factory is None and comp.source is not None and name not in skip}
    if isolate is None or isolate == "auto":
        chosen = set()
        for name, comp in fmu_components.items():
            if comp.fmu is None:
                comp.fmu = FmuFile(comp.source)
            if not built_by_this_project(comp.fmu):
                chosen.add(name)
        return chosen
    if isolate == "all":
        return set(fmu_components)
    if isolate == "none":
        return set()
    names = [n.strip() for n in isolate.split(",")] if isinstance(isolate, str) else list(isolate)
    if not names or any(not n for n in names):
        raise InputError(f"--isolate {isolate!r}: name instances (A,B) or choose auto, all or none")
    for name in names:
        if name not in system.components:
            from ..spelling import did_you_mean

            known = ", ".join(sorted(system.components))
            raise InputError(f"--isolate: no component {name!r} in {system.path or system.name}"
                             f"{did_you_mean(name, system.components)} (components: {known})")
        if name not in fmu_components:
            raise InputError(f"--isolate: component {name!r} is no FMU here (a stand-in or the rig takes its "
                             "place): it cannot run in a worker process")
    return set(names)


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
