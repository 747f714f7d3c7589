"""An FMI 2.0 co-simulation FMU as a master :class:`~cosim.engine.component.Unit` (via FMPy).

The model description is read once per FMU file and the archive extracted once
(:class:`FmuFile`); every instance (:class:`FmuUnit`) of it loads the same
binary.  Value access goes straight to the ctypes functions FMPy binds, with
value-reference and value arrays preallocated per prepared accessor, so one
macro step costs one ``fmi2SetReal``/``fmi2GetReal`` per unit and direction.

Every failing FMI call raises :class:`~cosim.errors.SimulationError` naming
the instance, the call and the simulation time; a NaN or Inf read from an
output names the variable too.
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import json
import math
import os
import re
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..engine.component import Reader, Unit, Variable, Writer, enumeration_items
from ..errors import InputError, SimulationError
from .elf_check import check_shared_library
from .start_values import typed_start

_STATUS = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}


_EXTRACTED: dict[str, str] = {}
_EXTRACT_ROOT: list[str] = []
_HASHES: dict[tuple[str, int, int], str] = {}


def _content_key(path: Path) -> str:
    """SHA-256 of the FMU file (cached by path, size and mtime): equal FMUs share one extraction,
    wherever they come from (every load of an SSP unpacks its FMUs to a new place)."""
    st = path.stat()
    stamp = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    digest = _HASHES.get(stamp)
    if digest is None:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            while chunk := f.read(1 << 20):
                h.update(chunk)
        digest = _HASHES[stamp] = h.hexdigest()
    return digest


#: members of an FMU the direct unit loader never opens: written when a unit first needs them
#: (:meth:`FmuFile.complete`; the binary loader), checked with the rest at the first extraction
DEFERRED_MEMBERS = ("binaries/",)
#: extraction folders whose :data:`DEFERRED_MEMBERS` are not written yet -> their FMU file
_PARTIAL: dict[str, tuple[Path, str, Path]] = {}


def _extracted(path: Path, complete: bool = False) -> str:
    """The folder ``path`` is extracted to, once per process and FMU file version.

    Every Python FMU imports its bundled package by name into the one shared
    interpreter, and the module stays in ``sys.modules`` (with its
    ``__file__`` pointing into the first extraction) after the FMU instance is
    freed.  Deleting that folder would break a later run of the same FMU in
    the same process (its data files vanish), so extractions are kept until
    the process exits, and reused.

    Unless ``complete``, the members under :data:`DEFERRED_MEMBERS` (the binaries) are left in
    the archive until :func:`_complete` writes them (``complete=True`` does it at once).
    """
    import zipfile

    from ..ssp.archive import extract_safely

    try:
        key = _content_key(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read the FMU ({exc.strerror})") from None
    found = _EXTRACTED.get(key)
    if found is not None and Path(found).is_dir():
        if complete:
            _complete(found)
        return found
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not an FMU (not a zip archive)")
    folder = tempfile.mkdtemp(prefix=path.stem[:40] + "_", dir=extraction_root())
    try:
        # the same bounds as every other archive (size, ratio, members, paths, links)
        deferred = extract_safely(path, Path(folder), defer=() if complete else DEFERRED_MEMBERS)
        if deferred:
            # the archive as it was read, for the deferred members: the file named may change or
            # vanish (an SSP's extraction folder) before a unit needs them; a hard link when the
            # file system allows (checked against the content key when used), else a copy
            kept = Path(folder + ".fmu")
            try:
                os.link(path, kept)
            except OSError:
                shutil.copyfile(path, kept)
            _PARTIAL[folder] = (kept, key, path)
    except BaseException:
        shutil.rmtree(folder, ignore_errors=True)
        Path(folder + ".fmu").unlink(missing_ok=True)
        raise
    _EXTRACTED[key] = folder
    return folder


def extraction_root() -> str:
    """This process's folder for FMU extractions (and out-of-process units' temporary files), made
    when first needed and removed at exit (and by a hard stop)."""
    if not _EXTRACT_ROOT or not Path(_EXTRACT_ROOT[-1]).is_dir():
        # a new root also when the temporary folder the first one lived in was removed (a caller
        # that ran with its own TMPDIR and cleaned it up)
        _EXTRACT_ROOT.append(tempfile.mkdtemp(prefix="cosim_fmus_"))
        atexit.register(shutil.rmtree, _EXTRACT_ROOT[-1], True)
    return _EXTRACT_ROOT[-1]


def _complete(folder: str) -> None:
    """Write the members :func:`_extracted` deferred into ``folder`` (nothing when there are none)."""
    entry = _PARTIAL.get(folder)
    if entry is None:
        return
    from ..ssp.archive import extract_safely

    kept, key, named = entry
    try:
        same = _content_key(kept) == key
    except OSError:
        same = False
    if not same:
        raise InputError(f"{named}: the FMU file changed or vanished after it was read; load it again")
    extract_safely(kept, Path(folder), only=DEFERRED_MEMBERS)
    del _PARTIAL[folder]
    kept.unlink(missing_ok=True)


def _summary(md: Any) -> dict[str, Any]:
    """What a run needs of FMPy's ``ModelDescription`` ``md``: the variables, output dependencies,
    unit definitions, FMI version and co-simulation model identifier (None: no co-simulation)."""
    from .. import si_units as unitlib

    variables = []
    for sv in md.modelVariables:
        unit = sv.unit
        if unit is None and sv.declaredType is not None:
            unit = getattr(sv.declaredType, "unit", None)
        variables.append(Variable(
            name=sv.name,
            value_reference=int(sv.valueReference),
            type=sv.type,
            causality=sv.causality or "local",
            variability=sv.variability or ("continuous" if sv.type == "Real" else "discrete"),
            unit=unit,
            start=typed_start(sv.type, sv.start),
            description=sv.description or "",
            initial=sv.initial,
            items=enumeration_items(sv.declaredType) if sv.type == "Enumeration" else (),
        ))
    dependencies: dict[str, list[str]] | None = None
    outputs = md.outputs or []
    if outputs and all(u.dependencies is not None for u in outputs):
        dependencies = {
            u.variable.name: [d.name for d in u.dependencies if d.causality == "input"] for u in outputs
        }
    elif outputs:
        # some outputs declare dependencies: the others depend on every input
        declared = {u.variable.name: [d.name for d in u.dependencies if d.causality == "input"]
                    for u in outputs if u.dependencies is not None}
        dependencies = declared or None
    unit_definitions: dict[str, tuple[tuple[int, ...], float, float] | None] = {}
    for ud in md.unitDefinitions or []:
        if unit_definitions.get(ud.name) is not None:
            continue  # the first definition of a name with a base unit counts
        b = ud.baseUnit
        unit_definitions[ud.name] = None if b is None else (
            tuple(int(getattr(b, k, 0) or 0) for k in unitlib.BASE), float(b.factor or 1.0),
            float(b.offset or 0.0))
    return {"fmiVersion": md.fmiVersion,
            "modelIdentifier": None if md.coSimulation is None else md.coSimulation.modelIdentifier,
            "variables": variables, "output_dependencies": dependencies,
            "unit_definitions": unit_definitions}


class ModelSummaryCache:
    """:func:`_summary` of a model description, kept across runs by the SHA-256 of the
    ``modelDescription.xml`` bytes (with FMPy's reader and this module), in the cache of
    :mod:`cosim.units.fmu_bytecode` (the same folder, switch and integrity check; nothing written when
    Python writes no bytecode).  The same bytes read the same, so a hit skips importing FMPy and
    parsing the XML; a model description FMPy cannot read is never kept (it is read, and refused,
    every time)."""

    REVISION = b"model-summary 1\n"

    def __init__(self) -> None:
        self._signature: bytes | None = None

    def _reader_signature(self) -> bytes:
        """Which FMPy reader and which summary code: a change in either is a miss."""
        if self._signature is None:
            import importlib.util

            parts = [self.REVISION]
            spec = importlib.util.find_spec("fmpy")
            locations = list(spec.submodule_search_locations or []) if spec else []
            for name in ("model_description.py", "__init__.py"):
                for folder in locations:
                    try:
                        st = os.stat(os.path.join(folder, name))
                    except OSError:
                        continue
                    parts.append(f"{name} {st.st_size} {st.st_mtime_ns}\n".encode())
            here = Path(__file__)
            package = here.parents[1]
            for source in (here, package / "engine" / "component.py", package / "si_units.py"):
                parts.append(hashlib.sha256(source.read_bytes()).digest())
            self._signature = b"".join(parts)
        return self._signature

    def _name(self, xml: bytes) -> str:
        return "md-" + hashlib.sha256(self._reader_signature() + xml).hexdigest()

    def read(self, xml: bytes) -> dict[str, Any] | None:
        from . import fmu_bytecode

        try:
            payload = fmu_bytecode.read_entry(self._name(xml))
        except OSError:
            return None
        if payload is None:
            return None
        try:
            data = json.loads(payload)
            return {
                "fmiVersion": data["fmiVersion"], "modelIdentifier": data["modelIdentifier"],
                "variables": [Variable(name=v[0], value_reference=v[1], type=v[2], causality=v[3],
                                       variability=v[4], unit=v[5], start=v[6], description=v[7],
                                       initial=v[8], items=tuple((str(n), int(k)) for n, k in v[9]))
                              for v in data["variables"]],
                "output_dependencies": data["output_dependencies"],
                "unit_definitions": {n: None if d is None else (tuple(d[0]), float(d[1]), float(d[2]))
                                     for n, d in data["unit_definitions"]},
            }
        except (ValueError, TypeError, KeyError, IndexError):
            return None  # an entry of another layout: read the XML

    def write(self, xml: bytes, summary: dict[str, Any]) -> None:
        from . import fmu_bytecode

        variables = [[v.name, v.value_reference, v.type, v.causality, v.variability, v.unit, v.start,
                      v.description, v.initial, [list(i) for i in v.items]] for v in summary["variables"]]
        if not all(isinstance(v[6], str | int | float | bool | None) for v in variables):
            return
        data = {"fmiVersion": summary["fmiVersion"], "modelIdentifier": summary["modelIdentifier"],
                "variables": variables, "output_dependencies": summary["output_dependencies"],
                "unit_definitions": [[n, None if d is None else [list(d[0]), d[1], d[2]]]
                                     for n, d in summary["unit_definitions"].items()]}
        try:
            fmu_bytecode.write_entry(self._name(xml), json.dumps(data).encode())
        except (OSError, TypeError, ValueError):
            pass


model_summary_cache = ModelSummaryCache()


class FmuFile:
    """One FMU archive: its model description and its extracted folder."""

    def __init__(self, path: str | Path) -> None:
        from ..ssp.safe_xml import MAX_XML_BYTES

        self.path = Path(path)
        if not self.path.exists():
            raise InputError(f"{self.path}: FMU not found")
        # extracted first, with the archive bounds, then read from the folder: fmpy reading the
        # zip itself would inflate a bomb modelDescription.xml into memory
        self.unzip_dir = str(self.path) if self.path.is_dir() else _extracted(self.path)
        #: SHA-256 of the archive (None for an unpacked folder): what the build registry is asked about
        #: (:func:`cosim.units.provenance.built_by_this_project`); the extraction is keyed by it too
        self.digest: str | None = None if self.path.is_dir() else _content_key(self.path)
        md_file = Path(self.unzip_dir) / "modelDescription.xml"
        if not md_file.is_file():
            raise InputError(f"{self.path}: not an FMU (no modelDescription.xml at its root)")
        if md_file.stat().st_size > MAX_XML_BYTES:
            raise InputError(f"{self.path}: modelDescription.xml is larger than {MAX_XML_BYTES} bytes")
        head = md_file.read_bytes()
        if b"<!DOCTYPE" in head or b"<!ENTITY" in head:
            raise InputError(f"{self.path}: modelDescription.xml declares a DOCTYPE/ENTITY (refused)")
        self._model_description: Any = None
        #: FMI 3.0: master scalar name -> where it lives (:mod:`cosim.units.fmu3_unit`); empty for FMI 2.0
        self.elements: dict[str, Any] = {}
        summary = None if b'fmiVersion="3.0"' in head else model_summary_cache.read(head)
        if summary is None and b'fmiVersion="3.0"' in head:  # not cached: the summary holds the arrays
            from .fmu3_summary import summary3

            md = self._model_description = self._parse()
            self._check_kind(md.fmiVersion, md.coSimulation is not None)
            summary, self.elements = summary3(md, self.path)
        elif summary is None:
            md = self._model_description = self._parse()
            self._check_kind(md.fmiVersion, md.coSimulation is not None)
            summary = _summary(md)
            model_summary_cache.write(head, summary)
        self._check_kind(summary["fmiVersion"], summary["modelIdentifier"] is not None)
        self.fmi_version: str = summary["fmiVersion"]
        self._model_identifier: str = check_model_identifier(summary["modelIdentifier"], self.path)
        self.variables: dict[str, Variable] = {v.name: v for v in summary["variables"]}
        self.output_dependencies: dict[str, list[str]] | None = summary["output_dependencies"]
        #: the model description's unit definitions: name -> (base unit exponents, factor, offset),
        #: None for a unit without a BaseUnit
        self.unit_definitions: dict[str, tuple[tuple[int, ...], float, float] | None] = \
            summary["unit_definitions"]

    def _check_kind(self, fmi_version: str, co_simulation: bool) -> None:
        if fmi_version not in ("2.0", "3.0"):
            raise InputError(f"{self.path}: FMI version {fmi_version} is not supported "
                             "(FMI 2.0 and 3.0 only)")
        if not co_simulation:
            raise InputError(f"{self.path}: the FMU does not support co-simulation")

    def _parse(self) -> Any:
        """The model description as FMPy reads it (the clear error for one it cannot read)."""
        import zipfile

        from fmpy import read_model_description

        try:
            return read_model_description(self.unzip_dir, validate=False)
        except zipfile.BadZipFile as exc:
            raise InputError(f"{self.path}: not an FMU (not a zip archive: {exc})") from exc
        except Exception as exc:  # fmpy raises plain Exceptions for bad XML
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(f"{self.path}: cannot read modelDescription.xml: {text}") from None

    @property
    def model_description(self) -> Any:
        """FMPy's ``ModelDescription`` of the FMU, read when first asked for (a run on the direct
        path needs only what :func:`_summary` keeps, which may come from the cache)."""
        if self._model_description is None:
            self._model_description = self._parse()
        return self._model_description

    @property
    def model_identifier(self) -> str:
        return self._model_identifier

    def complete(self) -> None:
        """Write the members the first extraction deferred (the binaries): what the binary loader
        calls before it opens the FMU's shared library."""
        if not self.path.is_dir():
            _complete(self.unzip_dir)

    def cleanup(self) -> None:
        """Nothing to do: extractions live as long as the process (see :func:`_extracted`)."""


