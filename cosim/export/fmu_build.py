"""Build the units of ``fmus/`` into FMI 2.0 co-simulation FMUs with pythonfmu.

Staging.  Every FMU gets the part of the ``fmus`` package it needs, under a package
name of its own, so that many Python FMUs can share one interpreter:

* the bundle holds the top-level modules of ``fmus/`` (``shell.py`` ...), the unit's own
  folder, and every shared package (``sbw_common``) or other unit folder the unit imports,
  found transitively from its relative imports (``from ..sbw_common.tables import X``), so a
  change in code a unit does not use does not rebuild it.  Data files go along,
  ``__pycache__`` and ``tests`` folders do not.  Code a unit reaches only dynamically
  (``importlib``) is not seen: import shared code with a relative ``from`` import;
* a unit folder outside ``fmus/`` (test units, ``tests/units/<name>``) is bundled as a
  sub-package of that copy, so its ``from ..shell import ShellSlave`` resolves;
* the bundle is staged as package ``_hc_<unit>_<hash8>``, where ``hash8`` comes from the
  bundled content, with an entry script ``hc_<unit>_<hash8>.py`` that imports the class.

Build.  pythonfmu builds the FMU from the entry script; then the model description is
completed from the unit's ``VARIABLES`` (:mod:`cosim.export.model_description`), the Linux binary
is linked to libpython and an interpreter shim so that a C host needs no preloading
(:mod:`cosim.export.libpython_link`), and the archive is rewritten with sorted members and fixed time
stamps.  The content hash is stored as the zip comment (``haptic-cosim-build <json>``):
:func:`build_unit` skips a unit whose FMU already carries the current hash.

Standalone (``build_unit(..., standalone=True)``, ``cosim build --standalone``).  The FMU also
carries the CPython runtime and numpy (:mod:`cosim.export.standalone_runtime`), its binary is linked to
that libpython and a shim that points the interpreter at the FMU's own ``resources/python``
(:func:`cosim.export.libpython_link.link_standalone_members`), and its entry script names no path of
the build machine.  The runtime is compressed once per process and every unit's archive starts
from it.  The mode is part of the content hash.
"""

from __future__ import annotations

import ast
import contextlib
import hashlib
import importlib
import json
import logging
import os
import shutil
import sys
import tempfile
import threading
import uuid
import warnings
import zipfile
from collections import deque
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..units import fmu_bytecode
from ..units.provenance import read_stamp, record_built
from .deterministic_zip import write_deterministic_zip
from .libpython_link import LinkError, link_fmu_members, link_signature, link_standalone_members

log = logging.getLogger(__name__)

#: the repository's ``fmus`` package (the units)
FMUS_DIR = Path(__file__).resolve().parents[2] / "fmus"
#: bump when the staging/patching changes in a way that must rebuild every FMU
BUILDER_REVISION = "3"
_GUID_NAMESPACE = uuid.UUID("5b0e7f5c-6a0b-4c59-9a53-1f0d8e4c2a11")
#: building imports the staged unit and edits sys.path / sys.modules: one build at a time
_BUILD_LOCK = threading.RLock()
_SKIP_DIRS = {"__pycache__", "tests", ".pytest_cache", ".ruff_cache"}
_SKIP_SUFFIXES = {".pyc", ".pyo", ".fmu", ".ssp"}


class BuildError(InputError):
    """A unit cannot be built (bad folder, bad VARIABLES, pythonfmu failure)."""


@dataclass(frozen=True)
class Bundle:
    """What goes into one FMU: archive path inside the package -> source file."""

    unit: str
    files: dict[str, Path]
    content_hash: str

    @property
    def package(self) -> str:
        return f"_hc_{self.unit}_{self.content_hash[:8]}"

    @property
    def entry_module(self) -> str:
        return f"hc_{self.unit}_{self.content_hash[:8]}"


# -- discovering units ---------------------------------------------------------
def is_unit_dir(path: Path) -> bool:
    return path.is_dir() and (path / "fmu.py").is_file()


def discover_units(fmus_dir: Path = FMUS_DIR) -> dict[str, Path]:
    """Every unit of ``fmus/`` (a sub-folder with an ``fmu.py``), by name."""
    return {p.name: p for p in sorted(fmus_dir.iterdir()) if is_unit_dir(p) and p.name.isidentifier()}


