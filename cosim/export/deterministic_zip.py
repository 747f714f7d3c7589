"""FMU and SSP archives written byte for byte the same on every rebuild: sorted members, fixed dates."""

from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any

from ..units.provenance import STAMP_PREFIX

#: fixed time stamp of every zip member (the zip epoch), so rebuilds do not churn
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: shared libraries (``x.so``, ``libpython3.11.so.1.0``, ``x.dll``, ``x.dylib``) get mode 755
_SHARED_LIBRARY = re.compile(r"(\.so(\.\d+)*|\.dll|\.dylib)$")


def write_deterministic_zip(
    dest: Path, members: dict[str, bytes], stamp: dict[str, Any], base: bytes | None = None
) -> None:
    """Write ``members`` sorted, with fixed dates and the stamp as comment; atomic replace.

    ``base``: a zip (written the same way) whose members come first, copied without being
    compressed again (a standalone FMU's runtime, shared by every unit).
    """
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    try:
        if base is not None:
            tmp.write_bytes(base)
        with zipfile.ZipFile(tmp, "a" if base is not None else "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(members):
                zf.writestr(zip_info(name), members[name])
            zf.comment = STAMP_PREFIX + json.dumps(stamp, sort_keys=True).encode()
        os.replace(tmp, dest)
    finally:
        if tmp.exists():
            tmp.unlink()


def zip_info(name: str) -> zipfile.ZipInfo:
    """A member's header: fixed date, mode 755 for shared libraries, stored if already a zip."""
    info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
    # an FMU inside an SSP is a zip already: store it as is
    info.compress_type = zipfile.ZIP_STORED if name.endswith(".fmu") else zipfile.ZIP_DEFLATED
    shared_library = _SHARED_LIBRARY.search(name) is not None
    info.external_attr = (0o755 if shared_library else 0o644) << 16
    return info
