"""The CPython runtime a standalone FMU carries, so that it runs where no Python is installed.

A standalone FMU (``cosim build --standalone``) holds, next to pythonfmu's binary and our code:

* ``binaries/linux64/libpython3.X.so.1.0``: the build interpreter's shared library, stripped,
  with its compiled-in installation prefix blanked (it is never used: the home is set), and
  the few non-glibc libraries the bundled extension modules need (``libffi``, ``libz``);
* ``resources/python/lib/python3X.zip``: the pure-Python standard library as ``.pyc`` files,
  stored (not deflated: the FMU archive compresses it, and zipimport then needs no zlib to
  start), without what an FMU never runs (tests, GUI, packaging, ``_sysconfigdata``);
* ``resources/python/lib/python3.X/lib-dynload/``: the standard extension modules that
  need nothing beyond glibc and the bundled libraries, stripped;
* ``resources/python/lib/python3.X/site-packages/``: numpy (``.pyc`` only, no tests, headers,
  f2py, typing stubs) and its ``numpy.libs`` (OpenBLAS).

Every ``.pyc`` records a path relative to the runtime (no build-machine path), every ELF file
a ``RUNPATH`` relative to ``$ORIGIN``.  The shim the binary loads first
(:mod:`cosim.export.libpython_link`) sets the interpreter's home to ``resources/python`` of the FMU
it was loaded from, unless an interpreter is already running (a Python host, or a C host
that already started the runtime of another standalone FMU: they all share it).
"""

from __future__ import annotations

import hashlib
import io
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import zipfile
from dataclasses import dataclass, field
from importlib.util import MAGIC_NUMBER
from pathlib import Path

import numpy

#: inside the FMU: the interpreter's home (``sys.prefix``)
HOME = "resources/python"
_VERSION = f"{sys.version_info.major}.{sys.version_info.minor}"
STDLIB_ZIP = f"{HOME}/lib/python{sys.version_info.major}{sys.version_info.minor}.zip"
LIB_DYNLOAD = f"{HOME}/lib/python{_VERSION}/lib-dynload"
SITE_PACKAGES = f"{HOME}/lib/python{_VERSION}/site-packages"
BINARIES = "binaries/linux64"
#: RUNPATH of a lib-dynload module: up to the FMU root, then binaries/linux64
_DYNLOAD_RUNPATH = "$ORIGIN/" + "/".join([".."] * (LIB_DYNLOAD.count("/") + 1)) + f"/{BINARIES}"

# standard-library packages/modules an FMU never imports (tests, GUI, tools, packaging)
_STDLIB_SKIP_TOP = {
    "test", "idlelib", "tkinter", "turtledemo", "turtle.py", "ensurepip", "lib2to3", "distutils",
    "pydoc_data", "venv", "sqlite3", "curses", "dbm", "site-packages", "lib-dynload", "__pycache__",
    "__phello__", "asyncio", "email", "http", "xmlrpc", "wsgiref", "multiprocessing",
    "pydoc.py", "doctest.py", "tabnanny.py", "idle.py", "antigravity.py", "this.py",
}
_STDLIB_SKIP_PREFIX = ("config-", "_sysconfigdata", "plat-")
_STDLIB_SKIP_PARTS = {"tests", "test", "__pycache__", "idle_test"}
# extension modules left out: tests, GUI/terminal, and those needing libraries not bundled
_DYNLOAD_SKIP = re.compile(
    r"^(_test\w*|_ctypes_test|xx\w*|_xxtestfuzz|_tkinter|_curses\w*|readline|nis|_sqlite3|_ssl|"
    r"_hashlib|_crypt|spwd|ossaudiodev|audioop|_bz2|_lzma|_uuid|_dbm|_gdbm|_codecs_\w+|"
    r"_multibytecodec|_decimal)\."
)
_NUMPY_SKIP_PARTS = {"tests", "f2py", "_pyinstaller", "doc", "__pycache__", "_examples"}
_NUMPY_SKIP_DIRS = {("numpy", "_core", "include"), ("numpy", "_core", "lib"), ("numpy", "random", "lib")}
_NUMPY_SKIP_SUFFIXES = {".pyi", ".h", ".c", ".pxd", ".a", ".pc", ".typed", ".txt", ".cython-30.pxd"}
#: glibc's libraries: every Linux has them, and they must come from the host
_SYSTEM_LIBS = re.compile(r"^(libc|libm|libdl|libpthread|librt|libutil|libresolv|ld-linux[\w-]*)\.so")


