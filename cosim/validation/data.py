"""Loading a validation data set: a CSV file with ``#`` comment lines.

Format: any number of ``#`` lines (free text: source, sampling; a line
``# units: col = unit, col = unit`` states the column units), then one header
row of column names, then rows of numbers.  Every error is an
:class:`~cosim.errors.InputError` that names the file, the column and the line
(1-based line number in the file), so a user can open the file and look.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import si_units as unit_table
from ..errors import InputError
from ..file_paths import input_file, open_regular
from ..number_text import real


@dataclass
class DataSet:
    """Columns of a data file by name, with the file line of every row."""

    path: Path
    columns: dict[str, np.ndarray]
    lines: np.ndarray  # file line number (1-based) of each row
    comments: list[str] = field(default_factory=list)
    units: dict[str, str] = field(default_factory=dict)  # from a "# units:" line
    excluded: np.ndarray | None = None  # rows left out of the metrics (bad frames of a log)
    quality: Any = None  # the log's frame-quality account (cosim.validation.log_resample.LogQuality)
    position: str = "line"  # what lines[] counts: file lines (CSV, ASC), frames (BLF), samples (MDF4)

    def column(self, name: str, role: str = "column") -> np.ndarray:
        if name not in self.columns:
            have = ", ".join(self.columns) or "none"
            raise InputError(f"{self.path}: {role} {name!r} is not a column of the data (columns: {have})")
        return self.columns[name]

    def converted(self, name: str, from_unit: str | None, to_unit: str | None, role: str = "column",
                  factor: float = 1.0, offset: float = 0.0) -> np.ndarray:
        """Column ``name`` converted from ``from_unit`` to ``to_unit``, then ``factor*x + offset``."""
        values = self.column(name, role)
        unit = from_unit if from_unit is not None else self.units.get(name)
        try:
            k, b = unit_table.conversion(unit, to_unit) if (unit or to_unit) else (1.0, 0.0)
        except unit_table.UnitError as exc:
            raise InputError(f"{self.path}: column {name!r}: {exc}") from None
        return factor * (k * values + b) + offset

    def row_line(self, index: int) -> int:
        return int(self.lines[index])

    def row_where(self, index: int) -> str:
        """Where row ``index`` is in the file: ``line 12``, ``frame #4711``, ``sample 30``."""
        line = self.row_line(index)
        return f"frame #{line}" if self.position == "frame" else f"{self.position} {line}"


def _parse_units_comment(text: str, path: Path, line_no: int) -> dict[str, str]:
    units: dict[str, str] = {}
    for item in text.split(","):
        if not item.strip():
            continue
        name, sep, unit = item.partition("=")
        if not sep:
            raise InputError(f"{path}: line {line_no}: units entry {item.strip()!r} is not 'column = unit'")
        units[name.strip()] = unit.strip()
    return units


def _records(text: str) -> list[tuple[int, str]]:
    """(first line number, record): a quoted field may span lines (RFC 4180, e.g. a column name
    with a newline in a results CSV), so such lines are joined back into one record."""
    records: list[tuple[int, str]] = []
    pending: list[str] = []
    start = 0
    for line_no, raw in enumerate(text.splitlines(), start=1):
        if not pending:
            start = line_no
        pending.append(raw)
        joined = "\n".join(pending)
        if joined.lstrip().startswith("#") or joined.count('"') % 2 == 0:
            records.append((start, joined))
            pending = []
    if pending:
        records.append((start, "\n".join(pending)))
    return records


def load_data(path: str | Path) -> DataSet:
    """Read a data CSV; checks every value is a finite number."""
    path = input_file(path, "data file", "data file not found")
    try:
        with open_regular(path, "data file") as f:
            text = f.read().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read data file: {exc}") from None
    comments: list[str] = []
    units: dict[str, str] = {}
    header: list[str] | None = None
    rows: list[list[float]] = []
    line_numbers: list[int] = []
    for line_no, raw in _records(text):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            body = line[1:].strip()
            comments.append(body)
            if body.lower().startswith("units:"):
                units.update(_parse_units_comment(body[len("units:"):], path, line_no))
            continue
        cells = next(csv.reader([line]))
        if header is None:
            header = [c.strip() for c in cells]
            dupes = {c for c in header if header.count(c) > 1}
            if dupes:
                raise InputError(f"{path}: line {line_no}: duplicate column name(s) {sorted(dupes)}")
            if any(not c for c in header):
                raise InputError(f"{path}: line {line_no}: empty column name in the header")
            continue
        if len(cells) != len(header):
            raise InputError(
                f"{path}: line {line_no}: {len(cells)} values, the header has {len(header)} columns"
            )
        values = []
        for name, cell in zip(header, cells, strict=True):
            try:
                value = real(cell)
            except ValueError:
                raise InputError(f"{path}: line {line_no}, column {name!r}: "
                                 f"{cell.strip()!r} is not a number") from None
            if not math.isfinite(value):
                raise InputError(f"{path}: line {line_no}, column {name!r}: "
                                 f"value is {cell.strip()} (not finite)")
            values.append(value)
        rows.append(values)
        line_numbers.append(line_no)
    if header is None:
        raise InputError(f"{path}: no header row (column names) in the data file")
    if not rows:
        raise InputError(f"{path}: the data file has a header but no rows")
    array = np.array(rows, dtype=float)
    columns = {name: array[:, i].copy() for i, name in enumerate(header)}
    for name in units:
        if name not in columns:
            raise InputError(f"{path}: '# units:' names {name!r}, which is not a column")
    return DataSet(path, columns, np.array(line_numbers), comments, units)


def check_increasing(data: DataSet, name: str, role: str = "time column", strict: bool = True) -> np.ndarray:
    """The column, checked to be (strictly) increasing; the error names the offending line."""
    values = data.column(name, role)
    steps = np.diff(values)
    bad = np.nonzero(steps <= 0 if strict else steps < 0)[0]
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(
            f"{data.path}: line {data.row_line(i)}, column {name!r}: {role} is not increasing "
            f"({float(values[i - 1]):.17g} then {float(values[i]):.17g})"
        )
    return values


LOG_SUFFIXES = (".blf", ".asc", ".mf4", ".mdf", ".dat")


def load_case_data(case: Any, path: str | Path | None = None) -> DataSet:
    """The case's data (or ``path``): a CSV, a CAN log (BLF/ASC + DBC) or an MDF4 file."""
    # a device, a FIFO or a link to one would be read without end: refused before it is opened
    path = input_file(path if path is not None else case.data, "data file", "data file not found")
    suffix = path.suffix.lower()
    if suffix not in LOG_SUFFIXES:
        return load_data(path)
    columns = [s.column for s in case.outputs + case.inputs]
    if case.time is None or case.time.column != "time":
        raise InputError(f"{case.path}: data from a log: [time] column must be 'time' (the resampled "
                         "time base)")
    settings = case.log
    if suffix in (".blf", ".asc"):
        from .can_log import read_can_log

        values, quality, positions = read_can_log(path, columns, settings.dbc, settings.sample_time,
                                                  settings.sync_frame, settings.e2e)
        position = "line" if suffix == ".asc" else "frame"
    else:
        from .mdf_log import read_mdf

        values, quality, positions = read_mdf(path, columns, settings.sample_time, settings.sync_frame,
                                              settings.e2e)
        position = "sample"
    return DataSet(path, values, positions, [], {}, quality.excluded, quality, position)
