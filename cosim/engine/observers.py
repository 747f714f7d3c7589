"""Who watches a run: the CSV writer, the in-memory recorder, the progress bar.

Results CSV: a header ``time,instance.variable,...`` (vector elements as
``name[i]``), then one row per recorded macro step, numbers written with
``%.17g`` (17 significant digits round-trip every double, so a re-read value
is bit-identical), Booleans as 1/0, Strings quoted only where needed.
Units per column go to a sidecar ``<stem>.units.json`` ({column: unit}), so
the CSV stays plain for numpy, pandas and spreadsheets.

The writer appends whole rows only: at least every ``flush_interval`` wall
seconds it pipes them, as one frame, to a small appender process that writes
whole frames to the file.  So a run that fails, is interrupted (Ctrl-C,
SIGTERM) or is killed leaves a valid file: a header and complete rows (on
failure and interruption every completed step; on SIGKILL every step up to
the last flush).  A write that fails (disk full, a file-size limit) is cut
back to the last whole row and the run fails
(:class:`~cosim.errors.SimulationError` naming the file).  The header is
RFC 4180 (names with commas or newlines quoted, see :mod:`cosim.engine.results_csv`);
the file is locked while it is written (a second run on it is refused), and
the sidecar is replaced atomically.
"""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import struct
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from ..errors import SimulationError
from .results_csv import format_header, lock_output, write_atomically


def units_path(csv_path: str | Path) -> Path:
    """The sidecar JSON holding the unit of every column of ``csv_path``."""
    p = Path(csv_path)
    return p.with_name(p.stem + ".units.json")


def _format(value: Any) -> str:
    if value is True:
        return "1"
    if value is False:
        return "0"
    if isinstance(value, str):
        return '"' + value.replace('"', '""') + '"' if any(c in value for c in ',"\n') else value
    return repr(value)


class CsvWriter:
    """Writes the results CSV incrementally (see the module docstring).

    The rows are formatted here; a small appender process (:class:`_Appender`) puts them in
    the file, so that a SIGKILL of this process can never leave a row cut in half: a process
    killed inside a ``write(2)`` to a file keeps the bytes the kernel copied so far (Linux stops a
    large write at a page boundary), but a killed writer of a pipe only cuts the pipe's stream,
    and the appender drops an incomplete frame.  The appender does no formatting (system calls
    only), so it costs nothing measurable on one core either.
    """

    #: what the appender makes of a frame: "text" (written as it is) or the column kinds
    #: ("r" double, "i" integer) of packed rows it formats
    _frames = "text"

    def __init__(self, path: str | Path, every: int = 1, flush_interval: float = 0.1) -> None:
        self.path = Path(path)
        self.every = max(1, int(every))
        self.flush_interval = flush_interval
        self._buffer: list[str] = []
        self._count = 0
        self._last_flush = 0.0
        self._all_real = True
        self.rows = 0
        self._last_time: float | None = None
        self._failed: SimulationError | None = None
        self._lock = threading.Lock()  # flush() from the watchdog thread and the run
        self._lock_fd: int | None = None  # holds the file's lock while the run writes
        self._appender: _Appender | None = None

    def start(self, columns: list[str], units: dict[str, str | None], types: list[str] | None = None) -> None:
        """Write the header; ``types`` (FMI type per column) picks the fast all-numeric path."""
        self._lock_fd = lock_output(self.path)
        # Real and Integer columns format with repr; only Boolean/String columns need _format
        self._special = [i for i, t in enumerate(types or []) if t in ("Boolean", "String")]
        self._all_real = not self._special
        # "%.17g" round-trips every double (re-read values are bit-identical) and formats
        # about twice as fast as repr(); one format string for the whole row
        self._row_format = ",".join(["%.17g"] * (len(columns) + 1)) + "\n"
        self._appender = _Appender(self.path, self._frames)
        self._send(format_header(["time", *columns]).encode())
        sidecar = {"time": "s", **{c: (units.get(c) or "") for c in columns}}
        try:
            write_atomically(units_path(self.path), json.dumps(sidecar, indent=1) + "\n")
        except OSError as exc:
            raise SimulationError(f"{units_path(self.path)}: cannot write the units sidecar "
                                  f"({exc.strerror})") from None
        self._last_flush = time.perf_counter()

    def _send(self, payload: bytes) -> None:
        """One frame (its length, then whole rows) to the appender."""
        view = memoryview(len(payload).to_bytes(8, "little") + payload)
        try:
            while view:
                view = view[os.write(self._appender.pipe, view):]  # type: ignore[union-attr]
        except OSError:  # the appender stopped: it failed to write the file
            self._child_failed()

    def _due(self, t: float, force: bool) -> bool:
        """Whether the sample at ``t`` is recorded: every ``every``-th call, once per time."""
        count = self._count
        self._count = count + 1
        if (count % self.every and not force) or self._last_time == t:
            return False
        self._last_time = t
        return True

    def sample(self, t: float, values: Sequence[Any], force: bool = False) -> None:
        if not self._due(t, force):
            return
        if self._all_real:
            line = self._row_format % (t, *values)
        else:
            row = list(values)
            for i in self._special:
                row[i] = _format(row[i])
            line = repr(t) + "," + ",".join(map(str, row)) + "\n"
        self._buffer.append(line)
        self.rows += 1
        now = time.perf_counter()
        if now - self._last_flush >= self.flush_interval:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        with self._lock:
            if self._appender is not None and self._buffer and self._failed is None:
                data = "".join(self._buffer).encode()
                self._buffer.clear()
                self._send(data)

    def _child_failed(self) -> None:
        appender = self._appender
        assert appender is not None
        appender.close()
        raise self._failure(appender)

    def _failure(self, appender: _Appender) -> SimulationError:
        detail = appender.error()
        reason = detail.split(": ", 1)[-1] if detail else f"writer process exited with {appender.returncode}"
        self._failed = SimulationError(f"{self.path}: {reason}; the file keeps its header and the rows "
                                       "written before")
        return self._failed

    def finish(self) -> None:
        """Hand over the last rows and wait until they are in the file."""
        appender = self._appender
        if appender is None:
            return
        try:
            if self._failed is None:
                self.flush()
        finally:
            with self._lock:
                self._appender = None
                appender.close()
                if self._lock_fd is not None:
                    os.close(self._lock_fd)
                    self._lock_fd = None
        if appender.returncode and self._failed is None:
            raise self._failure(appender)


