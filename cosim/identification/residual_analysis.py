"""Residual analysis after a fit: is the model adequate, or is something left in the residual?

As MATLAB's ``resid`` (System Identification Toolbox) and Ljung, *System
Identification* (2nd ed., section 16.6): a model that has captured the plant
leaves a residual ``e = y_model - y_data`` that is

* **white**: its normalised autocorrelation ``r_ee(k) = R_ee(k)/R_ee(0)`` stays
  within ``+-z/sqrt(N)`` for ``k = 1..M`` (``M = 25`` lags, ``z`` of the 99 % band, as
  ``resid``); the verdict is the Ljung-Box portmanteau
  ``Q = N(N+2) sum_k r_ee(k)^2/(N-k)``, chi-square with ``M`` degrees of freedom
  under whiteness, failed when its p-value is below 1 %;
* **independent of every input** ``u``: the cross-correlation
  ``r_eu(k) = R_eu(k)/sqrt(R_ee(0) R_uu(0))`` (``R_eu(k) = sum_t e(t+k) u(t)``: ``k > 0``
  is the residual after the input, the effect of the input the model missed) stays
  within its band for ``|k| <= M``.  The band is Bartlett's,
  ``z*sqrt(sum_j r_ee(j) r_uu(j) / N)`` (``= z/sqrt(N)`` for a white residual), so a
  coloured residual alone does not fail this test: it answers only whether the
  input is still in the residual.  Failed when more lags lie outside the band than
  the 99 % band lets through by chance (1 % of the ``2M+1`` lags, at least one: two or
  more lags outside fail, or one lag beyond 1.5 times the band).

Samples the log excluded are left out (the kept samples are treated as one series).
The input mean is removed, the residual's is not (a bias is part of what the model
missed).  The autocorrelation of a perfect model's residual is that of the
measurement noise: white for the quantisation of a moving encoder.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MAX_LAG = 25
CONFIDENCE = 0.99
#: Ljung-Box: fail below this p-value
ALPHA = 1.0 - CONFIDENCE


@dataclass
class CorrelationTest:
    """One correlation function with its band: ``values[i]`` at ``lags[i]``."""

    label: str  # "whiteness" or "independence from T_1"
    lags: np.ndarray
    values: np.ndarray
    band: float
    outside: list[int]  # the lags outside the band
    passed: bool
    statistic: float = float("nan")  # Ljung-Box Q (whiteness only)
    p_value: float = float("nan")


@dataclass
class OutputResiduals:
    output: str
    samples: int
    rms: float  # [the output's unit]
    whiteness: CorrelationTest
    independence: list[CorrelationTest] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return self.whiteness.passed and all(t.passed for t in self.independence)

    def failures(self) -> list[CorrelationTest]:
        return [t for t in [self.whiteness, *self.independence] if not t.passed]


@dataclass
class ResidualAnalysis:
    outputs: list[OutputResiduals]
    max_lag: int = MAX_LAG
    confidence: float = CONFIDENCE

    @property
    def adequate(self) -> bool:
        return all(o.passed for o in self.outputs)

    def verdict(self) -> str:
        if self.adequate:
            return "model adequate: yes (residuals white and independent of the inputs)"
        failed = [f"{o.output} {t.label} (lags {_lag_list(t.outside)})" for o in self.outputs
                  for t in o.failures()]
        return "model adequate: no: " + "; ".join(failed)

    def lines(self) -> list[str]:
        out = [f"residual analysis ({100 * self.confidence:g} % bands, lags up to {self.max_lag}):"]
        for o in self.outputs:
            w = o.whiteness
            parts = [f"whiteness {'ok' if w.passed else 'FAILED'} (Ljung-Box Q {w.statistic:.4g}, "
                     f"p {w.p_value:.3g}; r_ee outside +-{w.band:.3g} at lags {_lag_list(w.outside)})"]
            for t in o.independence:
                parts.append(f"{t.label} {'ok' if t.passed else 'FAILED'} (max |r_eu| "
                             f"{float(np.max(np.abs(t.values))):.3g}, band +-{t.band:.3g}, outside at "
                             f"lags {_lag_list(t.outside)})")
            status = "ok" if o.passed else "FAILED"
            out.append(f"  {o.output}: {status}, rms {o.rms:.3g}: " + "; ".join(parts))
        out.append(self.verdict())
        return out


def _lag_list(lags: list[int], most: int = 8) -> str:
    if not lags:
        return "none"
    text = ", ".join(str(k) for k in lags[:most])
    return text + (f", ... ({len(lags)} lags)" if len(lags) > most else "")


def _z() -> float:
    from scipy.stats import norm

    return float(norm.ppf(0.5 + CONFIDENCE / 2.0))


def autocorrelation(e: np.ndarray, max_lag: int) -> np.ndarray:
    """``r(k) = sum_t e(t+k) e(t) / sum_t e(t)^2`` for ``k = 0..max_lag`` (the biased estimate)."""
    n = e.size
    size = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(e, size)
    r = np.fft.irfft(f * np.conj(f), size)[: max_lag + 1]
    if not r[0] > 0.0:
        return np.zeros(max_lag + 1)
    return r / r[0]


def cross_correlation(e: np.ndarray, u: np.ndarray, max_lag: int) -> np.ndarray:
    """``r_eu(k) = sum_t e(t+k) u(t) / sqrt(sum e^2 sum u^2)`` for ``k = -max_lag..max_lag``."""
    norm = float(np.sqrt((e @ e) * (u @ u)))
    if norm <= 0.0:
        return np.zeros(2 * max_lag + 1)
    # by FFT, as autocorrelation (zero-padded to >= 2n: no wrap-around): the same sums to rounding,
    # and no BLAS call per lag (51 dot products of 20,000 samples took 0.27 s of CPU per call
    # through OpenBLAS's threads on a shared machine, 0.3 % of that this way)
    n = e.size
    size = 1 << int(np.ceil(np.log2(max(2 * n, n + max_lag))))
    c = np.fft.irfft(np.fft.rfft(e, size) * np.conj(np.fft.rfft(u, size)), size)
    values = np.concatenate([c[size - max_lag:], c[: max_lag + 1]])  # k = -max_lag .. max_lag
    return values / norm


def ljung_box(r: np.ndarray, n: int) -> tuple[float, float]:
    """(Q, p-value) of the autocorrelations ``r[1..M]`` of ``n`` samples."""
    from scipy.stats import chi2

    m = r.size - 1
    k = np.arange(1, m + 1)
    q = float(n * (n + 2) * np.sum(r[1:] ** 2 / (n - k)))
    return q, float(chi2.sf(q, m))


def analyse_output(output: str, e: np.ndarray, inputs: dict[str, np.ndarray],
                   max_lag: int = MAX_LAG) -> OutputResiduals:
    e = np.asarray(e, dtype=float)
    n = e.size
    z = _z()
    r_ee = autocorrelation(e, max_lag)
    band = z / np.sqrt(n)
    q, p = ljung_box(r_ee, n)
    lags = np.arange(1, max_lag + 1)
    outside = [int(k) for k, v in zip(lags, r_ee[1:], strict=True) if abs(v) > band]
    white = CorrelationTest("whiteness", lags, r_ee[1:], float(band), outside, p >= ALPHA, q, p)
    result = OutputResiduals(output, n, float(np.sqrt(np.mean(e**2))), white)
    # Bartlett: var r_eu(k) = sum_j r_ee(j) r_uu(j) / N (both correlations over the whole series)
    r_ee_all = autocorrelation(e, n - 1)
    cross_lags = np.arange(-max_lag, max_lag + 1)
    allowed = max(1, int(ALPHA * cross_lags.size))
    for name, u in inputs.items():
        u = np.asarray(u, dtype=float) - float(np.mean(u))
        if not np.any(u):
            continue  # a constant input: nothing to correlate with
        r_uu_all = autocorrelation(u, n - 1)
        spread = max(float(r_ee_all[0] * r_uu_all[0] + 2.0 * np.sum(r_ee_all[1:] * r_uu_all[1:])), 1.0 / n)
        u_band = z * np.sqrt(spread / n) if spread > 1.0 / n else band
        r_eu = cross_correlation(e, u, max_lag)
        out = [int(k) for k, v in zip(cross_lags, r_eu, strict=True) if abs(v) > u_band]
        ok = len(out) <= allowed and not np.any(np.abs(r_eu) > 1.5 * u_band)
        result.independence.append(CorrelationTest(f"independence from {name}", cross_lags, r_eu,
                                                   float(u_band), out, ok))
    return result


def analyse(residuals: dict[str, np.ndarray], inputs: dict[str, dict[str, np.ndarray]],
            max_lag: int = MAX_LAG) -> ResidualAnalysis:
    """``residuals[o]``: model - data over the kept samples; ``inputs[o]``: the inputs to test ``o``
    against (over the same samples)."""
    return ResidualAnalysis([analyse_output(o, e, inputs.get(o, {}), max_lag) for o, e in residuals.items()],
                            max_lag)
