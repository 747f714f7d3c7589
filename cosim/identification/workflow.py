"""``cosim identify CASE -o DIR``: from the data to a parameter file that makes the unit fit.

1. The data: the case's log or CSV; a case with ``[rig_run]`` (the bundled
   example) first makes its log with a bench run on the rig emulator
   (:func:`hil.bench.bench_run`), the true plant parameters known.
2. ``cosim validate`` with the start (nominal) parameters: the FMU, through FMI.
3. The estimation (:mod:`.equation_error`, then :mod:`.output_error` for
   ``method = "output_error"``) on the in-process replay.
4. ``DIR/identified.ssv``, ``DIR/estimates.csv`` (``parameter,true,estimate,ci_low,ci_high``),
   ``DIR/identify.txt`` (the report).
5. ``cosim validate`` again with the identified values: the FMU, through FMI.
"""

from __future__ import annotations

import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..validation.case import Case
from ..validation.data import DataSet, check_increasing, load_case_data
from ..validation.drive import unit_factor, variable_unit
from ..validation.metrics import SignalMetrics, compare
from ..validation.runner import ValidationResult, _data_to_model, open_unit, validate
from . import equation_error, output_error
from .model_replay import ModelReplay
from .parameter_file import write_ssv
from .settings import IdentifySettings, read_settings

RIG_RUN_KEYS = {"config", "duration", "seed", "log", "excitation", "plant"}


@dataclass
class IdentifyResult:
    case: Case
    settings: IdentifySettings
    names: list[str]
    start: dict[str, float]
    estimates: dict[str, float]
    ci: dict[str, tuple[float, float]]
    sigma: dict[str, float]
    truth: dict[str, float]
    correlation: np.ndarray
    fit_before: list[SignalMetrics]
    fit_after: list[SignalMetrics]
    equation: equation_error.EquationFit | None
    oe: output_error.OutputErrorFit | None
    data: DataSet
    before: ValidationResult | None = None
    after: ValidationResult | None = None
    files: dict[str, Path] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    lines: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.after is None or self.after.passed


def rig_run_log(case: Case, out_dir: Path) -> tuple[Path, dict[str, float]]:
    """Make the case's log with the bench run; (log path, true plant parameters)."""
    from hil.bench import bench_run

    table = dict(case.rig_run or {})
    unknown = sorted(set(table) - RIG_RUN_KEYS)
    if unknown:
        raise InputError(f"{case.path}: [rig_run] unknown key(s) {', '.join(unknown)} "
                         f"(known: {', '.join(sorted(RIG_RUN_KEYS))})")
    config = str(table.get("config", "rig_sbw_plant"))
    if (case.path.parent / config).is_file():
        config = str(case.path.parent / config)
    log = out_dir / str(table.get("log", Path(case.data).name))
    result = bench_run(config, log, float(table.get("duration", 20.0)), int(table.get("seed", 0)),
                       table.get("excitation"), table.get("plant"))
    return log, {k: float(v) for k, v in result.plant.items() if isinstance(v, (int, float))}


def case_data(case: Case, out_dir: Path, data_path: Path | None) -> tuple[Path, dict[str, float]]:
    if data_path is not None:
        return data_path, {}
    if case.rig_run is not None:
        return rig_run_log(case, out_dir)
    return case.data, {}


def _arrays(case: Case, data: DataSet, unit: Any) -> tuple[np.ndarray, dict, dict, dict]:
    assert case.time is not None
    t = check_increasing(data, case.time.column)
    k, b = unit_factor(case.time.unit, "s", f"{data.path}: time column")
    inputs = {s.variable: _data_to_model(data, s, variable_unit(unit, s.variable, "input", ("input",)),
                                         "input") for s in case.inputs}
    units = {s.variable: variable_unit(unit, s.variable, "output", ("output", "local")) for s in case.outputs}
    outputs = {s.variable: _data_to_model(data, s, units[s.variable], "output") for s in case.outputs}
    return k * t + b, inputs, outputs, units


