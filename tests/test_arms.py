"""Arm kinematics and dynamics (spec rehab.md section 2) against independent checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmus.rehab_common.arms import ElbowArm3, PlanarArm2, make_arm

ARMS = ["2link", "3link"]
RNG = np.random.default_rng(7)


def random_q(arm, count: int = 20) -> list[np.ndarray]:
    """Configurations on the IK branch away from singularities: elbow angle in (0.2, pi - 0.2);
    3-link: tip in front of the base axis (rho > 0.1, the branch q1 = atan2(y, x))."""
    out = []
    while len(out) < count:
        q = RNG.uniform(-math.pi, math.pi, arm.n)
        q[-1] = RNG.uniform(0.2, math.pi - 0.2)
        if arm.n == 3 and arm.a2 * math.cos(q[1]) + arm.a3 * math.cos(q[1] + q[2]) < 0.1:
            continue
        out.append(q)
    return out


def point_masses(arm) -> list[float]:
    if isinstance(arm, PlanarArm2):
        return [arm.m1, arm.m2]
    return [0.0, arm.m2, arm.m3]  # the shoulder point carries no mass


@pytest.mark.parametrize("kind", ARMS)
def test_mass_matrix_is_the_kinetic_energy_of_the_point_masses(kind):
    """1/2 dq^T M dq equals sum 1/2 m |v|^2 (+ base inertia), v by finite differences of the points."""
    arm = make_arm(kind)
    h = 1e-6
    for q in random_q(arm, 10):
        dq = RNG.normal(size=arm.n)
        kinetic = 0.0
        for m, p_plus, p_minus in zip(
            point_masses(arm), arm.link_points(q + h * dq), arm.link_points(q - h * dq), strict=True
        ):
            v = (p_plus - p_minus) / (2 * h)
            kinetic += 0.5 * m * float(v @ v)
        if isinstance(arm, ElbowArm3):
            kinetic += 0.5 * arm.I1 * dq[0] ** 2
        M = arm.mass(q)
        assert np.allclose(M, M.T)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        assert 0.5 * dq @ M @ dq == pytest.approx(kinetic, rel=1e-8)


@pytest.mark.parametrize("kind", ARMS)
def test_dMdt_minus_2C_is_skew(kind):
    """N = dM/dt - 2C is skew symmetric, dM/dt by central differences along dq."""
    arm = make_arm(kind)
    h = 1e-6
    for q in random_q(arm):
        dq = RNG.normal(size=arm.n)
        Mdot = (arm.mass(q + h * dq) - arm.mass(q - h * dq)) / (2 * h)
        N = Mdot - 2 * arm.coriolis(q, dq)
        scale = np.abs(Mdot).max() + 1e-12
        assert np.abs(N + N.T).max() < 1e-7 * scale
        assert abs(dq @ N @ dq) < 1e-7 * scale * (dq @ dq)
        # the fast C*dq the plant integrates is the same matrix times dq
        assert np.allclose(arm.coriolis_dq_t(q, dq), arm.coriolis(q, dq) @ dq, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ARMS)
def test_gravity_is_the_gradient_of_the_potential(kind):
    arm = make_arm(kind)
    h = 1e-6
    for q in random_q(arm, 10):
        grad = [
            (arm.potential(q + h * e) - arm.potential(q - h * e)) / (2 * h) for e in np.eye(arm.n)
        ]
        assert np.allclose(arm.gravity(q), grad, rtol=1e-7, atol=1e-7)


def test_3link_gravity_includes_the_tip_mass_in_G2():
    """Spec: G2 = (m2+m3) g a2 cos q2 + m3 g a3 cos(q2+q3) (the thesis drops the m3 part)."""
    arm = ElbowArm3()
    q = [0.3, 0.4, 0.5]
    expected = (arm.m2 + arm.m3) * arm.g * arm.a2 * math.cos(0.4) + arm.m3 * arm.g * arm.a3 * math.cos(0.9)
    assert arm.gravity(q)[1] == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("kind", ARMS)
def test_energy_is_conserved_without_torque_and_force(kind):
    """Free motion for 5 s (tight-tolerance integration): relative energy drift below 1e-8."""
    arm = make_arm(kind)
    n = arm.n
    q0 = np.array([0.3, 1.0]) if n == 2 else np.array([0.2, -0.4, 1.3])
    dq0 = np.array([1.5, -2.0]) if n == 2 else np.array([1.0, 0.5, -1.5])
    zero = [0.0] * n
    force = [0.0] * arm.dim

    def rhs(t, y):
        return np.concatenate([y[n:], arm.acceleration_t(y[:n], y[n:], zero, force)])

    sol = solve_ivp(rhs, (0.0, 5.0), np.concatenate([q0, dq0]), method="DOP853", rtol=1e-12, atol=1e-12,
                    t_eval=np.linspace(0, 5, 201))
    assert sol.success
    energies = np.array([arm.energy(y[:n], y[n:]) for y in sol.y.T])
    kinetic0 = 0.5 * dq0 @ arm.mass(q0) @ dq0
    drift = np.abs(energies - energies[0]).max() / kinetic0
    assert drift < 1e-8, f"relative energy drift {drift:.2e}"
    # and the motion is not trivial: the joints really moved
    assert np.ptp(sol.y[1]) > 0.5


@pytest.mark.parametrize("kind", ARMS)
def test_power_balance_with_torque_and_force(kind):
    """dE/dt = dq^T tau + dx^T F at any state (the input ports do exactly that work)."""
    arm = make_arm(kind)
    for q in random_q(arm, 10):
        dq = RNG.normal(size=arm.n)
        tau = RNG.normal(size=arm.n)
        F = RNG.normal(size=arm.dim)
        ddq = arm.acceleration(q, dq, tau, F)
        h = 1e-6
        e_plus = arm.energy(q + h * dq + 0.5 * h * h * ddq, dq + h * ddq)
        e_minus = arm.energy(q - h * dq + 0.5 * h * h * ddq, dq - h * ddq)
        power = (e_plus - e_minus) / (2 * h)
        expected = dq @ tau + (arm.jacobian(q) @ dq) @ F
        assert power == pytest.approx(expected, rel=1e-6, abs=1e-6)


@pytest.mark.parametrize("kind", ARMS)
def test_jacobian_and_its_derivative_against_finite_differences(kind):
    arm = make_arm(kind)
    h = 1e-6
    for q in random_q(arm):
        J = arm.jacobian(q)
        J_fd = np.column_stack([(arm.fk(q + h * e) - arm.fk(q - h * e)) / (2 * h) for e in np.eye(arm.n)])
        assert np.allclose(J, J_fd, atol=1e-8)
        dq = RNG.normal(size=arm.n)
        Jdot_fd = (arm.jacobian(q + h * dq) - arm.jacobian(q - h * dq)) / (2 * h)
        assert np.allclose(arm.jacobian_dot(q, dq), Jdot_fd, atol=1e-7)
        for k, (P, p_plus, p_minus) in enumerate(zip(
            arm.link_point_jacobians_t(q), arm.link_points(q + h * dq), arm.link_points(q - h * dq),
            strict=True,
        )):
            assert np.allclose(np.array(P) @ dq, (p_plus - p_minus) / (2 * h), atol=1e-7), k
        psi1, grad = arm.manipulability_t(q)
        assert psi1 == pytest.approx(np.linalg.det(J @ J.T), rel=1e-10)
        grad_fd = [
            (arm.manipulability_t(q + h * e)[0] - arm.manipulability_t(q - h * e)[0]) / (2 * h)
            for e in np.eye(arm.n)
        ]
        assert np.allclose(grad, grad_fd, atol=1e-7)


@pytest.mark.parametrize("kind", ARMS)
def test_fk_of_ik_and_ik_of_fk(kind):
    """x -> ik -> fk returns x; q on the IK branch (elbow in (0, pi)) -> fk -> ik returns q."""
    arm = make_arm(kind)
    for q in random_q(arm):
        x = arm.fk(q)
        assert arm.reachable(x)
        q_back = arm.ik(x)
        assert np.allclose(np.angle(np.exp(1j * (q_back - q))), 0.0, atol=1e-9)
        assert np.allclose(arm.fk(q_back), x, atol=1e-12)
    # the branch: the other elbow solution maps to the same point but ik returns the positive one
    q = np.array([0.4, -0.8]) if kind == "2link" else np.array([0.4, 0.1, -0.8])
    q_ik = arm.ik(arm.fk(q))
    assert q_ik[-1] == pytest.approx(0.8, abs=1e-9)
    assert np.allclose(arm.fk(q_ik), arm.fk(q), atol=1e-12)


def test_spec_initial_configurations():
    """2-link: IK(x_d(0)) = [0.2063, 1.2544]; 3-link: f(q(0)) = [0.5, 0.866, 1.0] (spec section 3)."""
    two = make_arm("2link")
    assert np.allclose(two.ik([1.6, 1.5]), [0.2063, 1.2544], atol=1e-4)
    three = make_arm("3link")
    assert np.allclose(three.fk([math.pi / 3, 5.3904, 1.9462]), [0.5, 0.866, 1.0], atol=1e-4)


def test_unreachable_point_and_bad_parameters():
    arm = make_arm("2link")
    assert not arm.reachable([3.0, 0.0])
    assert np.all(np.isfinite(arm.ik([3.0, 0.0])))  # clipped to the stretched arm, no NaN
    assert np.allclose(arm.ik([3.0, 0.0]), [0.0, 0.0])
    with pytest.raises(ValueError):
        make_arm("4link")
    with pytest.raises(ValueError):
        PlanarArm2(l1=0.0)
    assert make_arm("3link", a3=0.7).a3 == 0.7


@pytest.mark.parametrize("kind", ARMS)
def test_written_out_acceleration_equals_the_matrix_form(kind):
    """The plant's fast ddq equals M^-1 (tau + J^T F - C dq - G) from the matrices."""
    arm = make_arm(kind)
    for q in random_q(arm):
        dq, tau, F = RNG.normal(size=arm.n), RNG.normal(size=arm.n), RNG.normal(size=arm.dim)
        expected = np.linalg.solve(
            arm.mass(q), tau + arm.jacobian(q).T @ F - arm.coriolis(q, dq) @ dq - arm.gravity(q)
        )
        assert np.allclose(arm.acceleration(q, dq, tau, F), expected, rtol=1e-10, atol=1e-10)
