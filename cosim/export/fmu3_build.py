"""Build the units of ``fmus/`` into FMI 3.0 co-simulation FMUs with PythonFMU3 (``cosim build --fmi 3``).

The same ``fmus/<unit>/model.py`` and the same FMI 2.0 class (``fmus/<unit>/fmu.py``) as the FMI 2.0
FMUs: the bundle of :func:`cosim.export.fmu_build.collect_bundle` plus the FMI 3.0 shell
(``fmus/fmi3/shell.py``, :class:`Shell3Slave`), staged under the same unique package name scheme, with
an entry script that declares ``class <unit>(Shell3Slave, Fmi3Slave)`` on the unit's FMI 2.0 class.

After PythonFMU3's build the model description is completed here: ``UnitDefinitions`` for the units
the variables name (:mod:`cosim.si_units`), ``min``/``max`` of the Real variables, the ``Output``
dependencies (direct feedthrough as the unit declares it), an ``instantiationToken`` derived from the
content hash and no build date (so a rebuild gives the same bytes), and the co-simulation
capabilities the FMI 2.0 probe finds (``canGetAndSetFMUState``...).  The Linux binary
(``binaries/x86_64-linux``) is linked to libpython and the interpreter shim as the FMI 2.0 one is
(:mod:`cosim.export.libpython_link`), so a C host such as fmusim loads it.

Nothing here changes an FMI 2.0 FMU: the FMI 2.0 builder's sources and ``fmus/``'s top-level modules
(part of every FMI 2.0 content hash) are untouched, and the FMUs go to their own folder
(``build/fmus3``).

Standalone (``standalone=True``, ``cosim build --fmi 3 --standalone`` into ``build/standalone3``): the FMU
also carries the runtime of :mod:`cosim.export.standalone_runtime` (libpython and its libraries in
``binaries/linux64``, the standard library and numpy in ``resources/python``, the same members as an
FMI 2.0 standalone FMU) and the standalone shim beside them; the FMI 3.0 binary
(``binaries/x86_64-linux``) needs the shim and libpython with ``RUNPATH=$ORIGIN/../linux64``.  Every
FMI 3.0 FMU carries pythonfmu's Python files (the unit's FMI 2.0 class imports it), so neither kind
needs pythonfmu installed.
"""

from __future__ import annotations

import hashlib
import shutil
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path
from typing import Any

from ..units.provenance import read_stamp
from .deterministic_zip import write_deterministic_zip
from .fmu_build import (
    _BUILD_LOCK,
    FMUS_DIR,
    BuildError,
    Bundle,
    _forget_modules,
    _package_files,
    _record,
    _stage,
    _variables_of,
    collect_bundle,
    discover_units,
    fmu_state_options,
    validate_fmu,
)

#: bump when the FMI 3.0 staging/patching changes in a way that must rebuild every FMI 3.0 FMU
BUILDER3_REVISION = "1"
#: the FMI 3.0 shell's package inside ``fmus/``
SHELL3_PACKAGE = "fmi3"
_GUID_NAMESPACE = uuid.UUID("0d7c53f4-2b8e-4f1e-9a44-7c3be2d1f903")
_PLATFORM = "binaries/x86_64-linux/"
_ROOT_ORDER = ("CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories", "DefaultExperiment",
               "ModelVariables", "ModelStructure")


def _pythonfmu3_version() -> str:
    try:
        from pythonfmu3 import __version__
    except ImportError:
        raise BuildError("FMI 3.0 units need PythonFMU3: pip install pythonfmu3==0.3.4") from None
    return str(__version__)


def collect_bundle3(unit_dir: Path, fmus_dir: Path = FMUS_DIR, *, standalone: bool = False) -> Bundle:
    """The FMI 2.0 bundle of the unit plus the FMI 3.0 shell, with a content hash of its own."""
    from .libpython_link import link_signature
    from .standalone_runtime import runtime_signature

    base = collect_bundle(unit_dir, fmus_dir)
    shell_dir = Path(fmus_dir).resolve() / SHELL3_PACKAGE
    if not (shell_dir / "shell.py").is_file():
        raise BuildError(f"{shell_dir}/shell.py: the FMI 3.0 shell is missing")
    files = {**base.files, **_package_files(shell_dir, f"{SHELL3_PACKAGE}/")}
    digest = hashlib.sha256()
    digest.update(f"fmi3 builder {BUILDER3_REVISION} pythonfmu3 {_pythonfmu3_version()} "
                  f"fmi2 bundle {base.content_hash}\n".encode())
    digest.update(Path(__file__).read_bytes())
    digest.update(f"standalone {runtime_signature()}\n".encode() if standalone else link_signature().encode())
    for arcname in sorted(files):
        digest.update(arcname.encode() + b"\0")
        digest.update(hashlib.sha256(files[arcname].read_bytes()).digest())
    return Bundle(unit=base.unit, files=files, content_hash=digest.hexdigest())


