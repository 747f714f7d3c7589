"""Checks that a command's output can be written, made before the command does any work.

A read-only folder, or an existing file where a folder should be, is bad input (exit 2, "cannot
write ..."), said before a simulation or a planning ran, not an unexpected OSError after it.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ..errors import InputError


def writable_folder(folder: Path, what: str) -> Path:
    """``folder`` made if missing and checked writable (a file is created in it and removed)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".cosim_write_check_")
        os.close(fd)
        os.unlink(probe)
    except FileExistsError:
        raise InputError(f"{folder}: cannot write {what} (a file of that name is in the way, not a "
                         "folder)") from None
    except NotADirectoryError:
        raise InputError(f"{folder}: cannot write {what} (a part of the path is a file, not a "
                         "folder)") from None
    except OSError as exc:
        raise InputError(f"{folder}: cannot write {what} ({exc.strerror or exc})") from None
    return folder


def writable_file(path: Path, what: str) -> Path:
    """``path``'s folder checked as :func:`writable_folder`, and ``path`` not a folder itself."""
    writable_folder(path.parent if str(path.parent) else Path("."), what)
    if path.is_dir():
        raise InputError(f"{path}: cannot write {what} (it is a folder)")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{path}: cannot write {what} (the file is read-only)")
    return path