#: FMI 2.0 (section 2.2.1, ``modelIdentifier``): "the name must be a valid C function name" (it prefixes
#: the function names and names the shared library ``binaries/<platform>/<modelIdentifier>.so``)
_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
#: longer names are no file name on common file systems (255 bytes with the ``.so``/``.dylib``)
MAX_MODEL_IDENTIFIER = 200


def check_model_identifier(identifier: str, fmu: Path) -> str:
    """``identifier`` when it is a plain file name: a C identifier (FMI 2.0), so no path separator,
    no ``..`` and no absolute path can make the loader open a library outside the FMU's own
    ``binaries/`` folder; otherwise :class:`~cosim.errors.InputError` naming the FMU (before any
    library is loaded)."""
    if not isinstance(identifier, str) or len(identifier) > MAX_MODEL_IDENTIFIER \
            or _C_IDENTIFIER.fullmatch(identifier) is None:
        shown = repr(identifier)[:80]
        raise InputError(f"{fmu}: modelIdentifier {shown} is not a valid C identifier (FMI 2.0: the "
                         "shared library's plain file name, no path); refused")
    return identifier


def _platform_folder() -> str:
    from fmpy import platform

    return platform


def _library_suffix() -> str:
    from fmpy import sharedLibraryExtension

    return sharedLibraryExtension


