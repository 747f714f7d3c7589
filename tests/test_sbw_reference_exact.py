"""The exact steps of ``sbw_reference`` on the tables' linear pieces (issue 16).

* :func:`fmus.sbw_reference.exponential.expm` against scipy's ``expm`` (a Pade method), on random
  matrices and on the model's stiff linear part (the column friction's linear zone, -1.8e5 1/s);
* ``phi_matrices``: ``E x0 + P1 g0 + P2 g1`` against scipy Radau of ``x' = L x + g0 + g1*s``;
* ``OddTable.piece_line``: the line of the piece, the same for every point of it;
* the model's linear part plus its nonlinear rest is the right-hand side;
* with the aligning torque made linear (Mz2 = Mz3 = 0) the model is linear on a piece and one
  exact step is the exact solution (Radau at rtol 1e-12), with a zero correction;
* a step that ends on another piece, or whose nonlinear rest changes too much, is the ROS2
  step bit for bit (the fallback), and ``exact_linear_steps = false`` is ROS2 only.

The accuracy of the default model against Radau over the driver cases is in
``tests/test_sbw_reference.py`` (the issue's acceptance).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm as scipy_expm

from fmus.sbw_common.tables import OddTable
from fmus.sbw_reference.exponential import expm, phi_matrices
from fmus.sbw_reference.model import SbwReference

#: the slalom's state at 0.5 s: the column friction in its linear zone (stick, spool speed 0.015
#: rad/s of the zone's 0.05), the stiff piece
STICK = [0.014971, 0.014046, 0.0093825, 5.5104e-05, 0.00012942, 0.00042951, 0.0010531]
#: and at 1.5 s: slipping (spool speed 0.069 rad/s, on the friction's flat piece)
SLIP = [0.0036368, 0.11546, -0.00011267, -1.6047e-05, 0.00040960, -0.00014182, 0.0031912]


def _rest(m: SbwReference, x: list[float], tau: float) -> np.ndarray:
    """f(x) - L x - c - B*tau: the nonlinear rest at ``x``."""
    L, c = m.linear_part(x)
    f = np.array(m.derivatives(x, tau))
    drive = np.zeros(7)
    drive[1] = tau / m.Isw
    return f - np.array(L) @ np.array(x) - np.array(c) - drive


def test_expm_matches_scipy() -> None:
    rng = np.random.default_rng(3)
    for n, size in ((2, 0.1), (5, 3.0), (7, 40.0), (21, 1.0)):
        for _ in range(10):
            a = rng.normal(scale=size, size=(n, n))
            want = scipy_expm(a)
            got = np.array(expm(a))
            assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want)), (n, size)
    assert expm([[0.0]]) == [[1.0]]
    with pytest.raises(ValueError, match="square"):
        expm([[1.0, 2.0]])
    with pytest.raises(ValueError, match="non-finite"):
        expm([[float("nan")]])


def test_expm_of_the_stiff_linear_part_matches_scipy() -> None:
    """The model's linear part in the stick zone: eigenvalues from -1.8e5 1/s to the ~167 Hz
    column ringing, states of very different units (balanced by the error scale)."""
    m = SbwReference()
    L, _ = m.linear_part(STICK)
    eig = np.linalg.eigvals(L)
    assert eig.real.min() < -1e5  # the stiff zone indeed
    for h in (1e-3, 2.5e-4):
        d = np.array(m._error_scale)
        want = scipy_expm(h * np.array(L))
        got = np.array(phi_matrices(L, h, m._error_scale)[0])
        # compared in the balanced coordinates, where every entry is of order 1 or below
        scaled = (got - want) / d[:, None] * d[None, :]
        assert np.max(np.abs(scaled)) < 1e-11


@pytest.mark.parametrize("h", [1e-3, 1e-4])
def test_phi_matrices_give_the_solution_with_a_line_input(h: float) -> None:
    m = SbwReference()
    L, _ = m.linear_part(STICK)
    La = np.array(L)
    rng = np.random.default_rng(7)
    x0 = np.array(STICK) + rng.normal(scale=1e-4, size=7)
    g0 = rng.normal(size=7) * np.array([0, 1e3, 0, 0, 1e-2, 0, 10.0])
    g1 = rng.normal(size=7) * np.array([0, 1e5, 0, 0, 1.0, 0, 1e3])
    E, P1, P2 = (np.array(a) for a in phi_matrices(L, h, m._error_scale))
    got = E @ x0 + P1 @ g0 + P2 @ g1
    sol = solve_ivp(lambda s, x: La @ x + g0 + g1 * s, (0.0, h), x0, method="Radau", rtol=1e-12,
                    atol=1e-16, jac=lambda s, x: La)
    want = sol.y[:, -1]
    scale = np.array(m._error_scale)
    assert np.max(np.abs(got - want) / scale) < 1e-4  # 1e-4 of the sub-steps' error tolerance


def test_piece_line_is_the_piece() -> None:
    table = OddTable([0.0, 0.1, 0.5, 2.0], [0.0, 1.0, 1.5, 1.6], "t")
    rng = np.random.default_rng(1)
    for v in rng.uniform(-3.0, 3.0, 2000):
        k, offset = table.piece_line(float(v))
        lo, hi = table.piece_bounds(float(v))
        other = float(rng.uniform(lo, hi)) if np.isfinite([lo, hi]).all() else float(v) + 0.5 * np.sign(v)
        assert table.piece_line(other) == (k, offset)
        assert k * v + offset == pytest.approx(table(float(v)), rel=1e-12, abs=1e-14)
    assert table.piece_line(5.0) == (0.0, 1.6) and table.piece_line(-5.0) == (0.0, -1.6)
    assert table.piece_line(0.0) == (10.0, 0.0)


@pytest.mark.parametrize("x", [STICK, SLIP, [-v for v in SLIP], [0.3, 2.0, 0.29, 2e-3, 0.05, 0.015, 0.4]])
def test_linear_part_and_rest_are_the_right_hand_side(x: list[float]) -> None:
    """f = L x + c + B tau + n(x), n being the aligning torque's curvature only (Tv = 0), so n is
    0 with Mz2 = Mz3 = 0; with Tv the spool term joins it."""
    for params, rest_zero in (({}, False), ({"Mz2": 0.0, "Mz3": 0.0}, True), ({"Tv": 0.5}, False)):
        m = SbwReference(params)
        rest = _rest(m, x, 0.7)
        scale = np.abs(np.array(m.derivatives(x, 0.7))) + 1.0
        assert np.all(np.abs(rest[[0, 2, 3, 4, 5]]) <= 1e-12 * scale[[0, 2, 3, 4, 5]])
        if rest_zero:
            assert np.max(np.abs(rest) / scale) < 1e-12
        else:
            assert np.max(np.abs(rest)) > 0.0
        if "Tv" not in params:
            assert abs(rest[1]) <= 1e-12 * scale[1]


@pytest.mark.parametrize(("x0", "tau0", "slope"), [(STICK, 0.372, -2.17), (SLIP, 0.742, 1.40)])
def test_one_exact_step_of_the_linear_model_is_its_solution(x0: list[float], tau0: float,
                                                             slope: float) -> None:
    """From the slalom's states with its driver torque and slope there (input_hold = derivative)."""
    params = {"Mz2": 0.0, "Mz3": 0.0, "input_hold": "derivative"}
    m = SbwReference(params)
    m.x = list(x0)
    m.step(0.0, 1e-3, {"tau_sw": tau0, "dtau_sw": slope})
    assert m.exact_steps == 1 and m.substeps_taken == 0
    ref = SbwReference(params)
    sol = solve_ivp(lambda s, x: ref.derivatives(x, tau0 + slope * s), (0.0, 1e-3), x0, method="Radau",
                    rtol=1e-12, atol=1e-16, jac=lambda s, x: ref.jacobian(x, tau0 + slope * s))
    assert sol.success
    scale = np.array(m._error_scale)
    # measured: 7e-10 and 7e-12 of the sub-steps' error tolerance (Radau's own error included)
    assert np.max(np.abs(np.array(m.x) - sol.y[:, -1]) / scale) < 1e-6


