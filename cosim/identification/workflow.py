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
from . import (
    equation_error,
    output_error,
    residual_analysis,
    residual_plots,
    structure_choice,
    structure_sensitivity,
)
from .model_replay import ModelReplay
from .parameter_file import write_ssv
from .settings import IdentifySettings, Structure, read_settings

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
    ci_robust: dict[str, tuple[float, float]] = field(default_factory=dict)  # HAC; empty: not computed
    analysis: residual_analysis.ResidualAnalysis | None = None
    structure: Structure | None = None  # the kept one of [[identify.structures]]
    candidates: list[structure_choice.Candidate] = field(default_factory=list)
    structure_steps: list[structure_sensitivity.StructureStep] = field(default_factory=list)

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
        names = settings.names + [p.name for st in settings.structures for p in st.parameters]
        echo(f"bench run: {path} (true plant: "
             + ", ".join(f"{k}={truth[k]:g}" for k in dict.fromkeys(names) if k in truth) + ")")
    timings["bench run"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    data = load_case_data(case, path)
    timings["read log"] = time.perf_counter() - t0
    unit, base = open_unit(case)
    try:
        parameters = {**base, **case.parameters}
        t_s, inputs, outputs, units = _arrays(case, data, unit)
        known_parameters = {n: v for n, v in unit.variables.items() if v.causality == "parameter"}
        missing = [n for n in settings.names if n not in known_parameters]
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
    structure: Structure | None = None
    candidates: list[structure_choice.Candidate] = []
    t0 = time.perf_counter()
    replay = ModelReplay(case, t_s, inputs, list(outputs), parameters)
    sim_after = None
    kept_inputs = {k: v[keep] for k, v in inputs.items()}
    if settings.method == "output_error":
        to_fit = settings.structures or [None]
        if settings.keep_structure is not None:
            to_fit = [st for st in settings.structures if st.name == settings.keep_structure]
        for candidate in to_fit:
            specs = settings.parameters + (candidate.parameters if candidate else [])
            if candidate is not None:
                _check_structure(case, candidate, known_parameters)
                replay = ModelReplay(case, t_s, inputs, list(outputs), {**parameters, **candidate.fixed})
            extra = output_error.start_values(candidate.parameters, fixed) if candidate else {}
            these = [(label, {**s, **extra}) for label, s in starts]
            warm = _warm_start(candidates, specs)
            if warm is not None:
                # a structure that contains an earlier one's parameters starts from its optimum
                these = [(f"estimate of {warm.structure.name!r}", {
                    **these[0][1], **dict(zip(warm.fit.names, warm.fit.estimates.tolist(), strict=True))})]
            fit = output_error.fit(replay, specs, outputs, keep, these, settings.starts, settings.seed)
            if candidate is not None:
                echo(f"structure {candidate.name!r}: cost {fit.cost:.6g}, {fit.evaluations} replays")
            steps = _structure_steps(settings, candidate, replay, fit, specs, fixed, keep, outputs, echo)
            # never narrower than the white-noise interval: with a white residual the HAC estimate
            # is the white one plus the noise of estimating correlations that are zero
            white, hac = _intervals(fit, robust=False), _intervals(fit, robust=True)
            hull = {n: (min(white[n][0], hac[n][0]), max(white[n][1], hac[n][1])) for n in white}
            ci_robust = structure_sensitivity.widen(hull, steps)
            analysis = residual_analysis.analyse(fit.residuals, {o: kept_inputs for o in outputs})
            if candidate is not None:
                candidates.append(structure_choice.Candidate(
                    candidate, specs, fit, structure_choice.information_criterion(fit, settings.criterion),
                    replay, ci_robust, analysis, steps))
            oe = fit
        if candidates:
            kept = structure_choice.choose(candidates)
            oe, structure, replay = kept.fit, kept.structure, kept.replay
            ci_robust, analysis, steps = kept.ci_robust, kept.analysis, kept.steps
            start = {**start, **output_error.start_values(structure.parameters, fixed)}
        assert oe is not None
        estimates = dict(zip(oe.names, oe.estimates.tolist(), strict=True))
        sigma = dict(zip(oe.names, oe.sigma.tolist(), strict=True))
        ci = _intervals(oe, robust=False)
        correlation = oe.correlation
    else:
        assert eq is not None
        estimates = {n: eq.estimates.get(n, start[n]) for n in settings.names}
        sigma = {n: eq.sigma.get(n, math.nan) for n in settings.names}
        ci = {n: (estimates[n] - 1.96 * sigma[n], estimates[n] + 1.96 * sigma[n]) for n in settings.names}
        ci_robust = {}
        steps = []
        correlation = np.full((len(settings.names),) * 2, np.nan)
        sim_after = replay.simulate(estimates)
        residuals = {o: sim_after[o][keep] - outputs[o][keep] for o in outputs}
        analysis = residual_analysis.analyse(residuals, {o: kept_inputs for o in outputs})
    timings["estimation"] = time.perf_counter() - t0
    names = list(estimates)
    result = IdentifyResult(case, settings, names, start, estimates, ci, sigma, truth, correlation,
                            [], [], eq, oe, data, before, ci_robust=ci_robust, analysis=analysis,
                            structure=structure, candidates=candidates, structure_steps=steps)
    result.files["residuals"] = residual_plots.write(out_dir / "residuals.png", analysis, case.name)
    applied = {**(structure.fixed if structure else {}), **estimates}
    param_units = {n: known_parameters[n].unit for n in applied}
    types = {n: known_parameters[n].type for n in applied}
    result.files["ssv"] = write_ssv(out_dir / "identified.ssv", case.unit.instance, applied, param_units,
                                    types=types)
    result.files["estimates"] = write_estimates(out_dir / "estimates.csv", result)
    if validate_fmu:
        t0 = time.perf_counter()
        result.after = validate(case, applied, data=data)
        timings["validate identified (FMU)"] = time.perf_counter() - t0
        # the fit before/after: the FMU's own (the same samples, the same equations as the replay)
        assert before is not None
        result.fit_before, result.fit_after = before.signals, result.after.signals
    else:
        result.fit_before = _metrics(replay.simulate(start), outputs, keep, t_s, units)
        result.fit_after = _metrics(sim_after if sim_after is not None else replay.simulate(estimates),
                                    outputs, keep, t_s, units)
    result.timings = timings
    result.lines = report_lines(result, path)
    report = out_dir / "identify.txt"
    report.write_text("\n".join(result.lines) + "\n")
    result.files["report"] = report
    return result


def _structure_steps(settings: IdentifySettings, structure: Structure | None, replay: ModelReplay,
                     fit: output_error.OutputErrorFit, specs: list, fixed: dict[str, Any], keep: np.ndarray,
                     outputs: dict[str, np.ndarray], echo: Any) -> list[structure_sensitivity.StructureStep]:
    """One Gauss-Newton step per other candidate structure with continuous parameters the fitted one
    holds: how far the estimates would move (see :mod:`.structure_sensitivity`)."""
    fitted = {p.name for p in specs}
    held = {**fixed, **(structure.fixed if structure else {})}
    steps = []
    seen: set[tuple[str, ...]] = set()
    for other in settings.structures:
        if structure is not None and other.name == structure.name:
            continue
        extra = [p for p in other.parameters if p.name not in fitted]
        key = tuple(p.name for p in extra)
        if not extra or key in seen:
            continue
        seen.add(key)
        base = {p.name: float(held[p.name]) for p in extra}
        step = structure_sensitivity.one_step(replay, fit, specs, extra, base, keep, outputs)
        step.notes.append(f"from structure {other.name!r}")
        echo(f"structure sensitivity ({', '.join(key)} free): {step.replays} replays")
        steps.append(step)
    return steps


def _intervals(fit: output_error.OutputErrorFit, robust: bool) -> dict[str, tuple[float, float]]:
    low, high = (fit.ci_low_robust, fit.ci_high_robust) if robust else (fit.ci_low, fit.ci_high)
    assert low is not None and high is not None
    return {n: (float(lo), float(hi)) for n, lo, hi in zip(fit.names, low, high, strict=True)}


def _warm_start(done: list[structure_choice.Candidate], specs: list) -> structure_choice.Candidate | None:
    """The best of the structures fitted so far whose estimated parameters are all in ``specs``."""
    names = {p.name for p in specs}
    inside = [c for c in done if set(c.fit.names) <= names]
    return min(inside, key=lambda c: c.fit.cost) if inside else None


def _check_structure(case: Case, structure: Structure, known: dict[str, Any]) -> None:
    names = list(structure.fixed) + [p.name for p in structure.parameters]
    missing = [n for n in names if n not in known]
    if missing:
        raise InputError(f"{case.path}: [identify] structure {structure.name!r}: {', '.join(missing)}: "
                         "not parameters of the unit")


#: what each interval column of estimates.csv is (the ci_kind / ci_robust_kind columns)
WHITE_KIND = "95 % white-noise: t * sqrt(diag (J^T W J)^-1), residual samples independent"
ROBUST_KIND = ("95 % HAC: Newey-West sandwich H^-1 S H^-1, Bartlett, {lags} lags (at least the white-noise "
               "interval); holds for coloured residuals")


def robust_kind(result: IdentifyResult) -> str:
    assert result.oe is not None
    text = ROBUST_KIND.format(lags=result.oe.hac_lags)
    if result.structure_steps:
        freed = "; ".join(", ".join(s.extra) for s in result.structure_steps)
        text += f"; widened to the one-step estimate with {freed} free (structure sensitivity)"
    return text
EQUATION_KIND = "95 % equation error: white equation errors assumed (filtered, so too narrow)"


def write_estimates(path: Path, result: IdentifyResult) -> Path:
    """``parameter,true,estimate,ci_low,ci_high,ci_kind,ci_low_robust,ci_high_robust,ci_robust_kind``."""
    if result.oe is not None:
        kind, robust = WHITE_KIND, robust_kind(result)
    else:
        kind, robust = EQUATION_KIND, "not computed (output_error only)"
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["parameter", "true", "estimate", "ci_low", "ci_high", "ci_kind", "ci_low_robust",
                         "ci_high_robust", "ci_robust_kind"])
        for n in result.names:
            true = result.truth.get(n)
            ci = result.ci_robust.get(n)
            writer.writerow([n, "" if true is None else repr(true), repr(result.estimates[n]),
                             repr(result.ci[n][0]), repr(result.ci[n][1]), kind,
                             *(("", "") if ci is None else (repr(ci[0]), repr(ci[1]))), robust])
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
    if s.keep_structure is not None:
        lines.append(f"  structure: {s.keep_structure!r}, held (keep_structure: no choice; the other "
                     "candidates only widen the robust intervals)")
    elif r.candidates:
        lines += structure_choice.report_lines(r.candidates, next(c for c in r.candidates
                                                                   if c.structure is r.structure),
                                               s.criterion)
    robust = bool(r.ci_robust)
    head = (f"  {'parameter':<9} {'true':>9} {'start':>9} {'estimate':>14} {'95 % interval (white)':>31} "
            f"{'+-':>9}")
    if robust:
        head += f" {'95 % interval (robust)':>31} {'+-':>9}"
    lines.append(head + f" {'vs true':>10}")
    for n in r.names:
        true = r.truth.get(n)
        intervals = [r.ci[n]] + ([r.ci_robust[n]] if robust else [])
        err = f"{100 * (r.estimates[n] - true) / true:+.4f} %" if true else ""
        row = f"  {n:<9} {'' if true is None else _g(true):>9} {_g(r.start[n]):>9} {r.estimates[n]:>14.8g}"
        for lo, hi in intervals:
            half = f"{100 * (hi - lo) / 2 / abs(r.estimates[n]):.4f} %" if r.estimates[n] else ""
            row += f" [{lo:>14.8g}, {hi:>14.8g}] {half:>9}"
        inside = ""
        if true is not None:
            inside = "  (true inside: " + ", ".join(
                f"{label} {'yes' if lo <= true <= hi else 'NO'}"
                for label, (lo, hi) in zip(("white", "robust"), intervals, strict=False)) + ")"
        lines.append(row + f" {err:>10}{inside}")
    if r.oe is not None:
        lines.append(f"  intervals: white = {WHITE_KIND}; robust = {robust_kind(r)}")
        for step in r.structure_steps:
            lines.append(f"  structure sensitivity, {', '.join(step.extra)} free ({'; '.join(step.notes)}; "
                         "one Gauss-Newton step): "
                         + ", ".join(f"{k} -> {_g(v)}" for k, v in step.extra_values.items()) + "; "
                         + ", ".join(f"{k} {100 * v / r.estimates[k]:+.3f} %" for k, v in step.shift.items()
                                     if r.estimates[k]))
    if r.analysis is not None:
        lines += ["  " + line for line in r.analysis.lines()]
        if not r.analysis.adequate:
            lines.append("  the residuals carry what the model misses: trust the robust intervals, not the "
                         "white ones; try other structures ([[identify.structures]])")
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
