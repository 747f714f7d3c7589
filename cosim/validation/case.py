"""Validation case files (TOML): which unit, which data, how columns map, the limits.

A case file, every path relative to the case file's folder::

    name = "carsim_aligning_torque"
    description = "..."
    kind = "characteristic"            # or "time_series"
    data = "../data/carsim_aligning_torque.csv"

    [unit]                             # exactly one of fmu / unit / ssp
    fmu = "path/to/model.fmu"          # any FMI 2.0 co-simulation FMU
    unit = "sbw_reference"             # a unit of this project's fmus/ (built on demand)
    ssp = "sbw_circle.ssp"             # a system (path or bundled name) ...
    instance = "sbw_reference"         # ... and the component in it; also the name --set uses
    parameter_set = "default"          # with ssp: whose parameter values to apply

    [parameters]                       # applied before initialization (after the SSP's)
    mz_sign = -1.0

    # time_series: data columns replayed into inputs, outputs compared at the time stamps
    [time]
    column = "t"
    unit = "s"
    [[inputs]]
    column = "T1"
    variable = "T_1"
    unit = "N.m"                       # data column unit (default: '# units:' line, else the variable's)
    factor = 1.0                       # data -> variable after unit conversion: factor*x + offset
    offset = 0.0
    hold = "zoh"                       # or "linear" (inputs interpolated at each sub-step)
    step_size = 1e-3                   # optional: sub-steps no longer than this between samples

    # characteristic: a quasi-static sweep of one input, y(x) compared with the data curve
    [sweep]
    input = "tau_sw"                   # the input that is swept
    input_unit = "N.m"
    input_start = 0.0
    input_min = -20.0                  # bounds the sweep never leaves
    input_max = 20.0
    mode = "ramp"                      # input at a slow constant rate: up to the top of the data's
                                       # x range, down to the bottom, back (input_rate, sample_interval,
                                       # max_time); or staircases: "target_x" aims settled points at x
                                       # values over the data range (secant continuation), "input_levels"
                                       # holds given levels: input_levels = [...] / {start, stop, count}
    input_rate = 0.5                   # ramp: input units per second
    sample_interval = 0.01             # ramp: s between compared samples
    max_time = 600.0                   # ramp: simulated-time limit
    points = 31                        # x targets over the data range
    margin = 0.98                      # fraction of the data's x range targeted
    probe = 0.1                        # first input increment
    ramp_time = 0.1                    # input ramped to each new level over this time
    settle_time = 0.3                  # then held this long; x and y are sampled at the end
    step_size = 1e-3
    interpolation = "linear"           # data curve between its points; "cubic": not-a-knot spline
    [sweep.x]
    column = "theta_rw"
    variable = "theta_rw"
    unit = "deg"

    [log]                              # data from a CAN log (.blf/.asc) or MDF4 (.mf4): columns are
    dbc = "../../hil/sbw_rig.dbc"      # MESSAGE.SIGNAL (CAN, decoded with this DBC; default the rig's)
    sync_frame = "RIG_CONTROL"         # or GROUP.CHANNEL (MDF4); one sample per sync frame, else a
    sample_time = 1e-3                 # uniform grid; default the sync frame's DBC cycle time
    e2e = true                         # check E2E CRCs/alive counters where the matrix has them
    max_excluded = 0.05                # FAIL when more of the samples are excluded (bad frames)

    [identify]                         # for `cosim identify` (see cosim.identification.settings)

    [[outputs]]                        # compared signals (both kinds)
    column = "Mz"
    variable = "tau_road"
    unit = "N.m"
    [outputs.limits]                   # rmse, nrmse, max_abs: upper bounds; r2: lower bound
    max_abs = 0.05
    r2 = 0.99999

Bundled cases live in ``cosim/cases/<name>.toml``; ``cosim validate NAME`` finds them.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..file_paths import check_spelling, input_file, input_file_or_folder
from ..structured_text import read_toml
from .metrics import LIMITS

CASES_DIR = Path(__file__).resolve().parent.parent / "cases"
KINDS = ("time_series", "characteristic")


@dataclass
class SignalMap:
    """A data column and the unit variable it stands for."""

    column: str
    variable: str
    unit: str | None = None  # unit of the data column
    factor: float = 1.0
    offset: float = 0.0
    limits: dict[str, float] = field(default_factory=dict)


@dataclass
class UnitSource:
    fmu: Path | None = None
    unit: str | None = None
    ssp: str | None = None
    instance: str = ""
    parameter_set: str | None = None


@dataclass
class SweepSettings:
    input: str
    x: SignalMap
    input_unit: str | None = None
    input_start: float = 0.0
    input_min: float = -float("inf")
    input_max: float = float("inf")
    mode: str = "target_x"
    input_levels: list[float] = field(default_factory=list)
    points: int = 31
    margin: float = 0.98
    probe: float = 0.1
    ramp_time: float = 0.1
    settle_time: float = 0.3
    step_size: float = 1e-3
    interpolation: str = "linear"  # of the data curve between its points: linear | cubic
    input_rate: float = 1.0  # ramp mode: input units per second
    sample_interval: float = 0.01  # ramp mode: s between compared samples
    max_time: float = 600.0  # ramp mode: simulated time limit


@dataclass
class LogSettings:
    """How a CAN/MDF4 log becomes samples (see :mod:`cosim.validation.log_resample`)."""

    dbc: Path | None = None
    sync_frame: str | None = None
    sample_time: float | None = None
    e2e: bool = True
    max_excluded: float = 0.05


@dataclass
class Case:
    name: str
    path: Path
    kind: str
    data: Path
    unit: UnitSource
    description: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)
    outputs: list[SignalMap] = field(default_factory=list)
    # time series
    time: SignalMap | None = None
    inputs: list[SignalMap] = field(default_factory=list)
    hold: str = "zoh"
    step_size: float | None = None
    # characteristic
    sweep: SweepSettings | None = None
    log: LogSettings = field(default_factory=LogSettings)
    identify: dict[str, Any] | None = None  # [identify], read by cosim.identification.settings
    rig_run: dict[str, Any] | None = None  # [rig_run]: the bench run that makes the data (example)


def find_case(name_or_path: str | Path) -> Path:
    """A case file path, or the bundled case ``cosim/cases/<name>.toml``."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    bundled = CASES_DIR / f"{path.stem if path.suffix == '.toml' else path.name}.toml"
    if path.parent == Path(".") and bundled.is_file():
        return bundled
    known = ", ".join(sorted(p.stem for p in CASES_DIR.glob("*.toml"))) or "none"
    raise InputError(f"{name_or_path}: no such case file, and no bundled case of that name "
                     f"(bundled: {known})")


