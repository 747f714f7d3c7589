"""The validation report: a text summary and one PNG per compared signal."""

from __future__ import annotations

import math
from pathlib import Path

from .metrics import SignalMetrics
from .runner import ValidationResult


def _fmt(value: float) -> str:
    return f"{value:.6g}" if math.isfinite(value) else str(value)


def signal_lines(m: SignalMetrics, abscissa_label: str) -> list[str]:
    verdict = "PASS" if m.passed else "FAIL"
    lines = [
        f"  {m.name} [{m.unit}]: {verdict}  ({m.points} points)",
        f"    RMSE {_fmt(m.rmse)}  NRMSE {_fmt(m.nrmse)}  max|err| {_fmt(m.max_abs)}  R^2 {m.r2:.10g}",
    ]
    where = f"{abscissa_label.split(' [')[0]} = {_fmt(m.worst_at)}"
    unit = abscissa_label.partition("[")[2].rstrip("]")
    if unit:
        where += f" {unit}"
    if m.worst_input is not None:
        where += f" (input {_fmt(m.worst_input)})"
    lines.append(f"    worst point at {where}: model {_fmt(m.worst_model)}, data {_fmt(m.worst_data)}")
    if m.limits:
        lines.append("    limits: " + ", ".join(f"{k} {'>=' if k == 'r2' else '<='} {v!r}"
                                                for k, v in m.limits.items()))
    lines += [f"    violated: {f}" for f in m.failures]
    return lines


def summary(result: ValidationResult) -> str:
    case = result.case
    lines = [f"validation case {case.name!r} ({case.kind}) on unit {result.unit_name!r}",
             f"  data: {case.data}"]
    changed = {k: v for k, v in result.parameters.items()}
    if changed:
        lines.append("  parameters: " + ", ".join(f"{k}={v!r}" for k, v in changed.items()))
    lines += [f"  note: {n}" for n in result.notes]
    for m in result.signals:
        trace = result.traces.get(m.name)
        lines += signal_lines(m, trace.abscissa_label if trace else "at")
    lines += [f"  violated: {f}" for f in result.failures]
    lines.append(verdict_line(result))
    return "\n".join(lines)


def verdict_line(result: ValidationResult) -> str:
    """``verdict: FAIL (worst theta_2 ... at t = 3.2 s; 5 of 20000 samples excluded)``."""
    parts = []
    worst = result.worst()
    if worst is not None and not result.passed:
        trace = result.traces.get(worst.name)
        label = trace.abscissa_label if trace else "at"
        name, _, unit = label.partition(" [")
        parts.append(f"worst signal {worst.name}: max|err| {_fmt(worst.max_abs)} {worst.unit} at "
                     f"{name} = {_fmt(worst.worst_at)} {unit.rstrip(']')}".rstrip())
    if result.excluded is not None:
        replayed = f", {result.replayed} of them with replayed frames" if result.replayed else ""
        parts.append(f"{result.excluded[0]} of {result.excluded[1]} samples excluded{replayed}")
    tail = f" ({'; '.join(parts)})" if parts else ""
    return f"verdict: {'PASS' if result.passed else 'FAIL'}{tail}"


def write_plots(result: ValidationResult, out_dir: Path) -> list[Path]:
    """One PNG per signal: data and model (top), residual model - data (bottom)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for m in result.signals:
        trace = result.traces[m.name]
        fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 6),
                                          gridspec_kw={"height_ratios": [3, 1.4]})
        if trace.data_curve is not None:
            top.plot(trace.data_curve[0], trace.data_curve[1], "-", color="0.3", lw=1.5, label="data")
            top.plot(trace.abscissa, trace.model, "o", ms=3.5, mfc="none", color="C0",
                     label="model")
            bottom.plot(trace.abscissa, trace.model - trace.data, "o", ms=3, color="C3")
        else:
            top.plot(trace.abscissa, trace.data, "-", color="0.3", lw=1.5, label="data")
            top.plot(trace.abscissa, trace.model, "--", color="C0", lw=1.2, label="model")
            bottom.plot(trace.abscissa, trace.model - trace.data, "-", color="C3", lw=1)
        top.plot([m.worst_at], [m.worst_model], "x", color="C3", ms=9, label="worst point")
        top.set_ylabel(f"{m.name} [{m.unit}]")
        top.set_title(f"{result.case.name}: {m.name} ({'PASS' if m.passed else 'FAIL'}, "
                      f"max|err| {m.max_abs:.3g}, R² {m.r2:.6g})")
        top.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)  # beside
        top.grid(True, alpha=0.3)
        bottom.axhline(0.0, color="0.5", lw=0.8)
        bottom.set_ylabel(f"residual [{m.unit}]")
        bottom.set_xlabel(trace.abscissa_label)
        bottom.grid(True, alpha=0.3)
        fig.tight_layout()
        path = out_dir / f"{result.case.name}_{m.name.replace('[', '_').replace(']', '')}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
