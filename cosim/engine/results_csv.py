"""The results CSV as a file: its RFC 4180 header, reading it back, locking it, atomic rewrites.

* Header names are quoted as RFC 4180 says (a name holding a comma, a double
  quote, a CR or LF, or leading/trailing blanks is put in double quotes, inner
  quotes doubled): FMI structured names such as ``A[1,2]`` are legal variable
  names.  :func:`read_header` reads such a header back (it may span lines).
* :func:`lock_output` takes an exclusive, non-blocking ``flock`` on the file
  before it is truncated, so a second run writing the same ``-o`` stops with an
  input error instead of interleaving its rows with the first one's.
* :func:`write_atomically` replaces a file by a complete new version (temporary
  file in the same folder, fsync, rename): a kill at any moment leaves either
  the old or the new file, never a mixture or an empty one.
"""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import InputError

_SPECIAL = (",", '"', "\r", "\n")


def quote_field(text: str) -> str:
    """``text`` as one RFC 4180 field (quoted only where needed)."""
    if any(c in text for c in _SPECIAL) or text != text.strip():
        return '"' + text.replace('"', '""') + '"'
    return text


def format_header(names: list[str]) -> str:
    """The header line (with its newline) for the column ``names``."""
    return ",".join(quote_field(n) for n in names) + "\n"


def read_header(path: Path) -> tuple[list[str], int]:
    """The column names of the CSV at ``path`` and the number of text lines the header takes."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f, strict=True)
            names = next(reader, None)
            lines = reader.line_num
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except csv.Error as exc:
        raise InputError(f"{path}: malformed CSV header ({exc})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if not names:
        raise InputError(f"{path}: empty file (no header)")
    return names, lines


def read_numbers(path: Path, skip_lines: int, ncols: int) -> np.ndarray:
    """The numeric rows after the header, as a (rows, ncols) array; the error names the line."""
    try:
        with open(path, encoding="utf-8-sig", newline="") as f:
            for _ in range(skip_lines):
                f.readline()
            data = np.loadtxt(f, delimiter=",", ndmin=2, dtype=float)
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file ({exc.reason})") from None
    except ValueError as exc:
        raise InputError(f"{path}: unreadable results CSV: {str(exc).splitlines()[0]}") from None
    if data.size == 0:
        return np.zeros((0, ncols))
    if data.shape[1] != ncols:
        raise InputError(f"{path}: rows have {data.shape[1]} values, the header has {ncols} columns")
    return data


def lock_output(path: Path) -> int:
    """Open ``path`` for writing and lock it (exclusive); truncated only once the lock is held.

    Returns the file descriptor (keep it open while writing; closing it releases the lock).
    """
    import fcntl
    import stat

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # O_NONBLOCK: a FIFO put at the path cannot block the open (it fails, or is refused below)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK, 0o644)
    except OSError as exc:
        raise InputError(f"{path}: cannot write the results ({exc.strerror})") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise InputError(f"{path}: cannot write the results: not a regular file (a device, FIFO or socket)")
    os.set_blocking(fd, True)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise InputError(f"{path}: another run is writing this file (it is locked); "
                         "choose another -o or wait for it to finish") from None
    os.ftruncate(fd, 0)
    return fd


def write_atomically(path: Path, data: bytes | str) -> None:
    """Replace ``path`` by ``data``: temporary file beside it, fsync, rename (and fsync the folder)."""
    payload = data.encode() if isinstance(data, str) else data
    with atomic_output(path) as out:
        out.write(payload)


def lock_in_place(path: Path) -> int:
    """Lock the file at ``path`` (made empty if absent) without truncating it: the lock ``cosim run``
    takes, for a writer that appends to or resumes a file (``cosim sweep``).  Returns the descriptor
    (closing it releases the lock).  A file replaced while the lock was being taken is locked again."""
    import fcntl
    import stat

    for _ in range(8):
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise InputError(f"{path}: cannot write the results ({exc.strerror})") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise InputError(f"{path}: not a regular file (a device, FIFO or socket): cannot write results")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise InputError(f"{path}: another run or sweep is writing this file (it is locked); "
                             "choose another -o or wait for it to finish") from None
        try:
            if os.path.samestat(os.fstat(fd), os.stat(path)):
                return fd
        except OSError:
            pass
        os.close(fd)  # renamed over meanwhile (another writer's atomic rewrite): lock the new file
    raise InputError(f"{path}: the file keeps being replaced by another process; cannot lock it")


@contextmanager
def atomic_output(path: Path, lock: list[int] | None = None) -> Iterator[io.BufferedWriter]:
    """``with atomic_output(p) as f: f.write(...)``: ``p`` appears complete, or not at all.

    ``lock`` (a one-element list holding the descriptor of a :func:`lock_in_place` lock on ``p``):
    the new file is locked before it is renamed over ``p`` and the descriptor in the list replaced,
    so the lock never lapses (another writer can never lock the new file first)."""
    import fcntl

    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    held = None
    try:
        with open(tmp, "wb") as out:
            yield out
            out.flush()
            os.fsync(out.fileno())
        if lock is not None:
            held = os.open(tmp, os.O_RDONLY | os.O_CLOEXEC)
            fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.replace(tmp, path)
    except BaseException:
        if held is not None:
            os.close(held)
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    if lock is not None and held is not None:
        old, lock[0] = lock[0], held
        os.close(old)
    try:
        dir_fd = os.open(path.parent, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(dir_fd)
    except OSError:
        pass
    finally:
        os.close(dir_fd)


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name the same file (or would: equal resolved paths)."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()
