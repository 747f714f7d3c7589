"""How far the estimates move if the structure were larger: one Gauss-Newton step with more parameters.

An interval computed from the residuals (white or HAC) covers the value the fitted
structure converges to, the *pseudo-true* value (White, 1982), not the plant's:  a
model without the motors' current-loop lag ``tau`` fits ``I + B*tau`` for the inertia
at every frequency (``(1 + tau*s)(I*s^2 + B*s + K) = I*tau*s^3 + (I + B*tau)*s^2 + ...``),
a bias no amount of data or residual colour shows in the spread of the estimate.

What can be measured is the estimates' sensitivity to the structure: the parameters
the unit's other candidate structures estimate (``[[identify.structures]]``, e.g.
``T_1_lag``, ``T_2_lag``; held at their value, 0, by the fitted one) are freed for one
Gauss-Newton step of the weighted least squares from the optimum:
``[J  J_x] [dp; dx] ~ -r`` with ``J_x`` the forward-difference sensitivities of the outputs
to the extra parameters (one replay per group of parameters with disjoint outputs),
the extra parameters kept within their bounds (:func:`scipy.optimize.lsq_linear`).
``p + dp`` is where the larger structure would take the estimates (to first order: a
Newton step from a fit whose residual is what the extra parameters explain).  The
robust interval spans both: the HAC interval around ``p`` and around ``p + dp``.  With a
structure that already fits, ``dp`` is of the order of the noise and the interval is the
HAC one.  A value that is not continuous (``friction = "sign"``) cannot be linearised:
only the structure choice compares it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .model_replay import ModelReplay
from .output_error import REL_STEP, OutputErrorFit, _groups
from .settings import ParameterSpec

#: the step of an extra parameter for its sensitivity, as a fraction of its range
RANGE_STEP = 1e-6


@dataclass
class StructureStep:
    extra: list[str]  # the parameters freed
    shift: dict[str, float]  # d(estimate) of the fitted parameters
    extra_values: dict[str, float]  # where the extra parameters go
    replays: int = 0
    notes: list[str] = field(default_factory=list)


def one_step(replay: ModelReplay, fit: OutputErrorFit, specs: list[ParameterSpec],
             extra: list[ParameterSpec], base: dict[str, float], keep: np.ndarray,
             data: dict[str, np.ndarray]) -> StructureStep:
    """The Gauss-Newton step from ``fit`` with ``extra`` freed (``base``: their values now)."""
    from scipy.optimize import lsq_linear

    outputs = list(fit.residuals)
    estimates = dict(zip(fit.names, fit.estimates.tolist(), strict=True))
    n = next(iter(fit.residuals.values())).size
    jx = {o: np.zeros((n, len(extra))) for o in outputs}
    before = replay.evaluations
    affects = [set(p.outputs) if p.outputs is not None else set(outputs) for p in extra]
    for group in _groups(extra, outputs):
        values = dict(estimates)
        steps = {}
        for j in group:
            p = extra[j]
            x0 = float(base[p.name])
            step = max(RANGE_STEP * (p.high - p.low), REL_STEP * abs(x0))
            if x0 + step > p.high:
                step = -step
            values[p.name] = x0 + step
            steps[j] = step
        sim = replay.simulate(values)
        for j in group:
            for o in affects[j]:
                model_now = data[o][keep] + fit.residuals[o]
                jx[o][:, j] = (sim[o][keep] - model_now) / steps[j]
    rows, rhs = [], []
    for o in outputs:
        w = 1.0 / np.sqrt(max(fit.variances[o], 1e-300))
        rows.append(np.hstack([fit.sensitivities[o], jx[o]]) * w)
        rhs.append(-fit.residuals[o] * w)
    A = np.vstack(rows)
    b = np.concatenate(rhs)
    k = len(fit.names)
    # column scaling: the fitted parameters by their estimates, the extra ones by their range
    scale = np.concatenate([np.maximum(np.abs(fit.estimates), 1e-300),
                            [p.high - p.low for p in extra]])
    lo = np.concatenate([np.full(k, -np.inf), [(p.low - base[p.name]) for p in extra]]) / scale
    hi = np.concatenate([np.full(k, np.inf), [(p.high - base[p.name]) for p in extra]]) / scale
    step = lsq_linear(A * scale, b, bounds=(lo, hi), method="bvls").x * scale
    return StructureStep([p.name for p in extra], dict(zip(fit.names, step[:k].tolist(), strict=True)),
                         {p.name: float(base[p.name] + step[k + j]) for j, p in enumerate(extra)},
                         replay.evaluations - before)


def widen(ci: dict[str, tuple[float, float]], steps: list[StructureStep]) -> dict[str, tuple[float, float]]:
    """The hull of each interval and its copies moved by every step's shift."""
    out = {}
    for n, (lo, hi) in ci.items():
        shifts = [0.0] + [s.shift.get(n, 0.0) for s in steps]
        out[n] = (lo + min(shifts), hi + max(shifts))
    return out