class _Table:
    """A TOML table with the file and key path at hand, for errors that name both."""

    def __init__(self, path: Path, where: str, table: Any) -> None:
        if not isinstance(table, dict):
            raise InputError(f"{path}: [{where}] must be a table")
        self.path, self.where, self.table = path, where, table
        self.used: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def get(self, key: str, kind: type | tuple[type, ...], default: Any = None,
            required: bool = False, infinite: bool = False) -> Any:
        """The value at ``key``, checked to be a ``kind``; a float is finite (±inf too if
        ``infinite``: a bound that is not there), never nan, and an integer given for it must
        fit a double."""
        self.used.add(key)
        if key not in self.table:
            if required:
                raise InputError(f"{self.path}: missing key {self._name(key)!r}")
            return default
        value = self.table[key]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            try:
                value = float(value)
            except OverflowError:
                raise InputError(f"{self.path}: {self._name(key)!r} = {str(value)[:20]}... is beyond the "
                                 "range of a double") from None
        if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
            name = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
            raise InputError(f"{self.path}: {self._name(key)!r} must be a {name}, not {value!r}")
        if kind is float and not (math.isfinite(value) or (infinite and math.isinf(value))):
            raise InputError(f"{self.path}: {self._name(key)!r} must be a finite number, not {value!r}")
        return value

    def sub(self, key: str, required: bool = False) -> _Table | None:
        self.used.add(key)
        if key not in self.table:
            if required:
                raise InputError(f"{self.path}: missing table [{self._name(key)}]")
            return None
        return _Table(self.path, self._name(key), self.table[key])

    def check_unknown(self) -> None:
        unknown = sorted(set(self.table) - self.used)
        if unknown:
            raise InputError(f"{self.path}: unknown key(s) {', '.join(self._name(k) for k in unknown)}")


