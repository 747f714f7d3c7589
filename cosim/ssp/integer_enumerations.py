"""An SSP whose FMUs declare their Enumeration variables as Integers: for hosts that cannot set an
FMI 2.0 Enumeration.

libcosim 0.x and Ecos 0.7 drop FMI 2.0 Enumeration variables from the model descriptions they read
(libcosim: "FMI 2.0 Enumeration variable type not supported, variable ... will be ignored", its issue
#246; Ecos: ``fmi2_model_description.cpp`` skips them), so neither applies a binding to one: Ecos
warns "No variable named 'profile' of type int registered" and runs the FMU's start value.  Nor can
the SSV say it the SSP 1.0 way: ``<ssv:Enumeration value="slalom"/>`` makes Ecos refuse the whole SSP
("Unknown XML node in ssv:Parameter encountered!") and libcosim abort (``COSIM_PANIC``), which is
why the bundled SSPs bind an Enumeration by its FMI value (``ssv:Integer``).

:func:`integer_enumeration_view` writes a copy of the SSP whose FMUs declare those variables as
``Integer`` of the same value reference, start and range
(:func:`cosim.export.model_description.enumerations_as_integers`); the binaries are the same (an
enumeration's C calls are ``fmi2Get/SetInteger``), so such a host then applies the ``ssv:Integer``
values.  Command line: ``python -m cosim.ssp.integer_enumerations SSP FOLDER`` prints the copy's path.
"""

from __future__ import annotations

import io
import shutil
import sys
import zipfile
from pathlib import Path


def fmu_with_integer_enumerations(data: bytes) -> bytes | None:
    """The FMU archive ``data`` with its Enumerations declared as Integers (None: none to change)."""
    from ..export.model_description import enumerations_as_integers

    with zipfile.ZipFile(io.BytesIO(data)) as fmu:
        xml = fmu.read("modelDescription.xml")
        if b"<Enumeration" not in xml:
            return None
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as dest:
            for info in fmu.infolist():
                body = fmu.read(info)
                if info.filename == "modelDescription.xml":
                    body = enumerations_as_integers(body)
                dest.writestr(info, body)
    return out.getvalue()


def integer_enumeration_view(ssp: str | Path, folder: str | Path) -> Path:
    """``ssp`` (archive or folder) as a host that ignores FMI 2.0 Enumerations can set it: a copy in
    ``folder`` (same name) whose FMUs declare their Enumeration variables as Integers, or ``ssp``
    itself when no FMU in it has one."""
    source, folder = Path(ssp), Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if source.is_dir():
        fmus = sorted(source.rglob("*.fmu"))
        changed = {f: fmu_with_integer_enumerations(f.read_bytes()) for f in fmus}
        if not any(v is not None for v in changed.values()):
            return source
        target = folder / source.name
        shutil.copytree(source, target)
        for f, data in changed.items():
            if data is not None:
                (target / f.relative_to(source)).write_bytes(data)
        return target
    with zipfile.ZipFile(source) as archive:
        members = {info.filename: (info, archive.read(info)) for info in archive.infolist()}
    changed = {name: fmu_with_integer_enumerations(body) for name, (_, body) in members.items()
               if name.endswith(".fmu")}
    if not any(v is not None for v in changed.values()):
        return source
    target = folder / source.name
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as dest:
        for name, (info, body) in members.items():
            new = changed.get(name)
            dest.writestr(info, body if new is None else new)
    return target


if __name__ == "__main__":
    if len(sys.argv) != 3:
        print("usage: python -m cosim.ssp.integer_enumerations SSP FOLDER", file=sys.stderr)
        sys.exit(2)
    try:
        print(integer_enumeration_view(sys.argv[1], sys.argv[2]))
    except (OSError, zipfile.BadZipFile, KeyError) as exc:  # KeyError: an FMU without modelDescription.xml
        print(f"{sys.argv[1]}: {exc}", file=sys.stderr)
        sys.exit(2)
