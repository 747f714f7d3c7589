"""Which instances of a system run out of process (``cosim run --isolate``).

Beside :mod:`cosim.units.provenance` (which FMUs this checkout built) and not in it, since the choice
opens the FMU files (:class:`~cosim.units.fmu_unit.FmuFile`) and the loader reads the provenance.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ..errors import InputError
from .fmu_unit import FmuFile
from .provenance import built_by_this_project


def isolated_instances(system: Any, isolate: str | Iterable[str] | None,
                       replaced: Iterable[str] = ()) -> set[str]:
    """The instances of ``system`` whose FMUs run out of process under ``isolate`` (never one of
    ``replaced``: a rig or stand-in takes its place).

    ``isolate``: None or ``"auto"`` (every FMU this checkout did not build: a third-party FMU),
    ``"all"``, ``"none"``, ``"A,B"`` or a collection of instance names (an unknown name is an
    :class:`~cosim.errors.InputError` naming the components).  Components without an FMU (a Python
    stand-in) always run in-process.
    """
    skip = set(replaced)
    fmu_components = {name: comp for name, comp in system.components.items()
                      if comp.factory is None and comp.source is not None and name not in skip}
    if isolate is None or isolate == "auto":
        chosen = set()
        for name, comp in fmu_components.items():
            if comp.fmu is None:
                comp.fmu = FmuFile(comp.source)
            if not built_by_this_project(comp.fmu):
                chosen.add(name)
        return chosen
    if isolate == "all":
        return set(fmu_components)
    if isolate == "none":
        return set()
    names = [n.strip() for n in isolate.split(",")] if isinstance(isolate, str) else list(isolate)
    if not names or any(not n for n in names):
        raise InputError(f"--isolate {isolate!r}: name instances (A,B) or choose auto, all or none")
    for name in names:
        if name not in system.components:
            from ..spelling import did_you_mean

            known = ", ".join(sorted(system.components))
            raise InputError(f"--isolate: no component {name!r} in {system.path or system.name}"
                             f"{did_you_mean(name, system.components)} (components: {known})")
        if name not in fmu_components:
            raise InputError(f"--isolate: component {name!r} is no FMU here (a stand-in or the rig takes its "
                             "place): it cannot run in a worker process")
    return set(names)
