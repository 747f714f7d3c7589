"""Open an SSP (a zip archive or an unpacked folder) safely.

An archive is extracted into a private temporary folder, member by member,
after checks: no absolute or ``..`` paths, no member that resolves outside the
folder, no symbolic links, bounded member count and sizes (and compression
ratio, against zip bombs).  A file that is not a zip, a truncated zip and a
member with a bad CRC each get an :class:`~cosim.errors.InputError` naming the
file.

One policy serves every archive the package opens: the SSP, an SSP nested in
it, every FMU inside either, and an FMU named on the command line
(:mod:`cosim.units.fmu_unit` extracts with :func:`extract_safely` too).  The bytes
written by all the archives of one load share one :class:`ExtractionBudget`
(:data:`MAX_TOTAL_BYTES`), so nesting cannot multiply the bound.
"""

from __future__ import annotations

import contextvars
import os
import shutil
import stat
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from ..errors import InputError, SimulationError

#: bounds on what an archive may hold (documented in docs/reliability.md)
MAX_MEMBERS = 10_000
MAX_TOTAL_BYTES = 1024**3  # everything extracted for one load (SSP + nested SSPs + FMUs)
MAX_MEMBER_BYTES = 512 * 1024**2
MAX_RATIO = 200  # uncompressed / compressed, for members above RATIO_FLOOR
RATIO_FLOOR = 1024**2
MAX_NAME_LENGTH = 1024


class ExtractionBudget:
    """Bytes that may still be extracted in one load (shared by nested archives)."""

    def __init__(self, total: int | None = None) -> None:
        self.total = MAX_TOTAL_BYTES if total is None else total
        self.used = 0

    def take(self, archive: Path, nbytes: int) -> None:
        self.used += nbytes
        if self.used > self.total:
            raise InputError(f"{archive}: extracting it exceeds the bound of {self.total} bytes for one "
                             "system (archives nested in the SSP count together; refused)")


_BUDGET: contextvars.ContextVar[ExtractionBudget | None] = contextvars.ContextVar("cosim_budget",
                                                                                 default=None)


def current_budget() -> ExtractionBudget:
    """The budget of the load in progress, or a fresh one."""
    return _BUDGET.get() or ExtractionBudget()


class budget_scope:
    """``with budget_scope():`` every archive extracted inside shares one budget (re-entrant)."""

    def __enter__(self) -> ExtractionBudget:
        existing = _BUDGET.get()
        self._token = None if existing is not None else _BUDGET.set(ExtractionBudget())
        return _BUDGET.get()  # type: ignore[return-value]

    def __exit__(self, *exc: object) -> None:
        if self._token is not None:
            _BUDGET.reset(self._token)


SSD_NAME = "SystemStructure.ssd"


class SspSource:
    """An SSP's files on disk: ``root`` holds ``SystemStructure.ssd`` and ``resources/``.

    ``path`` is what the user named (archive or folder).  A temporary
    extraction folder is removed by :meth:`close` (also on garbage collection).
    """

    def __init__(self, path: Path, root: Path, ssd: Path, temp: Path | None) -> None:
        self.path = path
        self.root = root
        self.ssd = ssd
        self._temp = temp

    def close(self) -> None:
        if self._temp is not None:
            shutil.rmtree(self._temp, ignore_errors=True)
            self._temp = None

    def __del__(self) -> None:
        self.close()

    def __enter__(self) -> SspSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _resolved_target(dest: Path, parts: tuple[str, ...], folders: dict[tuple[str, ...], str]) -> Path:
    """``(dest / *parts).resolve()``, with the folders' resolutions kept in ``folders`` (one
    extraction's: it writes no links, so a folder resolves the same for all its members).  Only
    the last component is looked at on disk for each member, instead of every component."""
    head = parts[:-1]
    folder = folders.get(head)
    if folder is None:
        folder = folders[head] = os.path.realpath(os.path.join(dest, *head))
    target = os.path.join(folder, parts[-1])
    if os.path.islink(target):
        target = os.path.realpath(target)
    return Path(target)


def _check_member(archive: Path, info: zipfile.ZipInfo, dest: Path,
                  folders: dict[tuple[str, ...], str] | None = None) -> Path | None:
    name = info.filename
    if len(name) > MAX_NAME_LENGTH or "\0" in name:
        raise InputError(f"{archive}: member name {name[:60]!r}... is too long or has a NUL (refused)")
    pure = PurePosixPath(name.replace("\\", "/"))
    if pure.is_absolute() or name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":"):
        raise InputError(f"{archive}: member {name!r} has an absolute path (refused)")
    if ".." in pure.parts:
        raise InputError(f"{archive}: member {name!r} points outside the archive folder (refused)")
    mode = info.external_attr >> 16
    if stat.S_ISLNK(mode):
        raise InputError(f"{archive}: member {name!r} is a symbolic link (refused)")
    if not pure.parts:
        target = dest
    elif folders is not None:
        target = _resolved_target(dest, pure.parts, folders)
    else:
        target = (dest / Path(*pure.parts)).resolve()
    text, root = str(target), str(dest)
    if text != root and not text.startswith(root if root.endswith(os.sep) else root + os.sep):
        raise InputError(f"{archive}: member {name!r} would be extracted outside the archive folder")
    if info.file_size > MAX_MEMBER_BYTES:
        raise InputError(f"{archive}: member {name!r} is too large ({info.file_size} bytes)")
    if info.file_size > RATIO_FLOOR and info.file_size > MAX_RATIO * max(1, info.compress_size):
        raise InputError(f"{archive}: member {name!r} has a suspicious compression ratio (refused)")
    if name.endswith("/"):
        return None
    return target


