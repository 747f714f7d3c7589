"""The sweep's results file: one CSV row per run, written as runs finish; resume from it.

Columns: ``run`` (the run's index in the design), one column per varied
parameter (``instance.variable``), ``status`` (``ok``, or the error), the
metrics (the system's end-of-run figures, then the user's expressions), and
``wall_time_s`` (the run's own wall time in its worker).  Numbers are written
with ``repr`` so they read back bit-for-bit.  Rows are in completion order.

Resume: the file's rows are read back; a row whose parameters differ from the
design's values for that run is an error (the file belongs to another sweep);
a truncated last line (the sweep was killed while writing) is dropped.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import number_text
from ..engine.results_csv import atomic_output
from ..errors import InputError, SimulationError
from .design import Design


@dataclass
class Outcome:
    """What one run produced."""

    index: int
    parameters: dict[str, Any]
    status: str  # "ok" or the error
    metrics: dict[str, float] = field(default_factory=dict)
    wall_time: float = 0.0
    trajectory: str | None = None
    #: where the run's wall time went in its worker [s] (not written to the file): "stepping" (the
    #: simulation's step loop), "initialization" (setup and initialization of the units), "simulate"
    #: (the whole simulate() call: units made or reset, master built, results), "metrics"
    split: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def format_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return str(value)


def parse_value(text: str) -> Any:
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return float(a) == float(b) or (math.isnan(float(a)) and math.isnan(float(b)))
    return str(a) == str(b)


@dataclass
class Existing:
    columns: list[str]
    rows: list[dict[str, str]]
    lines: list[int] = field(default_factory=list)  # the line of each row in the file (1: the header)


def read_results(path: Path, strict: bool = False) -> Existing:
    """Rows of a results file (complete rows only); ``strict``: a row with another number of fields
    than the header is an error naming its line (else it is skipped)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # the last line was cut off mid-write
    reader = csv.reader(io.StringIO("".join(lines)), strict=True)
    try:
        header = next(reader)
        rows = []
        numbers = []
        start = reader.line_num + 1
        for row in reader:
            if len(row) != len(header):
                if strict:
                    raise InputError(f"{path}: line {start}: {len(row)} fields, the header has {len(header)} "
                                     "(a damaged results file: use --fresh or another -o)")
                start = reader.line_num + 1
                continue
            rows.append(dict(zip(header, row, strict=True)))
            numbers.append(start)
            start = reader.line_num + 1
    except StopIteration:
        return Existing([], [])
    except csv.Error as exc:
        raise InputError(f"{path}: malformed CSV ({exc})") from None
    return Existing(header, rows, numbers)


class ResultsWriter:
    """Appends one row per outcome; the header is fixed by the first successful run.

    Failed runs that finish before any run succeeds are held back until the
    header is known (or the sweep ends), so every row has every column.  Each row
    is one ``write(2)`` to the file; a write that fails (disk full) cuts the file
    back to its last whole row and is a :class:`~cosim.errors.SimulationError`
    (exit 1) naming the file, as the run CSV's.
    """

    def __init__(self, path: Path, parameter_names: Sequence[str], metric_names: Sequence[str] | None = None,
                 header: list[str] | None = None) -> None:
        self.path = path
        self.parameter_names = list(parameter_names)
        self.header: list[str] | None = header
        self.pending: list[Outcome] = []
        self.dropped_metrics: set[str] = set()
        self.rows_written = 0
        self.failed = False
        if header is None and metric_names is not None:
            self.header = self._make_header(metric_names)
        self._fd: int | None = None
        if header is not None:
            self._fd = self._open(os.O_APPEND)
        elif self.header is not None:
            self._open_new()

    def _make_header(self, metrics: Sequence[str]) -> list[str]:
        return ["run", *self.parameter_names, "status", *metrics, "wall_time_s"]

    def _open(self, mode: int) -> int:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            return os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_CLOEXEC | mode, 0o644)
        except OSError as exc:
            raise InputError(f"{self.path}: cannot write the sweep results ({exc.strerror})") from None

    def _open_new(self) -> None:
        self._fd = self._open(os.O_TRUNC | os.O_APPEND)
        self._append([self.header])

    def _append(self, rows: list[list[str] | None]) -> None:
        assert self._fd is not None
        if self.failed:
            raise SimulationError(f"{self.path}: the sweep results could not be written (see above)")
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        for row in rows:
            writer.writerow(row)
        data = memoryview(text.getvalue().encode("utf-8"))
        start = os.lseek(self._fd, 0, os.SEEK_END)
        try:
            while data:
                data = data[os.write(self._fd, data):]
        except OSError as exc:
            self.failed = True
            try:
                os.ftruncate(self._fd, start)
            except OSError:
                pass
            raise SimulationError(f"{self.path}: cannot write the sweep results ({exc.strerror}); the file "
                                  f"ends with its last whole row ({self.rows_written} rows written by this "
                                  "sweep): free space, then run the same command to resume") from None

    def write(self, outcome: Outcome) -> None:
        if self.header is None:
            if not outcome.ok:
                self.pending.append(outcome)
                return
            self.header = self._make_header(list(outcome.metrics))
            self._open_new()
        for held in self.pending:
            self._row(held)
        self.pending.clear()
        self._row(outcome)

    def _row(self, outcome: Outcome) -> None:
        assert self.header is not None
        metric_cols = self.header[len(self.parameter_names) + 2:-1]
        extra = set(outcome.metrics) - set(metric_cols)
        self.dropped_metrics |= extra
        status = outcome.status.replace("\r", " ").replace("\n", " ")
        row = [str(outcome.index)]
        row += [format_value(outcome.parameters[n]) for n in self.parameter_names]
        row.append(status)
        row += [format_value(outcome.metrics[m]) if m in outcome.metrics else "" for m in metric_cols]
        row.append(f"{outcome.wall_time:.4f}")
        self._append([row])
        self.rows_written += 1

    def close(self) -> None:
        try:
            if self.pending and not self.failed:
                if self.header is None:
                    self.header = self._make_header([])
                    self._open_new()
                for held in self.pending:
                    self._row(held)
                self.pending.clear()
        finally:
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None