class RuntimeBuildError(RuntimeError):
    """The runtime cannot be bundled (no shared libpython, patchelf/strip missing, ...)."""


@dataclass(frozen=True)
class Runtime:
    """The files of the bundled runtime: archive name -> bytes."""

    members: dict[str, bytes]
    libpython_soname: str
    _archive: list[bytes] = field(default_factory=list, compare=False, repr=False)

    @property
    def size(self) -> int:
        return sum(len(v) for v in self.members.values())

    def archive(self) -> bytes:
        """The members as a zip, compressed once: every standalone FMU starts from it."""
        if not self._archive:
            from .deterministic_zip import zip_info

            buffer = io.BytesIO()
            with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as zf:
                for name in sorted(self.members):
                    zf.writestr(zip_info(name), self.members[name])
            self._archive.append(buffer.getvalue())
        return self._archive[0]


_cache: dict[str, Runtime] = {}


def runtime_signature() -> str:
    """What the runtime is made of: part of a standalone FMU's content hash."""
    return "|".join((sys.version, sys.base_prefix, numpy.__version__, str(Path(numpy.__file__).parent)))


def libpython_file() -> tuple[str, Path]:
    soname = sysconfig.get_config_var("INSTSONAME")
    libdir = sysconfig.get_config_var("LIBDIR")
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not soname or not libdir:
        raise RuntimeBuildError(f"{sys.executable} has no shared libpython: a standalone FMU needs a Python "
                                "built with --enable-shared")
    path = Path(libdir) / soname
    if not path.is_file():
        raise RuntimeBuildError(f"libpython {path} not found")
    return str(soname), path


#: a folder where the runtime's compressed archive is kept across processes (unset: built in each process)
CACHE_ENV = "HAPTIC_COSIM_RUNTIME_CACHE"


def build_runtime() -> Runtime:
    """The runtime of this interpreter and numpy (built once per process).

    With ``$HAPTIC_COSIM_RUNTIME_CACHE`` set to a folder, its compressed archive is also kept there,
    keyed on what it is made of (:func:`_disk_key`), and a later process reads it back instead of
    building and compressing it again (8-9 CPU-s): the test suite's processes share one build."""
    key = runtime_signature()
    if key not in _cache:
        folder = os.environ.get(CACHE_ENV, "").strip()
        _cache[key] = _cached_runtime(Path(folder)) if folder else _build_runtime()
    return _cache[key]


def _disk_key() -> str:
    """The inputs of the runtime: the signature, this module's code, and the files it bundles from."""
    digest = hashlib.sha256(runtime_signature().encode())
    digest.update(Path(__file__).read_bytes())
    _, lib_path = libpython_file()
    roots = [lib_path, _base_lib_dynload(), _stdlib_dir(), Path(numpy.__file__).parent]
    for root in roots:
        stat = root.stat()
        digest.update(f"{root} {stat.st_size} {stat.st_mtime_ns}\n".encode())
    return digest.hexdigest()[:32]


def cache_entry(folder: Path) -> Path:
    """The file of this runtime in the cache folder ``folder``."""
    return folder / f"runtime_{_disk_key()}.zip"


def read_cached(entry: Path) -> Runtime | None:
    """The runtime kept in ``entry``; None if it is not there or damaged (a CRC error)."""
    try:
        archive = entry.read_bytes()
        with zipfile.ZipFile(io.BytesIO(archive)) as zf:
            members = {name: zf.read(name) for name in zf.namelist()}
    except (OSError, zipfile.BadZipFile):
        return None
    soname = libpython_file()[0]
    if f"{BINARIES}/{soname}" not in members:
        return None
    return Runtime(members=members, libpython_soname=soname, _archive=[archive])