def extract_safely(archive: Path, dest: Path, budget: ExtractionBudget | None = None, *,
                   defer: tuple[str, ...] = (), only: tuple[str, ...] | None = None) -> bool:
    """Extract the zip ``archive`` into the folder ``dest`` with every check above.

    ``budget`` (default: the current load's) is charged with the bytes actually written.
    ``defer``: member name prefixes not written now (an FMU's ``binaries/``, which the direct
    unit loader never opens); they are checked like the others (names, sizes, ratio, the total)
    all the same.  ``only``: write just the members with these prefixes (what an earlier call
    deferred).  Returns whether members were deferred.
    """
    budget = budget or current_budget()
    dest = dest.resolve()
    deferred = False
    folders: dict[tuple[str, ...], str] = {}  # resolved folders of this extraction
    made: set[Path] = set()  # folders created (or found) by this extraction
    try:
        with zipfile.ZipFile(archive) as zf:
            infos = zf.infolist()
            if len(infos) > MAX_MEMBERS:
                raise InputError(f"{archive}: too many members ({len(infos)} > {MAX_MEMBERS})")
            total = sum(i.file_size for i in infos)
            if total > budget.total - budget.used:
                raise InputError(f"{archive}: uncompressed size {total} bytes exceeds the bound of "
                                 f"{budget.total} bytes for one system ({budget.used} already extracted)")
            for info in infos:
                target = _check_member(archive, info, dest, folders)
                if only is not None and not info.filename.startswith(only):
                    continue
                if defer and info.filename.startswith(defer):
                    deferred = True
                    continue
                if target is None:
                    parts = PurePosixPath(info.filename.replace("\\", "/")).parts
                    (dest / Path(*parts) if parts else dest).mkdir(parents=True, exist_ok=True)
                    continue
                if target.parent not in made:
                    target.parent.mkdir(parents=True, exist_ok=True)
                    made.add(target.parent)
                written = 0
                with zf.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(1 << 20):
                        written += len(chunk)
                        if written > info.file_size or written > MAX_MEMBER_BYTES:
                            raise InputError(f"{archive}: member {info.filename!r} is larger than declared")
                        budget.take(archive, len(chunk))
                        out.write(chunk)
    except zipfile.BadZipFile as exc:
        raise InputError(f"{archive}: damaged zip archive ({exc})") from None
    except (EOFError, zipfile.LargeZipFile, NotImplementedError, RuntimeError, ValueError) as exc:
        # RuntimeError: an encrypted member; ValueError: odd headers (e.g. negative sizes)
        raise InputError(f"{archive}: cannot read zip archive ({exc or type(exc).__name__})") from None
    except OSError as exc:
        if isinstance(exc, FileNotFoundError | IsADirectoryError | NotADirectoryError | FileExistsError):
            raise InputError(f"{archive}: odd archive layout ({exc.strerror}: "
                             f"{Path(exc.filename or '').name!r})") from None
        # the disk, not the archive (full, a file-size limit): the run fails
        raise SimulationError(f"{archive}: cannot extract to {dest} ({exc.strerror or exc})") from None
    return deferred


def _zip_problem(path: Path) -> str | None:
    """Why ``path`` is no usable zip (None when it is one)."""
    with open(path, "rb") as f:
        head = f.read(4)
    if zipfile.is_zipfile(path):
        return None
    if head in (b"PK\x03\x04", b"PK\x05\x06"):
        return "truncated or damaged zip archive (no valid central directory)"
    return "not a zip archive (an SSP is a zip file or a folder)"


def open_ssp(path: str | Path) -> SspSource:
    """Make an SSP's files available on disk, checking that the SSD exists."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    if path.is_dir():
        ssd = path / SSD_NAME
        if not ssd.is_file():
            raise InputError(f"{path}: folder has no {SSD_NAME}")
        return SspSource(path, path.resolve(), ssd.resolve(), None)
    if path.suffix.lower() == ".ssd":
        return SspSource(path, path.resolve().parent, path.resolve(), None)
    try:
        problem = _zip_problem(path)
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if problem:
        raise InputError(f"{path}: {problem}")
    temp = Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
    try:
        extract_safely(path, temp, current_budget())
        ssd = temp / SSD_NAME
        if not ssd.is_file():
            raise InputError(f"{path}: archive has no {SSD_NAME} at its root")
    except BaseException:
        shutil.rmtree(temp, ignore_errors=True)
        raise
    return SspSource(path, temp.resolve(), ssd.resolve(), temp)