def _package_files(folder: Path, prefix: str) -> dict[str, Path]:
    files: dict[str, Path] = {}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        if any(part in _SKIP_DIRS or part.startswith(".") for part in rel.parts):
            continue
        if path.is_file() and path.suffix not in _SKIP_SUFFIXES:
            files[f"{prefix}{rel.as_posix()}"] = path
    return files


#: (file, package parts) -> (size, mtime_ns, import targets): every resolve of a bundled system
#: checks each unit's bundle, and parsing the same shared modules again for every unit cost
#: 0.3 s of a ``cosim run``'s start-up
_IMPORT_TARGETS: dict[tuple[str, tuple[str, ...]], tuple[int, int, frozenset[str]]] = {}


def _relative_import_targets(py_file: Path, package_parts: Sequence[str]) -> set[str]:
    """First component (below the bundle root) of every relative import leaving the unit."""
    st = py_file.stat()
    key = (str(py_file), tuple(package_parts))
    known = _IMPORT_TARGETS.get(key)
    if known is not None and known[:2] == (st.st_size, st.st_mtime_ns):
        return set(known[2])
    # across processes: by the file's content (a file whose scan failed is scanned again, and fails)
    source = py_file.read_bytes()
    entry = "imports-" + hashlib.sha256(repr(tuple(package_parts)).encode() + b"\0" + source).hexdigest()
    stored = fmu_bytecode.read_entry(entry)
    try:
        targets = set(json.loads(stored)) if stored is not None else None
    except (ValueError, TypeError):
        targets = None
    if targets is None:
        targets = _parse_import_targets(py_file, package_parts)
        fmu_bytecode.write_entry(entry, json.dumps(sorted(targets)).encode())
    _IMPORT_TARGETS[key] = (st.st_size, st.st_mtime_ns, frozenset(targets))
    return targets


#: the fields of a node that hold statements (bodies, branches, handlers, match cases)
_BLOCK_FIELDS = frozenset(("body", "orelse", "finalbody", "handlers", "cases"))


def _statements(tree: ast.AST) -> Iterable[ast.AST]:
    """The statements of ``tree`` (with their handlers and match cases) in the order ``ast.walk``
    visits them, without descending into expressions: imports are statements, and a walk over every
    expression node cost most of the up-to-date check that every ``cosim run`` of a bundled system
    makes."""
    queue = deque([tree])
    while queue:
        node = queue.popleft()
        yield node
        for name in node._fields:
            if name in _BLOCK_FIELDS:
                block = getattr(node, name, None)
                if isinstance(block, list):
                    queue.extend(block)


def _parse_import_targets(py_file: Path, package_parts: Sequence[str]) -> set[str]:
    try:
        tree = ast.parse(py_file.read_text(encoding="utf-8"), filename=str(py_file))
    except SyntaxError as exc:
        raise BuildError(f"{py_file}: syntax error: {exc}") from None
    targets: set[str] = set()
    for node in _statements(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0:
                top = (node.module or "").split(".")[0]
                if top in ("fmus", "cosim", "hil"):
                    raise BuildError(
                        f"{py_file}:{node.lineno}: absolute import of {node.module!r}; units use "
                        "relative imports only (the package is renamed in every FMU)"
                    )
                continue
            if node.level > len(package_parts):
                raise BuildError(f"{py_file}:{node.lineno}: relative import beyond the fmus package")
            base = list(package_parts[: len(package_parts) - node.level + 1])
            if node.module:
                names = [base + node.module.split(".")]
            else:
                names = [base + [alias.name] for alias in node.names]
            for parts in names:
                if len(parts) >= 2:
                    targets.add(parts[1])
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] in ("fmus", "cosim", "hil"):
                    raise BuildError(f"{py_file}:{node.lineno}: import of {alias.name!r} inside a unit")
    return targets