def check_binaries(binary: Path) -> None:
    """Every shared library in the folder of the FMU's ``binary`` checked as a whole ELF file
    (:func:`~cosim.units.elf_check.check_shared_library`): the binary loads its neighbours by
    ``$ORIGIN`` (ours: ``libhc_pyinit.so``), and a truncated one would crash the process in dlopen
    as surely as a truncated main library.  ``ValueError`` naming the library."""
    check_shared_library(binary)
    for neighbour in sorted(binary.parent.iterdir()):
        if neighbour != binary and neighbour.is_file() and not neighbour.is_symlink() \
                and ".so" in neighbour.name:
            check_shared_library(neighbour)


#: what a pythonfmu binary reads when it is instantiated (``resources/slavemodule.txt``)
_PYTHONFMU_MARKER = b"/slavemodule.txt"


def check_pythonfmu_resources(fmu: FmuFile, binary: Path) -> None:
    """A pythonfmu binary (it names ``slavemodule.txt``) needs ``resources/slavemodule.txt`` naming a
    module the FMU's resources hold: without it pythonfmu's fmi2Instantiate dereferences what it did
    not get and the process dies (SIGSEGV).  ``ValueError`` saying what is missing."""
    from .provenance import slave_module_name

    with open(binary, "rb") as f:
        if _PYTHONFMU_MARKER not in f.read(64 * 1024 * 1024):
            return
    module = slave_module_name(fmu)
    if module is None:
        raise ValueError("a pythonfmu binary without a readable resources/slavemodule.txt naming its module")
    resources = Path(fmu.unzip_dir) / "resources"
    if not any(p.name == module or p.name.startswith(module + ".") for p in resources.iterdir()):
        raise ValueError(f"resources/slavemodule.txt names module {module!r}, which resources/ does not hold")


