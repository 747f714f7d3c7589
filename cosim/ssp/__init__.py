"""SSP 1.0 systems: safe archive access, the SSD/SSV reader (and the writer, ``writer.py``).

``load_ssp(path)`` opens an archive or folder and returns the flattened
:class:`cosim.engine.system.System`; call ``system.close()`` (or use it as a context
manager) to remove the extraction folder.
"""

from __future__ import annotations

from pathlib import Path

from ..engine.system import System
from .archive import SspSource, budget_scope, open_ssp


def load_ssp(path: str | Path, bindings: str = "ssp") -> System:
    """Read the SSP archive/folder (or a bare ``.ssd`` file) at ``path``.

    ``bindings``: ``"ssp"`` (SSP 1.0: all parameter bindings apply, in order) or ``"libcosim"`` (the
    bindings of an element are alternative sets, the first is the default); see :mod:`cosim.ssp.ssd`.
    Every archive extracted on the way (nested SSPs, FMUs) shares one extraction budget.
    """
    from .ssd import read_ssd

    with budget_scope():
        source = open_ssp(path)
        try:
            return read_ssd(source, bindings)
        except BaseException:
            source.close()
            raise


__all__ = ["SspSource", "load_ssp", "open_ssp"]
