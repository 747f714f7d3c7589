"""Run a validation case: load the data, drive the unit, compare, judge.

``validate(case, overrides)`` returns a :class:`ValidationResult` with one
:class:`~cosim.validation.metrics.SignalMetrics` per compared signal (every
value in the *unit's* units) and the arrays the report plots.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..engine.component import Unit
from ..errors import InputError
from .case import Case, SignalMap, load_case
from .data import DataSet, check_increasing, load_case_data
from .drive import replay, sweep_case, unit_factor, variable_unit
from .metrics import SignalMetrics, check_limits, compare


@dataclass
class SignalTrace:
    """What the report plots for one signal."""

    abscissa: np.ndarray  # time [s] or x in the data column's unit
    abscissa_label: str
    model: np.ndarray
    data: np.ndarray
    data_curve: tuple[np.ndarray, np.ndarray] | None = None  # the whole data curve (characteristic)


@dataclass
class ValidationResult:
    case: Case
    unit_name: str
    parameters: dict[str, Any]
    signals: list[SignalMetrics] = field(default_factory=list)
    traces: dict[str, SignalTrace] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)  # case-level (coverage)
    steps: int = 0
    excluded: tuple[int, int] | None = None  # (samples excluded from the metrics, samples) of a log
    replayed: int = 0  # of the excluded samples, those with replayed frames (a replayed window)

    @property
    def passed(self) -> bool:
        return not self.failures and all(s.passed for s in self.signals)

    def worst(self) -> SignalMetrics | None:
        """The failing signal with the largest normalised error (else the largest of all)."""
        pool = [s for s in self.signals if not s.passed] or self.signals
        return max(pool, key=lambda s: s.nrmse, default=None)


def open_unit(case: Case) -> tuple[Unit, dict[str, Any]]:
    """The unit a case names, and the parameter values its source brings (SSP)."""
    from .target import open_case_unit

    return open_case_unit(case)


def _data_to_model(data: DataSet, signal: SignalMap, model_unit: str | None, where: str) -> np.ndarray:
    column = data.column(signal.column, f"{where} column")
    unit = signal.unit if signal.unit is not None else data.units.get(signal.column, model_unit)
    k, b = unit_factor(unit, model_unit, f"{data.path}: column {signal.column!r} ({where})")
    return signal.factor * (k * column + b) + signal.offset


def _model_to_data_abscissa(values: np.ndarray, data: DataSet, signal: SignalMap,
                            model_unit: str | None) -> np.ndarray:
    unit = signal.unit if signal.unit is not None else data.units.get(signal.column, model_unit)
    k, b = unit_factor(unit, model_unit, str(data.path))
    return ((values - signal.offset) / signal.factor - b) / k


def _converted(overrides: dict[str, Any], unit: Unit) -> dict[str, Any]:
    """``overrides`` with every :class:`cosim.ssp.ssv.Parameter` (from ``--parameters FILE.ssv``; its
    :class:`~cosim.ssp.ssv.ParameterSet` under the key ``""``) converted to the unit variable's unit,
    by the conversion an SSD binding takes."""
    from ..ssp.ssv import Parameter, converted_value

    pset = overrides.get("")
    tables = (getattr(pset, "units", {}), getattr(unit, "unit_definitions", None) or {})
    source = getattr(pset, "source", "--parameters")
    result: dict[str, Any] = {}
    for name, value in overrides.items():
        if name == "":
            continue
        if isinstance(value, Parameter):
            param, value = value, value.value
            var = unit.variables.get(name)
            if isinstance(value, float) and var is not None and var.type == "Real":
                value = converted_value(value, param.unit, var.unit, f"{source}: parameter {param.name!r}",
                                        tables, tables)
        result[name] = value
    return result


def validate(case: Case | str | Path, overrides: dict[str, Any] | None = None,
             unit: Unit | None = None, data: DataSet | None = None,
             data_path: str | Path | None = None) -> ValidationResult:
    """Validate ``case`` (a Case, a case file or a bundled name) with parameter overrides.

    ``data`` (already loaded) or ``data_path`` replace the case's data file.
    """
    if not isinstance(case, Case):
        case = load_case(case)
    if data is None:
        data = load_case_data(case, data_path)
    for signal in case.outputs + case.inputs + ([case.sweep.x] if case.sweep else []):
        data.column(signal.column, "mapped column")
    own_unit = unit is None
    base_parameters: dict[str, Any] = {}
    if unit is None:
        unit, base_parameters = open_unit(case)
    parameters = {**base_parameters, **case.parameters, **_converted(overrides or {}, unit)}
    try:
        result = ValidationResult(case, unit.name, parameters)
        if case.kind == "time_series":
            _time_series(unit, case, data, parameters, result)
        else:
            _characteristic(unit, case, data, parameters, result)
        try:
            unit.terminate()
        except Exception:  # noqa: BLE001 - a unit that cannot terminate does not change the verdict
            pass
    finally:
        if own_unit:
            unit.close()
    return result


def _outputs(unit: Unit, case: Case) -> list[tuple[SignalMap, str | None]]:
    return [(s, variable_unit(unit, s.variable, "output", ("output", "local"))) for s in case.outputs]


def _judge(result: ValidationResult, signal: SignalMap, unit_str: str | None, model: np.ndarray,
           data_values: np.ndarray, abscissa: np.ndarray, label: str,
           curve: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    metrics = compare(signal.variable, unit_str or "1", model, data_values, abscissa)
    check_limits(metrics, signal.limits, str(result.case.path))
    result.signals.append(metrics)
    result.traces[signal.variable] = SignalTrace(abscissa, label, model, data_values, curve)


def _time_series(unit: Unit, case: Case, data: DataSet, parameters: dict[str, Any],
                 result: ValidationResult) -> None:
    assert case.time is not None
    time = check_increasing(data, case.time.column)
    k, b = unit_factor(case.time.unit, "s", f"{data.path}: time column {case.time.column!r}")
    time_s = k * time + b
    inputs = {}
    for signal in case.inputs:
        model_unit = variable_unit(unit, signal.variable, "input", ("input",))
        inputs[signal.variable] = _data_to_model(data, signal, model_unit, "input")
    outputs = _outputs(unit, case)
    expected = {s.variable: _data_to_model(data, s, u, "output") for s, u in outputs}
    model = replay(unit, time_s, inputs, [s.variable for s, _ in outputs], parameters,
                   case.hold, case.step_size, str(case.path))
    result.steps = len(time_s) - 1
    keep = slice(None)
    if data.excluded is not None:
        keep = ~data.excluded
        excluded = int(np.count_nonzero(data.excluded))
        result.excluded = (excluded, len(time_s))
        if data.quality is not None:
            result.notes.extend(data.quality.lines())
            result.replayed = int(getattr(data.quality, "replayed_rows", 0))
        if excluded > case.log.max_excluded * len(time_s):
            result.failures.append(f"{excluded} of {len(time_s)} samples excluded (bad or missing frames), "
                                   f"more than log.max_excluded = {case.log.max_excluded:g}")
        if excluded == len(time_s):
            return
    for signal, unit_str in outputs:
        _judge(result, signal, unit_str, model[signal.variable][keep], expected[signal.variable][keep],
               time[keep], f"{case.time.column} [{case.time.unit}]")


def _characteristic(unit: Unit, case: Case, data: DataSet, parameters: dict[str, Any],
                    result: ValidationResult) -> None:
    s = case.sweep
    assert s is not None
    x_unit = variable_unit(unit, s.x.variable, "sweep.x", ("output", "local"))
    x_data = _data_to_model(data, s.x, x_unit, "sweep.x")
    order = np.argsort(x_data, kind="stable")
    x_sorted = x_data[order]
    if np.any(np.diff(x_sorted) <= 0):
        i = int(np.nonzero(np.diff(x_sorted) <= 0)[0][0])
        raise InputError(f"{data.path}: line {data.row_line(int(order[i + 1]))}, column {s.x.column!r}: "
                         "x values repeat: a characteristic needs one y per x")
    outputs = _outputs(unit, case)
    y_data = {sig.variable: _data_to_model(data, sig, u, "output")[order] for sig, u in outputs}
    x_low, x_high = float(x_sorted[0]), float(x_sorted[-1])
    run = sweep_case(unit, case, parameters, (x_low, x_high), [sig.variable for sig, _ in outputs])
    result.steps = run.steps
    result.notes.extend(run.notes)
    xs = np.array([p.x for p in run.points])
    inside = (xs >= x_low) & (xs <= x_high)
    dropped = int(np.count_nonzero(~inside))
    if dropped:
        result.notes.append(f"{dropped} of {len(xs)} points lie outside the data's x range (not compared)")
    if s.mode == "ramp":
        rate_unit = f"{s.input_unit}/s" if s.input_unit else "input units/s"
        result.notes.append(f"{len(xs)} points sampled along the ramp of {s.input} "
                            f"({s.input_rate:g} {rate_unit})")
    else:
        drift = max((p.drift for p in run.points), default=0.0)
        result.notes.append(f"{len(xs)} settled points; largest x drift over the last 10 % of a hold: "
                            f"{drift:.3g} {x_unit or ''}".rstrip())
    if np.count_nonzero(inside) < 2:
        result.failures.append(f"the sweep produced {np.count_nonzero(inside)} point(s) "
                               "inside the data's x range")
        return
    covered = (float(xs[inside].max()) - float(xs[inside].min())) / (x_high - x_low)
    if covered < 0.9 * s.margin:
        result.failures.append(f"the sweep covered only {100 * covered:.0f} % of the data's x range "
                               "(widen input_min/input_max or check the model)")
    x_abscissa = _model_to_data_abscissa(xs[inside], data, s.x, x_unit)
    data_x_abscissa = _model_to_data_abscissa(x_sorted, data, s.x, x_unit)
    label = f"{s.x.column} [{s.x.unit or data.units.get(s.x.column, x_unit or '')}]"
    for i, (signal, unit_str) in enumerate(outputs):
        model = np.array([p.y[i] for p in run.points])[inside]
        if s.interpolation == "cubic":
            from scipy.interpolate import CubicSpline

            expected = CubicSpline(x_sorted, y_data[signal.variable])(xs[inside])
        else:
            expected = np.interp(xs[inside], x_sorted, y_data[signal.variable])
        _judge(result, signal, unit_str, model, expected, x_abscissa, label,
               (data_x_abscissa, y_data[signal.variable]))
    inputs = np.array([p.input for p in run.points])[inside]
    for metrics in result.signals:
        metrics.worst_input = float(inputs[metrics.worst_index])