def _metrics(sim: dict[str, np.ndarray], data: dict[str, np.ndarray], keep: np.ndarray, time: np.ndarray,
             units: dict[str, str | None]) -> list[SignalMetrics]:
    return [compare(o, units[o] or "1", sim[o][keep], data[o][keep], time[keep]) for o in data]


def identify(case: Case, out_dir: Path, data_path: Path | None = None, validate_fmu: bool = True,
             echo: Any = print) -> IdentifyResult:
    settings = read_settings(case)
    out_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    path, truth = case_data(case, out_dir, data_path)
    if truth:
        echo(f"bench run: {path} (true plant: "
             + ", ".join(f"{k}={truth[k]:g}" for k in settings.names if k in truth) + ")")
    timings["bench run"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    data = load_case_data(case, path)
    timings["read log"] = time.perf_counter() - t0
    unit, base = open_unit(case)
    try:
        parameters = {**base, **case.parameters}
        t_s, inputs, outputs, units = _arrays(case, data, unit)
        param_units = {n: unit.variables[n].unit if n in unit.variables else None for n in settings.names}
        missing = [n for n in settings.names if n not in unit.variables]
        if missing:
            raise InputError(f"{case.path}: [identify] {', '.join(missing)}: not parameters of the unit")
        defaults = {n: unit.variables[n].start for n in unit.variables
                    if unit.variables[n].causality == "parameter"}
    finally:
        unit.close()
    fixed = {**defaults, **parameters}
    keep = ~data.excluded if data.excluded is not None else np.ones(len(t_s), dtype=bool)
    if not keep.any():
        raise InputError(f"{path}: every one of the {len(t_s)} samples is excluded (bad or missing frames: "
                         "see cosim validate's frame account): nothing to identify from")
    before = None
    if validate_fmu:
        t0 = time.perf_counter()
        before = validate(case, data=data)
        timings["validate start (FMU)"] = time.perf_counter() - t0
    start = output_error.start_values(settings.parameters, fixed)
    replay = ModelReplay(case, t_s, inputs, list(outputs), parameters)
    eq = None
    starts: list[tuple[str, dict[str, float]]] = []
    if settings.equations:
        t0 = time.perf_counter()
        eq = equation_error.fit_axes(settings, t_s, inputs, outputs, keep, fixed, str(case.path))
        timings["equation error"] = time.perf_counter() - t0
        starts.append(("equation error estimate", {**start, **eq.estimates}))
    else:
        starts.append(("case start", start))
    oe = None
    t0 = time.perf_counter()
    if settings.method == "output_error":
        oe = output_error.fit(replay, settings.parameters, outputs, keep, starts, settings.starts,
                              settings.seed)
        estimates = dict(zip(oe.names, oe.estimates.tolist(), strict=True))
        sigma = dict(zip(oe.names, oe.sigma.tolist(), strict=True))
        ci = {n: (float(lo), float(hi)) for n, lo, hi in zip(oe.names, oe.ci_low, oe.ci_high, strict=True)}
        correlation = oe.correlation
    else:
        assert eq is not None
        estimates = {n: eq.estimates.get(n, start[n]) for n in settings.names}
        sigma = {n: eq.sigma.get(n, math.nan) for n in settings.names}
        ci = {n: (estimates[n] - 1.96 * sigma[n], estimates[n] + 1.96 * sigma[n]) for n in settings.names}
        correlation = np.full((len(settings.names),) * 2, np.nan)
    timings["estimation"] = time.perf_counter() - t0
    result = IdentifyResult(case, settings, settings.names, start, estimates, ci, sigma, truth, correlation,
                            [], [], eq, oe, data, before)
    result.files["ssv"] = write_ssv(out_dir / "identified.ssv", case.unit.instance, estimates, param_units)
    result.files["estimates"] = write_estimates(out_dir / "estimates.csv", result)
    if validate_fmu:
        t0 = time.perf_counter()
        result.after = validate(case, {**estimates}, data=data)
        timings["validate identified (FMU)"] = time.perf_counter() - t0
        # the fit before/after: the FMU's own (the same samples, the same equations as the replay)
        assert before is not None
        result.fit_before, result.fit_after = before.signals, result.after.signals
    else:
        result.fit_before = _metrics(replay.simulate(start), outputs, keep, t_s, units)
        result.fit_after = _metrics(replay.simulate(estimates), outputs, keep, t_s, units)
    result.timings = timings
    result.lines = report_lines(result, path)
    report = out_dir / "identify.txt"
    report.write_text("\n".join(result.lines) + "\n")
    result.files["report"] = report
    return result


def write_estimates(path: Path, result: IdentifyResult) -> Path:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["parameter", "true", "estimate", "ci_low", "ci_high"])
        for n in result.names:
            true = result.truth.get(n)
            writer.writerow([n, "" if true is None else repr(true), repr(result.estimates[n]),
                             repr(result.ci[n][0]), repr(result.ci[n][1])])
    return path