def collect_bundle(unit_dir: Path, fmus_dir: Path = FMUS_DIR, *, standalone: bool = False) -> Bundle:
    """The files one unit's FMU bundles, and their content hash (which depends on the mode)."""
    unit_dir = Path(unit_dir).resolve()
    fmus_dir = Path(fmus_dir).resolve()
    unit = unit_dir.name
    if not is_unit_dir(unit_dir):
        raise BuildError(f"{unit_dir}: not a unit folder (no fmu.py)")
    if not unit.isidentifier():
        raise BuildError(f"{unit_dir}: unit name {unit!r} is not a Python identifier")
    inside = unit_dir.parent == fmus_dir
    if not inside and unit in discover_units(fmus_dir):
        raise BuildError(f"{unit_dir}: a unit named {unit!r} already exists in {fmus_dir}")

    # folders a relative import can reach: units and shared packages of fmus/ (and, for a unit
    # outside fmus/, its sibling unit folders, staged next to it)
    reachable: dict[str, Path] = {}
    for path in sorted(fmus_dir.iterdir()):
        if path.is_dir() and path.name not in _SKIP_DIRS and not path.name.startswith("."):
            if is_unit_dir(path) or (path / "__init__.py").is_file():
                reachable[path.name] = path
    if not inside:
        for name, path in discover_units(unit_dir.parent).items():
            reachable.setdefault(name, path)

    # top-level modules (shell.py ...) always; then the unit and, transitively, every unit
    # or shared package it imports relatively (``from ..sbw_common.tables import X``)
    files: dict[str, Path] = {}
    for path in sorted(fmus_dir.iterdir()):
        if path.is_file() and path.suffix not in _SKIP_SUFFIXES and not path.name.startswith("."):
            files[path.name] = path
    wanted = [unit_dir] + [
        reachable[t]
        for py in sorted(p for p in fmus_dir.glob("*.py"))
        for t in _relative_import_targets(py, ["fmus"])
        if t in reachable
    ]
    seen: set[str] = set()
    while wanted:
        folder = wanted.pop()
        if folder.name in seen:
            continue
        seen.add(folder.name)
        files.update(_package_files(folder, f"{folder.name}/"))
        for py in sorted(folder.rglob("*.py")):
            if any(part in _SKIP_DIRS for part in py.relative_to(folder).parts):
                continue
            parts = ["fmus", folder.name, *py.relative_to(folder).parent.parts]
            for target in _relative_import_targets(py, parts):
                if target in reachable and target not in seen:
                    wanted.append(reachable[target])
    if f"{unit}/__init__.py" not in files:
        files[f"{unit}/__init__.py"] = Path(os.devnull)

    digest = hashlib.sha256()
    digest.update(f"builder {BUILDER_REVISION} pythonfmu {_pythonfmu_version()}\n".encode())
    digest.update(_builder_source_digest())
    if standalone:
        from .standalone_runtime import runtime_signature

        digest.update(f"standalone {runtime_signature()}\n".encode())
    else:
        digest.update(link_signature().encode())
    for arcname in sorted(files):
        digest.update(arcname.encode() + b"\0")
        digest.update(hashlib.sha256(files[arcname].read_bytes()).digest())
    return Bundle(unit=unit, files=files, content_hash=digest.hexdigest())


def _pythonfmu_version() -> str:
    from pythonfmu import __version__

    return str(__version__)


def _builder_source_digest() -> bytes:
    """The builder's own sources: a change in the patcher rebuilds every FMU."""
    here = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for name in ("fmu_build.py", "deterministic_zip.py", "model_description.py", "libpython_link.py",
                 "standalone_runtime.py", "../units/provenance.py", "../si_units.py"):
        digest.update((here / name).read_bytes())
    return digest.digest()


