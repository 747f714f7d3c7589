"""One check for every path a command reads or writes, made before the path is opened.

A path from the command line or from a file (a case, a sweep file, an SSD) must name what the
command expects: a **regular file** (or a symbolic link to one) for data, a DBC, an SSP or FMU
archive, a results file; a **folder** where one is expected (an output folder, a build folder,
an unpacked SSP).  A device (``/dev/zero``, ``/dev/urandom``, ``/dev/null``), a FIFO or a socket
would hang the reader or feed it without end, so it is refused before any ``open``, as are an
empty path, a NUL byte, a path longer than the system allows and a path below a file.

Every refusal is an :class:`~cosim.errors.InputError` (exit 2) naming the option or file
``what`` and the path.  :func:`open_regular` opens a file for reading without blocking (a FIFO
put in place after the check cannot hang it) and checks the opened descriptor again.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError, SimulationError

#: longest path accepted (bytes, Linux PATH_MAX less the terminating NUL)
MAX_PATH_BYTES = 4095
#: longest file or folder name in a path (bytes, Linux NAME_MAX)
MAX_NAME_BYTES = 255


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _shown(path: str) -> str:
    return path if len(path) <= 200 else path[:100] + f"...({len(path)} characters)"


def check_spelling(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a :class:`Path` if it can name a file at all (not empty, no NUL, not too long)."""
    text = os.fspath(path)
    if not isinstance(text, str):
        raise InputError(f"{what}: a path must be text, got {type(text).__name__}")
    if not text.strip():
        raise InputError(f"{what}: empty path (name a file)")
    if "\0" in text:
        raise InputError(f"{what} {_shown(text)!r}: a path cannot contain a NUL byte")
    try:
        raw = os.fsencode(text)
    except UnicodeError:
        raise InputError(f"{what} {_shown(text)!r}: the path cannot be encoded for this system") from None
    if len(raw) > MAX_PATH_BYTES:
        raise InputError(f"{what} {_shown(text)!r}: the path is too long ({len(raw)} bytes, more than "
                         f"{MAX_PATH_BYTES})")
    longest = max((len(part) for part in raw.split(b"/")), default=0)
    if longest > MAX_NAME_BYTES:
        raise InputError(f"{what} {_shown(text)!r}: a name in the path is too long ({longest} bytes, more "
                         f"than {MAX_NAME_BYTES})")
    return Path(text)


def _stat(path: Path, what: str, verb: str = "cannot use it") -> os.stat_result | None:
    """``os.stat`` (following links) or None when nothing is there; other failures are bad input."""
    try:
        return os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        if exc.errno == errno.ENOTDIR:
            raise InputError(f"{what} {_shown(str(path))}: {verb}: a part of the path is a file, "
                             "not a folder") from None
        if exc.errno == errno.ELOOP:
            raise InputError(f"{what} {_shown(str(path))}: {verb}: too many symbolic links "
                             "(a loop?)") from None
        raise InputError(f"{what} {_shown(str(path))}: {verb} ({exc.strerror})") from None


def input_file(path: str | os.PathLike[str], what: str, missing: str = "not found") -> Path:
    """An existing regular file to read (a link to one counts); anything else is refused."""
    checked = check_spelling(path, what)
    info = _stat(checked, what)
    if info is None:
        raise InputError(f"{what} {_shown(str(checked))}: {missing}")
    if not stat.S_ISREG(info.st_mode):
        raise InputError(f"{what} {_shown(str(checked))}: {_kind(info.st_mode)}, expected a regular file")
    return checked


def input_file_or_folder(path: str | os.PathLike[str], what: str, missing: str = "not found") -> Path:
    """An existing regular file or folder (an SSP archive or an unpacked one)."""
    checked = check_spelling(path, what)
    info = _stat(checked, what)
    if info is None:
        raise InputError(f"{what} {_shown(str(checked))}: {missing}")
    if not (stat.S_ISREG(info.st_mode) or stat.S_ISDIR(info.st_mode)):
        raise InputError(f"{what} {_shown(str(checked))}: {_kind(info.st_mode)}, expected a file or a folder")
    return checked


