"""Open an SSP (a zip archive or an unpacked folder) safely.

An archive is extracted into a private temporary folder, member by member,
after checks: no absolute or ``..`` paths, no member that resolves outside the
folder, no symbolic links, bounded member count and sizes (and compression
ratio, against zip bombs).  A file that is not a zip, a truncated zip and a
member with a bad CRC each get an :class:`~cosim.errors.InputError` naming the
file.
"""

from __future__ import annotations

import shutil
import stat
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

from ..errors import InputError

#: bounds on what an archive may hold
MAX_MEMBERS = 10_000
MAX_TOTAL_BYTES = 2 * 1024**3
MAX_MEMBER_BYTES = 1024**3
MAX_RATIO = 1000  # uncompressed / compressed, for members above 1 MiB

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


def _check_member(archive: Path, info: zipfile.ZipInfo, dest: Path) -> Path | None:
    name = info.filename
    pure = PurePosixPath(name.replace("\\", "/"))
    if pure.is_absolute() or name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":"):
        raise InputError(f"{archive}: member {name!r} has an absolute path (refused)")
    if ".." in pure.parts:
        raise InputError(f"{archive}: member {name!r} points outside the archive folder (refused)")
    mode = info.external_attr >> 16
    if stat.S_ISLNK(mode):
        raise InputError(f"{archive}: member {name!r} is a symbolic link (refused)")
    target = (dest / Path(*pure.parts)).resolve() if pure.parts else dest
    if target != dest and dest not in target.parents:
        raise InputError(f"{archive}: member {name!r} would be extracted outside the archive folder")
    if info.file_size > MAX_MEMBER_BYTES:
        raise InputError(f"{archive}: member {name!r} is too large ({info.file_size} bytes)")
    if info.file_size > 2**20 and info.compress_size and info.file_size / info.compress_size > MAX_RATIO:
        raise InputError(f"{archive}: member {name!r} has a suspicious compression ratio (refused)")
    if name.endswith("/"):
        return None
    return target


def extract_safely(archive: Path, dest: Path) -> None:
    """Extract the zip ``archive`` into the folder ``dest`` with every check above."""
    dest = dest.resolve()
    try:
        with zipfile.ZipFile(archive) as zf:
            infos = zf.infolist()
            if len(infos) > MAX_MEMBERS:
                raise InputError(f"{archive}: too many members ({len(infos)} > {MAX_MEMBERS})")
            total = sum(i.file_size for i in infos)
            if total > MAX_TOTAL_BYTES:
                raise InputError(f"{archive}: uncompressed size {total} bytes exceeds {MAX_TOTAL_BYTES}")
            for info in infos:
                target = _check_member(archive, info, dest)
                if target is None:
                    (dest / info.filename).mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                written = 0
                with zf.open(info) as src, open(target, "wb") as out:
                    while chunk := src.read(1 << 20):
                        written += len(chunk)
                        if written > info.file_size or written > MAX_MEMBER_BYTES:
                            raise InputError(f"{archive}: member {info.filename!r} is larger than declared")
                        out.write(chunk)
    except zipfile.BadZipFile as exc:
        raise InputError(f"{archive}: damaged zip archive ({exc})") from None
    except (EOFError, zipfile.LargeZipFile, NotImplementedError) as exc:
        raise InputError(f"{archive}: cannot read zip archive ({exc or type(exc).__name__})") from None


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
    problem = _zip_problem(path)
    if problem:
        raise InputError(f"{path}: {problem}")
    temp = Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
    try:
        extract_safely(path, temp)
        ssd = temp / SSD_NAME
        if not ssd.is_file():
            raise InputError(f"{path}: archive has no {SSD_NAME} at its root")
    except BaseException:
        shutil.rmtree(temp, ignore_errors=True)
        raise
    return SspSource(path, temp.resolve(), ssd.resolve(), temp)