def _entry_script3(bundle: Bundle, standalone: bool = False) -> str:
    if standalone:
        from .standalone_runtime import SITE_PACKAGES

        version = tuple(sys.version_info[:2])
        fallback = (
            "# In a C host the interpreter runs from this FMU's resources/python (numpy included).  In a\n"
            "# Python host (same CPython minor version) without numpy, this FMU's numpy serves.\n"
            f'if _util.find_spec("numpy") is None and tuple(_sys.version_info[:2]) == {version!r}:\n'
            "    import os as _os\n\n"
            "    _sys.path.append(_os.path.join(_os.path.dirname(_os.path.abspath(__file__)), "
            f"{str(Path(SITE_PACKAGES).relative_to('resources'))!r}))\n\n"
        )
    else:
        site_dirs = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
        fallback = (
            "# A non-Python host starts an embedded interpreter that sees only its base installation:\n"
            "# when numpy is not importable there, use the build's.\n"
            f"_BUILD_SITE_PACKAGES = {site_dirs!r}\n"
            'if _util.find_spec("numpy") is None:\n'
            "    _sys.path.extend(p for p in _BUILD_SITE_PACKAGES if p not in _sys.path)\n\n"
        )
    return (
        f'"""PythonFMU3 entry script of unit {bundle.unit} (generated by cosim build --fmi 3)."""\n'
        "import importlib.util as _util\n"
        "import sys as _sys\n\n"
        f"{fallback}"
        "from pythonfmu3 import Fmi3Slave  # noqa: E402\n\n"
        f"from {bundle.package}.{SHELL3_PACKAGE}.shell import Shell3Slave  # noqa: E402\n"
        f"from {bundle.package}.{bundle.unit}.fmu import {bundle.unit} as _Unit  # noqa: E402\n\n\n"
        f"class {bundle.unit}(Shell3Slave, Fmi3Slave):\n"
        "    UNIT = _Unit\n"
    )


def fmu3_path(unit: str, out_dir: Path) -> Path:
    return Path(out_dir) / f"{unit}.fmu"


def is_up_to_date3(unit_dir: Path, out_dir: Path, fmus_dir: Path = FMUS_DIR, *,
                   standalone: bool = False) -> bool:
    bundle = collect_bundle3(unit_dir, fmus_dir, standalone=standalone)
    stamp = read_stamp(fmu3_path(bundle.unit, out_dir))
    return bool(stamp) and stamp.get("hash") == bundle.content_hash


def build_unit3(unit_dir: Path | str, out_dir: Path | str, *, force: bool = False,
                fmus_dir: Path | str = FMUS_DIR, validate: bool = True, standalone: bool = False) -> Path:
    """Build ``unit_dir`` into the FMI 3.0 FMU ``out_dir/<unit>.fmu`` (skipped when up to date)."""
    with _BUILD_LOCK:
        return _build_unit3(Path(unit_dir), Path(out_dir), Path(fmus_dir), force=force, validate=validate,
                            standalone=standalone)