class _Appender:
    """The child process that appends whole frames to the results file (see :func:`_append_frames`).

    Forked, not started afresh: a fork costs about a millisecond where a new interpreter costs
    30 ms, which a short run would wait for at its end.  The child touches nothing of the
    parent's but the two pipes (every other descriptor is closed, stdout goes to /dev/null) and
    runs in its own session, so a Ctrl-C or SIGTERM of the terminal's process group leaves it be.
    """

    def __init__(self, path: Path, frames: str) -> None:
        rows_in, rows_out = os.pipe()
        errors_in, errors_out = os.pipe()
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                gc.disable()  # no finalizer of the parent's objects (an FMU instance, a socket) runs here
                os.setsid()
                os.dup2(rows_in, 0)
                os.dup2(errors_out, 2)
                null = os.open(os.devnull, os.O_WRONLY)
                os.dup2(null, 1)
                os.closerange(3, os.sysconf("SC_OPEN_MAX"))
                code = _append_frames(str(path), frames)
            finally:
                os._exit(code)
        os.close(rows_in)
        os.close(errors_out)
        self.pid, self.pipe, self._errors = pid, rows_out, errors_in
        self.returncode: int | None = None
        self.capacity = 65536
        try:  # Linux: a bigger pipe buffer absorbs bursts (up to /proc/sys/fs/pipe-max-size)
            import fcntl

            self.capacity = fcntl.fcntl(rows_out, 1031, 1 << 20)  # F_SETPIPE_SZ
        except (ImportError, OSError):
            pass

    def close(self) -> int:
        """End of input; wait for the child to write what it has and exit."""
        if self.pipe >= 0:
            os.close(self.pipe)
            self.pipe = -1
        if self.returncode is None:
            _, status = os.waitpid(self.pid, 0)
            self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def error(self) -> str:
        """What the child said on its way out (after :meth:`close`)."""
        if self._errors < 0:
            return ""
        chunks = []
        while chunk := os.read(self._errors, 65536):
            chunks.append(chunk)
        os.close(self._errors)
        self._errors = -1
        return b"".join(chunks).decode(errors="replace").strip()

    def __del__(self) -> None:
        for fd in (getattr(self, "pipe", -1), getattr(self, "_errors", -1)):
            if fd >= 0:
                os.close(fd)


