"""Output error: least squares over the replay, ``scipy.optimize.least_squares`` in the bounds.

The residual is, for every compared output ``y`` and every sample the log did
not exclude, ``(y_model(p) - y_data) / range(y_data)`` (so outputs of other
units weigh alike); ``y_model`` is the unit replayed with the data's inputs
(:class:`.model_replay.ModelReplay`).  The parameters are scaled by their
start values (``x = p / p_start``).  The Jacobian is a forward difference
(relative step 1e-7); parameters that affect disjoint outputs (the case's
``outputs`` per parameter: the two assemblies of the plant are coupled only
through the controller, which the open-loop data leave out) are perturbed in
the same replay, so a Jacobian costs as many replays as the largest group.

Coulomb friction makes the cost non-convex (a friction level that stops the
axis changes the whole trajectory after), so the local trust-region solver
starts from the equation-error estimate (a convex problem,
:mod:`.equation_error`) and from ``starts`` extra points (a Latin hypercube in
the bounds); the lowest cost wins.

Confidence intervals: from the Jacobian ``J`` at the optimum, with each
output's own residual variance ``s_o^2 = SSR_o / (n_o - p_o)``:
``Cov = (sum_o J_o^T J_o / s_o^2)^-1`` and ``estimate +- t(0.975, n - p) * sqrt(Cov_jj)``;
correlations ``Cov_ij / sqrt(Cov_ii Cov_jj)``.  They are valid when the
residual is the measurement noise (white, here the encoders' quantisation:
uniform, +-half a count); a model that cannot fit the data leaves a
structured residual, and the report's fit metrics show it.  Beside them the
robust intervals: the same Jacobian in a HAC (Newey-West) sandwich
(:mod:`.robust_covariance`), which holds when the residual is coloured.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .model_replay import ModelReplay
from .robust_covariance import sandwich
from .settings import ParameterSpec

REL_STEP = 1e-7
#: stop when a step changes the scaled parameters by less than 1e-8 (far inside any interval the
#: data support) or the cost by less than 1e-9 relative
XTOL, FTOL, MAX_NFEV = 1e-7, 1e-7, 40


@dataclass
class OutputErrorFit:
    names: list[str]
    estimates: np.ndarray
    sigma: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    correlation: np.ndarray
    cost: float
    starts: list[tuple[str, float]] = field(default_factory=list)  # (start label, final cost)
    evaluations: int = 0
    residual_rms: dict[str, float] = field(default_factory=dict)
    message: str = ""
    #: model - data at the optimum per output [the output's unit], over the samples not excluded
    residuals: dict[str, np.ndarray] = field(default_factory=dict)
    #: d(model output)/d(parameter) at the optimum per output [output unit / parameter unit]
    sensitivities: dict[str, np.ndarray] = field(default_factory=dict)
    #: each output's residual variance s_o^2 [output unit^2] (its weight in the information)
    variances: dict[str, float] = field(default_factory=dict)
    #: the HAC (Newey-West sandwich) intervals, which hold under coloured residuals
    sigma_robust: np.ndarray | None = None
    ci_low_robust: np.ndarray | None = None
    ci_high_robust: np.ndarray | None = None
    hac_lags: int = 0  # the Newey-West bandwidth [samples]


def _groups(specs: list[ParameterSpec], outputs: list[str]) -> list[list[int]]:
    """Greedy colouring: parameters whose output sets do not overlap share one replay."""
    sets = [set(p.outputs) if p.outputs is not None else set(outputs) for p in specs]
    groups: list[tuple[list[int], set[str]]] = []
    for j, s in enumerate(sets):
        for members, covered in groups:
            if not covered & s:
                members.append(j)
                covered |= s
                break
        else:
            groups.append(([j], set(s)))
    return [members for members, _ in groups]


class _Problem:
    def __init__(self, replay: ModelReplay, specs: list[ParameterSpec], data: dict[str, np.ndarray],
                 keep: np.ndarray, scale: np.ndarray) -> None:
        self.replay, self.specs = replay, specs
        self.outputs = list(data)
        self.keep = keep
        self.data = {o: data[o][keep] for o in self.outputs}
        self.norm = {o: max(float(np.ptp(data[o][keep])), 1e-300) for o in self.outputs}
        self.scale = scale
        self.groups = _groups(specs, self.outputs)
        self.affects = [set(p.outputs) if p.outputs is not None else set(self.outputs) for p in specs]
        n = int(np.count_nonzero(keep))
        self.blocks = {o: slice(i * n, (i + 1) * n) for i, o in enumerate(self.outputs)}
        self._cache: tuple[np.ndarray, np.ndarray] | None = None

    def values(self, x: np.ndarray) -> dict[str, float]:
        return {p.name: float(v) for p, v in zip(self.specs, x * self.scale, strict=True)}

    def residual(self, x: np.ndarray) -> np.ndarray:
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        sim = self.replay.simulate(self.values(x))
        r = np.concatenate([(sim[o][self.keep] - self.data[o]) / self.norm[o] for o in self.outputs])
        self._cache = (x.copy(), r)
        return r

    def jacobian(self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        r0 = self.residual(x)
        J = np.zeros((r0.size, x.size))
        for group in self.groups:
            xp = x.copy()
            steps = {}
            for j in group:
                step = REL_STEP * max(1.0, abs(x[j]))
                if xp[j] + step > hi[j]:
                    step = -step
                xp[j] += step
                steps[j] = step
            sim = self.replay.simulate(self.values(xp))
            for j in group:
                for o in self.affects[j]:
                    block = self.blocks[o]
                    rp = (sim[o][self.keep] - self.data[o]) / self.norm[o]
                    J[block, j] = (rp - r0[block]) / steps[j]
        return J


def _latin_hypercube(specs: list[ParameterSpec], count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    points = []
    cells = np.array([rng.permutation(count) for _ in specs])  # one permutation per parameter
    for i in range(count):
        u = (cells[:, i] + rng.random(len(specs))) / count
        points.append(np.array([p.low + ui * (p.high - p.low) for p, ui in zip(specs, u, strict=True)]))
    return points


def fit(replay: ModelReplay, specs: list[ParameterSpec], data: dict[str, np.ndarray], keep: np.ndarray,
        starts: list[tuple[str, dict[str, float]]], extra_starts: int = 0, seed: int = 0) -> OutputErrorFit:
    from scipy.optimize import least_squares
    from scipy.stats import t as student_t

    first = starts[0][1]
    scale = np.array([abs(first[p.name]) if first[p.name] != 0 else (p.high - p.low) for p in specs])
    problem = _Problem(replay, specs, data, keep, scale)
    lo = np.array([p.low for p in specs]) / scale
    hi = np.array([p.high for p in specs]) / scale
    candidates = [(label, np.array([s[p.name] for p in specs]) / scale) for label, s in starts]
    candidates += [(f"random start {i + 1}", point / scale)
                   for i, point in enumerate(_latin_hypercube(specs, extra_starts, seed))]
    best = None
    tried = []
    for label, x0 in candidates:
        x0 = np.clip(x0, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
        result = least_squares(problem.residual, x0, jac=lambda x: problem.jacobian(x, lo, hi),
                               bounds=(lo, hi), method="trf", x_scale="jac", xtol=XTOL, ftol=FTOL,
                               gtol=FTOL, max_nfev=MAX_NFEV)
        tried.append((label, float(result.cost)))
        if best is None or result.cost < best.cost:
            best = result
    assert best is not None
    x = best.x
    r = best.fun
    J = best.jac / scale  # d r / d p (the solver's last Jacobian, at the solution)
    info = np.zeros((len(specs), len(specs)))
    rms = {}
    residuals, sensitivities, variances = {}, {}, {}
    for o, block in problem.blocks.items():
        p_o = sum(1 for a in problem.affects if o in a)
        ro = r[block]
        s2 = float(ro @ ro) / max(1, ro.size - p_o)
        rms[o] = float(np.sqrt(np.mean(ro**2))) * problem.norm[o]
        Jo = J[block]
        info += Jo.T @ Jo / max(s2, 1e-300)
        residuals[o] = ro * problem.norm[o]
        sensitivities[o] = Jo * problem.norm[o]
        variances[o] = s2 * problem.norm[o] ** 2
    try:
        cov = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        cov = np.full_like(info, np.nan)
    sigma = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    dof = max(1, r.size - len(specs))
    tq = float(student_t.ppf(0.975, dof))
    estimates = x * scale
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sigma, sigma)
    hac = sandwich(sensitivities, residuals, variances)
    sigma_robust = np.sqrt(np.clip(np.diag(hac.covariance), 0.0, None))
    return OutputErrorFit([p.name for p in specs], estimates, sigma, estimates - tq * sigma,
                          estimates + tq * sigma, corr, float(best.cost), tried, replay.evaluations, rms,
                          str(best.message), residuals, sensitivities, variances, sigma_robust,
                          estimates - tq * sigma_robust, estimates + tq * sigma_robust, hac.lags)


def start_values(specs: list[ParameterSpec], base: dict[str, Any]) -> dict[str, float]:
    return {p.name: float(p.start if p.start is not None else base[p.name]) for p in specs}
