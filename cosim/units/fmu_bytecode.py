"""The compiled code of the FMUs' Python modules, kept across runs (the direct unit loader).

Every run extracts its FMUs to new temporary folders, so Python's own ``__pycache__``
beside the sources never serves a second run: each ``cosim run`` compiled every module
of every unit again (``shell.py``, the model, the shared packages: about 0.1 s of its
start-up).  For the ``resources/`` folders the direct path imports from,
:func:`install` puts a path hook first whose loader looks the code up by the SHA-256 of
the source bytes, the interpreter's magic number and the optimization level, in
``$HAPTIC_COSIM_BYTECODE_CACHE`` (default ``~/.cache/haptic-cosim/bytecode``; an empty
value turns the cache off).  The code is the one ``compile`` makes of those bytes (its
file name is set to the module's path, as Python does for a ``.pyc``), so a unit runs
the same code whether it was compiled now or read back.

The up-to-date check of the bundled systems' FMUs (:mod:`cosim.export.fmu_build`) keeps its
scan of each source's relative imports there too (:func:`read_entry`, :func:`write_entry`,
keyed by the source's content): parsing them was most of that check.

An entry carries the SHA-256 of its payload and is checked before it is read; a
damaged entry is compiled (or scanned) again.  Nothing is written when Python is told not to write
bytecode (``PYTHONDONTWRITEBYTECODE``, ``-B``) or the folder cannot be written.
"""

from __future__ import annotations

import _imp
import hashlib
import importlib.machinery as machinery
import importlib.util
import marshal
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

#: folders whose modules (at any depth) load through the cache
_ROOTS: set[str] = set()


def cache_folder() -> Path | None:
    """Where entries go; None when the cache is off or there is no home directory."""
    configured = os.environ.get("HAPTIC_COSIM_BYTECODE_CACHE")
    if configured is not None:
        return Path(configured) if configured.strip() else None
    try:
        return Path.home() / ".cache" / "haptic-cosim" / "bytecode"
    except (RuntimeError, KeyError, OSError):
        return None


def entry_key(source: bytes) -> str:
    """The cache key of a module's source bytes (with the interpreter's magic and -O level)."""
    digest = hashlib.sha256(importlib.util.MAGIC_NUMBER)
    digest.update(b"optimize %d\n" % sys.flags.optimize)
    digest.update(source)
    return digest.hexdigest()


class CachedSourceLoader(machinery.SourceFileLoader):
    """``SourceFileLoader`` whose code comes from the content-keyed cache when it is there."""

    def get_code(self, fullname: str) -> Any:
        path = self.get_filename(fullname)
        source = self.get_data(path)
        folder = cache_folder()
        if folder is None:
            return self.source_to_code(source, path)
        entry = folder / f"{entry_key(source)}.code"
        try:
            data = entry.read_bytes()
        except OSError:
            data = b""
        if len(data) > 32 and hashlib.sha256(data[32:]).digest() == data[:32]:
            try:
                code = marshal.loads(data[32:])
            except (ValueError, EOFError, TypeError):
                code = None
            if code is not None:
                _imp._fix_co_filename(code, path)  # as importlib does for a .pyc
                return code
        code = self.source_to_code(source, path)
        if not sys.dont_write_bytecode:
            _write_entry(folder, entry, marshal.dumps(code))
        return code


def read_entry(name: str) -> bytes | None:
    """The payload of the cache entry ``name`` if it is there and intact (else None)."""
    folder = cache_folder()
    if folder is None:
        return None
    try:
        data = (folder / name).read_bytes()
    except OSError:
        return None
    if len(data) > 32 and hashlib.sha256(data[32:]).digest() == data[:32]:
        return data[32:]
    return None


def write_entry(name: str, payload: bytes) -> None:
    """Keep ``payload`` as the entry ``name`` (not when Python writes no bytecode, or cannot)."""
    folder = cache_folder()
    if folder is not None and not sys.dont_write_bytecode:
        _write_entry(folder, folder / name, payload)


def _write_entry(folder: Path, entry: Path, payload: bytes) -> None:
    """``entry`` = digest + payload, replaced atomically; a folder that cannot be written is no error."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(hashlib.sha256(payload).digest() + payload)
            os.replace(tmp, entry)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        pass


def _finder_for(path: str) -> machinery.FileFinder:
    """A path hook: the cached loader for folders under a registered root (else not ours)."""
    if not any(path == root or path.startswith(root + os.sep) for root in _ROOTS):
        raise ImportError(f"{path}: not an FMU resources folder of the direct path")
    return machinery.FileFinder(
        path,
        (machinery.ExtensionFileLoader, machinery.EXTENSION_SUFFIXES),
        (CachedSourceLoader, machinery.SOURCE_SUFFIXES),
        (machinery.SourcelessFileLoader, machinery.BYTECODE_SUFFIXES),
    )


def install(resources: str) -> None:
    """Load the modules under the folder ``resources`` (an extracted FMU's) through the cache."""
    root = os.path.abspath(resources)
    _ROOTS.add(root)
    if _finder_for not in sys.path_hooks:
        sys.path_hooks.insert(0, _finder_for)
    for cached in [p for p in sys.path_importer_cache if p == root or p.startswith(root + os.sep)]:
        del sys.path_importer_cache[cached]
