"""Run an SSP with libcosim (libcosimpy) in a child process: the cross-tool reference.

libcosim aborts the whole process on some model errors (``terminate called
after throwing``), and every Python FMU shares the interpreter it is loaded
into; so the reference run happens in a fresh ``python -m cosim.libcosim_run``
process that records every Real output with a time-series observer and hands
back an ``.npz`` file (``time:<name>`` and ``value:<name>`` arrays, plus
``wall``: seconds of load + run).

libcosim 0.x ignores FMI 2.0 Enumeration variables (its issue #246: "FMI 2.0
Enumeration variable type not supported, variable ... will be ignored"), so an SSP
that sets one (``driver.profile``, ``sbw_reference.input_hold``) would run with the
FMU's start value there.  :func:`libcosim_view` hands libcosim a copy whose FMUs
declare those variables as Integers of the same value reference and range
(:func:`cosim.ssp.integer_enumerations.integer_enumeration_view`, which Ecos needs
as well); the binaries are the same, and libcosim sets them by their integer value
(``ssv:Integer``, as our writer writes them, or ``CosimExecution.integer_initial_value``).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .errors import SimulationError


def libcosim_view(ssp: str | Path, folder: str | Path) -> Path:
    """``ssp`` (archive or folder) as libcosim 0.x can set it: a copy in ``folder`` whose FMUs
    declare their Enumeration variables as Integers (see the module docstring), or ``ssp``
    itself when no FMU in it has one."""
    from .ssp.integer_enumerations import integer_enumeration_view

    return integer_enumeration_view(ssp, folder)


def _record(ssp: str, stop: float, out: str, scenario: str = "", record: str = "") -> None:
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    t0 = time.perf_counter()
    execution = CosimExecution.from_ssp_file(ssp)
    observer = CosimObserver.create_time_series()
    execution.add_observer(observer)
    if scenario:  # libcosim's own scenario manager reads the file
        from libcosimpy.CosimManipulator import CosimManipulator

        manager = CosimManipulator.create_scenario_manager()
        execution.add_manipulator(manager)
        if not execution.load_scenario(manager, scenario):
            raise SystemExit(f"libcosim refused the scenario {scenario}")
    extra = set(record.split(",")) if record else set()  # inputs and parameters to record as well
    observed = []
    for info in execution.slave_infos():
        name = info.name.decode()
        for var in execution.slave_variables(info.index):
            is_output = (var.causality == CosimVariableCausality.OUTPUT.value
                         or f"{name}.{var.name.decode()}" in extra)
            if is_output and var.type == CosimVariableType.REAL.value:
                observer.start_time_series(info.index, var.reference, CosimVariableType.REAL)
                observed.append((f"{name}.{var.name.decode()}", info.index, var.reference))
    execution.simulate_until(int(round(stop * 1e9)))
    wall = time.perf_counter() - t0
    arrays: dict[str, np.ndarray] = {"wall": np.array(wall)}
    chunk = 50_000
    for qualified, index, ref in observed:
        times: list[float] = []
        values: list[float] = []
        while True:  # in chunks: the call allocates its buffers at the requested size
            t, _, x = observer.time_series_real_samples(index, ref, len(times), chunk)
            times += t
            values += x
            if len(t) < chunk:
                break
        arrays[f"time:{qualified}"] = np.asarray(times, dtype=float) * 1e-9
        arrays[f"value:{qualified}"] = np.asarray(values, dtype=float)
    np.savez(out, **arrays)


def run_libcosim(ssp: str | Path, stop: float, timeout: float = 600.0, scenario: str | Path | None = None,
                 record: tuple[str, ...] = (), *,
                 view: bool = True) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], float]:
    """(times, values, wall seconds) per Real output ``instance.variable``, from libcosim; with
    ``scenario`` (an OSP scenario file) run through libcosim's scenario manager, ``record`` naming
    inputs or parameters recorded as well.

    ``view``: run :func:`libcosim_view` of the SSP (its Enumerations settable); ``False``: the SSP as
    it is (a bundled SSP's FMUs carry the system's values as start values, Enumerations included)."""
    with tempfile.TemporaryDirectory(prefix="cosim_libcosim_") as tmp:
        out = Path(tmp) / "run.npz"
        resolved = Path(ssp).resolve()
        target = str(libcosim_view(resolved, tmp) if view else resolved)  # the child runs in its own folder
        command = [sys.executable, "-m", "cosim.libcosim_run", target, repr(float(stop)), str(out),
                   str(Path(scenario).resolve()) if scenario else "", ",".join(record)]
        proc = subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=tmp)
        if proc.returncode != 0 or not out.exists():
            tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-5:])
            raise SimulationError(f"libcosim failed on {ssp} (exit {proc.returncode}): {tail}")
        data = np.load(out)
        times = {k[5:]: data[k] for k in data.files if k.startswith("time:")}
        values = {k[6:]: data[k] for k in data.files if k.startswith("value:")}
        return times, values, float(data["wall"])


if __name__ == "__main__":
    _record(sys.argv[1], float(sys.argv[2]), sys.argv[3], *sys.argv[4:6])