def _g(x: float) -> str:
    return f"{x:.6g}" if math.isfinite(x) else str(x)


def report_lines(r: IdentifyResult, path: Path) -> list[str]:
    s = r.settings
    lines = [f"identification case {r.case.name!r} on unit {r.case.unit.instance!r}: method {s.method}",
             f"  data: {path} ({len(r.data.columns['time']) if 'time' in r.data.columns else '?'} samples)"]
    if r.data.quality is not None:
        lines += ["  " + line for line in r.data.quality.lines()]
    if r.equation is not None:
        lines.append(f"  stage 1, equation error (convex, linear in the parameters): {r.equation.rows} "
                     "samples; "
                     + ", ".join(f"{k}={_g(v)}" for k, v in r.equation.estimates.items()))
    if r.oe is not None:
        lines.append(f"  stage 2, output error: {r.oe.evaluations} replays; starts: "
                     + "; ".join(f"{label}: cost {_g(c)}" for label, c in r.oe.starts))
    lines.append(f"  {'parameter':<9} {'true':>9} {'start':>9} {'estimate':>14} {'95 % interval':>31} "
                 f"{'+-':>9} {'vs true':>10}")
    for n in r.names:
        true = r.truth.get(n)
        lo, hi = r.ci[n]
        err = f"{100 * (r.estimates[n] - true) / true:+.4f} %" if true else ""
        half = f"{100 * (hi - lo) / 2 / abs(r.estimates[n]):.4f} %" if r.estimates[n] else ""
        inside = "" if true is None else ("  (true inside)" if lo <= true <= hi else "  (true OUTSIDE)")
        lines.append(f"  {n:<9} {'' if true is None else _g(true):>9} {_g(r.start[n]):>9} "
                     f"{r.estimates[n]:>14.8g} [{lo:>14.8g}, {hi:>14.8g}] {half:>9} {err:>10}{inside}")
    if r.oe is not None and len(r.names) > 1:
        lines.append("  correlations of the estimates:")
        lines.append("    " + " ".join(f"{n:>7}" for n in r.names))
        for n, row in zip(r.names, r.correlation, strict=True):
            lines.append(f"    {n:<6} " + " ".join(f"{v:+7.3f}" for v in row))
    where = "FMU" if r.after is not None else "in-process replay"
    lines.append(f"  fit ({where}, samples not excluded): start -> identified")
    for b, a in zip(r.fit_before, r.fit_after, strict=True):
        lines.append(f"    {b.name} [{b.unit}]: NRMSE {_g(b.nrmse)} -> {_g(a.nrmse)}, "
                     f"max|err| {_g(b.max_abs)} -> "
                     f"{_g(a.max_abs)}, R^2 {b.r2:.8g} -> {a.r2:.10g}")
    from ..validation.report import verdict_line

    if r.before is not None:
        lines.append(f"  cosim validate, start parameters (FMU): {verdict_line(r.before)}")
    if r.after is not None:
        lines.append(f"  cosim validate, identified parameters (FMU): {verdict_line(r.after)}")
    lines += [f"  wrote {p}" for p in r.files.values()]
    lines.append("  time: " + ", ".join(f"{k} {v:.1f} s" for k, v in r.timings.items()))
    return lines