def output_file(path: str | os.PathLike[str], what: str) -> Path:
    """A file to write: absent, or a regular file; its folder absent or a folder."""
    checked = check_spelling(path, what)
    info = _stat(checked, what, "cannot write the results")
    if info is not None and not stat.S_ISREG(info.st_mode):
        raise InputError(f"{what} {_shown(str(checked))}: cannot write the results: {_kind(info.st_mode)}, "
                         "expected a regular file (or a new file)")
    _output_parent(checked, what, "cannot write the results")
    return checked


def output_folder(path: str | os.PathLike[str], what: str) -> Path:
    """A folder to write into: absent (it is made) or a folder this user may write in."""
    checked = check_spelling(path, what)
    info = _stat(checked, what)
    if info is not None:
        if not stat.S_ISDIR(info.st_mode):
            raise InputError(f"{what} {_shown(str(checked))}: cannot write there: {_kind(info.st_mode)}, "
                             "expected a folder (or a new one) to write into")
        if not os.access(checked, os.W_OK | os.X_OK):
            raise InputError(f"{what} {_shown(str(checked))}: cannot write there: this folder is not "
                             "writable")
        return checked
    _output_parent(checked, what)
    return checked


def _output_parent(path: Path, what: str, verb: str = "cannot write there") -> None:
    for parent in path.absolute().parents:
        info = _stat(parent, what, verb)
        if info is None:
            continue
        if not stat.S_ISDIR(info.st_mode):
            raise InputError(f"{what} {_shown(str(path))}: {verb}: {parent} is {_kind(info.st_mode)}, "
                             "not a folder")
        return


def make_output_folder(path: str | os.PathLike[str], what: str) -> Path:
    """:func:`output_folder`, then made (with its parents); a failure is bad input naming it."""
    checked = output_folder(path, what)
    try:
        checked.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{what} {_shown(str(checked))}: cannot write there: cannot make the folder "
                         f"({exc.strerror})") from None
    return checked


def open_regular(path: str | os.PathLike[str], what: str, mode: str = "rb"):  # noqa: ANN201 - file object
    """Open a checked input file for reading; the descriptor is checked again once open (no FIFO
    swapped in after the check can block the open or the reads)."""
    checked = input_file(path, what)
    try:
        fd = os.open(checked, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InputError(f"{what} {_shown(str(checked))}: cannot read ({exc.strerror})") from None
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode):
        os.close(fd)
        raise InputError(f"{what} {_shown(str(checked))}: {_kind(info.st_mode)}, expected a regular file")
    os.set_blocking(fd, True)
    return os.fdopen(fd, mode)


def read_bounded(path: str | os.PathLike[str], what: str, limit: int) -> bytes:
    """The bytes of a checked input file of at most ``limit`` bytes (more is refused, exit 2); read in
    pieces, so the limit is never allocated up front."""
    checked = input_file(path, what)
    chunks: list[bytes] = []
    size = 0
    with open_regular(checked, what) as f:
        while True:
            chunk = f.read(1 << 16)
            if not chunk:
                break
            size += len(chunk)
            if size > limit:
                raise InputError(f"{what} {_shown(str(checked))}: larger than {limit} bytes (refused)")
            chunks.append(chunk)
    return b"".join(chunks)


@contextmanager
def writing(what: str) -> Iterator[None]:
    """Around the writing of a command's outputs: an ``OSError`` (disk full, a file-size limit, a
    folder that vanished) becomes one :class:`~cosim.errors.SimulationError` line (exit 1) naming the
    file, instead of an unexpected error."""
    try:
        yield
    except OSError as exc:
        name = exc.filename or what
        raise SimulationError(f"{name}: cannot write {what} ({exc.strerror or exc})") from None