def _ros2_only(params: dict, x0: list[float], inputs: dict) -> SbwReference:
    m = SbwReference({**params, "exact_linear_steps": False})
    m.x = list(x0)
    m.step(0.0, 1e-3, inputs)
    return m


def test_a_step_across_a_kink_is_the_ros2_step() -> None:
    """From rest at the edge of the column friction's linear zone a driver torque takes the spool
    speed over the kink within the step: no exact step, the ROS2 sub-steps' result to the bit."""
    params = {"input_hold": "zoh"}
    x0 = [0.0] * 7
    inputs = {"tau_sw": 2.0}
    m = SbwReference(params)
    m.x = list(x0)
    m.step(0.0, 1e-3, inputs)
    assert m.exact_steps == 0 and m.substeps_taken > 0 and m.kink_splits > 0
    assert m.x == _ros2_only(params, x0, inputs).x


def test_a_large_nonlinear_rest_falls_back_to_ros2() -> None:
    """A strong spool term Tv*sgn(theta_sp)*theta_sp^2 (the rest) at a large spool angle: its
    change over the step exceeds the tolerance, so the step is the ROS2 one, to the bit."""
    params = {"Tv": 50.0, "input_hold": "zoh"}
    x0 = [1.0, 0.0, 0.999, 0.0079, 0.0, 0.066, 0.0]
    inputs = {"tau_sw": 0.0}
    m = SbwReference(params)
    m.x = list(x0)
    m.step(0.0, 1e-3, inputs)
    assert m.exact_steps == 0 and m.substeps_taken > 0
    assert m.x == _ros2_only(params, x0, inputs).x


def test_exact_linear_steps_off_is_ros2_only() -> None:
    from fmus.driver.model import Driver

    driver = Driver({"profile": "slalom"})
    on, off = SbwReference(), SbwReference({"exact_linear_steps": "false"})
    for k in range(300):
        u = {"tau_sw": driver.value(k * 1e-3)[0]}
        on.step(k * 1e-3, 1e-3, u)
        off.step(k * 1e-3, 1e-3, u)
    assert on.exact_steps > 250 and off.exact_steps == 0 and off.substeps_taken >= 300
    # within the sub-steps' error tolerance of each other (measured: 0.24 of it on theta_sw)
    assert np.max(np.abs(np.array(on.x) - np.array(off.x)) / np.array(on._error_scale)) < 1.0
    with pytest.raises(ValueError, match="exact_linear_steps"):
        SbwReference({"exact_linear_steps": "maybe"})