# -- building --------------------------------------------------------------------
# pythonfmu 0.7's fmi2Instantiate (findClass in pythonfmu-export's SlaveInstance.cpp) imports
# this script's module, takes its dict with PyModule_GetDict (a *borrowed* reference), runs the
# script again with PyEval_EvalCode(code, module_dict, fresh_locals) and then Py_DECREFs the
# module dict: one reference too few per fmi2Instantiate, for every instance of every FMU.
# The only exact compensation is one reference nobody owns, taken in that PyEval_EvalCode
# run (the one where locals() is not globals(); the import's own run is not followed by a
# DECREF).  Storing the dict in a container (the former workaround: a list inside the dict)
# does not compensate: the container gives its references back when it is freed, at the
# latest when the interpreter clears the module at exit, and the dict is then freed while the
# module still points at it (a use-after-free; glibc's "free(): corrupted unsorted chunks").
# ctypes.pythonapi resolves Py_IncRef in the process's global scope, where a Python host has
# libpython and where libhc_pyinit.so puts it in a C host; libpython's soname is the fallback.
_DICT_REF_FIX = (
    "# pythonfmu 0.7's fmi2Instantiate re-runs this file with the module's dict as globals and a\n"
    "# fresh locals dict, then Py_DECREFs the module dict (a borrowed reference).  Give that run\n"
    "# one reference nobody owns, so the dict outlives the module (see cosim/export/fmu_build.py).\n"
    "if locals() is not globals():\n"
    "    import ctypes as _ctypes\n\n"
    "    _prototype = _ctypes.PYFUNCTYPE(None, _ctypes.py_object)\n"
    "    try:\n"
    "        _incref = _prototype((\"Py_IncRef\", _ctypes.pythonapi))\n"
    "    except AttributeError:  # libpython loaded privately (RTLD_LOCAL) by a C host\n"
    "        import sysconfig as _sysconfig\n\n"
    "        _libpython = _ctypes.PyDLL(_sysconfig.get_config_var(\"INSTSONAME\"))\n"
    "        _incref = _prototype((\"Py_IncRef\", _libpython))\n"
    "    _incref(globals())\n"
)


def _standalone_entry_script(bundle: Bundle, libpython_soname: str) -> str:
    """The entry script of a standalone FMU: no build-machine path in it."""
    from .standalone_runtime import SITE_PACKAGES

    fix = _DICT_REF_FIX.replace(
        "        import sysconfig as _sysconfig\n\n"
        "        _libpython = _ctypes.PyDLL(_sysconfig.get_config_var(\"INSTSONAME\"))\n",
        f"        _libpython = _ctypes.PyDLL({libpython_soname!r})\n",
    )
    assert fix != _DICT_REF_FIX
    version = tuple(sys.version_info[:2])
    return (
        f'"""pythonfmu entry script of unit {bundle.unit} (generated by cosim build --standalone)."""\n'
        "import importlib.util as _util\n"
        "import os as _os\n"
        "import sys as _sys\n\n"
        f"{fix}\n"
        "# In a C host the interpreter runs from this FMU's resources/python (numpy included).  In a\n"
        "# Python host (same CPython minor version) without numpy, this FMU's numpy serves.\n"
        f'if _util.find_spec("numpy") is None and tuple(_sys.version_info[:2]) == {version!r}:\n'
        "    _sys.path.append(_os.path.join(_os.path.dirname(_os.path.abspath(__file__)), "
        f"{str(Path(SITE_PACKAGES).relative_to('resources'))!r}))\n\n"
        f"from {bundle.package}.{bundle.unit}.fmu import {bundle.unit}  # noqa: E402,F401\n"
    )


def _entry_script(bundle: Bundle) -> str:
    site_dirs = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    return (
        f'"""pythonfmu entry script of unit {bundle.unit} (generated by cosim build)."""\n'
        "import importlib.util as _util\n"
        "import sys as _sys\n\n"
        f"{_DICT_REF_FIX}\n"
        "# A non-Python host starts an embedded interpreter that sees only its base installation:\n"
        "# when numpy is not importable there, fall back to the site-packages of the build.\n"
        f"_BUILD_SITE_PACKAGES = {site_dirs!r}\n"
        'if _util.find_spec("numpy") is None:\n'
        "    _sys.path.extend(p for p in _BUILD_SITE_PACKAGES if p not in _sys.path)\n\n"
        f"from {bundle.package}.{bundle.unit}.fmu import {bundle.unit}  # noqa: E402,F401\n"
    )


def _stage(bundle: Bundle, stage_dir: Path, entry_text: str) -> tuple[Path, Path]:
    package_dir = stage_dir / bundle.package
    for arcname, source in bundle.files.items():
        target = package_dir / arcname
        target.parent.mkdir(parents=True, exist_ok=True)
        if source == Path(os.devnull):
            target.write_text("")
        else:
            shutil.copyfile(source, target)
    entry = stage_dir / f"{bundle.entry_module}.py"
    entry.write_text(entry_text)
    return entry, package_dir


def _forget_modules(prefixes: Iterable[str]) -> None:
    prefixes = tuple(prefixes)
    for name in [m for m in sys.modules if m.startswith(prefixes)]:
        del sys.modules[name]


