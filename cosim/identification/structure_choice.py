"""Choosing between model structures by an information criterion.

Each candidate of ``[[identify.structures]]`` (values it fixes, e.g. ``friction =
"sign"``, and parameters it estimates beside the case's, e.g. the motor lags) is
fitted by output error; the one with the lowest criterion is kept:

* ``bic`` (default): ``sum_o n_o ln(SSR_o/n_o) + k ln(N)``, Schwarz's criterion for
  Gaussian residuals with a variance of their own per output (``SSR_o`` the sum of
  squared residuals of output ``o`` over its ``n_o`` samples, ``k`` the number of
  estimated parameters, ``N = sum n_o``);
* ``aic``: the same with ``2k`` in place of ``k ln(N)``.

The penalty assumes white residuals; with coloured ones the effective number of
samples is smaller and the penalty too small, so a difference of a few units means
little.  Structures that differ in what they get wrong differ by hundreds or
thousands here (the residual of a missing lag is many times the encoder's
quantisation), and the report prints every candidate's criterion and residual rms
so the choice can be checked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .output_error import OutputErrorFit
from .residual_analysis import ResidualAnalysis
from .settings import ParameterSpec, Structure
from .structure_sensitivity import StructureStep


@dataclass
class Candidate:
    structure: Structure
    specs: list[ParameterSpec]
    fit: OutputErrorFit
    criterion: float
    replay: Any  # the ModelReplay with the structure's fixed values
    ci_robust: dict[str, tuple[float, float]] = field(default_factory=dict)
    analysis: ResidualAnalysis | None = None
    steps: list[StructureStep] = field(default_factory=list)


def information_criterion(fit: OutputErrorFit, kind: str = "bic") -> float:
    n_total = sum(r.size for r in fit.residuals.values())
    k = len(fit.names)
    fit_term = 0.0
    for r in fit.residuals.values():
        ssr = float(r @ r)
        fit_term += r.size * math.log(max(ssr / r.size, 1e-300))
    penalty = k * math.log(n_total) if kind == "bic" else 2.0 * k
    return fit_term + penalty


def choose(candidates: list[Candidate]) -> Candidate:
    return min(candidates, key=lambda c: c.criterion)


def report_lines(candidates: list[Candidate], chosen: Candidate, kind: str) -> list[str]:
    lines = [f"  structure choice ({kind.upper()}: lower is better; residual rms per output):"]
    for c in candidates:
        fixed = ", ".join(f"{k}={v}" for k, v in c.structure.fixed.items()) or "as the case"
        extra = ", ".join(p.name for p in c.structure.parameters)
        rms = ", ".join(f"{o} {v:.3g}" for o, v in c.fit.residual_rms.items())
        mark = "  <- kept" if c is chosen else ""
        adequate = "" if c.analysis is None else f", adequate {'yes' if c.analysis.adequate else 'no'}"
        lines.append(f"    {c.structure.name!r} ({fixed}{'; estimates ' + extra if extra else ''}): "
                     f"{kind.upper()} {c.criterion:.1f}, rms {rms}, {len(c.fit.names)} parameters"
                     f"{adequate}{mark}")
    others = sorted(c.criterion for c in candidates if c is not chosen)
    if others:
        lines.append(f"  kept {chosen.structure.name!r}: the lowest {kind.upper()}, "
                     f"{others[0] - chosen.criterion:.1f} below the next candidate")
    return lines

