"""A system's copy of a unit's FMU: the same archive, the system's start values in its model description.

A host that applies no SSP binding (FMPy's ``simulate_ssp``, Ecos without ``--parameterSet``) or
cannot set an FMI Enumeration (libcosim 0.x, Ecos 0.7) runs each FMU on the start values of its
model description, and FMI 2.0 says those are the values after ``fmi2Instantiate``.  So the FMU
that a bundled SSP carries as ``resources/<unit>.fmu`` declares the *system's* values as its start
values: the parameters of the default set and, for the inputs that a connection drives, the values
they have when initialization ends (docs/other_tools.md: initialization that does not depend on the
host).  Every other member, the binaries and the code, is the byte-for-byte copy of
``build/fmus/<unit>.fmu``; the shell (``fmus/shell.py``) starts from the declared start values.

The model description is edited as text, attribute by attribute: nothing else in it changes but the
``guid``, which is derived from the unit's GUID and the new start values, so that a host that caches
extracted FMUs by GUID cannot hand out the unit's copy (with its defaults); pythonfmu's binary does not
compare the GUID it is given.
"""

from __future__ import annotations

import io
import re
import struct
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Mapping
from pathlib import Path
from xml.sax.saxutils import quoteattr

from ..errors import InputError

MODEL_DESCRIPTION = "modelDescription.xml"
_GUID = re.compile(rb'(<fmiModelDescription\b[^>]*?\sguid=)"([^"]*)"')
_NAMESPACE = uuid.UUID("0c6f2a8e-2c33-4b8e-9f39-5d0a7f1e6b41")


def declared_starts(model_description: bytes) -> dict[str, str]:
    """{variable name: start text} of every variable with a start value."""
    root = ET.fromstring(model_description)
    found: dict[str, str] = {}
    for sv in root.iter("ScalarVariable"):
        node = next(iter(sv), None)
        if node is not None and node.get("start") is not None:
            found[sv.get("name", "")] = node.get("start", "")
    return found


def with_start_values(model_description: bytes, starts: Mapping[str, str], where: str = "") -> bytes:
    """``model_description`` with the start attribute of each named variable replaced (texts as the
    model description holds them: ``repr`` of a double, an Enumeration's FMI value, ``true``...) and a
    GUID of its own when anything changed; every other byte stays."""
    current = declared_starts(model_description)
    text = model_description
    changed = {}
    for name, value in starts.items():
        if name not in current:
            raise InputError(f"{where}: the FMU declares no start value for {name!r}")
        if current[name] == value:
            continue
        pattern = re.compile(rb'(<ScalarVariable\s+name=' + re.escape(quoteattr(name).encode())
                             + rb'[^>]*>\s*<\w+\b[^>]*?\sstart=)"[^"]*"')
        replacement = quoteattr(value).encode()
        text, count = pattern.subn(lambda m, r=replacement: m.group(1) + r, text, count=1)
        if count != 1:
            raise InputError(f"{where}: cannot find the start value of {name!r} in {MODEL_DESCRIPTION}")
        changed[name] = value
    if not changed:
        return model_description
    guid = _GUID.search(text)
    if guid is None:
        raise InputError(f"{where}: {MODEL_DESCRIPTION} has no guid")
    new = "{" + str(uuid.uuid5(_NAMESPACE, guid.group(2).decode() + repr(sorted(changed.items())))) + "}"
    text = _GUID.sub(lambda m: m.group(1) + f'"{new}"'.encode(), text, count=1)
    if declared_starts(text) != {**current, **changed}:  # the edit touched exactly these values
        raise InputError(f"{where}: editing the start values of {MODEL_DESCRIPTION} failed")
    return text


def system_fmu(fmu: Path | str, starts: Mapping[str, str], where: str = "") -> bytes:
    """The bytes of ``fmu`` with :func:`with_start_values` applied to its model description: the same
    members in the same order, the same time stamps, compression and archive comment (the build stamp)."""
    fmu = Path(fmu)
    with zipfile.ZipFile(fmu) as source:
        old = source.read(MODEL_DESCRIPTION)
        new = with_start_values(old, starts, where or str(fmu))
        if new == old:
            return fmu.read_bytes()
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as dest:
            for info in source.infolist():
                if info.filename == MODEL_DESCRIPTION or not _copy_compressed(source, dest, info):
                    body = new if info.filename == MODEL_DESCRIPTION else source.read(info)
                    dest.writestr(info, body, compress_type=info.compress_type)
            dest.comment = source.comment
    return buffer.getvalue()


def _copy_compressed(source: zipfile.ZipFile, dest: zipfile.ZipFile, info: zipfile.ZipInfo) -> bool:
    """Append ``info``'s member of ``source`` to ``dest`` as its compressed bytes, with the local header
    ``dest.writestr(info, source.read(info), compress_type=info.compress_type)`` writes; False (nothing
    written) for a member this cannot copy (encrypted, ZIP64-sized, another compression).

    The same bytes as that call, without inflating and deflating the member again: zlib deflates the same
    data at the same level to the same stream, and a standalone FMU's 60 MB runtime took 3 s a copy.
    zipfile has no public call for it; this is what ``ZipFile._open_to_write`` and ``_ZipWriteFile.close``
    do for a seekable archive (tests/test_build_ssp.py compares the two ways, byte for byte)."""
    if (info.compress_type not in (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED) or info.flag_bits & 0x1
            or info.file_size * 1.05 > zipfile.ZIP64_LIMIT or info.compress_size > zipfile.ZIP64_LIMIT):
        return False
    fp = source.fp
    assert fp is not None
    fp.seek(info.header_offset)
    local = fp.read(zipfile.sizeFileHeader)
    if len(local) != zipfile.sizeFileHeader or local[:4] != zipfile.stringFileHeader:
        return False
    name_length, extra_length = struct.unpack("<HH", local[26:30])
    fp.seek(info.header_offset + zipfile.sizeFileHeader + name_length + extra_length)
    data = fp.read(info.compress_size)
    if len(data) != info.compress_size:
        return False
    crc, compress_size, file_size = info.CRC, info.compress_size, info.file_size
    info.flag_bits = 0x00
    if not info.external_attr:
        info.external_attr = 0o600 << 16
    info.CRC, info.compress_size, info.file_size = crc, compress_size, file_size
    dest.fp.seek(dest.start_dir)  # type: ignore[attr-defined,union-attr]
    info.header_offset = dest.fp.tell()  # type: ignore[union-attr]
    dest._writecheck(info)  # type: ignore[attr-defined]
    dest._didModify = True  # type: ignore[attr-defined]
    dest.fp.write(info.FileHeader(False))  # type: ignore[union-attr]
    dest.fp.write(data)  # type: ignore[union-attr]
    dest.start_dir = dest.fp.tell()  # type: ignore[attr-defined,union-attr]
    dest.filelist.append(info)
    dest.NameToInfo[info.filename] = info
    return True


def start_differences(unit_fmu: bytes, system_fmu_bytes: bytes) -> dict[str, tuple[str, str]]:
    """{variable: (the unit's start, the system's start)} where a system's FMU differs from the unit's."""
    def starts(data: bytes) -> dict[str, str]:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            return declared_starts(zf.read(MODEL_DESCRIPTION))

    mine, theirs = starts(unit_fmu), starts(system_fmu_bytes)
    return {name: (mine[name], theirs[name]) for name in theirs
            if name in mine and mine[name] != theirs[name]}
