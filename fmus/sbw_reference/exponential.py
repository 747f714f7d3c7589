"""Exact steps of a linear system whose input is a line in time: ``x' = L x + g0 + g1*s``.

Over a step of length ``h`` the solution is ``x(h) = E x(0) + P1 g0 + P2 g1`` with::

    E  = exp(h L)
    P1 = integral_0^h exp((h - s) L) ds   = h   * phi_1(h L)
    P2 = integral_0^h exp((h - s) L) s ds = h^2 * phi_2(h L)

All three come from one exponential of the block matrix
``[[h L, h I, 0], [0, 0, h I], [0, 0, 0]]``, whose first block row is ``[E, P1, P2]``
(Van Loan, IEEE Trans. Autom. Control 23, 1978; Al-Mohy and Higham, SIAM J. Sci. Comput. 33,
2011).  The exponential is scaling and squaring of the Taylor series: the matrix is halved until
its 1-norm is at most 1/2, the series summed until a term no longer changes the sum, and the
result squared back.  Done in numpy (the one run-time dependency an FMU may have), once per
matrix: :class:`fmus.sbw_reference.model.SbwReference` caches the result per linear piece of
its tables and step size.
"""

from __future__ import annotations

from collections.abc import Sequence


def expm(m: Sequence[Sequence[float]]) -> list[list[float]]:
    """``exp(m)`` of a square matrix (lists or a numpy array), as nested lists of floats."""
    import numpy as np

    a = np.array(m, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"expm: a square matrix is needed, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("expm: the matrix has non-finite entries")
    norm = float(np.max(np.sum(np.abs(a), axis=0))) if a.size else 0.0
    squarings = 0
    while norm > 0.5:
        norm *= 0.5
        squarings += 1
    a = a * 0.5 ** squarings
    result = np.eye(a.shape[0])
    term = np.eye(a.shape[0])
    for k in range(1, 40):
        term = term @ a / k
        before = result
        result = result + term
        if np.array_equal(result, before):
            break
    for _ in range(squarings):
        result = result @ result
    return result.tolist()


def phi_matrices(L: Sequence[Sequence[float]], h: float,
                 scale: Sequence[float] | None = None) -> tuple[list[list[float]], ...]:
    """``(E, P1, P2)`` of the module docstring for the square matrix ``L`` and the step ``h``.

    ``scale`` (the states' typical sizes) balances the matrix first: the exponential is taken of
    ``D^-1 L D``, ``D = diag(scale)``, and transformed back (``E = D exp(h D^-1 L D) D^-1``, the
    same for ``P1`` and ``P2``), so states of very different units share the rounding fairly.
    """
    import numpy as np

    lin = np.array(L, dtype=float)
    n = lin.shape[0]
    d = np.ones(n) if scale is None else np.array(scale, dtype=float)
    if d.shape != (n,) or not np.all(d > 0.0):
        raise ValueError(f"phi_matrices: scale must be {n} positive numbers, got {scale!r}")
    lin = lin * d[None, :] / d[:, None]
    block = np.zeros((3 * n, 3 * n))
    block[:n, :n] = h * lin
    block[:n, n:2 * n] = h * np.eye(n)
    block[n:2 * n, 2 * n:] = h * np.eye(n)
    full = np.array(expm(block))
    back = d[:, None] / d[None, :]
    return ((full[:n, :n] * back).tolist(), (full[:n, n:2 * n] * back).tolist(),
            (full[:n, 2 * n:] * back).tolist())
