"""One run of a sweep, as a worker (or the serial path) executes it.

:func:`execute_run` is what every dask task calls: it loads the system once
per process (cached by the SSP's content digest, so the FMUs are extracted
once per worker, not once per run), runs :func:`cosim.simulation.simulate`
with the run's parameter values as ``set_values`` on the units the process
keeps for that system (:class:`cosim.units.unit_pool.UnitPool`: instantiated once,
reset by ``fmi2Reset`` between runs, made anew after a failed run; off with
``reuse_units=False``), and computes the metrics:
the system's own end-of-run figures (``cosim.metrics.evaluate``) and the
user's expressions.  Any error becomes the run's status: a failed run never
stops the sweep.

Workers on another machine (``--scheduler``) get the SSP's bytes with the
task (scattered once to every worker) and write them to a temporary folder;
they need this package and its run-time dependencies installed
(``pip install haptic-cosim``: numpy, scipy, fmpy, pythonfmu; dask/distributed),
the same Python minor version the FMUs were built for, and nothing else.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import CosimError
from .expressions import Expression
from .output import Outcome


@dataclass(frozen=True)
class SystemRef:
    """The system a sweep runs, as a worker finds it."""

    name: str  # file name, e.g. sbw_slalom.ssp
    digest: str  # sha256 of the SSP bytes
    path: str | None = None  # valid where the path is visible (local cluster, shared disk)
    data: bytes | None = field(default=None, repr=False)  # shipped to remote workers

    @classmethod
    def from_path(cls, path: Path, ship: bool = False) -> SystemRef:
        data = path.read_bytes() if path.is_file() else None
        digest = hashlib.sha256(data if data is not None else str(path.resolve()).encode()).hexdigest()
        return cls(path.name, digest, str(path.resolve()), data if ship else None)

    def without_data(self) -> SystemRef:
        return SystemRef(self.name, self.digest, self.path, None)


@dataclass(frozen=True)
class RunSettings:
    """Everything a run needs besides its parameter values (the same for every run)."""

    system: SystemRef
    stop_time: float | None = None
    step_size: float | None = None
    start_time: float | None = None
    algorithm: str = "gauss-seidel"
    parameter_set: str | None = None
    parameter_bindings: str = "ssp"  # how the SSP's ParameterBindings read (cosim.ssp.ssd)
    fixed: tuple[tuple[str, Any], ...] = ()  # --set for every run
    expressions: tuple[tuple[str, str], ...] = ()  # (name, text)
    system_metrics: bool = True
    trajectories: str | None = None  # folder for one results CSV per run
    record: tuple[str, ...] | None = None
    max_wall_time: float | None = None  # wall-clock limit of one run [s] (cosim sweep: on by default)
    max_step_wall_time: float | None = None  # of one macro step [s]
    unit_loader: str = "auto"  # auto | binary | python (cosim run --unit-loader)
    reuse_units: bool = True  # keep the units alive across the runs of a worker, reset between runs


#: the sweep's default limits per sample: a hung unit fails its run, not the sweep
SAMPLE_MAX_WALL_TIME = 3600.0
SAMPLE_MAX_STEP_WALL_TIME = 60.0


_SYSTEMS: dict[str, Any] = {}
_POOLS: dict[tuple[str, str], Any] = {}  # (system key, unit loader) -> cosim.units.unit_pool.UnitPool


def close_pools() -> None:
    """Free the unit instances kept for the cached systems."""
    while _POOLS:
        _, pool = _POOLS.popitem()
        try:
            pool.close()
        except Exception:  # noqa: BLE001 - best effort
            pass


@atexit.register
def close_systems() -> None:
    """Free the kept units and remove the extraction folders of the cached systems when the process ends."""
    close_pools()
    while _SYSTEMS:
        _, system = _SYSTEMS.popitem()
        try:
            system.close()
        except Exception:  # noqa: BLE001 - best effort at exit
            pass


def _ssp_path(ref: SystemRef) -> Path:
    if ref.path and Path(ref.path).exists():
        return Path(ref.path)
    if ref.data is None:
        raise CosimError(f"{ref.name}: not visible on this worker ({ref.path}) and not shipped")
    folder = Path(tempfile.gettempdir()) / f"cosim_sweep_{ref.digest[:16]}"
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / ref.name
    if not target.exists():
        partial = folder / f".{ref.name}.{os.getpid()}"
        partial.write_bytes(ref.data)
        partial.replace(target)
    return target


def _system_key(ref: SystemRef, bindings: str) -> str:
    return ref.digest if bindings == "ssp" else f"{ref.digest}:{bindings}"


def load_system(ref: SystemRef, bindings: str = "ssp") -> Any:
    """The system, loaded once per process (and reading of its parameter bindings)."""
    key = _system_key(ref, bindings)
    system = _SYSTEMS.get(key)
    if system is None:
        from ..simulation import open_system

        system, _ = open_system(_ssp_path(ref), bindings)
        _SYSTEMS[key] = system
    return system


def unit_pool(ref: SystemRef, bindings: str = "ssp", loader: str = "auto") -> Any:
    """The :class:`~cosim.units.unit_pool.UnitPool` of the system in this process (one per unit loader)."""
    key = (_system_key(ref, bindings), loader)
    pool = _POOLS.get(key)
    if pool is None:
        from ..units.unit_pool import UnitPool

        pool = _POOLS[key] = UnitPool(load_system(ref, bindings), loader)
    return pool


def system_metrics(system: Any, results: Any) -> dict[str, float]:
    """The system's end-of-run figures (``cosim.metrics.evaluate``), flattened to name -> value."""
    try:
        from .. import metrics as registry
    except ImportError:
        return {}
    evaluate = getattr(registry, "evaluate", None)
    if evaluate is None:
        return {}
    found = evaluate(system, results)
    if found is None:
        return {}
    items = found if isinstance(found, (list, tuple)) else [found]
    values: dict[str, float] = {}
    for item in items:
        table = item if isinstance(item, dict) else getattr(item, "values", {})
        for key, value in table.items():
            try:
                values[key] = float(value)
            except (TypeError, ValueError):
                continue
    return values