def _variables_of(bundle: Bundle, unit_dir: Path) -> tuple[Any, tuple[Any, ...]]:
    """Import the staged unit module (from the staging dir on sys.path) and read its class."""
    try:
        module = importlib.import_module(f"{bundle.package}.{bundle.unit}.fmu")
    except Exception as exc:  # the unit's own import error, whatever it is
        raise BuildError(f"{unit_dir}/fmu.py cannot be imported: {exc!r}") from exc
    cls = getattr(module, bundle.unit, None)
    if cls is None:
        raise BuildError(f"{bundle.unit}/fmu.py defines no class named {bundle.unit!r}")
    variables = tuple(getattr(cls, "VARIABLES", ()))
    if not variables:
        raise BuildError(f"{bundle.unit}: class {bundle.unit} declares no VARIABLES")
    return cls, variables


def fmu_state_options(cls: Any, resources: Path) -> dict[str, bool]:
    """``canGetAndSetFMUstate`` / ``canSerializeFMUstate`` for a unit class: declared only if true.

    A class may opt out with ``CAN_GET_AND_SET_FMU_STATE = False`` or
    ``CAN_SERIALIZE_FMU_STATE = False``.  Otherwise a probe instance (default parameters, one
    step of the default experiment with the inputs at their start values) must get its state,
    and pickle and unpickle it; what fails is declared false, with a warning naming the cause.
    """
    can_get_set = bool(getattr(cls, "CAN_GET_AND_SET_FMU_STATE", True))
    can_serialize = can_get_set and bool(getattr(cls, "CAN_SERIALIZE_FMU_STATE", True))
    if can_get_set:
        step = float((getattr(cls, "DEFAULT_EXPERIMENT", None) or (0.0, 1.0, 1e-3))[2])
        stage = "instantiate"
        try:
            probe = cls(instance_name="state_probe", resources=str(resources))
            stage = "initialize"
            probe.setup_experiment(0.0, None, None)
            probe.enter_initialization_mode()
            probe.exit_initialization_mode()
            stage = "step"
            probe.do_step(0.0, step)
            stage = "get the FMU state"
            state = probe._get_fmu_state()
            probe._set_fmu_state(state)
            if can_serialize:
                stage = "serialize the FMU state"
                probe._fmu_state_from_bytes(probe._fmu_state_to_bytes(state))
        except Exception as exc:  # whatever the unit's code raises
            if stage == "serialize the FMU state":
                can_serialize = False
            else:
                can_get_set = can_serialize = False
            warnings.warn(f"unit {cls.__name__}: cannot {stage} ({exc!r}); declaring "
                          f"canGetAndSetFMUstate={str(can_get_set).lower()}, "
                          f"canSerializeFMUstate={str(can_serialize).lower()}", RuntimeWarning, stacklevel=3)
    return {"canGetAndSetFMUstate": can_get_set, "canSerializeFMUstate": can_serialize}


def fmu_path(unit: str, out_dir: Path) -> Path:
    return Path(out_dir) / f"{unit}.fmu"


def is_up_to_date(
    unit_dir: Path, out_dir: Path, fmus_dir: Path = FMUS_DIR, *, standalone: bool = False
) -> bool:
    bundle = collect_bundle(unit_dir, fmus_dir, standalone=standalone)
    stamp = read_stamp(fmu_path(bundle.unit, out_dir))
    return bool(stamp) and stamp.get("hash") == bundle.content_hash


def build_unit(
    unit_dir: Path | str,
    out_dir: Path | str,
    *,
    force: bool = False,
    fmus_dir: Path | str = FMUS_DIR,
    validate: bool = True,
    standalone: bool = False,
    bundle: Bundle | None = None,
) -> Path:
    """Build ``unit_dir`` (``fmus/<unit>`` or a test unit folder) into ``out_dir/<unit>.fmu``.

    ``standalone``: the FMU carries the CPython runtime and numpy (:mod:`cosim.export.standalone_runtime`)
    and runs in a host with no Python installed.

    Skips the build when the FMU there already carries the current content hash (unless
    ``force``).  Returns the FMU path.  Raises :class:`BuildError` on any problem.
    Thread-safe (builds are serialised); processes may build into the same folder (the FMU is
    replaced atomically).  ``bundle``: ``collect_bundle(unit_dir, fmus_dir, standalone=...)`` if the
    caller has it already (the up-to-date check of a system hashes each unit's files once).
    """
    with _BUILD_LOCK, _folder_lock(Path(out_dir), Path(unit_dir).name):
        return _build_unit(Path(unit_dir), Path(out_dir), Path(fmus_dir), force=force, validate=validate,
                           standalone=standalone, bundle=bundle)