def _signal(table: _Table, with_limits: bool) -> SignalMap:
    signal = SignalMap(
        column=table.get("column", str, required=True),
        variable=table.get("variable", str, required=True),
        unit=table.get("unit", str),
        factor=table.get("factor", float, 1.0),
        offset=table.get("offset", float, 0.0),
    )
    if with_limits:
        limits = table.sub("limits")
        if limits is not None:
            for key in limits.table:
                if key not in LIMITS:
                    raise InputError(f"{table.path}: unknown limit {limits.where}.{key} "
                                     f"(known: {', '.join(LIMITS)})")
                value = limits.get(key, float)
                if key == "r2" and not value <= 1:
                    raise InputError(f"{table.path}: {limits.where}.r2 = {value!r}: a lower bound of R^2 "
                                     "must be at most 1 (1 is a perfect fit)")
                if key != "r2" and not value >= 0:
                    raise InputError(f"{table.path}: {limits.where}.{key} = {value!r}: an upper bound of an "
                                     "error must be >= 0")
                signal.limits[key] = value
        if not signal.limits:
            # without a limit the verdict would be PASS whatever the model does
            raise InputError(f"{table.path}: {table.where} (column {signal.column!r} -> "
                             f"{signal.variable!r}) has no [outputs.limits]: give at least one of "
                             f"{', '.join(LIMITS)}")
    table.check_unknown()
    return signal


def _signals(root: _Table, key: str, with_limits: bool) -> list[SignalMap]:
    root.used.add(key)
    items = root.table.get(key, [])
    if not isinstance(items, list):
        raise InputError(f"{root.path}: {key} must be an array of tables ([[{key}]])")
    return [_signal(_Table(root.path, f"{key}[{i}]", item), with_limits) for i, item in enumerate(items)]


