"""A shared library checked before it is loaded: a truncated ELF file must not crash the process.

``dlopen`` maps an ELF file's loadable segments by its program headers; where the file is shorter
than a segment says, touching that page raises SIGBUS and the whole process dies (the CSV of a run,
every other unit, the exit-code promise).  :func:`check_shared_library` reads the headers and
refuses a file whose headers, segments or section table reach past its end.
"""

from __future__ import annotations

import struct
from pathlib import Path

_PT_LOAD = 1


def check_shared_library(path: Path) -> None:
    """Raise ``ValueError`` naming what is wrong when ``path`` is not a whole ELF file.

    Files of other formats (a Mach-O or PE binary of another platform) are left to the loader.
    """
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(64)
        if head[:4] != b"\x7fELF":
            return
        if len(head) < 52:
            raise ValueError(f"{path.name}: truncated ELF header ({size} bytes)")
        wide = head[4] == 2
        order = "<" if head[5] == 1 else ">"
        if wide:
            if len(head) < 64:
                raise ValueError(f"{path.name}: truncated ELF header ({size} bytes)")
            phoff, shoff = struct.unpack_from(order + "QQ", head, 32)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 54)
        else:
            phoff, shoff = struct.unpack_from(order + "II", head, 28)
            phentsize, phnum, shentsize, shnum = struct.unpack_from(order + "HHHH", head, 42)
        if phoff + phnum * phentsize > size:
            raise ValueError(f"{path.name}: truncated (program headers end at {phoff + phnum * phentsize}, "
                             f"the file has {size} bytes)")
        if shoff and shoff + shnum * shentsize > size:
            raise ValueError(f"{path.name}: truncated (section headers end at {shoff + shnum * shentsize}, "
                             f"the file has {size} bytes)")
        f.seek(phoff)
        table = f.read(phnum * phentsize)
    for k in range(phnum):
        entry = table[k * phentsize:(k + 1) * phentsize]
        if wide:
            p_type, _flags, p_offset = struct.unpack_from(order + "IIQ", entry, 0)
            (p_filesz,) = struct.unpack_from(order + "Q", entry, 32)
        else:
            p_type, p_offset = struct.unpack_from(order + "II", entry, 0)
            (p_filesz,) = struct.unpack_from(order + "I", entry, 16)
        if p_type == _PT_LOAD and p_offset + p_filesz > size:
            raise ValueError(f"{path.name}: truncated (a loadable segment ends at {p_offset + p_filesz}, "
                             f"the file has {size} bytes)")