@contextlib.contextmanager
def _folder_lock(out_dir: Path, unit: str) -> Iterator[None]:
    """One build of ``unit`` into ``out_dir`` at a time across processes (test workers, parallel
    ``cosim run``s): the second waits for the first, then finds the FMU up to date instead of building
    it again.  Without a writable folder there is no lock (the build itself then says why it fails)."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(out_dir / f".{unit}.build.lock", os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        yield
        return
    try:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _build_unit(unit_dir: Path, out_dir: Path, fmus_dir: Path, *, force: bool, validate: bool,
                standalone: bool, bundle: Bundle | None = None) -> Path:
    if bundle is None:
        bundle = collect_bundle(unit_dir, fmus_dir, standalone=standalone)
    dest = fmu_path(bundle.unit, out_dir)
    stamp = read_stamp(dest)
    if not force and stamp and stamp.get("hash") == bundle.content_hash:
        _record(dest)  # built before the registry existed, or the registry was removed
        return dest
    from pythonfmu.builder import FmuBuilder  # only when building (the up-to-date check is every run's)

    with tempfile.TemporaryDirectory(prefix=f"hc_build_{bundle.unit}_") as tmp:
        stage_dir = Path(tmp) / "stage"
        stage_dir.mkdir()
        raw_dir = Path(tmp) / "raw"
        runtime = None
        if standalone:
            from .standalone_runtime import RuntimeBuildError, build_runtime

            try:
                runtime = build_runtime()
            except RuntimeBuildError as exc:
                raise BuildError(f"unit {bundle.unit}: {exc}") from None
            entry_text = _standalone_entry_script(bundle, runtime.libpython_soname)
        else:
            entry_text = _entry_script(bundle)
        entry, package_dir = _stage(bundle, stage_dir, entry_text)
        saved_path = list(sys.path)
        # an earlier run of this very unit in this process (the direct loader, or a host's embedded
        # interpreter in it) left its package in sys.modules, pointing into an extraction that may be
        # gone: import the staged copy, not that one
        _forget_modules((bundle.package, bundle.entry_module))
        try:
            sys.path.insert(0, str(stage_dir))
            cls, variables = _variables_of(bundle, unit_dir)
            state_options = fmu_state_options(cls, package_dir)
            try:
                raw_fmu = FmuBuilder.build_FMU(
                    entry,
                    dest=raw_dir,
                    project_files=[package_dir],
                    **state_options,
                )
            except Exception as exc:  # pythonfmu raises anything the unit's import raises
                raise BuildError(f"{unit_dir}: pythonfmu could not build the unit: {exc!r}") from exc
            sys.path[:] = saved_path
            members = _finish_members(Path(raw_fmu), bundle, cls, variables, state_options, runtime)
        finally:
            sys.path[:] = saved_path
            _forget_modules((bundle.package, bundle.entry_module))
        importlib.invalidate_caches()
    new_stamp: dict[str, Any] = {"hash": bundle.content_hash, "unit": bundle.unit}
    if standalone:
        new_stamp["standalone"] = True
    write_deterministic_zip(dest, members, new_stamp, base=runtime.archive() if runtime else None)
    if validate:
        problems = validate_fmu(dest)
        if problems:
            dest.unlink()
            raise BuildError(f"{dest}: fmpy validation failed: " + "; ".join(problems))
    _record(dest)
    return dest


def _record(fmu: Path) -> None:
    """The FMU's SHA-256 into this checkout's build registry: what lets ``cosim run`` take the
    direct path for it (:mod:`cosim.units.provenance`; the zip comment's stamp does not)."""
    digest = hashlib.sha256()
    with open(fmu, "rb") as f:
        while chunk := f.read(1 << 20):
            digest.update(chunk)
    record_built(digest.hexdigest())


def _finish_members(
    raw_fmu: Path, bundle: Bundle, cls: Any, variables: tuple[Any, ...], state_options: dict[str, bool],
    runtime: Any = None,
) -> dict[str, bytes]:
    with zipfile.ZipFile(raw_fmu) as zf:
        members = {info.filename: zf.read(info) for info in zf.infolist() if not info.is_dir()}
    members = {
        name: data
        for name, data in members.items()
        if "__pycache__" not in name and not name.endswith((".pyc", ".pyo"))
    }
    # only when building (the up-to-date check, every run's, does not need the patcher)
    from .model_description import ModelDescriptionError, patch_model_description

    guid = "{" + str(uuid.uuid5(_GUID_NAMESPACE, bundle.content_hash)) + "}"
    experiment = getattr(cls, "DEFAULT_EXPERIMENT", None)
    try:
        members["modelDescription.xml"] = patch_model_description(
            members["modelDescription.xml"],
            variables,
            guid=guid,
            default_experiment=tuple(experiment) if experiment else None,
            description=getattr(cls, "description", None),
            generation_tool=f"PythonFMU {_pythonfmu_version()} + haptic-cosim build {BUILDER_REVISION}",
            # a standalone FMU carries its interpreter: it needs no tool (PyFMI refuses an FMU that says
            # it does); a tool-coupling FMU needs the build's Python installation, and says so
            cosimulation_options={**state_options, "needsExecutionTool": runtime is None},
        )
    except ModelDescriptionError as exc:
        raise BuildError(f"unit {bundle.unit}: {exc}") from None
    try:
        if runtime is None:
            note = link_fmu_members(members)
        else:
            from .standalone_runtime import HOME, libpython_file

            note = link_standalone_members(members, runtime.libpython_soname, libpython_file()[1], HOME)
    except LinkError as exc:
        raise BuildError(f"unit {bundle.unit}: {exc}") from None
    log.debug("%s: %s", bundle.unit, note)
    return members


def validate_fmu(path: Path) -> list[str]:
    """fmpy's validation of an FMU (schema, variables, model structure, units)."""
    from fmpy.validation import validate_fmu as fmpy_validate

    return list(fmpy_validate(str(path)))


def build_all(
    out_dir: Path | str,
    units: Sequence[str] | None = None,
    *,
    force: bool = False,
    fmus_dir: Path | str = FMUS_DIR,
    standalone: bool = False,
) -> dict[str, tuple[Path, bool]]:
    """Build every unit of ``fmus/`` (or those named) into ``out_dir``.

    Returns ``{unit: (fmu_path, rebuilt)}``.
    """
    available = discover_units(Path(fmus_dir))
    names = list(available) if units is None else list(units)
    unknown = [n for n in names if n not in available]
    if unknown:
        raise BuildError(f"unknown unit(s) {', '.join(unknown)}; units in {fmus_dir}: {', '.join(available)}")
    results: dict[str, tuple[Path, bool]] = {}
    for name in names:
        fresh = not force and is_up_to_date(available[name], Path(out_dir), Path(fmus_dir),
                                            standalone=standalone)
        path = build_unit(available[name], out_dir, force=force, fmus_dir=fmus_dir, standalone=standalone)
        results[name] = (path, not fresh)
    return results


def unit_content_hash(unit: str, fmus_dir: Path | str = FMUS_DIR) -> str:
    """Content hash a fresh FMU of ``unit`` carries (used for SSP staleness)."""
    units = discover_units(Path(fmus_dir))
    if unit not in units:
        raise BuildError(f"unknown unit {unit!r} (no {Path(fmus_dir) / unit / 'fmu.py'})")
    return collect_bundle(units[unit], Path(fmus_dir)).content_hash


def member_bytes(archive: Path, name: str) -> bytes:
    with zipfile.ZipFile(archive) as zf:
        return zf.read(name)


def _main(argv: Sequence[str] | None = None) -> int:  # pragma: no cover - debugging aid
    import argparse

    parser = argparse.ArgumentParser(description="build one unit folder into an FMU")
    parser.add_argument("unit_dir")
    parser.add_argument("out_dir")
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args(argv)
    print(build_unit(args.unit_dir, args.out_dir, force=args.force))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(_main())
