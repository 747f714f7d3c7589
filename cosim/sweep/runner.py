"""Run a sweep's design on dask.distributed (or serially), writing rows as runs finish.

Default engine: a :class:`distributed.LocalCluster` of ``workers`` worker
*processes* with one thread each (every run owns a whole interpreter, Python
FMUs need no locking, and two runs never share a GIL).  ``scheduler`` connects
to an existing cluster instead (``tcp://HOST:PORT``); the SSP's bytes are then
scattered to every worker once (see :mod:`cosim.sweep.execute`).  ``serial``
runs everything in this process (debugging, and the reference the parallel
results are checked against).
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..engine.results_csv import lock_in_place, write_atomically
from ..errors import InputError, SimulationError
from ..file_paths import output_file
from ..structured_text import read_json
from .design import Design
from .execute import RunSettings, execute_run
from .output import Outcome, ResultsWriter, resume_state, stale_temporaries


@dataclass
class SweepSummary:
    total: int
    skipped: int  # already in the results file (resume)
    ok: int = 0
    failed: int = 0
    wall_time: float = 0.0  # whole sweep, cluster start-up included
    cluster_time: float = 0.0  # starting/connecting the cluster and loading the system on every worker
    run_time: float = 0.0  # sum of the runs' own wall times
    outcomes: list[Outcome] = field(default_factory=list)
    errors: dict[str, int] = field(default_factory=dict)  # status -> count
    output: Path | None = None
    dropped_metrics: set[str] = field(default_factory=set)

    def lines(self) -> list[str]:
        done = self.ok + self.failed
        lines = [f"sweep: {done} run(s) done ({self.ok} ok, {self.failed} failed)"
                 + (f", {self.skipped} already in {self.output}" if self.output else "")]
        if done:
            per_run = self.run_time / done
            lines.append(f"  wall time {self.wall_time:.1f} s (cluster start {self.cluster_time:.1f} s); "
                         f"mean run {per_run:.2f} s; {done / max(self.wall_time, 1e-9):.2f} runs/s")
        metrics: dict[str, list[float]] = {}
        for outcome in self.outcomes:
            if outcome.ok:
                for key, value in outcome.metrics.items():
                    metrics.setdefault(key, []).append(value)
        for key, values in metrics.items():
            finite = [v for v in values if math.isfinite(v)]
            if finite:
                lines.append(f"  {key:<24s} min {min(finite):<12.6g} mean {sum(finite) / len(finite):<12.6g} "
                             f"max {max(finite):.6g}")
        for status, count in sorted(self.errors.items(), key=lambda kv: -kv[1])[:5]:
            lines.append(f"  failed x{count}: {status[:200]}")
        if self.dropped_metrics:
            lines.append(f"  not in the file's columns (dropped): {', '.join(sorted(self.dropped_metrics))}")
        return lines


class Progress:
    """A one-line progress bar on stderr (a line per 10 % when stderr is not a terminal)."""

    def __init__(self, total: int, enabled: bool = True) -> None:
        self.total, self.enabled = total, enabled and total > 0
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()
        self.done = self.failed = 0
        self._last_decile = -1

    def update(self, outcome: Outcome) -> None:
        self.done += 1
        self.failed += not outcome.ok
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.done * (self.total - self.done)
        text = (f"{self.done}/{self.total} runs, {self.failed} failed, {elapsed:.0f} s elapsed, "
                f"~{eta:.0f} s left")
        if self.tty:
            width = 30
            filled = int(width * self.done / self.total)
            sys.stderr.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {text}  ")
            if self.done == self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()
        else:
            decile = int(10 * self.done / self.total)
            if decile != self._last_decile:
                self._last_decile = decile
                print(f"sweep: {text}", file=sys.stderr, flush=True)


def _serial(settings: RunSettings, runs: list, on_outcome: Callable[[Outcome], None]) -> None:
    from .execute import close_pools

    try:
        for run in runs:
            on_outcome(execute_run(settings, run.index, run.parameters))
    finally:
        close_pools()  # this process goes on after the sweep: it does not keep the units


def _dask(settings: RunSettings, runs: list, on_outcome: Callable[[Outcome], None], workers: int,
          scheduler: str | None, summary: SweepSummary) -> None:
    from distributed import Client, LocalCluster, as_completed

    t0 = time.perf_counter()
    cluster = None
    scratch = None
    if scheduler:
        client = connect(scheduler)
        # remote workers may not see our disk: ship the SSP bytes once to every worker
        from .execute import SystemRef

        path = Path(settings.system.path or "")
        shipped = SystemRef.from_path(path, ship=True)
        ref_future = client.scatter(shipped, broadcast=True)
    else:
        # the workers' scratch space in a folder of ours, removed after the cluster (dask's default,
        # $TMPDIR/dask-scratch-space, would stay behind after every sweep)
        import dask

        scratch = tempfile.mkdtemp(prefix="cosim-dask-")
        try:
            with dask.config.set({"temporary-directory": scratch}):
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=":0", silence_logs=logging.ERROR,
                                       local_directory=scratch)
            client = Client(cluster)
        except BaseException:
            if cluster is not None:
                cluster.close()
            shutil.rmtree(scratch, ignore_errors=True)
            raise
        ref_future = None
        shipped = None
    try:
        from .worker_plugin import CloseSystems

        client.register_plugin(CloseSystems())
        # every worker imports the engine and loads (extracts) the system once, before the runs
        try:
            client.run(warm_up, shipped if shipped is not None else settings.system,
                       settings.parameter_bindings, settings.unit_loader if settings.reuse_units else None)
        except Exception:  # noqa: BLE001 - a worker that cannot load the system fails its runs instead
            pass
        summary.cluster_time = time.perf_counter() - t0
        if ref_future is not None:
            futures = [client.submit(_execute_with_ref, settings, ref_future, run.index, run.parameters,
                                     pure=False) for run in runs]
        else:
            futures = [client.submit(execute_run, settings, run.index, run.parameters, pure=False)
                       for run in runs]
        by_future = {f.key: run for f, run in zip(futures, runs, strict=True)}
        for future in as_completed(futures):
            run = by_future[future.key]
            try:
                outcome = future.result()
            except Exception as exc:  # noqa: BLE001 - a worker died: record the run as failed
                why = (" (every worker running it died: a unit hung past the wall-clock limits and the "
                       "watchdog ended the worker, or the unit crashed it)"
                       if type(exc).__name__ == "KilledWorker" else f": {exc}")
                outcome = Outcome(run.index, dict(run.parameters), f"worker error: {type(exc).__name__}{why}")
            on_outcome(outcome)
            future.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)


#: seconds to wait for a --scheduler to answer
CONNECT_TIMEOUT = 10.0


def connect(scheduler: str) -> Any:
    """A dask client of ``scheduler``; a wrong address is bad input (exit 2), not a traceback."""
    from distributed import Client

    text = scheduler.strip()
    if not text or any(c.isspace() for c in text):
        raise InputError(f"--scheduler {scheduler!r}: expected an address like tcp://HOST:PORT")
    try:
        from distributed.comm import parse_address

        parse_address(text)
        return Client(text, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise InputError(f"--scheduler {scheduler!r}: cannot connect ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:200]})") from None
    except Exception as exc:  # noqa: BLE001 - distributed raises assorted errors for odd addresses
        raise InputError(f"--scheduler {scheduler!r}: cannot connect ({type(exc).__name__}: "
                         f"{' '.join(str(exc).split())[:200]})") from None


def warm_up(ref: object, bindings: str = "ssp", unit_loader: str | None = None) -> None:
    """Load the system on a worker (``client.run``), so the first run does not pay for it; with
    ``unit_loader``, also make the units the worker keeps (:mod:`cosim.units.unit_pool`), take them through
    one macro step of the system's default experiment (every module the run needs imported, the
    units reset afterwards as after any run) and import the metrics."""
    from .execute import load_system, unit_pool

    system = load_system(ref, bindings)  # type: ignore[arg-type]
    if unit_loader is None:
        return
    pool = unit_pool(ref, bindings, unit_loader)  # type: ignore[arg-type]
    try:
        from ..simulation import simulate

        start = float(system.experiment.start_time or 0.0)
        simulate(system, stop_time=start + float(system.experiment.step_size), start_time=start,
                 unit_pool=pool, quiet=True, in_memory=True)
        from .. import metrics  # noqa: F401 - imported once here, not in the first run
    except Exception:  # noqa: BLE001 - no default experiment, or the defaults fail: the runs will tell
        pool.prepare()


def _execute_with_ref(settings: RunSettings, ref: object, index: int, parameters: dict) -> Outcome:
    from dataclasses import replace

    return execute_run(replace(settings, system=ref), index, parameters)


def run_sweep(design: Design, settings: RunSettings, output: Path | None = None, workers: int = 2,
              scheduler: str | None = None, serial: bool = False, fresh: bool = False,
              retry_failed: bool = False, progress: bool = True,
              on_outcome: Callable[[Outcome], None] | None = None) -> SweepSummary:
    """Run every run of ``design`` not yet in ``output``; rows are appended as runs finish."""
    started = time.perf_counter()
    if output is None:
        return _run_sweep(design, settings, None, workers, scheduler, serial, fresh, retry_failed, progress,
                          on_outcome, started, None, False)
    output = output_file(output, "-o")
    results_existed = output.exists()
    # the lock cosim run takes: a second sweep (or run) on the same -o is refused, not interleaved
    lock = [lock_in_place(output)]
    try:
        for stale in stale_temporaries(output):  # of a resume killed mid-rewrite; ours, under the lock
            stale.unlink(missing_ok=True)
        return _run_sweep(design, settings, output, workers, scheduler, serial, fresh, retry_failed, progress,
                          on_outcome, started, lock, results_existed)
    finally:
        os.close(lock[0])


def _run_sweep(design: Design, settings: RunSettings, output: Path | None, workers: int,
               scheduler: str | None, serial: bool, fresh: bool, retry_failed: bool, progress: bool,
               on_outcome: Callable[[Outcome], None] | None, started: float, lock: list[int] | None,
               results_existed: bool) -> SweepSummary:
    done: set[int] = set()
    header = None
    if output is not None and not fresh:
        def check(resuming: bool) -> list[str] | None:
            return _check_provenance(output, design, settings, resuming)

        try:
            done, header = resume_state(output, design, retry_failed, check=check, lock=lock)
        except OSError as exc:
            raise SimulationError(f"{output}: cannot rewrite the results to resume ({exc.strerror}); the "
                                  "file is unchanged") from None
    provenance_existed = output is not None and provenance_path(output).exists()
    if output is not None:
        _write_provenance(output, design, settings, header)
    todo = [run for run in design.runs if run.index not in done]
    summary = SweepSummary(total=len(design.runs), skipped=len(done), output=output)
    writer = ResultsWriter(output, design.names, header=header) if output is not None else None
    bar = Progress(len(todo), enabled=progress)
    columns_recorded = [header is not None]

    def record(outcome: Outcome) -> None:
        summary.outcomes.append(outcome)
        summary.run_time += outcome.wall_time
        if outcome.ok:
            summary.ok += 1
        else:
            summary.failed += 1
            summary.errors[outcome.status] = summary.errors.get(outcome.status, 0) + 1
        if writer is not None:
            writer.write(outcome)
            if not columns_recorded[0] and writer.header is not None and output is not None:
                _write_provenance(output, design, settings, writer.header)  # so a resume can check it
                columns_recorded[0] = True
        bar.update(outcome)
        if on_outcome is not None:
            on_outcome(outcome)

    try:
        if todo:
            if serial:
                _serial(settings, todo, record)
            else:
                _dask(settings, todo, record, workers, scheduler, summary)
    except BaseException:
        # the engine failed before any run finished (no cluster, no scheduler, interrupted at the
        # start): take back the files this call created, so a retry starts clean and nothing
        # computed is lost (a resumed file keeps its rows and its provenance)
        if output is not None and not summary.outcomes and not done:
            if writer is not None:
                writer.close()
                writer = None
            if not provenance_existed:
                provenance_path(output).unlink(missing_ok=True)
            if not results_existed:
                output.unlink(missing_ok=True)
        raise
    finally:
        if writer is not None:
            writer.close()
            summary.dropped_metrics = writer.dropped_metrics
        summary.wall_time = time.perf_counter() - started
    return summary


def provenance_path(output: Path) -> Path:
    """``<output>.sweep.json``: what the rows of ``output`` were computed from."""
    return output.with_name(output.name + ".sweep.json")


def provenance(design: Design, settings: RunSettings) -> dict[str, Any]:
    """Everything the rows of a sweep depend on (as JSON values)."""
    info = {
        "system": settings.system.name,
        "system_sha256": settings.system.digest,
        "seed": design.seed,
        "samples": design.samples,
        "vary": {f.name: f.text for f in design.factors},
        "fixed": {k: v for k, v in settings.fixed},
        "metrics": dict(settings.expressions),
        "system_metrics": settings.system_metrics,
        "start_time": settings.start_time,
        "stop_time": settings.stop_time,
        "step_size": settings.step_size,
        "algorithm": settings.algorithm,
        "parameter_set": settings.parameter_set,
        "parameter_bindings": settings.parameter_bindings,
        "record": list(settings.record) if settings.record else None,
        # how the runs were executed (the same numbers either way: not compared on resume)
        "unit_loader": settings.unit_loader,
        "reuse_units": settings.reuse_units,
        "units": dict(design.units),
        "metric_units": dict(design.metric_units),
    }
    return json.loads(json.dumps(info, default=str))


#: what must be equal for a resume (``system`` is the file name only; its content is the digest)
_SETTINGS = ("system_sha256", "seed", "samples", "vary", "fixed", "metrics", "system_metrics", "start_time",
             "stop_time", "step_size", "algorithm", "parameter_set", "parameter_bindings", "record")
#: keys files written before they were recorded lack, with the value those runs had
_OLD_DEFAULTS = {"system_metrics": (None, True), "start_time": (None, True), "record": (None, True),
                 "parameter_bindings": ("ssp",)}


def _write_provenance(output: Path, design: Design, settings: RunSettings,
                      columns: list[str] | None = None) -> None:
    output.parent.mkdir(parents=True, exist_ok=True)
    info = provenance(design, settings)
    if columns is not None:
        info["columns"] = list(columns)  # the results file's header, once known
    try:
        write_atomically(provenance_path(output), json.dumps(info, indent=1) + "\n")
    except OSError as exc:
        raise InputError(f"{provenance_path(output)}: cannot write ({exc.strerror})") from None


def _check_provenance(output: Path, design: Design, settings: RunSettings,
                      resuming: bool) -> list[str] | None:
    """Refuse to resume when the rows of ``output`` were computed under other settings (exit 2);
    the header the provenance records (None: not recorded)."""
    path = provenance_path(output)
    if not resuming:
        return None
    hint = "use --fresh to start over, or another -o"
    if not path.is_file():
        raise InputError(f"{output}: cannot resume: {path.name} (the settings its rows were computed "
                         f"with) is missing; {hint}")
    try:
        old = read_json(path, "settings file")
    except InputError as exc:
        raise InputError(f"{path}: cannot resume: the settings file is corrupt ({exc}); {hint}") from None
    if not isinstance(old, dict):
        raise InputError(f"{path}: cannot resume: the settings file is corrupt (not an object); {hint}")
    new = provenance(design, settings)
    changes = []
    for key in _SETTINGS:
        if key not in old and new[key] in _OLD_DEFAULTS.get(key, ()):
            continue  # files from before these keys were recorded, with the defaults
        if old.get(key) != new[key]:
            if key == "system_sha256":
                changes.append(f"the system {settings.system.name} changed (other SSP content)")
            else:
                changes.append(f"{key} {old.get(key)!r} -> {new[key]!r}")
    if changes:
        raise InputError(f"{output}: cannot resume: its rows were computed with other settings: "
                         + "; ".join(changes) + f" ({hint})")
    columns = old.get("columns")
    if columns is not None and not (isinstance(columns, list) and all(isinstance(c, str) for c in columns)):
        raise InputError(f"{path}: cannot resume: the settings file is corrupt (columns); {hint}")
    return columns


def outcomes_by_index(outcomes: Iterable[Outcome]) -> dict[int, Outcome]:
    return {o.index: o for o in outcomes}