def load_case(name_or_path: str | Path) -> Case:
    path = find_case(name_or_path)
    raw = read_toml(path, "case file")
    root = _Table(path, "", raw)
    base = path.parent
    kind = root.get("kind", str, required=True)
    if kind not in KINDS:
        raise InputError(f"{path}: kind = {kind!r}: must be one of {', '.join(KINDS)}")
    unit_table = root.sub("unit", required=True)
    assert unit_table is not None
    source = UnitSource(
        unit=unit_table.get("unit", str),
        ssp=unit_table.get("ssp", str),
        instance=unit_table.get("instance", str, ""),
        parameter_set=unit_table.get("parameter_set", str),
    )
    fmu = unit_table.get("fmu", str)
    if fmu is not None:
        check_spelling(fmu, f"{path}: unit.fmu")
        source.fmu = base / fmu
        if os.path.lexists(source.fmu):  # missing: said when the unit is opened (a test may pass its own)
            input_file(source.fmu, f"{path}: unit.fmu")
    if source.ssp is not None:
        check_spelling(source.ssp, f"{path}: unit.ssp")
        candidate = base / source.ssp
        if os.path.lexists(candidate) or os.path.lexists(source.ssp):
            found = candidate if os.path.lexists(candidate) else Path(source.ssp)
            input_file_or_folder(found, f"{path}: unit.ssp")
    chosen = [k for k in ("fmu", "unit", "ssp") if unit_table.table.get(k) is not None]
    if len(chosen) != 1:
        raise InputError(f"{path}: [unit] needs exactly one of fmu, unit, ssp "
                         f"(has: {', '.join(chosen) or 'none'})")
    if source.ssp is not None and not source.instance:
        raise InputError(f"{path}: [unit] ssp needs instance = the component to validate")
    if not source.instance:
        source.instance = source.unit or (source.fmu.stem if source.fmu else "")
    unit_table.check_unknown()

    case = Case(
        name=root.get("name", str, path.stem),
        path=path,
        kind=kind,
        data=(base / check_spelling(root.get("data", str, required=True), f"{path}: data")).resolve(),
        unit=source,
        description=root.get("description", str, ""),
    )
    params = root.sub("parameters")
    if params is not None:
        case.parameters = dict(params.table)
        for key, value in case.parameters.items():
            if not isinstance(value, (int, float, str, bool)):
                raise InputError(f"{path}: parameters.{key} must be a number, string or boolean")
    case.outputs = _signals(root, "outputs", with_limits=True)
    if not case.outputs:
        raise InputError(f"{path}: no [[outputs]]: nothing to compare")

    if kind == "time_series":
        time = root.sub("time", required=True)
        assert time is not None
        case.time = SignalMap(column=time.get("column", str, required=True), variable="time",
                              unit=time.get("unit", str, "s"))
        time.check_unknown()
        case.inputs = _signals(root, "inputs", with_limits=False)
        case.hold = root.get("hold", str, "zoh")
        if case.hold not in ("zoh", "linear"):
            raise InputError(f"{path}: hold = {case.hold!r}: must be 'zoh' or 'linear'")
        case.step_size = root.get("step_size", float)
        if case.step_size is not None and case.step_size <= 0:
            raise InputError(f"{path}: step_size must be > 0")
    else:
        sweep = root.sub("sweep", required=True)
        assert sweep is not None
        x_table = sweep.sub("x", required=True)
        assert x_table is not None
        s = SweepSettings(input=sweep.get("input", str, required=True), x=_signal(x_table, with_limits=False))
        s.input_unit = sweep.get("input_unit", str)
        for key in ("input_start", "input_min", "input_max", "margin", "probe", "ramp_time",
                    "settle_time", "step_size", "input_rate", "sample_interval", "max_time"):
            bound = key in ("input_min", "input_max")  # +-inf: no bound
            setattr(s, key, sweep.get(key, float, getattr(s, key), infinite=bound))
        s.points = sweep.get("points", int, s.points)
        s.mode = sweep.get("mode", str, s.mode)
        s.interpolation = sweep.get("interpolation", str, s.interpolation)
        if s.interpolation not in ("linear", "cubic"):
            raise InputError(f"{path}: sweep.interpolation = {s.interpolation!r}: "
                             "must be 'linear' or 'cubic'")
        levels = sweep.get("input_levels", (list, dict))
        if s.mode not in ("target_x", "input_levels", "ramp"):
            raise InputError(f"{path}: sweep.mode = {s.mode!r}: must be 'ramp', 'target_x' or 'input_levels'")
        if s.mode == "ramp" and (s.input_rate == 0 or s.sample_interval <= 0 or s.max_time <= 0):
            raise InputError(f"{path}: sweep.mode = 'ramp' needs input_rate != 0, sample_interval > 0, "
                             "max_time > 0")
        if s.mode == "input_levels":
            s.input_levels = _levels(path, levels)
        if not s.input_min <= s.input_start <= s.input_max:
            raise InputError(f"{path}: sweep.input_start must lie within [input_min, input_max]")
        if (not 2 <= s.points <= MAX_LEVELS or not 0 < s.margin <= 1 or s.settle_time <= 0 or s.step_size <= 0
                or s.probe == 0):
            raise InputError(f"{path}: sweep needs 2 <= points <= {MAX_LEVELS}, 0 < margin <= 1, "
                             "settle_time > 0, step_size > 0, probe != 0")
        _check_sweep_length(path, s)
        sweep.check_unknown()
        case.sweep = s
    log = root.sub("log")
    if log is not None:
        dbc = log.get("dbc", str)
        case.log = LogSettings(
            dbc=(base / check_spelling(dbc, f"{path}: log.dbc")).resolve() if dbc is not None else None,
            sync_frame=log.get("sync_frame", str),
            sample_time=log.get("sample_time", float),
            e2e=log.get("e2e", bool, True),
            max_excluded=log.get("max_excluded", float, 0.05),
        )
        if case.log.sample_time is not None and not case.log.sample_time > 0:
            raise InputError(f"{path}: log.sample_time must be > 0")
        if not 0 <= case.log.max_excluded <= 1:
            raise InputError(f"{path}: log.max_excluded must lie in [0, 1]")
        log.check_unknown()
    for key in ("identify", "rig_run"):
        table = root.sub(key)
        if table is not None:
            setattr(case, key, dict(table.table))
    root.check_unknown()
    return case


#: the most macro steps a sweep may take: 1e8 steps of a 10 us unit are 17 minutes
MAX_SWEEP_STEPS = 100_000_000
#: the most input levels a sweep may settle at
MAX_LEVELS = 100_000