def store_cached(entry: Path, runtime: Runtime) -> None:
    """Keep ``runtime``'s archive in ``entry`` (atomically: a concurrent reader sees all of it or none)."""
    from ..engine.results_csv import write_atomically

    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(entry, runtime.archive())  # a failed write leaves no temporary file behind
    except OSError:
        pass  # an unwritable cache only costs the next process the build


def _cached_runtime(folder: Path) -> Runtime:
    entry = cache_entry(folder)
    runtime = read_cached(entry)
    if runtime is None:
        runtime = _build_runtime()
        store_cached(entry, runtime)
    return runtime


def _tool(name: str) -> str:
    found = shutil.which(name) or (str(Path(sys.executable).parent / name)
                                   if (Path(sys.executable).parent / name).exists() else None)
    if not found:
        hint = "pip install patchelf" if name == "patchelf" else "apt-get install binutils"
        raise RuntimeBuildError(f"{name} not found ({hint}): needed to bundle the Python runtime")
    return found


def _build_runtime() -> Runtime:
    soname, lib_path = libpython_file()
    members: dict[str, bytes] = {}
    with tempfile.TemporaryDirectory(prefix="hc_runtime_") as tmp:
        work = Path(tmp)
        members[f"{BINARIES}/{soname}"] = _blank_prefixes(_elf(lib_path, work, runpath="$ORIGIN"))
        needed: set[str] = set()
        for module in sorted(_base_lib_dynload().glob("*.so")):
            if _DYNLOAD_SKIP.match(module.name):
                continue
            members[f"{LIB_DYNLOAD}/{module.name}"] = _elf(module, work, runpath=_DYNLOAD_RUNPATH)
            needed.update(_needed(module))
        for lib in sorted(n for n in needed if not _SYSTEM_LIBS.match(n) and n != soname):
            members[f"{BINARIES}/{lib}"] = _elf(_resolve_library(lib), work, runpath="$ORIGIN")
    members[STDLIB_ZIP] = _stdlib_zip()
    members.update(_numpy_files())
    return Runtime(members=members, libpython_soname=soname)


def _base_lib_dynload() -> Path:
    """lib-dynload of the base installation (a virtual environment has none of its own)."""
    return Path(sys.base_exec_prefix, sys.platlibdir, f"python{_VERSION}", "lib-dynload")


def _stdlib_dir() -> Path:
    return Path(sys.base_prefix, sys.platlibdir, f"python{_VERSION}")


def _elf(path: Path, work: Path, *, runpath: str | None) -> bytes:
    """A stripped copy of an ELF file with ``runpath`` (None: keep its own)."""
    copy = work / path.name
    shutil.copyfile(path, copy)
    try:
        subprocess.run([_tool("strip"), "--strip-unneeded", str(copy)], check=True, capture_output=True)
        if runpath is not None:
            subprocess.run([_tool("patchelf"), "--set-rpath", runpath, str(copy)], check=True,
                           capture_output=True)
    except subprocess.CalledProcessError as exc:
        raise RuntimeBuildError(f"stripping/patching {path} failed: {exc.stderr!r}") from None
    data = copy.read_bytes()
    copy.unlink()
    return data


def _needed(path: Path) -> list[str]:
    out = subprocess.run([_tool("patchelf"), "--print-needed", str(path)], check=True, capture_output=True,
                         text=True).stdout
    return out.split()


def _resolve_library(soname: str) -> Path:
    """Where the dynamic linker finds ``soname`` on the build machine (ldconfig's cache)."""
    libdir = Path(sysconfig.get_config_var("LIBDIR") or "/nonexistent")
    if (libdir / soname).is_file():
        return libdir / soname
    out = subprocess.run(["/sbin/ldconfig", "-p"], capture_output=True, text=True).stdout
    for line in out.splitlines():
        name, _, target = line.strip().partition(" => ")
        if name.split(" ")[0] == soname and "x86-64" in name and Path(target).is_file():
            return Path(target)
    raise RuntimeBuildError(f"{soname} (needed by a standard extension module) not found by ldconfig")