def _in_dask_worker() -> bool:
    try:
        from distributed import get_worker

        get_worker()
    except (ImportError, ValueError, AttributeError):
        return False
    return True


def execute_run(settings: RunSettings, index: int, parameters: dict[str, Any]) -> Outcome:
    """Run one design point; never raises for a failing run (the error is the status)."""
    from ..simulation import simulate

    started = time.perf_counter()
    trajectory = None
    try:
        system = load_system(settings.system, settings.parameter_bindings)
        pool = (unit_pool(settings.system, settings.parameter_bindings, settings.unit_loader)
                if settings.reuse_units else None)
        values = dict(settings.fixed)
        values.update(parameters)
        if settings.trajectories:
            Path(settings.trajectories).mkdir(parents=True, exist_ok=True)
            trajectory = str(Path(settings.trajectories) / f"run_{index:05d}.csv")
        simulating = time.perf_counter()
        results = simulate(system, stop_time=settings.stop_time, step_size=settings.step_size,
                           start_time=settings.start_time, algorithm=settings.algorithm,
                           parameter_set=settings.parameter_set, set_values=values, output=trajectory,
                           record=list(settings.record) if settings.record else None, quiet=True,
                           in_memory=True,  # the metrics read every column: keep them, not re-read the file
                           max_wall_time=settings.max_wall_time,
                           max_step_wall_time=settings.max_step_wall_time,
                           # a unit stuck in native code cannot be interrupted: in a dask worker the
                           # watchdog ends the worker process (dask restarts it; the run fails)
                           hard_stop="cosim sweep worker" if _in_dask_worker() else None,
                           unit_loader=settings.unit_loader, unit_pool=pool)
        measuring = time.perf_counter()
        metrics = system_metrics(system, results) if settings.system_metrics else {}
        columns = {name: results[name] for name in results.names}
        columns["time"] = results.time
        for name, text in settings.expressions:
            metrics[name] = Expression(name, text).evaluate(columns)
        done = time.perf_counter()
        split = {"stepping": results.stats.wall_time, "initialization": results.stats.init_wall_time,
                 "simulate": measuring - simulating, "metrics": done - measuring}
        return Outcome(index, dict(parameters), "ok", metrics, done - started, trajectory, split)
    except CosimError as exc:
        status = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # noqa: BLE001 - any failure of a run is recorded, not raised
        last = traceback.extract_tb(exc.__traceback__)[-1:]
        where = f" ({Path(last[0].filename).name}:{last[0].lineno})" if last else ""
        status = f"{type(exc).__name__}: {exc}{where}"
    return Outcome(index, dict(parameters), status, {}, time.perf_counter() - started, trajectory)
