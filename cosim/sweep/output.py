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
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..engine.results_csv import atomic_output
from ..errors import InputError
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


def read_results(path: Path) -> Existing:
    """Rows of a results file (complete rows only)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    lines = text.splitlines(keepends=True)
    if lines and not lines[-1].endswith("\n"):
        lines = lines[:-1]  # the last line was cut off mid-write
    reader = csv.reader(io.StringIO("".join(lines)))
    try:
        header = next(reader)
        rows = []
        for row in reader:
            if len(row) != len(header):
                continue
            rows.append(dict(zip(header, row, strict=True)))
    except StopIteration:
        return Existing([], [])
    except csv.Error as exc:
        raise InputError(f"{path}: malformed CSV ({exc})") from None
    return Existing(header, rows)


class ResultsWriter:
    """Appends one row per outcome; the header is fixed by the first successful run.

    Failed runs that finish before any run succeeds are held back until the
    header is known (or the sweep ends), so every row has every column.
    """

    def __init__(self, path: Path, parameter_names: Sequence[str], metric_names: Sequence[str] | None = None,
                 header: list[str] | None = None) -> None:
        self.path = path
        self.parameter_names = list(parameter_names)
        self.header: list[str] | None = header
        self.pending: list[Outcome] = []
        self.dropped_metrics: set[str] = set()
        self.rows_written = 0
        if header is None and metric_names is not None:
            self.header = self._make_header(metric_names)
        self._file: Any = None
        if header is not None:
            self._file = path.open("a", encoding="utf-8", newline="")
        elif self.header is not None:
            self._open_new()

    def _make_header(self, metrics: Sequence[str]) -> list[str]:
        return ["run", *self.parameter_names, "status", *metrics, "wall_time_s"]

    def _open_new(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("w", encoding="utf-8", newline="")
        csv.writer(self._file, lineterminator="\n").writerow(self.header)
        self._file.flush()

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
        csv.writer(self._file, lineterminator="\n").writerow(row)
        self._file.flush()
        self.rows_written += 1

    def close(self) -> None:
        if self.pending:
            if self.header is None:
                self.header = self._make_header([])
                self._open_new()
            for held in self.pending:
                self._row(held)
            self.pending.clear()
        if self._file is not None:
            self._file.close()
            self._file = None


def resume_state(path: Path, design: Design, retry_failed: bool = False,
                 check: Any = None) -> tuple[set[int], list[str] | None]:
    """Runs already in ``path`` (finished, and matching the design) and the file's header.

    ``check(resuming)`` runs before anything is written (the settings check: it raises when the
    rows were computed under other settings).  The file is then replaced, atomically (temporary
    file, fsync, rename), without a cut-off last line (and without failed rows when
    ``retry_failed``), so appending continues a valid CSV and a kill during the rewrite loses
    nothing.
    """
    if not path.exists() or path.stat().st_size == 0:
        return set(), None
    existing = read_results(path)
    if not existing.columns:
        return set(), None
    needed = ["run", *design.names, "status"]
    missing = [c for c in needed if c not in existing.columns]
    if missing:
        raise InputError(f"{path}: cannot resume: the file has no column(s) {', '.join(missing)} "
                         "(is it the results of this sweep? use another -o or delete it)")
    if existing.columns[1:1 + len(design.names)] != design.names:
        raise InputError(f"{path}: cannot resume: its parameter columns are "
                         f"{existing.columns[1:1 + len(design.names)]}, this sweep varies {design.names}")
    done: set[int] = set()
    keep: list[dict[str, str]] = []
    by_index = {run.index: run for run in design.runs}
    for row in existing.rows:
        try:
            index = int(row["run"])
        except ValueError:
            raise InputError(f"{path}: cannot resume: run {row['run']!r} is not an integer") from None
        run = by_index.get(index)
        if run is None:
            raise InputError(f"{path}: cannot resume: run {index} is not in this sweep's design "
                             f"({len(design.runs)} runs)")
        for name in design.names:
            if not _same(parse_value(row[name]), run.parameters[name]):
                raise InputError(f"{path}: cannot resume: run {index} has {name} = {row[name]}, this sweep's "
                                 f"design has {format_value(run.parameters[name])} (other seed or SPEC?)")
        if retry_failed and row["status"] != "ok":
            continue
        done.add(index)
        keep.append(row)
    if check is not None:
        check(bool(existing.rows))
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(existing.columns)
    for row in keep:
        writer.writerow([row[c] for c in existing.columns])
    with atomic_output(path) as f:
        f.write(text.getvalue().encode("utf-8"))
    return done, existing.columns