def _blank_prefixes(binary: bytes) -> bytes:
    """Overwrite libpython's compiled-in installation paths (unused: the home is set) in place."""
    patched = bytearray(binary)
    prefixes = {sys.base_prefix, sys.base_exec_prefix, sysconfig.get_config_var("prefix") or sys.base_prefix}
    for prefix in sorted(prefixes, key=len, reverse=True):
        needle = prefix.encode()
        start = patched.find(needle)
        while start >= 0:
            end = patched.index(b"\0", start)
            # back to the string's start (the prefix may follow other characters of one string)
            begin = patched.rfind(b"\0", 0, start) + 1
            replacement = b"/nonexistent"[: end - begin]
            patched[begin:end] = replacement + b"\0" * (end - begin - len(replacement))
            start = patched.find(needle, end)
    return bytes(patched)


def _pyc(source: bytes, display_name: str) -> bytes:
    """Unchecked-hash ``.pyc`` of ``source``; tracebacks name ``display_name`` (no build path)."""
    import marshal

    code = compile(source, display_name, "exec", dont_inherit=True, optimize=0)
    flags = 0b01  # hash-based, unchecked: the source is not there to check against
    source_hash = hashlib.blake2b(source, digest_size=8).digest()  # any 8 bytes do when unchecked
    return MAGIC_NUMBER + flags.to_bytes(4, "little") + source_hash + marshal.dumps(code)


def _stdlib_zip() -> bytes:
    root = _stdlib_dir()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as zf:
        for path in sorted(root.rglob("*.py")):
            rel = path.relative_to(root)
            top = rel.parts[0]
            if top in _STDLIB_SKIP_TOP or top.startswith(_STDLIB_SKIP_PREFIX):
                continue
            if any(part in _STDLIB_SKIP_PARTS for part in rel.parts[:-1]):
                continue
            try:
                data = _pyc(path.read_bytes(), f"<python>/{rel.as_posix()}")
            except SyntaxError:  # the odd bad-syntax test fixture
                continue
            info = zipfile.ZipInfo(rel.with_suffix(".pyc").as_posix(), date_time=(1980, 1, 1, 0, 0, 0))
            zf.writestr(info, data)
    return buffer.getvalue()


def _numpy_files() -> dict[str, bytes]:
    site = Path(numpy.__file__).resolve().parent.parent
    members: dict[str, bytes] = {}
    for folder in ("numpy", "numpy.libs"):
        root = site / folder
        if not root.is_dir():
            continue
        for path in sorted(root.rglob("*")):
            rel = path.relative_to(site)
            if not path.is_file() or any(part in _NUMPY_SKIP_PARTS for part in rel.parts[1:-1]):
                continue
            if any(rel.parts[: len(d)] == d for d in _NUMPY_SKIP_DIRS):
                continue
            if path.name == "conftest.py" or any(path.name.endswith(s) for s in _NUMPY_SKIP_SUFFIXES):
                continue
            if path.suffix == ".py":
                members[f"{SITE_PACKAGES}/{rel.with_suffix('.pyc').as_posix()}"] = _pyc(
                    path.read_bytes(), f"<site-packages>/{rel.as_posix()}")
            else:
                members[f"{SITE_PACKAGES}/{rel.as_posix()}"] = path.read_bytes()
    return members


def build_paths() -> list[str]:
    """Absolute paths of the build machine that no standalone FMU file may contain."""
    paths = {sys.prefix, sys.base_prefix, sys.exec_prefix, str(Path(sys.executable).parent),
             str(Path(numpy.__file__).resolve().parent.parent), str(Path(__file__).resolve().parents[2])}
    home = os.environ.get("HOME")
    if home and home != "/":
        paths.add(home)
    return sorted(p for p in paths if p and p != "/")