def _build_unit3(unit_dir: Path, out_dir: Path, fmus_dir: Path, *, force: bool, validate: bool,
                 standalone: bool) -> Path:
    bundle = collect_bundle3(unit_dir, fmus_dir, standalone=standalone)
    dest = fmu3_path(bundle.unit, out_dir)
    stamp = read_stamp(dest)
    if not force and stamp and stamp.get("hash") == bundle.content_hash:
        return dest
    from pythonfmu3.builder import FmuBuilder

    with tempfile.TemporaryDirectory(prefix=f"hc_build3_{bundle.unit}_") as tmp:
        stage_dir = Path(tmp) / "stage"
        stage_dir.mkdir()
        runtime = None
        if standalone:
            from .standalone_runtime import RuntimeBuildError, build_runtime

            try:
                runtime = build_runtime()
            except RuntimeBuildError as exc:
                raise BuildError(f"unit {bundle.unit}: {exc}") from None
        entry, package_dir = _stage(bundle, stage_dir, _entry_script3(bundle, standalone))
        pythonfmu_copy = _stage_pythonfmu(Path(tmp) / "pythonfmu_src")
        saved_path = list(sys.path)
        try:
            sys.path.insert(0, str(stage_dir))
            cls, variables = _variables_of(bundle, unit_dir)
            state_options = fmu_state_options(cls, package_dir)
            try:
                raw_fmu = FmuBuilder.build_FMU(entry, dest=Path(tmp) / "raw",
                                               project_files=[package_dir, pythonfmu_copy])
            except Exception as exc:  # PythonFMU3 raises anything the unit's import raises
                raise BuildError(f"{unit_dir}: PythonFMU3 could not build the unit: {exc!r}") from exc
            sys.path[:] = saved_path
            members = _finish_members3(Path(raw_fmu), bundle, variables, state_options, runtime)
        finally:
            sys.path[:] = saved_path
            _forget_modules((bundle.package, bundle.entry_module))
    stamp3: dict[str, Any] = {"hash": bundle.content_hash, "unit": bundle.unit, "fmi": "3.0"}
    if standalone:
        stamp3["standalone"] = True
    write_deterministic_zip(dest, members, stamp3, base=runtime.archive() if runtime else None)
    if validate:
        problems = validate_fmu(dest)
        if problems:
            dest.unlink()
            raise BuildError(f"{dest}: fmpy validation failed: " + "; ".join(problems))
    _record(dest)  # built by this checkout: cosim run runs it in-process (not isolated as a foreign FMU)
    return dest


def _stage_pythonfmu(dest: Path) -> Path:
    """pythonfmu's Python files (not its FMI 2.0 binaries) as a folder ``pythonfmu`` to bundle."""
    import pythonfmu

    source = Path(pythonfmu.__file__).parent
    target = dest / "pythonfmu"
    for py in sorted(source.glob("*.py")):
        target.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(py, target / py.name)
    return target


def _finish_members3(raw_fmu: Path, bundle: Bundle, variables: tuple[Any, ...],
                     state_options: dict[str, bool], runtime: Any = None) -> dict[str, bytes]:
    with zipfile.ZipFile(raw_fmu) as zf:
        members = {i.filename: zf.read(i) for i in zf.infolist() if not i.is_dir()}
    members = {n: d for n, d in members.items()
               if "__pycache__" not in n and not n.endswith((".pyc", ".pyo"))}
    members["modelDescription.xml"] = patch_model_description3(
        members["modelDescription.xml"], variables,
        token="{" + str(uuid.uuid5(_GUID_NAMESPACE, bundle.content_hash)) + "}",
        state_options=state_options, standalone=runtime is not None,
    )
    if runtime is None:
        _link_members(members)
    else:
        _link_standalone_members(members, runtime.libpython_soname)
    return members


def patch_model_description3(xml: bytes, variables: tuple[Any, ...], *, token: str,
                             state_options: dict[str, bool], standalone: bool = False) -> bytes:
    """PythonFMU3's model description completed from the unit's ``VARIABLES``."""
    from ..si_units import parse

    root = ET.fromstring(xml)
    root.set("instantiationToken", token)
    root.set("generationTool", f"PythonFMU3 {_pythonfmu3_version()} + haptic-cosim build --fmi 3 "
             f"{BUILDER3_REVISION}")
    root.attrib.pop("generationDateAndTime", None)
    cs = root.find("CoSimulation")
    if cs is None:
        raise BuildError(f"unit {bundle_name(root)}: PythonFMU3 wrote no CoSimulation element")
    # PythonFMU3 0.3.4 writes every co-simulation option with one value (a loop variable left over)
    # tool coupling: the build's Python installation; standalone: nothing (PyFMI refuses "true")
    cs.set("needsExecutionTool", "false" if standalone else "true")
    cs.set("canBeInstantiatedOnlyOncePerProcess", "false")
    cs.set("canGetAndSetFMUState", str(state_options["canGetAndSetFMUstate"]).lower())
    cs.set("canSerializeFMUState", str(state_options["canSerializeFMUstate"]).lower())
    cs.set("canHandleVariableCommunicationStepSize", "true")

    by_name = {v.name: v for v in variables}
    model_vars = root.find("ModelVariables")
    assert model_vars is not None
    vr_of: dict[str, str] = {}
    units_used: set[str] = set()
    for node in model_vars:
        name = node.get("name", "")
        vr_of[name] = node.get("valueReference", "")
        unit = node.get("unit")
        if unit:
            units_used.add(unit)
        var = by_name.get(name)
        if node.tag != "Float64" or var is None:  # the independent variable: time
            continue
        bounds = [var.bound_of(i) for i in range(max(var.size, 1))]
        for attr, values in (("min", {b[0] for b in bounds}), ("max", {b[1] for b in bounds})):
            if len(values) == 1 and None not in values:
                node.set(attr, repr(float(values.pop())))
    if units_used:
        definitions = ET.Element("UnitDefinitions")
        for name in sorted(units_used):
            unit_node = ET.SubElement(definitions, "Unit", {"name": name})
            ET.SubElement(unit_node, "BaseUnit", parse(name).base_unit_attributes())
        for old in root.findall("UnitDefinitions"):
            root.remove(old)
        root.append(definitions)
    structure = root.find("ModelStructure")
    assert structure is not None
    name_of = {vr: name for name, vr in vr_of.items()}
    for node in structure.findall("Output"):
        var = by_name[name_of[node.get("valueReference", "")]]
        node.set("dependencies", " ".join(vr_of[d] for d in var.depends_on))
    rank = {tag: i for i, tag in enumerate(_ROOT_ORDER)}
    children = sorted(root, key=lambda el: rank.get(el.tag, len(rank)))
    for child in list(root):
        root.remove(child)
    root.extend(children)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def bundle_name(root: ET.Element) -> str:
    return root.get("modelName", "?")


