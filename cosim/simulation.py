"""``simulate()``: run an SSP system (or a :class:`~cosim.engine.system.System`) and get :class:`Results`.

::

    from cosim.simulation import simulate
    res = simulate("sbw_circle.ssp", stop_time=5.0, set_values={"mrac.k_1": 2.0}, output="out.csv")
    res.time, res["mrac.e_1"], res.units["mrac.e_1"], res.stats.real_time_factor

Every argument defaults to the system's ``DefaultExperiment`` (start, stop,
OSP base step).  ``replace_units={instance: unit}`` swaps an instance for any
other :class:`~cosim.engine.component.Unit` with the same variables (a HIL rig
adapter, a Python stand-in); a unit with ``real_time = True`` makes the run
paced against the wall clock.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from .engine.component import Unit
from .engine.loop_priority import DEFAULT_PRIORITY, check_priority, loop_priority
from .engine.master import Master, RunStats
from .engine.observers import MemoryRecorder, ProgressBar, csv_writer, units_path
from .engine.pacing import Pacer, frozen_heap
from .engine.results_csv import read_header, read_numbers
from .engine.system import System
from .engine.watchdog import WallClockExceeded, Watchdog
from .errors import CosimError, InputError, Interrupted, SimulationError
from .units.unit_pool import UnitPool

#: bounds on a run's time axis (docs/reliability.md)
MAX_TIME = 1e12
#: 1e9 steps are 11.6 days at 1 ms and hours of wall time even for the smallest units: more
#: (a --stop-time of 2^31 s at 10 ms) would not end in anyone's lifetime
MAX_STEPS = 1e9


class Results:
    """Recorded trajectories: ``time``, one array per column, units per column.

    Held in memory, or (``simulate(..., output=..., in_memory=False)``, what ``cosim run`` does)
    read back from the results CSV one column at a time, when first asked for.
    """

    def __init__(self, time: np.ndarray | None, columns: Mapping[str, np.ndarray],
                 units: dict[str, str | None], stats: RunStats | None = None, csv_path: Path | None = None,
                 system: System | None = None, names: list[str] | None = None):
        self._time = time
        self._columns = columns
        self.names = list(names if names is not None else columns)
        self.units = dict(units)
        self.stats = stats or RunStats()
        self.csv_path = csv_path
        self.system = system

    @property
    def time(self) -> np.ndarray:
        if self._time is None:
            self._time = self._columns["time"]
        return self._time

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "time":
            return self.time
        if name not in self.names:
            raise KeyError(f"no column {name!r} in the results")
        return self._columns[name]

    def __contains__(self, name: object) -> bool:
        return name == "time" or name in self.names

    def __len__(self) -> int:
        return len(self.time)

    def select(self, pattern: str) -> list[str]:
        from .engine.master import pattern_matches

        return [n for n in self.names if pattern_matches(pattern, n)]

    def final(self, name: str) -> Any:
        return self[name][-1]

    @classmethod
    def from_csv(cls, path: str | Path, lazy: bool = False) -> Results:
        """Read a results CSV written by ``cosim run`` (units from its sidecar JSON).

        The header is RFC 4180 (quoted names may hold commas and newlines); every value must
        be a number (NaN/Inf are refused: the row and column are named).
        """
        path = Path(path)
        if not path.is_file():
            raise InputError(f"{path}: results file not found")
        names, header_lines = read_header(path)
        if not names or names[0] != "time":
            raise InputError(f"{path}: not a results CSV (first column must be 'time')")
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise InputError(f"{path}: duplicate column name(s) {dupes[:5]}")
        units = read_units_sidecar(path)
        unit_map = {n: units.get(n) for n in names[1:]}
        if lazy:
            return cls(None, CsvColumns(path, names, header_lines), unit_map, csv_path=path, names=names[1:])
        data = read_numbers(path, header_lines, len(names))
        bad = np.argwhere(~np.isfinite(data))
        if bad.size:
            r, c = bad[0]
            raise InputError(f"{path}: row {int(r) + 1}, column {names[c]!r}: value {float(data[r, c])!r} "
                             "is not finite")
        columns = {n: data[:, i] for i, n in enumerate(names) if i > 0}
        return cls(data[:, 0], columns, unit_map, csv_path=path)


class CsvColumns(Mapping[str, np.ndarray]):
    """Columns of a results CSV, each read from the file when first asked for (then kept)."""

    def __init__(self, path: Path, names: list[str], header_lines: int) -> None:
        self.path, self.names, self.header_lines = path, names, header_lines
        self._index = {n: i for i, n in enumerate(names)}
        self._cache: dict[str, np.ndarray] = {}

    #: a file up to this size is read whole at the first access (one parse instead of one per column)
    WHOLE_FILE_BYTES = 32 * 1024**2

    def __getitem__(self, name: str) -> np.ndarray:
        found = self._cache.get(name)
        if found is None and not self._cache and self.path.stat().st_size <= self.WHOLE_FILE_BYTES:
            data = read_numbers(self.path, self.header_lines, len(self.names))
            self._cache = {n: data[:, i].copy() for i, n in enumerate(self.names)}
            found = self._cache[name]
        if found is None:
            i = self._index[name]
            with open(self.path, encoding="utf-8-sig", newline="") as f:
                for _ in range(self.header_lines):
                    f.readline()
                found = np.loadtxt(f, delimiter=",", usecols=(i,), ndmin=1, dtype=float)
            self._cache[name] = found
        return found

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)


def read_units_sidecar(path: Path) -> dict[str, str | None]:
    """The units sidecar of the results CSV ``path`` ({} when missing; an error when corrupt)."""
    sidecar = units_path(path)
    if not sidecar.is_file():
        return {}
    try:
        units = json.loads(sidecar.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, OSError) as exc:
        raise InputError(f"{sidecar}: corrupt units sidecar ({exc})") from None
    if not isinstance(units, dict) or not all(isinstance(v, str | None) for v in units.values()):
        raise InputError(f"{sidecar}: corrupt units sidecar (expected {{column: unit}})")
    return units


def open_system(system: str | Path | System, bindings: str = "ssp") -> tuple[System, bool]:
    """The system object, and whether the caller owns it (must close it).

    ``bindings``: how an SSP's parameter bindings are read (:func:`cosim.ssp.load_ssp`).
    """
    if isinstance(system, System):
        return system, False
    from .file_paths import check_spelling, input_file_or_folder
    from .ssp import load_ssp

    path = check_spelling(system, "system")  # empty, NUL byte, too long: bad input, not an OSError
    if os.path.lexists(path):
        return load_ssp(input_file_or_folder(path, "system"), bindings), True
    if path.parent == Path(".") and path.suffix in ("", ".ssp"):  # a bundled system by name
        try:
            from .export.systems import resolve_system
        except ImportError as exc:
            raise InputError(f"{system}: no such file, and bundled systems are unavailable ({exc})") from None
        resolved = resolve_system(str(system))
        return load_ssp(resolved, bindings), True
    raise InputError(f"{system}: no such file or folder")


class _Interrupt:
    """Set by SIGINT/SIGTERM/SIGHUP/SIGQUIT; the master loop checks it between macro steps.

    Raising from the handler itself could land inside a Python FMU's code (all
    Python FMUs share this interpreter) and turn a Ctrl-C into an FMU error; so
    the first signal only sets the flag, a second one raises at once.
    """

    def __init__(self) -> None:
        self.signal: int | None = None

    def __bool__(self) -> bool:
        return self.signal is not None


@contextmanager
def _interrupt_flag() -> Iterator[_Interrupt]:
    """Install SIGINT/SIGTERM/SIGHUP/SIGQUIT handlers setting the flag (main thread only)."""
    flag = _Interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: Any) -> None:
        if flag.signal is not None:
            raise KeyboardInterrupt(signal.Signals(signum).name)
        flag.signal = signum

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT):
        try:
            previous[sig] = signal.signal(sig, handler)
        except ValueError:
            pass
    try:
        yield flag
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _steps_between(start: float, stop: float, step: float) -> int:
    ratio = (stop - start) / step
    near = round(ratio)
    # whole steps that end at or before the stop time: the last step never goes past it
    return int(near) if abs(ratio - near) < 1e-9 * max(1.0, abs(ratio)) else int(math.floor(ratio))


def simulate(
    system: str | Path | System,
    stop_time: float | None = None,
    step_size: float | None = None,
    start_time: float | None = None,
    algorithm: str = "gauss-seidel",
    parameter_set: str | None = None,
    set_values: Mapping[str, Any] | None = None,
    output: str | Path | None = None,
    record: Iterable[str] | None = None,
    quiet: bool = True,
    real_time: float | None = None,
    replace_units: Mapping[str, Unit] | None = None,
    output_interval: float | None = None,
    step_multiples: Mapping[str, int] | None = None,
    unit_loader: str = "auto",
    in_memory: bool | None = None,
    max_wall_time: float | None = None,
    max_step_wall_time: float | None = None,
    hard_stop: str | None = None,
    unit_pool: UnitPool | None = None,
    changes: Any = None,
    isolate: str | Iterable[str] | None = None,
    unit_memory_limit: int | None = None,
    rt_priority: int = DEFAULT_PRIORITY,
) -> Results:
    """Run ``system`` and return its :class:`Results` (see the module docstring).

    ``in_memory``: keep every recorded row in memory (default: only when there is no ``output``;
    otherwise the results are read back from the CSV, a column when first used, so memory stays
    flat with run length).  ``max_wall_time`` / ``max_step_wall_time``: wall-clock limits [s] for
    the run and for one macro step (off by default), see :mod:`cosim.engine.watchdog`.  ``hard_stop``
    (the command line's name, e.g. ``"cosim run"``): a unit that does not return within the grace
    time after a limit or SIGTERM ends the process (valid CSV, temporary folders removed).
    ``unit_pool`` (a :class:`~cosim.units.unit_pool.UnitPool` of this very ``system``): the units come
    from it, reset from an earlier run, and go back to it (discarded when the run fails); its loader is
    the run's.  ``changes`` (a :class:`~cosim.engine.changes.ChangePlan`): a scenario and/or the live
    console change variables during the run; every change is in ``<output>.events.json``.
    ``isolate``: which FMUs run in a worker process of their own
    (:mod:`cosim.units.isolated_unit`): None/``"auto"`` every FMU this checkout did not build,
    ``"all"``, ``"none"``, or instance names; ``unit_memory_limit``: such a worker's address-space
    limit [MiB] (default 4096; not with ``unit_pool``, whose units are its own).
    ``rt_priority``: with ``real_time``, the loop's thread runs its steps at this SCHED_FIFO priority
    where permitted (:mod:`cosim.engine.loop_priority`; reported in ``stats.scheduling``, never fatal);
    0: normal priority.
    """
    for label, limit in (("max_wall_time", max_wall_time), ("max_step_wall_time", max_step_wall_time)):
        if limit is not None and not (limit > 0 and math.isfinite(limit)):
            raise InputError(f"{label} {limit!r}: must be a positive number of seconds")
    try:
        check_priority(rt_priority)
    except ValueError as exc:
        raise InputError(f"rt_priority: {exc}") from None
    sys_obj, owned = open_system(system)
    if unit_pool is not None and (unit_pool.system is not sys_obj or replace_units
                                  or unit_loader not in ("auto", unit_pool.unit_loader)):
        if owned:
            sys_obj.close()
        raise ValueError("unit_pool: a pool of the System object being run, with the run's unit loader, "
                         "and no replace_units")
    options = _Options(in_memory, max_wall_time, max_step_wall_time, hard_stop, sys_obj if owned else None,
                       unit_pool, isolate, unit_memory_limit)
    options.changes = changes
    options.rt_priority = rt_priority if real_time is not None else 0  # a rig config sets its own
    try:
        return _run(sys_obj, stop_time, step_size, start_time, algorithm, parameter_set, set_values, output,
                    record, quiet, real_time, replace_units, output_interval, step_multiples, options,
                    unit_loader)
    finally:
        if owned:
            sys_obj.close()


class _Options:
    """The run's resource options (memory, wall-clock limits, hard stop)."""

    def __init__(self, in_memory: bool | None, max_wall_time: float | None, max_step_wall_time: float | None,
                 hard_stop: str | None, owned_system: System | None,
                 unit_pool: UnitPool | None = None, isolate: str | Iterable[str] | None = None,
                 unit_memory_limit: int | None = None) -> None:
        self.in_memory = in_memory
        self.isolate = isolate
        self.unit_memory_limit = unit_memory_limit
        self.max_wall_time = max_wall_time
        self.max_step_wall_time = max_step_wall_time
        self.hard_stop = hard_stop
        self.owned_system = owned_system
        self.unit_pool = unit_pool
        self.changes: Any = None  # a cosim.engine.changes.ChangePlan
        self.rt_priority = 0  # SCHED_FIFO priority of the paced loop's thread (0: as it is)


def time_axis(system: System, start_time: float | None, stop_time: float | None,
              step_size: float | None) -> tuple[float, float, float]:
    """(start, stop, step) of a run of ``system``: the given times, else the SSD's; refused
    (:class:`~cosim.errors.InputError`) unless within the bounds of docs/reliability.md."""
    exp = system.experiment
    start = float(start_time if start_time is not None else exp.start_time or 0.0)
    stop = stop_time if stop_time is not None else exp.stop_time
    step = step_size if step_size is not None else exp.step_size
    where = system.path or system.name
    if stop is None:
        raise InputError(f"{where}: no stop time (the SSD has no DefaultExperiment stopTime; "
                         "use --stop-time)")
    if step is None:
        raise InputError(f"{where}: no step size (no osp:FixedStepAlgorithm baseStepSize; use --step-size)")
    stop, step = float(stop), float(step)
    if not math.isfinite(start) or abs(start) > MAX_TIME:
        raise InputError(f"start time {start!r} must be a finite number of magnitude at most "
                         f"{MAX_TIME:g} s")
    if not (step > 0 and math.isfinite(step)) or step > MAX_TIME:
        raise InputError(f"step size {step!r} must be a positive number of at most {MAX_TIME:g} s")
    if not (stop > start and math.isfinite(stop)) or abs(stop) > MAX_TIME:
        raise InputError(f"stop time {stop!r} must be finite, at most {MAX_TIME:g} s, and after the "
                         f"start time {start!r}")
    if (stop - start) / step > MAX_STEPS:
        raise InputError(f"{(stop - start) / step:.3g} steps of {step!r} s from {start!r} to {stop!r} s: "
                         f"more than the bound of {MAX_STEPS:g} steps per run (raise the step size or "
                         "shorten the run)")
    if start + step == start:
        raise InputError(f"step size {step!r} is below the resolution of the time {start!r}")
    return start, stop, step


def require_whole_steps(start: float, stop: float, step: float) -> None:
    """Refuse (:class:`~cosim.errors.InputError`, naming the values and the nearest stop times) a run
    from ``start`` to ``stop`` that is no whole number of ``step``: the command line's check, when its
    user chose the times.  A fixed-step master has no shorter last step (libcosim's fixed-step
    algorithm has none either; FMPy shortens it only for FMUs that can change their step), so such a
    run would end before the asked stop time without a word.  :func:`simulate` itself runs the whole
    steps that end at or before the stop time (an SSD's experiment, an API caller's stop time)."""
    steps = (stop - start) / step
    if not _whole(steps):
        below, above = math.floor(steps), math.ceil(steps)
        raise InputError(f"stop time {stop!r} s is not a whole number of steps of {step!r} s from the start "
                         f"time {start!r} s ({steps:.4g} steps): stop at {start + below * step:.9g} or "
                         f"{start + above * step:.9g} s, or choose a step size that divides "
                         f"{stop - start:.9g} s")


def _whole(ratio: float) -> bool:
    return abs(ratio - round(ratio)) < 1e-9 * max(1.0, abs(ratio))


def _run(system: System, stop_time: float | None, step_size: float | None, start_time: float | None,
         algorithm: str, parameter_set: str | None, set_values: Mapping[str, Any] | None,
         output: str | Path | None, record: Iterable[str] | None, quiet: bool, real_time: float | None,
         replace_units: Mapping[str, Unit] | None, output_interval: float | None,
         step_multiples: Mapping[str, int] | None, options: _Options | None = None,
         unit_loader: str = "auto") -> Results:
    start, stop, step = time_axis(system, start_time, stop_time, step_size)
    where = system.path or system.name
    if parameter_set is not None and not str(parameter_set).strip():
        raise InputError("parameter_set '': name a parameter set (or leave the option out)")
    values = system.parameter_values(parameter_set)
    for qualified, value in (set_values or {}).items():
        values[system.split_name(qualified)] = value
    replace = dict(replace_units or {})
    for name in replace:
        if name not in system.components:
            raise InputError(f"replace_units: no component {name!r} in {where}")
    units: dict[str, Unit] = {}
    pool = options.unit_pool if options is not None else None
    completed = False
    try:
        if pool is not None:
            units = pool.acquire()
        else:
            from .units.isolation_choice import isolated_instances

            isolated = isolated_instances(system, options.isolate if options else None, replace)
            memory = options.unit_memory_limit if options else None
            for name, comp in system.components.items():
                if name in replace:
                    units[name] = replace[name]
                elif name in isolated:  # imported only then: a run isolating nothing pays nothing
                    from .units.isolated_unit import make_isolated_unit

                    units[name] = make_isolated_unit(comp, unit_loader, memory)
                else:
                    units[name] = comp.make_unit(unit_loader)
        plan = options.changes if options is not None else None
        also = plan.recorded(system, units) if plan is not None else []
        master = Master(system, units, step, algorithm, record, dict(step_multiples or {}), also)
        for (inst, vname) in values:
            if vname not in units[inst].variables:
                from .spelling import did_you_mean

                hint = did_you_mean(vname, units[inst].variables)
                raise InputError(f"set_values/parameter {inst}.{vname}: component {inst!r} has no "
                                 f"variable {vname!r}{hint}")
        manipulators = plan.start(master, units, system, start, stop) if plan is not None else []
        try:
            results = _loop(system, master, units, start, stop, step, values, output, quiet, real_time,
                            output_interval, options or _Options(None, None, None, None, None), manipulators)
        finally:
            if plan is not None:
                plan.finish(output, stop, f"changes during the run of {where}", sys.exc_info()[1])
        completed = True
        return results
    finally:
        if pool is not None:
            pool.release(units, reusable=completed)  # a failed run's instances are not used again
        else:
            for name, unit in units.items():
                if name not in replace:
                    unit.close()


def _loop(system: System, master: Master, units: dict[str, Unit], start: float, stop: float, step: float,
          values: dict, output: str | Path | None, quiet: bool, real_time: float | None,
          output_interval: float | None, options: _Options, manipulators: list[Any] | None = None) -> Results:
    every = 1
    if output_interval is not None:
        if not (output_interval > 0 and math.isfinite(output_interval)):
            raise InputError(f"output_interval {output_interval!r} must be a positive number of seconds")
        if output_interval > max(stop - start, step):
            raise InputError(f"output_interval {output_interval!r} s is longer than the run "
                             f"({stop - start!r} s from {start!r} s)")
        every = max(1, int(round(output_interval / step)))
        if abs(output_interval - every * step) > 1e-9 * output_interval:
            # rounding silently would record at another interval than the one asked for
            below = max(1, int(output_interval / step))
            raise InputError(f"output_interval {output_interval!r} s is not a whole multiple of the step "
                             f"size {step!r} s (e.g. {below * step:.9g} or {(below + 1) * step:.9g})")
    csv_path = Path(output) if output is not None else None
    column_types = [units[i].variables[v].type for i, v in master.recorded]
    # read back from the CSV only what reads back the same (numbers; Booleans/Strings stay in memory)
    numeric = all(t in ("Real", "Integer", "Enumeration") for t in column_types)
    in_memory = options.in_memory if options.in_memory is not None else csv_path is None
    if csv_path is None or not numeric:
        in_memory = True
    memory = MemoryRecorder(every) if in_memory else None
    observers: list[Any] = [memory] if memory is not None else []
    if options.changes is not None:
        observers += options.changes.observers()
    n_steps = _steps_between(start, stop, step)
    writer = None
    if csv_path is not None:
        writer = csv_writer(csv_path, every, column_types, n_steps // every + 1)
        observers.append(writer)
    factor = real_time
    if factor is None and any(u.real_time for u in units.values()):
        factor = 1.0
    pacer = Pacer(factor) if factor else None
    progress = ProgressBar(start, start + n_steps * step, enabled=None if not quiet else False)
    stats = master.stats
    for manipulator in manipulators or ():
        watch = getattr(manipulator, "watch", None)  # the console shows the pacing's overruns
        if watch is not None:
            watch(pacer, stats)

    def hard_stop(reason: str, code: int) -> None:
        """The watchdog's last resort: whole rows to the file, temporary folders gone, one line."""
        if writer is not None:
            try:
                writer.finish()
            except Exception:  # noqa: BLE001 - the process ends now anyway
                pass
        _remove_temporary_folders(options.owned_system or system)
        print(f"{options.hard_stop}: error: {reason}"
              + (f" (results so far: {csv_path})" if csv_path else ""), file=sys.stderr)

    dog = Watchdog(options.max_wall_time, options.max_step_wall_time, hard=options.hard_stop is not None,
                   on_hard_stop=hard_stop if options.hard_stop else None)
    failure: BaseException | None = None
    stepping = False
    priority = ExitStack()  # the loop's real-time priority, from the first paced step to the end
    try:
        with _interrupt_flag() as interrupted, dog:
            try:
                if interrupted:
                    raise KeyboardInterrupt(signal.Signals(interrupted.signal or 2).name)
                dog.step_started(start)
                master.initialize(start, stop, values)
                dog.step_done()
                for obs in observers:
                    obs.start(master.columns, master.column_units, column_types)
                stepping = True  # from here an interruption says how far the run got
                row = master.row
                t = master.time
                sample = [obs.sample for obs in observers]
                first = row(master.values)
                for s in sample:
                    s(t, first)
                stats.unit_time = {name: 0.0 for name in units}  # count stepping only
                if pacer is not None and real_time is not None:  # a rig unit's pacing: its config decides
                    # (hil.unit's disable_gc collects, freezes and stops the collector itself)
                    priority.enter_context(frozen_heap())  # no full collection of the loaded heap mid-run
                    if options.rt_priority:
                        stats.scheduling = priority.enter_context(loop_priority(options.rt_priority))
                wall0 = time.perf_counter()
                if pacer is not None:
                    pacer.start(t)
                step_fn = master.step
                update = progress.update
                perf = time.perf_counter
                recording = waiting = 0.0
                watched = dog.needed
                commencing = [m.step_commencing for m in manipulators or ()]
                for i in range(n_steps):
                    if interrupted.signal is not None:  # the flag's __bool__, without a call per step
                        raise KeyboardInterrupt(signal.Signals(interrupted.signal or 2).name)
                    if commencing and _commence(commencing, t, pacer) == "stop":
                        break
                    if watched:
                        if dog.expired:
                            raise SimulationError(f"{dog.expired} (stopped at t={t:.9g})")
                        dog.step_started(t)
                        t = step_fn()
                        dog.step_done()
                    else:
                        t = step_fn()
                    r0 = perf()
                    current = row(master.values)
                    for s in sample:
                        s(t, current)
                    recording += perf() - r0
                    if i & 63 == 63:
                        update(t)
                    if pacer is not None:
                        w0 = perf()
                        pacer.wait_until(t, step)
                        waiting += perf() - w0
                stats.wall_time = time.perf_counter() - wall0
                stats.record_time = recording
                stats.wait_time = waiting
                for obs in observers:
                    obs.sample(t, row(master.values), force=True)
                master.terminate()
            except KeyboardInterrupt as exc:
                if not stepping:
                    raise
                raise Interrupted(str(exc) or "SIGINT", master.time, stop, csv_path) from None
            except (CosimError, WallClockExceeded) as exc:
                if dog.expired:  # an out-of-process unit says which one did not answer
                    raise SimulationError(f"{dog.expired} (stopped at t={master.time:.9g}"
                                          f"{getattr(exc, 'while_expired', '')})") from None
                if isinstance(exc, WallClockExceeded):
                    raise SimulationError(f"simulation stopped at t={master.time:.9g}") from None
                raise
            except BaseException as exc:  # noqa: BLE001 - a unit raised something else (SystemExit too):
                # a failed run, never the end of the process with the unit's exit code
                if dog.expired:
                    raise SimulationError(f"{dog.expired} (stopped at t={master.time:.9g})") from None
                raise SimulationError(f"simulation failed at t={master.time:.9g}: "
                                      f"{type(exc).__name__}: {exc}") from exc
    except BaseException as exc:
        failure = exc
        raise
    finally:
        priority.close()  # normal priority again before the results are finished
        if stats.wall_time == 0.0 and stats.steps:
            stats.wall_time = max(1e-9, time.perf_counter() - locals().get("wall0", time.perf_counter()))
        progress.close()
        if pacer is not None:
            stats.overruns = pacer.overruns
        for obs in observers:
            try:
                obs.finish()
            except CosimError:
                if failure is None:  # a write error at the end is the run's failure
                    raise
    if memory is not None:
        times = np.asarray(memory.times, dtype=float)
        return Results(times, memory.column_arrays(), master.column_units, stats, csv_path, system)
    assert csv_path is not None
    lazy = Results.from_csv(csv_path, lazy=True)
    lazy.units = dict(master.column_units)
    lazy.stats, lazy.system = stats, system
    return lazy


def _commence(calls: list[Any], t: float, pacer: Pacer | None) -> str | None:
    """The manipulators' turn before the macro step at ``t`` (scenario events, console changes); "stop"
    ends the run here (its results kept); after a pause the real-time pacing starts again at ``t``."""
    order = None
    for call in calls:
        said = call(t)
        if said == "stop":
            order = "stop"
        elif said == "resumed" and pacer is not None:
            pacer.start(t)
    return order


def _remove_temporary_folders(system: System) -> None:
    """What a hard stop must not leave behind: the SSP's extraction folders and the FMUs'."""
    try:
        system.close()
    except Exception:  # noqa: BLE001 - best effort, the process is ending
        pass
    from .units import fmu_unit

    for root in fmu_unit._EXTRACT_ROOT:
        shutil.rmtree(root, ignore_errors=True)
