"""Residual analysis and HAC covariance of ``cosim identify``, on series whose answer is known.

Independent references: direct sums (a loop over lags) for the correlation functions and the
Newey-West estimator; for the covariance, the spread of ordinary least squares estimates over
many regressions with AR(1) errors (Monte Carlo), which the white-noise covariance understates
by a known factor and the sandwich does not.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter
from scipy.stats import chi2

from cosim.identification.residual_analysis import (
    MAX_LAG,
    analyse,
    analyse_output,
    autocorrelation,
    cross_correlation,
)
from cosim.identification.robust_covariance import andrews_bandwidth, long_run_covariance, sandwich


def _inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    t = np.arange(n) * 1e-3
    return {"u": np.sin(2 * np.pi * (0.5 + 2.0 * t) * t) + 0.1 * rng.normal(size=n)}


def test_correlations_match_direct_sums():
    rng = np.random.default_rng(1)
    e, u = rng.normal(size=300), rng.normal(size=300)
    r = autocorrelation(e, 10)
    direct = [sum(e[t + k] * e[t] for t in range(300 - k)) / sum(e * e) for k in range(11)]
    assert np.allclose(r, direct, rtol=0, atol=1e-12)
    c = cross_correlation(e, u, 5)
    norm = np.sqrt(np.sum(e * e) * np.sum(u * u))
    for i, k in enumerate(range(-5, 6)):
        value = sum(e[t + k] * u[t] for t in range(300) if 0 <= t + k < 300) / norm
        assert c[i] == pytest.approx(value, abs=1e-12)
    # lags beyond the series (n = 4, lags to 6): no wrap-around of the FFT, the sums are empty
    e, u = e[:4], u[:4]
    c = cross_correlation(e, u, 6)
    norm = np.sqrt(np.sum(e * e) * np.sum(u * u))
    for i, k in enumerate(range(-6, 7)):
        value = sum(e[t + k] * u[t] for t in range(4) if 0 <= t + k < 4) / norm
        assert c[i] == pytest.approx(value, abs=1e-12), k


def test_white_residual_is_adequate_and_ljung_box_is_chi_square():
    rng = np.random.default_rng(2)
    n = 5000
    inputs = _inputs(n, rng)
    passed = 0
    q_values = []
    for _ in range(40):
        result = analyse_output("y", rng.normal(size=n), inputs)
        passed += result.passed
        q_values.append(result.whiteness.statistic)
    # under whiteness Q ~ chi2(M): its mean is M, and the 99 % tests pass nearly always
    assert abs(np.mean(q_values) - MAX_LAG) < 3 * np.sqrt(2 * MAX_LAG / 40)
    assert passed >= 36
    assert chi2.sf(np.mean(q_values), MAX_LAG) > 0.01


def test_coloured_residual_fails_whiteness_and_names_the_lags():
    rng = np.random.default_rng(3)
    n = 5000
    e = lfilter([1.0], [1.0, -0.5], rng.normal(size=n))  # AR(1): r(k) = 0.5^k
    result = analyse_output("theta", e, _inputs(n, rng))
    assert not result.whiteness.passed and result.whiteness.p_value < 1e-10
    assert result.whiteness.outside[:3] == [1, 2, 3]
    # Bartlett's band allows for the colour: the input is not in this residual
    assert all(t.passed for t in result.independence)
    analysis = analyse({"theta": e}, {"theta": _inputs(n, rng)})
    assert not analysis.adequate
    assert analysis.verdict().startswith("model adequate: no: theta whiteness (lags 1, 2, 3")


def test_input_left_in_the_residual_fails_independence():
    rng = np.random.default_rng(4)
    n = 5000
    inputs = _inputs(n, rng)
    u = inputs["u"]
    e = 0.05 * np.concatenate(([0.0, 0.0], u[:-2])) + rng.normal(size=n)  # the input, 2 samples late
    result = analyse_output("y", e, inputs)
    test = result.independence[0]
    assert not test.passed and 2 in test.outside
    assert "independence from u" in analyse({"y": e}, {"y": inputs}).verdict()
    # the same noise without the input passes
    assert analyse_output("y", e - 0.05 * np.concatenate(([0.0, 0.0], u[:-2])), inputs).passed


def test_newey_west_by_fft_equals_the_direct_sum():
    rng = np.random.default_rng(5)
    g = rng.normal(size=(400, 3))
    g[:, 2] += np.convolve(g[:, 0], np.ones(4), "same")
    lags = 9
    direct = g.T @ g
    for lag in range(1, lags + 1):
        gamma = g[lag:].T @ g[:-lag]
        direct += (1 - lag / (lags + 1)) * (gamma + gamma.T)
    assert np.allclose(long_run_covariance(g, lags), direct, rtol=1e-10, atol=1e-9)


def _regression(rng: np.random.Generator, n: int, phi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.linspace(0.0, 1.0, n)
    X = np.column_stack([np.ones(n), np.sin(2 * np.pi * 3 * t)])
    e = lfilter([1.0], [1.0, -phi], rng.normal(size=n)) * np.sqrt(1 - phi**2)
    return X, X @ np.array([1.0, 0.5]) + e, np.array([1.0, 0.5])


def test_hac_intervals_cover_under_coloured_residuals():
    """OLS with AR(1) errors (phi 0.9): the white-noise intervals cover far less than 95 %, the
    sandwich's close to it."""
    rng = np.random.default_rng(6)
    n, runs = 2000, 150
    white = robust = 0
    for _ in range(runs):
        X, y, truth = _regression(rng, n, 0.9)
        b = np.linalg.lstsq(X, y, rcond=None)[0]
        r = X @ b - y  # model - data, as the identification's residual
        s2 = float(r @ r) / (n - 2)
        cov_white = s2 * np.linalg.inv(X.T @ X)
        hac = sandwich({"y": X}, {"y": r}, {"y": s2})
        white += int(np.sum(np.abs(b - truth) <= 1.96 * np.sqrt(np.diag(cov_white))))
        robust += int(np.sum(np.abs(b - truth) <= 1.96 * np.sqrt(np.diag(hac.covariance))))
    assert white / (2 * runs) < 0.7
    assert robust / (2 * runs) > 0.85


def test_hac_is_the_white_covariance_for_white_residuals():
    rng = np.random.default_rng(7)
    X, y, _ = _regression(rng, 20000, 0.0)
    b = np.linalg.lstsq(X, y, rcond=None)[0]
    r = X @ b - y
    s2 = float(r @ r) / (len(y) - 2)
    hac = sandwich({"y": X}, {"y": r}, {"y": s2})
    white = s2 * np.linalg.inv(X.T @ X)
    assert hac.lags < 30
    assert np.allclose(np.sqrt(np.diag(hac.covariance)), np.sqrt(np.diag(white)), rtol=0.1)
    # a slowly varying residual asks for a long bandwidth
    slow = lfilter([1.0], [1.0, -0.995], rng.normal(size=(20000, 2)), axis=0)
    assert andrews_bandwidth(slow) > 300