#: a stale temporary file of an atomic rewrite of ``NAME.csv`` or its provenance (a SIGKILL during a
#: resume leaves one; under the file's lock no other process can be writing it)
def stale_temporaries(path: Path) -> list[Path]:
    pattern = re.compile(rf"\.{re.escape(path.name)}(\.sweep\.json)?\.[0-9]+\.tmp")
    try:
        return [p for p in path.parent.iterdir() if pattern.fullmatch(p.name)]
    except OSError:
        return []


def check_header(path: Path, columns: list[str], design: Design, expected: list[str] | None) -> None:
    """The header of a results file to resume: this sweep's layout, and the provenance's columns."""
    n = len(design.names)
    needed = ["run", *design.names, "status"]
    missing = [c for c in needed if c not in columns]
    if missing:
        raise InputError(f"{path}: cannot resume: the file has no column(s) {', '.join(missing)} "
                         "(is it the results of this sweep? use another -o or delete it)")
    if columns[1:1 + n] != design.names:
        raise InputError(f"{path}: cannot resume: its parameter columns are "
                         f"{columns[1:1 + n]}, this sweep varies {design.names}")
    problems = []
    if columns[0] != "run" or columns[1 + n] != "status" or columns[-1] != "wall_time_s":
        problems.append("the columns must be run, the parameters, status, the metrics, wall_time_s")
    duplicates = sorted({c for c in columns if columns.count(c) > 1})
    if duplicates:
        problems.append(f"column(s) {', '.join(duplicates)} appear twice")
    if expected is not None and columns != expected:
        problems.append(f"the header is {columns}, the sweep wrote {expected}")
    if problems:
        raise InputError(f"{path}: line 1: cannot resume: the header is damaged ({'; '.join(problems)}); "
                         "use --fresh or another -o")


def check_rows(path: Path, existing: Existing, design: Design) -> None:
    """Every row a resume keeps: a run of the design, once, with its parameters, a status, numbers
    where numbers belong; anything else is an :class:`InputError` naming the line."""
    by_index = {run.index: run for run in design.runs}
    n = len(design.names)
    metric_cols = existing.columns[2 + n:-1]
    seen: dict[int, int] = {}
    for row, line in zip(existing.rows, existing.lines or [0] * len(existing.rows), strict=True):
        where = f"{path}: line {line}: cannot resume"
        try:
            index = number_text.xsd_integer(row["run"])
        except ValueError:
            raise InputError(f"{where}: run {row['run']!r} is not an integer") from None
        run = by_index.get(index)
        if run is None:
            raise InputError(f"{where}: run {index} is not in this sweep's design ({len(design.runs)} runs)")
        if index in seen:
            raise InputError(f"{where}: run {index} appears again (first at line {seen[index]}): a damaged "
                             "file, use --fresh or another -o")
        seen[index] = line
        for name in design.names:
            if not _same(parse_value(row[name]), run.parameters[name]):
                raise InputError(f"{path}: cannot resume: run {index} has {name} = {row[name]}, this sweep's "
                                 f"design has {format_value(run.parameters[name])} (other seed or SPEC?)")
        if not row["status"].strip():
            raise InputError(f"{where}: run {index} has no status")
        for name in metric_cols:
            cell = row[name]
            if cell and not number_text.is_number(cell):
                raise InputError(f"{where}: run {index}: metric {name} = {cell[:40]!r} is not a number")
        try:
            wall = number_text.real(row["wall_time_s"])
        except ValueError:
            wall = math.nan
        if not (math.isfinite(wall) and wall >= 0):
            raise InputError(f"{where}: run {index}: wall_time_s = {row['wall_time_s'][:40]!r} is not a "
                             "time >= 0")


def resume_state(path: Path, design: Design, retry_failed: bool = False,
                 check: Any = None, lock: list[int] | None = None) -> tuple[set[int], list[str] | None]:
    """Runs already in ``path`` (finished, and matching the design) and the file's header.

    ``check(resuming)`` runs before anything is written (the settings check: it raises when the
    rows were computed under other settings; it returns the header the provenance records, or
    None).  The header and every row kept are checked (:func:`check_header`, :func:`check_rows`).
    The file is then replaced, atomically (temporary file, fsync, rename; under ``lock``, see
    :func:`cosim.engine.results_csv.atomic_output`), without a cut-off last line (and without
    failed rows when ``retry_failed``), so appending continues a valid CSV and a kill during the
    rewrite loses nothing.
    """
    if not path.exists() or path.stat().st_size == 0:
        return set(), None
    existing = read_results(path, strict=True)
    if not existing.columns:
        return set(), None
    check_header(path, existing.columns, design, None)
    check_rows(path, existing, design)
    expected = check(bool(existing.rows)) if check is not None else None
    if expected is not None:
        check_header(path, existing.columns, design, list(expected))
    done: set[int] = set()
    keep: list[dict[str, str]] = []
    for row in existing.rows:
        if retry_failed and row["status"] != "ok":
            continue
        done.add(int(row["run"]))
        keep.append(row)
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(existing.columns)
    for row in keep:
        writer.writerow([row[c] for c in existing.columns])
    with atomic_output(path, lock=lock) as f:
        f.write(text.getvalue().encode("utf-8"))
    return done, existing.columns