class FmuValueAccess(Unit):
    """What both ways of running an FMU share (:class:`FmuUnit` through its binary,
    :class:`cosim.units.direct_unit.DirectFmuUnit` directly): the variables of the model description, and
    ``get``/``set`` by name, grouped by FMI type onto the subclass's prepared ``reader``/``writer``.
    Subclasses set ``name``, ``fmu_file`` and ``_variables``."""

    name: str
    fmu_file: FmuFile
    _variables: dict[str, Variable]

    # -- metadata ---------------------------------------------------------------
    @property
    def variables(self) -> dict[str, Variable]:
        return self._variables

    @property
    def output_dependencies(self) -> dict[str, list[str]] | None:
        return self.fmu_file.output_dependencies

    # -- values -----------------------------------------------------------------
    def _lookup(self, names: Sequence[str]) -> list[Variable]:
        try:
            return [self._variables[n] for n in names]
        except KeyError as exc:
            from ..spelling import did_you_mean

            raise InputError(f"unit {self.name!r} has no variable {exc.args[0]!r}"
                             f"{did_you_mean(exc.args[0], self._variables)}") from None

    def _groups(self, names: Sequence[str]) -> dict[str, list[int]]:
        groups: dict[str, list[int]] = {}
        for i, var in enumerate(self._lookup(names)):
            vtype = "Integer" if var.type == "Enumeration" else var.type
            groups.setdefault(vtype, []).append(i)
        return groups

    def get(self, names: Sequence[str]) -> list[Any]:
        names = list(names)
        out: list[Any] = [None] * len(names)
        for _vtype, idx in self._groups(names).items():
            values = self.reader([names[i] for i in idx])()
            for i, v in zip(idx, values, strict=True):
                out[i] = v
        return out

    def set(self, values: dict[str, Any]) -> None:
        names = list(values)
        for _vtype, idx in self._groups(names).items():
            group = [names[i] for i in idx]
            variables = self._lookup(group)
            try:
                cast = [var.cast(values[n]) for var, n in zip(variables, group, strict=True)]
            except (TypeError, ValueError) as exc:
                raise InputError(f"unit {self.name!r}: bad value for {group}: {exc}") from None
            self.writer(group)(cast)