def _link_members(members: dict[str, bytes]) -> None:
    """The FMI 3.0 binary linked to libpython and the shim, as :func:`link_fmu_members` does for FMI 2.0."""
    import warnings

    from .libpython_link import SHIM_NAME, build_shim, drop_unload_hook, libpython, link_binary, patchelf_tool

    binaries = [n for n in members if n.startswith(_PLATFORM) and n.endswith(".so")]
    if not binaries or libpython() is None or patchelf_tool() is None:
        warnings.warn("FMI 3.0 binary left as PythonFMU3 made it (no shared libpython or no patchelf): a "
                      "non-Python FMI host must preload libpython", RuntimeWarning, stacklevel=3)
        return
    shim = build_shim()
    for name in binaries:
        members[name], _hook = drop_unload_hook(link_binary(members[name], with_shim=shim is not None))
    if shim is not None:
        members[f"{_PLATFORM}{SHIM_NAME}"] = shim


def _link_standalone_members(members: dict[str, bytes], libpython_soname: str) -> None:
    """The FMI 3.0 binary linked to the bundled libpython and the standalone shim, both in the runtime's
    ``binaries/linux64`` (``RUNPATH=$ORIGIN/../linux64``): the same shim as an FMI 2.0 standalone FMU's,
    three folders below the FMU root too."""
    import subprocess

    from .libpython_link import SHIM_NAME, LinkError, build_standalone_shim, drop_unload_hook, patchelf_tool
    from .standalone_runtime import BINARIES, HOME, libpython_file

    tool = patchelf_tool()
    if tool is None:
        raise BuildError("patchelf not found (pip install patchelf): needed for a standalone FMU")
    binaries = [n for n in members if n.startswith(_PLATFORM) and n.endswith(".so")]
    if not binaries:
        raise BuildError(f"no {_PLATFORM} binary to link")
    with tempfile.TemporaryDirectory(prefix="hc_elf3_") as tmp:
        for name in binaries:
            path = Path(tmp) / "binary.so"
            path.write_bytes(members[name])
            try:
                for lib in (libpython_soname, SHIM_NAME):  # --add-needed prepends: the shim ends up first
                    subprocess.run([tool, "--add-needed", lib, str(path)], check=True, capture_output=True)
                subprocess.run([tool, "--set-rpath", "$ORIGIN/../linux64", str(path)], check=True,
                               capture_output=True)
            except (OSError, subprocess.CalledProcessError) as exc:
                raise BuildError(f"patchelf failed on {name}: {exc}") from None
            members[name], _hook = drop_unload_hook(path.read_bytes())
    try:
        shim = build_standalone_shim(libpython_soname, libpython_file()[1], HOME)
        members[f"{BINARIES}/{SHIM_NAME}"] = shim
    except LinkError as exc:
        raise BuildError(str(exc)) from None


def build_all3(out_dir: Path | str, units: list[str] | None = None, *, force: bool = False,
               fmus_dir: Path | str = FMUS_DIR) -> dict[str, Path]:
    """Every unit of ``fmus/`` (or those named) as an FMI 3.0 FMU in ``out_dir``."""
    available = discover_units(Path(fmus_dir))
    names = list(available) if units is None else list(units)
    unknown = [n for n in names if n not in available]
    if unknown:
        raise BuildError(f"unknown unit(s) {', '.join(unknown)}; units in {fmus_dir}: {', '.join(available)}")
    return {n: build_unit3(available[n], out_dir, force=force, fmus_dir=fmus_dir) for n in names}