def _append_frames(path: str, kinds: str) -> int:
    """The appender's loop: length-prefixed frames from standard input, each appended whole.

    The first frame is the header, the others whole rows: text as it is (``kinds`` "text"), or
    rows of packed doubles that it formats (``kinds`` one letter a column, "r" double, "i"
    integer).  It ignores SIGINT/SIGTERM and stops at the end of its input, so whatever happens
    to the parent (Ctrl-C, failure, SIGKILL) every frame it sent ends up in the file, and a frame
    cut off by the parent's death is dropped: the file always ends in a whole row.  A write that
    fails cuts the file back to its last whole row (rows of the failed frame included); returns 3
    then, else 0.
    """
    from array import array

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a file-size limit fails the write instead
    n = len(kinds)
    fmt = ",".join("%d" if k == "i" else "%.17g" for k in kinds) + "\n"
    fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    whole = os.fstat(fd).st_size
    header = True
    data = bytearray()
    while chunk := os.read(0, 1 << 20):
        data += chunk
        at = 0
        while len(data) - at >= 8:
            size = int.from_bytes(data[at:at + 8], "little")
            if len(data) - at - 8 < size:
                break
            frame = data[at + 8:at + 8 + size]
            if not header and kinds != "text":
                values = array("d")
                values.frombytes(frame)
                frame = bytearray("".join([fmt % tuple(values[i * n:(i + 1) * n])
                                           for i in range(len(values) // n)]).encode())
            header = False
            at += 8 + size
            view = memoryview(frame)
            try:
                while view:
                    view = view[os.write(fd, view):]
            except OSError as exc:
                # keep the frame's rows that made it into the file whole: a write stopped by a
                # file-size limit or a full disk writes what fits first, and one frame can hold more
                # than the limit (a flush's worth of rows), so cutting back to the frame would lose them
                written = len(frame) - len(view)
                os.ftruncate(fd, whole + frame.rfind(b"\n", 0, written) + 1)  # the file ends in a whole row
                os.write(2, f"{path}: writing the results failed ({exc.strerror})\n".encode())
                return 3
            whole += len(frame)
        del data[:at]
    os.close(fd)
    return 0


class CsvWriterProcess(CsvWriter):
    """The same CSV as :class:`CsvWriter`, but the numbers are formatted in the child process.

    Formatting 17-digit doubles is most of what recording costs (about a
    microsecond per value); the parent only packs each row into an array of
    doubles and pipes it over every ``flush_interval``, so on a multi-core
    machine the text is produced in parallel with the simulation.  Numeric
    columns only (Real, Integer); see :func:`csv_writer`.
    """

    def start(self, columns: list[str], units: dict[str, str | None], types: list[str] | None = None) -> None:
        from array import array

        self._frames = "r" + "".join("i" if t in ("Integer", "Enumeration") else "r" for t in (types or []))
        self._array = array("d")
        # one row as native doubles in one C call (array.extend of a tuple converts value by value,
        # 4x slower); the same bits: both convert with PyFloat_AsDouble
        self._pack = struct.Struct(f"{len(columns) + 1}d").pack
        super().start(columns, units, types)
        assert self._appender is not None
        self._chunk_values = max(len(columns) + 1, self._appender.capacity // 2 // 8)

    def sample(self, t: float, values: Sequence[Any], force: bool = False) -> None:
        if not self._due(t, force):
            return
        self._array.frombytes(self._pack(t, *values))
        self.rows += 1
        # small, frequent writes: a chunk that fits the pipe never blocks while the child is busy
        if len(self._array) >= self._chunk_values:
            self.flush()
            self._last_flush = time.perf_counter()
            return
        now = time.perf_counter()
        if now - self._last_flush >= self.flush_interval:
            self.flush()
            self._last_flush = now

    def flush(self) -> None:
        with self._lock:
            if self._appender is not None and self._array and self._failed is None:
                data = self._array.tobytes()
                del self._array[:]
                self._send(data)


def csv_writer(path: str | Path, every: int, types: list[str], expected_rows: int) -> CsvWriter:
    """The writer for a run: a child process for large all-numeric results (more than 100 000
    values) on a machine with a second core, else in-process.  ``COSIM_CSV_WRITER=inline|process``
    forces one.
    """
    choice = os.environ.get("COSIM_CSV_WRITER", "auto")
    numeric = all(t in ("Real", "Integer", "Enumeration") for t in types)
    large = expected_rows * (len(types) + 1) > 100_000
    # a writer process needs a second core (measured on a loaded 2-core machine, SBW circle,
    # 2 s: wall 1.3-1.9 s vs 1.3-2.0 s inline, master overhead 5-10 % vs 12-18 %)
    spare = len(os.sched_getaffinity(0)) >= 2 if hasattr(os, "sched_getaffinity") else False
    if choice == "process" or (choice == "auto" and numeric and large and spare):
        if numeric:
            return CsvWriterProcess(path, every)
    return CsvWriter(path, every)


class MemoryRecorder:
    """Keeps every recorded row in memory (for :class:`cosim.simulation.Results`).

    All-numeric rows go into one flat ``array('d')`` (8 bytes a value, no
    Python objects kept); rows with Boolean/String columns are kept as tuples.
    """

    def __init__(self, every: int = 1) -> None:
        from array import array

        self.every = max(1, int(every))
        self.times = array("d")
        self.flat = array("d")
        self.rows: list[Sequence[Any]] = []
        self.numeric = True
        self._pack: Any = lambda *values: array("d", values).tobytes()  # until start() knows the width
        self._count = 0
        self.columns: list[str] = []
        self.units: dict[str, str | None] = {}

    def start(self, columns: list[str], units: dict[str, str | None], types: list[str] | None = None) -> None:
        self.columns = list(columns)
        self.units = dict(units)
        kinds = types if types is not None else ["Real"] * len(columns)
        self.numeric = all(t in ("Real", "Integer", "Enumeration") for t in kinds)
        # one row as native doubles in one C call (array.extend of a tuple converts value by value,
        # 4x slower); the same bits: both convert with PyFloat_AsDouble
        self._pack = struct.Struct(f"{len(self.columns)}d").pack

    def sample(self, t: float, values: Sequence[Any], force: bool = False) -> None:
        count = self._count
        self._count = count + 1
        if count % self.every and not force:
            return
        if self.times and self.times[-1] == t:
            return
        self.times.append(t)
        if self.numeric:
            self.flat.frombytes(self._pack(*values))
        else:
            self.rows.append(values)

    def __len__(self) -> int:
        return len(self.times)

    def column_arrays(self) -> dict[str, Any]:
        """Column name -> numpy array of the recorded values."""
        import numpy as np

        n = len(self.times)
        if self.numeric:
            data = np.frombuffer(self.flat, dtype=float).reshape(n, len(self.columns)) if n else \
                np.zeros((0, len(self.columns)))
            return {name: data[:, i].copy() for i, name in enumerate(self.columns)}
        return {name: np.asarray([r[i] for r in self.rows]) for i, name in enumerate(self.columns)}

    def finish(self) -> None:
        pass


class ProgressBar:
    """A one-line progress bar on stderr, shown once a run has taken ``delay`` seconds."""

    def __init__(self, start: float, stop: float, stream: TextIO | None = None, delay: float | None = None,
                 enabled: bool | None = None) -> None:
        self.stream = stream or sys.stderr
        self.start_time, self.stop_time = start, stop
        # COSIM_PROGRESS_DELAY overrides the 2 s before the bar appears (tests, impatient users)
        self.delay = delay if delay is not None else float(os.environ.get("COSIM_PROGRESS_DELAY", "2.0"))
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._wall0 = time.perf_counter()
        self._last = 0.0
        self._shown = False

    def update(self, t: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self._wall0
        if elapsed < self.delay or now - self._last < 0.2:
            return
        self._last = now
        span = self.stop_time - self.start_time
        frac = min(1.0, (t - self.start_time) / span) if span > 0 else 1.0
        width = 30
        filled = int(round(frac * width))
        rtf = (t - self.start_time) / elapsed if elapsed > 0 else math.inf
        eta = elapsed * (1 - frac) / frac if frac > 0 else math.inf
        self.stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {frac * 100:5.1f}%  "
                          f"t={t:.3f}/{self.stop_time:.3f} s  {rtf:.2f}x real time  eta {eta:.0f} s ")
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


def summary_lines(stats: Any, csv_path: Path | None) -> list[str]:
    """The end-of-run summary ``cosim run`` prints."""
    lines = [
        f"steps: {stats.steps}",
        f"simulated time: {stats.simulated_time:.6g} s ({stats.start_time:.6g} .. {stats.end_time:.6g})",
        f"wall time: {stats.wall_time:.3f} s (+{stats.init_wall_time:.3f} s setup)",
        f"real-time factor: {stats.real_time_factor:.3g}x",
        f"time in units: {stats.time_in_units:.3f} s; master overhead {stats.overhead_share * 100:.1f} % "
        f"({stats.algorithm_share * 100:.1f} % without writing results)",
    ]
    if getattr(stats, "scheduling", ""):
        lines.append(f"real-time priority: {stats.scheduling}")
    if stats.overruns:
        # not the rig loop's "overruns" (every cycle late by any amount): steps a whole step behind
        lines.append(f"real-time overruns: {stats.overruns} (macro steps more than one step behind the wall "
                     "clock; the schedule was re-anchored each time)")
    lines.append(f"results: {csv_path}" if csv_path else "results: not written (no -o)")
    return lines