class FmuUnit(FmuValueAccess):
    """One instance of an FMU in the master.

    ``logging`` turns the FMU's logging on: its messages are kept (the last
    20) and quoted in the error when a call fails, e.g. why a step was
    discarded.
    """

    def __init__(self, name: str, fmu: FmuFile | str | Path, logging: bool = True) -> None:
        from fmpy.fmi2 import FMU2Slave

        self.name = name
        self.fmu_file = fmu if isinstance(fmu, FmuFile) else FmuFile(fmu)
        self._owns_file = not isinstance(fmu, FmuFile)
        md = self.fmu_file.model_description
        self._variables = self.fmu_file.variables
        self.time = 0.0
        self._messages: list[str] = []
        self._instantiated = False
        self._terminated = False
        self._fatal = False
        #: set before the first setup by a caller that will reset the unit (cosim.units.unit_pool)
        self.will_reset = False
        self._fresh_state: Any = None  # the FMU state taken right after fmi2Instantiate
        self.fmu_file.complete()
        try:
            binary = Path(self.fmu_file.unzip_dir) / "binaries" / _platform_folder() / (
                self.fmu_file.model_identifier + _library_suffix())
            if binary.is_file():
                check_binaries(binary)
                check_pythonfmu_resources(self.fmu_file, binary)
            self._slave = FMU2Slave(
                guid=md.guid,
                unzipDirectory=self.fmu_file.unzip_dir,
                modelIdentifier=self.fmu_file.model_identifier,
                instanceName=name,
            )
        except Exception as exc:  # missing binary (fmpy: "Cannot find shared library"), broken .so
            text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise InputError(f"{self.fmu_file.path}: unit {name!r}: cannot load the FMU's binary "
                             f"({text})") from None
        f = self._slave._functions
        self._do_step = f["fmi2DoStep"]
        self._get_fn = {"Real": f["fmi2GetReal"], "Integer": f["fmi2GetInteger"],
                        "Boolean": f["fmi2GetBoolean"], "String": f["fmi2GetString"]}
        self._set_fn = {"Real": f["fmi2SetReal"], "Integer": f["fmi2SetInteger"],
                        "Boolean": f["fmi2SetBoolean"], "String": f["fmi2SetString"]}
        self._logging = logging

    # -- errors -----------------------------------------------------------------
    @staticmethod
    def call_label(call: str, names: Sequence[str]) -> str:
        """``fmi2GetReal(['a', 'b'])``; a long list is cut (a 44-name list buried the FMU's message)."""
        if len(names) <= 4:
            return f"{call}({list(names)})"
        shown = ", ".join(repr(n) for n in names[:3])
        return f"{call}([{shown}, ... {len(names)} variables])"

    def _fail(self, call: str, status: int | None = None, detail: str = "") -> SimulationError:
        if status == 4:  # fmi2Fatal: the instance must not be used again, not even freed
            self._fatal = True
        what = f" returned {_STATUS.get(status, status)}" if status is not None else " failed"
        log = "; ".join(self._messages[-3:])
        text = f"unit {self.name!r}: {call}{what} at t={self.time:.9g}"
        if detail:
            text += f": {detail}"
        if log:
            text += f" (FMU log: {log})"
        return SimulationError(text)

    def _guard(self, call: str, fn: Any, *args: Any) -> Any:
        try:
            return fn(*args)
        except SimulationError:
            raise
        except Exception as exc:
            status = getattr(exc, "status", None)
            raise self._fail(call, status, "" if status is not None else str(exc)) from exc

    # -- life cycle -------------------------------------------------------------
    def setup(self, start_time: float, stop_time: float | None) -> None:
        self.time = start_time
        if not self._instantiated:
            self._instantiate_with_logger()
        self._guard("fmi2SetupExperiment", self._slave.setupExperiment, None, start_time, stop_time)

    def _instantiate_with_logger(self) -> None:
        def logger(component: Any, instance: Any, status: int, category: Any, message: bytes) -> None:
            text = message.decode(errors="replace") if isinstance(message, bytes) else str(message)
            self._messages.append(text)
            del self._messages[:-20]

        from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

        callbacks = fmi2CallbackFunctions()
        self._logger_ref = fmi2CallbackLoggerTYPE(logger)  # keep alive while the FMU lives
        callbacks.logger = self._logger_ref
        callbacks.allocateMemory = defaultCallbacks.allocateMemory
        callbacks.freeMemory = defaultCallbacks.freeMemory
        self._callbacks = callbacks
        self._guard("fmi2Instantiate", self._instantiate, callbacks)
        self._instantiated = True
        if self.will_reset and self._reset_by_state():
            self._fresh_state = self._guard("fmi2GetFMUstate", self._slave.getFMUstate)

    def _reset_by_state(self) -> bool:
        """Whether :meth:`reset` restores the state taken after fmi2Instantiate instead of fmi2Reset: for
        an FMU this project built (its shell's FMU state holds every value and the model, and it says
        canGetAndSetFMUstate)."""
        from .provenance import built_by_this_project

        return bool(self.fmu_file.model_description.coSimulation.canGetAndSetFMUstate) and \
            built_by_this_project(self.fmu_file)

    def _instantiate(self, callbacks: Any) -> None:
        self._slave.instantiate(callbacks=callbacks, loggingOn=self._logging)

    def enter_initialization(self) -> None:
        self._guard("fmi2EnterInitializationMode", self._slave.enterInitializationMode)

    def exit_initialization(self) -> None:
        self._guard("fmi2ExitInitializationMode", self._slave.exitInitializationMode)

    def step(self, time: float, step_size: float) -> None:
        self.time = time
        status = self._do_step(self._slave.component, time, step_size, 1)
        if status > 1:
            raise self._fail(f"fmi2DoStep(t={time:.9g}, h={step_size:.9g})", status)
        self.time = time + step_size

    def terminate(self) -> None:
        if self._instantiated and not self._terminated and not self._fatal:
            self._terminated = True
            self._guard("fmi2Terminate", self._slave.terminate)

    can_reset = True

    def reset(self) -> None:
        """Back to the state after ``fmi2Instantiate``; the instance (loaded binary, FMPy's bindings, the
        FMU's instance) stays, and the next :meth:`setup` calls ``fmi2SetupExperiment`` only.

        ``fmi2Reset`` (pythonfmu builds a new slave object from its class), or, for an FMU this project
        built and a unit told it :attr:`will_reset` before its first setup, ``fmi2SetFMUstate`` with the
        state taken right after ``fmi2Instantiate`` (the same values, without building the slave and
        registering its variables again)."""
        if self._fatal:
            raise self._fail("fmi2Reset", 4, "the instance returned fmi2Fatal before: it cannot be reset")
        if self._instantiated:
            self.time = 0.0
            if self._fresh_state is not None:
                self._guard("fmi2SetFMUstate", self._slave.setFMUstate, self._fresh_state)
            else:
                self._guard("fmi2Reset", self._slave.reset)
        self._terminated = False
        self._messages.clear()

    def close(self) -> None:
        if self._instantiated and self._fatal:
            # FMI 2.0: after fmi2Fatal no function may be called; freeing a Python FMU in that
            # state can crash the shared interpreter, so the instance is left alone
            self._instantiated = False
        if self._instantiated:
            self._instantiated = False
            try:
                if self._fresh_state is not None:
                    state, self._fresh_state = self._fresh_state, None
                    self._slave.freeFMUstate(state)
                self._slave.freeInstance()
            except Exception:  # noqa: BLE001 - best effort on shutdown
                pass
        if self._owns_file:
            self.fmu_file.cleanup()

    # -- values -----------------------------------------------------------------
    def reader(self, names: Sequence[str]) -> Reader:
        variables = self._lookup(names)
        n = len(variables)
        types = {("Integer" if v.type == "Enumeration" else v.type) for v in variables}
        if len(types) != 1:
            raise ValueError("reader(): all names must have one type")
        vtype = types.pop()
        vrs = (ctypes.c_uint * n)(*[v.value_reference for v in variables])
        buf: Any
        if vtype == "Real":
            buf = (ctypes.c_double * n)()
        elif vtype == "Integer":
            buf = (ctypes.c_int * n)()
        elif vtype == "Boolean":
            buf = (ctypes.c_int * n)()
        else:
            buf = (ctypes.c_char_p * n)()
        fn = self._get_fn[vtype]
        slave = self._slave
        unit = self
        checked = [v.name for v in variables] if vtype == "Real" else None

        def read() -> list[Any]:
            status = fn(slave.component, vrs, n, buf)
            if status > 1:
                raise unit._fail(unit.call_label(f"fmi2Get{vtype}", [v.name for v in variables]), status)
            values = buf[:]
            if checked is not None:
                total = sum(values)
                if total - total != 0.0:  # NaN or Inf somewhere
                    bad = [name for name, x in zip(checked, values, strict=True) if not math.isfinite(x)]
                    if not bad:  # finite values whose sum overflowed
                        return values
                    raise SimulationError(
                        f"unit {unit.name!r}: output {bad[0]!r} = {values[checked.index(bad[0])]!r}"
                        f" at t={unit.time:.9g}"
                    )
                return values
            if vtype == "Boolean":
                return [bool(x) for x in values]
            if vtype == "String":
                return [(x or b"").decode() for x in values]
            return values

        return read

    def writer(self, names: Sequence[str]) -> Writer:
        variables = self._lookup(names)
        n = len(variables)
        types = {("Integer" if v.type == "Enumeration" else v.type) for v in variables}
        if len(types) != 1:
            raise ValueError("writer(): all names must have one type")
        vtype = types.pop()
        vrs = (ctypes.c_uint * n)(*[v.value_reference for v in variables])
        array_type: Any = {"Real": ctypes.c_double, "Integer": ctypes.c_int,
                           "Boolean": ctypes.c_int, "String": ctypes.c_char_p}[vtype]
        buf = (array_type * n)()
        fn = self._set_fn[vtype]
        slave = self._slave
        unit = self
        label = [v.name for v in variables]

        if vtype == "String":
            def write(values: Sequence[Any]) -> None:
                data = (array_type * n)(*[str(v).encode() for v in values])
                status = fn(slave.component, vrs, n, data)
                if status > 1:
                    raise unit._fail(unit.call_label("fmi2SetString", label), status)
            return write

        def write_numbers(values: Sequence[Any]) -> None:
            buf[:] = values
            status = fn(slave.component, vrs, n, buf)
            if status > 1:
                raise unit._fail(unit.call_label(f"fmi2Set{vtype}", label), status)

        if vtype == "Real":
            return write_numbers

        def write_ints(values: Sequence[Any]) -> None:
            write_numbers([int(v) for v in values])

        return write_ints
