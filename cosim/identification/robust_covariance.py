"""Covariance of least-squares estimates that holds when the residuals are coloured.

The white-noise covariance of :mod:`.output_error`, ``H^-1`` with the information
``H = sum_o J_o^T J_o / s_o^2``, assumes that the residual samples are independent.
A model that is not the plant leaves a residual that is correlated over many
samples (the misfit of a lag or of stiction is a smooth signal), and ``H^-1`` then
understates the spread of the estimate by about the residual's correlation length.

The heteroscedasticity-and-autocorrelation consistent (HAC) "sandwich" does not
assume white residuals:  ``Cov = H^-1 S H^-1`` with ``S`` the long-run covariance of
the per-sample scores ``g_t = sum_o J_o,t^T r_o,t / s_o^2``, estimated by Newey and
West's (1987) Bartlett-weighted sum of the score's autocovariances up to ``L`` lags:
``S = G_0 + sum_l (1 - l/(L+1)) (G_l + G_l^T)``.  With white residuals ``S -> H`` and
the sandwich is the white-noise covariance again.  The bandwidth ``L`` is Andrews'
(1991) plug-in for the Bartlett kernel from AR(1) fits of the score components,
``L = 1.1447 (alpha N)^(1/3)``: a few lags for white residuals, thousands for the
slow misfit of a wrong structure (capped at a fifth of the samples).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the bandwidth never exceeds this fraction of the samples (beyond it S has too few blocks)
MAX_LAG_FRACTION = 0.2


@dataclass
class SandwichCovariance:
    covariance: np.ndarray
    lags: int  # the Newey-West bandwidth L [samples]


def andrews_bandwidth(scores: np.ndarray) -> int:
    """Andrews' (1991) AR(1) plug-in bandwidth of the Bartlett kernel for an ``(N, p)`` score series."""
    n = scores.shape[0]
    num = den = 0.0
    for a in range(scores.shape[1]):
        x = scores[:, a]
        x0, x1 = x[:-1], x[1:]
        denom = float(x0 @ x0)
        if denom <= 0.0:
            continue
        rho = min(float(x0 @ x1) / denom, 0.999)
        s2 = float(np.mean((x1 - rho * x0) ** 2))
        num += 4.0 * rho**2 * s2**2 / ((1.0 - rho) ** 6 * (1.0 + rho) ** 2)
        den += s2**2 / (1.0 - rho) ** 4
    if den <= 0.0:
        return 0
    lags = 1.1447 * (num / den * n) ** (1.0 / 3.0)
    return int(min(max(lags, 0.0), MAX_LAG_FRACTION * n))


def long_run_covariance(scores: np.ndarray, lags: int) -> np.ndarray:
    """Newey-West: ``G_0 + sum_{l=1..L} (1 - l/(L+1)) (G_l + G_l^T)``, ``G_l = sum_t g_t g_{t-l}^T``.

    All the lagged products at once through the FFT (the cross-correlations of the score
    components), so a bandwidth of thousands of lags costs no more than one of ten.
    """
    n, p = scores.shape
    if lags <= 0:
        return scores.T @ scores
    size = 1 << int(np.ceil(np.log2(2 * n)))
    f = np.fft.rfft(scores, size, axis=0)
    # cross[l, a, b] = sum_t g_{t+l, a} g_{t, b}
    cross = np.fft.irfft(f[:, :, None] * np.conj(f[:, None, :]), size, axis=0)[: lags + 1]
    weights = 1.0 - np.arange(lags + 1) / (lags + 1.0)
    gamma = np.tensordot(weights[1:], cross[1:], axes=1)
    return cross[0] + gamma + gamma.T


def sandwich(sensitivities: dict[str, np.ndarray], residuals: dict[str, np.ndarray],
             variances: dict[str, float], lags: int | None = None) -> SandwichCovariance:
    """HAC covariance of the weighted least-squares estimate.

    ``sensitivities[o]``: ``(N, p)`` d(model o)/d(parameters) at the optimum; ``residuals[o]``:
    model - data over the same ``N`` samples; ``variances[o]``: the weight ``s_o^2``.  All outputs
    share the time axis, so the scores of one instant are summed before their autocovariances.
    """
    outputs = list(sensitivities)
    n, p = sensitivities[outputs[0]].shape
    info = np.zeros((p, p))
    scores = np.zeros((n, p))
    for o in outputs:
        w = 1.0 / max(variances[o], 1e-300)
        J = sensitivities[o]
        info += w * (J.T @ J)
        scores += w * J * residuals[o][:, None]
    if lags is None:
        lags = andrews_bandwidth(scores)
    S = long_run_covariance(scores, lags)
    try:
        h_inv = np.linalg.inv(info)
    except np.linalg.LinAlgError:
        return SandwichCovariance(np.full((p, p), np.nan), lags)
    return SandwichCovariance(h_inv @ S @ h_inv, lags)