def target_settles(points: int) -> int:
    """The most settles a ``target_x`` sweep of ``points`` targets may take (aiming again at the
    targets it fell short of): its budget, and the bound :func:`_check_sweep_length` checks."""
    return 4 * points + 10


def _check_sweep_length(path: Path, s: SweepSettings) -> None:
    """Refuse a sweep whose step size does not fit its times, or that would take ages."""
    if s.ramp_time < 0:
        raise InputError(f"{path}: sweep.ramp_time must be >= 0")
    if s.step_size > s.settle_time:
        raise InputError(f"{path}: sweep.step_size = {s.step_size:g} s is longer than sweep.settle_time = "
                         f"{s.settle_time:g} s")
    if s.mode == "ramp":
        if not s.step_size <= s.sample_interval <= s.max_time:
            raise InputError(f"{path}: sweep needs step_size <= sample_interval <= max_time, not "
                             f"{s.step_size:g} s, {s.sample_interval:g} s, {s.max_time:g} s")
        # the settle at the start, then the ramp up to max_time
        steps = (s.ramp_time + s.settle_time + s.max_time) / s.step_size
        what = f"ramp_time + settle_time + max_time = {s.ramp_time + s.settle_time + s.max_time:g} s"
    else:
        settles = len(s.input_levels) + 1 if s.mode == "input_levels" else target_settles(s.points)
        steps = settles * (s.ramp_time + s.settle_time) / s.step_size
        what = f"{settles} settles of ramp_time + settle_time = {s.ramp_time + s.settle_time:g} s"
    if steps > MAX_SWEEP_STEPS:
        raise InputError(f"{path}: the sweep could take {steps:.3g} macro steps ({what} at step_size = "
                         f"{s.step_size:g} s), more than {MAX_SWEEP_STEPS:.0e}: raise sweep.step_size or "
                         "shorten the sweep")


def _levels(path: Path, levels: Any) -> list[float]:
    def number(value: Any, name: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{path}: sweep.input_levels{name} must be a number, not {value!r}")
        try:
            result = float(value)
        except OverflowError:
            raise InputError(f"{path}: sweep.input_levels{name} is beyond the range of a double") from None
        if not math.isfinite(result):
            raise InputError(f"{path}: sweep.input_levels{name} must be finite, not {value!r}")
        return result

    if isinstance(levels, list) and levels:
        if len(levels) > MAX_LEVELS:
            raise InputError(f"{path}: sweep.input_levels has {len(levels)} levels, more than {MAX_LEVELS}")
        return [number(v, f"[{i}]") for i, v in enumerate(levels)]
    if isinstance(levels, dict) and set(levels) == {"start", "stop", "count"}:
        start, stop = number(levels["start"], ".start"), number(levels["stop"], ".stop")
        count = levels["count"]
        if isinstance(count, bool) or not isinstance(count, int) or not 2 <= count <= MAX_LEVELS:
            raise InputError(f"{path}: sweep.input_levels.count must be an integer from 2 to {MAX_LEVELS}, "
                             f"not {count!r}")
        return [start + (stop - start) * i / (count - 1) for i in range(count)]
    raise InputError(f"{path}: sweep.input_levels must be a list of numbers or {{start, stop, count}}")


def parse_set(items: list[str] | None, instance: str) -> dict[str, Any]:
    """``--set INSTANCE.VAR=VALUE`` items for the case's instance -> {VAR: value}."""
    values: dict[str, Any] = {}
    for item in items or []:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"--set {item!r}: expected INSTANCE.VAR=VALUE")
        owner, dot, var = name.partition(".")
        if not dot or not var:
            raise InputError(f"--set {item!r}: expected INSTANCE.VAR=VALUE")
        if owner != instance:
            raise InputError(f"--set {item!r}: the case validates instance {instance!r}, not {owner!r}")
        values[var] = parse_value(text.strip())
    return values


def parse_value(text: str) -> Any:
    """A number when the text is one, else the string itself (``rad``, ``true``)."""
    from ..number_text import integer, is_number, real

    raw = text.strip()
    if not is_number(raw):
        return text
    # the digits themselves: int(float(text)) rounds past 2^53 and overflows past 1e308
    return integer(raw) if raw.isascii() and raw.lstrip("+-").isdigit() else real(raw)
