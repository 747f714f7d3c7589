"""The safe design's mechanisms one by one (issue 14), without FMUs: tier 1 curvature-bounded
path, tier 2 speed governor, tier 3 walls and gains, actuator saturation, thesis defaults off."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmus.arm_plant.model import ArmPlant
from fmus.rehab_common.arms import make_arm
from fmus.rehab_common.path_smoothing import inflated_scenario, path_margins, safe_table
from fmus.rehab_common.path_table import PathTable
from fmus.rehab_common.planner import PlanningError, planned_table
from fmus.rehab_common.scenarios import scenario
from fmus.rehab_controller.generator import TrajectoryGenerator
from fmus.rehab_controller.model import GovernorDamping, TableContour
from fmus.rehab_controller.speed_limit import ONSET, CurvatureSpeedLimit
from fmus.rehab_controller.stability import (
    routh_hurwitz_stable,
    sampled_spectral_radius_arm,
    task_space_inertia_range,
)
from fmus.rehab_controller.walls import ProtectiveWalls

SYSTEMS = Path(__file__).parents[1] / "systems"


def safe_parameters(kind: str) -> dict:
    with (SYSTEMS / f"rehab_{kind}_safe.toml").open("rb") as fh:
        source = tomllib.load(fh)
    return source["components"]["rehab_controller"]["parameters"]


@pytest.fixture(scope="module")
def safe_tables():
    out = {}
    for kind in ("2link", "3link"):
        p = safe_parameters(kind)
        arm, sc = make_arm(kind), scenario(kind)
        out[kind] = (arm, sc, *safe_table(arm, sc, 2, p["min_turn_radius"], p["plan_obstacle_margin"],
                                          p["plan_joint_margin"], ds=2.5e-4))
    return out


def ellipse_table(a: float = 2.0, b: float = 1.0, laps: int = 2) -> PathTable:
    ds = 1e-3
    t = np.arange(0.0, laps * 2 * math.pi + ds / 2, ds)
    r = np.column_stack([a * np.cos(t), b * np.sin(t)])
    dr = np.column_stack([-a * np.sin(t), b * np.cos(t)])
    return PathTable.from_samples(ds, r, dr, np.ones((len(t), 4)), 2 * math.pi)


# -- tier 1 ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_safe_path_keeps_its_stated_margins_and_curvature_bound(kind, safe_tables):
    """Every node: |kappa| <= 1/R_min, link end points >= the obstacle margin from the obstacle,
    joints >= the joint margin from their limits, psi1..3 > 0; the last lap closes onto itself."""
    arm, sc, table, raw, margins = safe_tables[kind]
    p = safe_parameters(kind)
    assert margins.kappa_max <= 1.0 / p["min_turn_radius"]
    assert margins.clearance >= p["plan_obstacle_margin"]
    assert margins.joint_margin >= p["plan_joint_margin"]
    assert min(margins.psi_min) > 0.0
    assert table.periodic_mismatch < 1e-4
    # independent of path_margins: the IK of a few hundred nodes, distances computed here
    for r in table.r[::25]:
        for point in arm.link_points_t(arm.ik_t(tuple(r))):
            gap = math.dist(point, sc.obstacles[0].center) - sc.obstacles[0].radius
            assert gap >= p["plan_obstacle_margin"]
    # arc-length parametrisation: |r'| = 1, and the smoothed path stays near the raw one
    assert np.abs(np.linalg.norm(table.dr, axis=1) - 1.0).max() < 1e-3
    far = max(np.min(np.linalg.norm(raw.r[::20] - r, axis=1)) for r in table.r[::50])
    assert far < 0.2


def test_the_thesis_path_has_the_sharp_turn_the_safe_one_removes(safe_tables):
    arm, sc = make_arm("2link"), scenario("2link")
    thesis = planned_table(arm, sc, s_end=2 * 2 * math.pi)
    assert path_margins(arm, sc, thesis, every=10).kappa_max > 1e4
    assert safe_tables["2link"][4].kappa_max < 10.0


def test_a_margin_the_start_cannot_keep_is_a_planning_error():
    """The 2-link start x_d(0) is 0.0099 rad above q1's limit: a 0.02 rad margin cannot hold."""
    with pytest.raises(PlanningError):
        safe_table(make_arm("2link"), scenario("2link"), 2, 0.1, 0.05, 0.02, ds=2.5e-4)
    with pytest.raises(ValueError, match="margin"):
        inflated_scenario(scenario("2link"), -0.1, 0.0)


# -- tier 2 ----------------------------------------------------------------------------------------

def test_speed_limit_profile_bounds_curvature_and_tangential_acceleration():
    table = ellipse_table()
    a_max = 1.0
    limit = CurvatureSpeedLimit(table, a_max)
    t = table.s
    kappa = 2.0 / (4.0 * np.sin(t) ** 2 + np.cos(t) ** 2) ** 1.5  # ellipse 2 x 1, exact
    v = limit.v_lim
    assert np.all(v ** 2 <= a_max / kappa * (1 + 1e-5))  # kappa of the table: differences, ~1e-6
    sigma = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(table.r, axis=0), axis=1))))
    assert np.all(np.abs(np.diff(v ** 2)) <= 2 * a_max * np.diff(sigma) * 1.01 + 1e-9)
    assert v[0] == pytest.approx(1e-3)  # from rest at the start (floor 1 mm/s)
    later = 1.5 * 2 * math.pi
    assert limit(later + 2 * math.pi) == pytest.approx(limit(later), rel=1e-9)  # past the end


@pytest.mark.parametrize("force", [2.0, 5.0])
def test_governor_generator_matches_an_independent_solution_and_keeps_the_limit(force):
    """Constrained generator with the governor on the ellipse vs solve_ivp of
    m dv/dt = F - B_u(s, v) v, ds/dt = v/|r'(s)|; the speed stays below v_lim for F <= F_ref;
    (2.21) and (2.22) hold."""
    table = ellipse_table()
    damping = GovernorDamping(table, 1.0, a_max=1.0, f_ref=5.0)
    gen = TrajectoryGenerator(TableContour(table, 2), 0.1, (1.0, 1000.0), damping_u=damping, s_min=0.0)
    dt, steps = 1e-3, 6000
    speeds, s_values = [], []
    for _ in range(steps):
        frame = gen.frame()
        gen.step(dt, [force * frame.u[0], force * frame.u[1]])
        speeds.append(gen.v_d1)
        s_values.append(gen.s)

    def rhs(_t, y):
        point = table.lookup(y[0])
        return [y[1] / point.speed, (force - damping(y[0], y[1]) * y[1]) / 0.1]

    # LSODA (stiff near B_u,max: m_d/B_u = 0.1 ms): within 5e-8 of RK45 at max_step 2e-4 s (the same
    # tolerances), at a sixth of the cost; the generator is 5e-4 .. 8e-4 off, the bound 1e-2
    ref = solve_ivp(rhs, (0.0, steps * dt), [0.0, 0.0], t_eval=np.arange(1, steps + 1) * dt,
                    method="LSODA", rtol=1e-9, atol=1e-11)
    assert np.max(np.abs(np.array(speeds) - ref.y[1])) < 0.01 * max(ref.y[1].max(), 1e-9)
    assert s_values[-1] == pytest.approx(ref.y[0][-1], rel=2e-3)
    v_lim = np.array([damping.limit(s) for s in s_values])
    # braking ahead of the ellipse's ends the governor lags v_lim by a little (m_d/B_u ~ 20 ms)
    assert np.all(np.array(speeds) <= v_lim * 1.03)
    if force == 5.0:  # the governor really acts: the speed sits near v_lim
        assert np.max(np.array(speeds) / v_lim) > ONSET
    assert abs(gen.energy_residual()) < 1e-4 * (gen.dissipated + 1e-9)
    assert gen.work >= 0.0 and gen.dissipated > 0.0


def test_governor_at_rest_at_the_start_holds_in_one_substep():
    """At rest at s_min, pushed backwards or not at all, the inelastic stop holds the mass for the whole
    step in one sub-step (exact: x_d stays, no work, no dissipation).  The governor's damping there is
    F_ref/v_floor, whose sub-step limit 0.1 m_d/B_u,max (2 us) made this 500 sub-steps per 1 ms step: a
    patient pausing or pushing back at the start cost 5-9 ms of CPU per macro step."""
    table = ellipse_table()
    damping = GovernorDamping(table, 1.0, a_max=6.25, f_ref=5.0)
    gen = TrajectoryGenerator(TableContour(table, 2), 0.1, (1.0, 1000.0), damping_u=damping, s_min=0.0)
    start = gen.x_d
    for push in (-5.0, 0.0, -0.25):
        for _ in range(50):
            frame = gen.frame()
            gen.step(1e-3, [push * frame.u[0] + 3.0 * frame.p[0], push * frame.u[1] + 3.0 * frame.p[1]])
    assert gen.substeps == 150
    assert gen.s == 0.0 and gen.v_d1 == 0.0 and gen.x_d == start
    assert gen.work == 0.0 and gen.dissipated == 0.0
    for _ in range(200):  # a forward push still starts it, under the governor's limit from rest
        frame = gen.frame()
        gen.step(1e-3, [2.0 * frame.u[0], 2.0 * frame.u[1]])
    assert gen.s > 0.0 and 0.0 < gen.v_d1 <= damping.limit(gen.s) * 1.03
    assert abs(gen.energy_residual()) < 1e-4 * gen.dissipated


def limited_reference(force_of_t, a_lim: float, t_end: float, v0: float = 0.0):
    """solve_ivp of m dv/dt = clip(F(t) - B_u v, -m a, m a) (m 0.1 kg, B_u 1 N.s/m)."""
    def rhs(t, y):
        net = force_of_t(t) - 1.0 * y[0]
        return [min(max(net / 0.1, -a_lim), a_lim)]
    return rhs


@pytest.mark.parametrize("a_lim", [6.25, 2.0])
def test_acceleration_limit_matches_an_independent_solution_and_stays_passive(a_lim):
    """Constrained generator with a_tangential_max on a constant-B_u ellipse, push +5 N for 0.6 s
    then -3 N (a reversal): v(t) against solve_ivp of m dv/dt = clip(F - B_u v, +-m a); |dv/dt| <=
    a throughout; (2.21) holds and D_d >= 0 at every step (the limited braking is paid from the energy
    dissipated before: W_d >= -V_d(0) = 0)."""
    table = ellipse_table()
    gen = TrajectoryGenerator(TableContour(table, 2), 0.1, (1.0, 1000.0), s_min=0.0, s0=1.0,
                              max_acceleration=a_lim)
    dt, steps = 1e-3, 1500

    def push(t):
        return 5.0 if t < 0.6 else -3.0

    speeds, lowest = [], 0.0
    for k in range(steps):
        frame = gen.frame()
        f = push(k * dt)
        gen.step(dt, [f * frame.u[0], f * frame.u[1]])
        speeds.append(gen.v_d1)
        lowest = min(lowest, gen.dissipated)
    ref = solve_ivp(limited_reference(push, a_lim, steps * dt), (0.0, steps * dt), [0.0],
                    t_eval=np.arange(1, steps + 1) * dt, method="RK45", rtol=1e-10, atol=1e-12,
                    max_step=1e-4)
    speeds = np.array(speeds)
    assert np.max(np.abs(speeds - ref.y[0])) < 1e-3 * np.abs(ref.y[0]).max()
    assert np.max(np.abs(np.diff(speeds))) <= a_lim * dt * (1 + 1e-9)
    assert gen.limited_substeps > 0 and gen.unlimited_substeps == 0
    assert lowest >= 0.0 and gen.work >= 0.0
    assert abs(gen.energy_residual()) < 1e-4 * gen.dissipated


def test_acceleration_limit_falls_back_to_the_unlimited_braking_when_the_tank_is_empty():
    """A reversal right after the start: the limited braking would give back more than was
    dissipated, so the generator brakes unlimited (the thesis's), counts it, and D_d stays >= 0."""
    table = ellipse_table()
    gen = TrajectoryGenerator(TableContour(table, 2), 0.1, (1.0, 1000.0), s_min=0.0, s0=1.0, v0=1.0,
                              max_acceleration=0.5)
    for _ in range(300):
        frame = gen.frame()
        gen.step(1e-3, [-5.0 * frame.u[0], -5.0 * frame.u[1]])
        assert gen.dissipated >= 0.0
    assert gen.unlimited_substeps > 0
    assert gen.work >= -gen.energy0 - 1e-12
    with pytest.raises(ValueError, match="constrained"):
        TrajectoryGenerator(TableContour(table, 2, orthonormal=True), 0.1, (1.0, 1000.0), mode="full",
                            max_acceleration=1.0)
    assert abs(gen.energy_residual()) < 1e-4 * (gen.dissipated + gen.energy0)


def test_governor_in_full_mode_keeps_the_exact_energy_balance():
    """'full' mode with the governor: every frozen sub-step is exact, so (2.21) holds to
    round-off and (2.22) W_d >= -V_d(0) although the push reverses."""
    table = ellipse_table()
    damping = GovernorDamping(table, 1.0, a_max=1.0, f_ref=5.0)
    gen = TrajectoryGenerator(TableContour(table, 2, orthonormal=True), 0.1, (1.0, 1000.0), mode="full",
                              damping_u=damping, v0=0.5)
    v_start = gen.kinetic_energy()
    lowest = 0.0
    for k in range(3000):
        frame = gen.frame()
        push = (5.0, 1.0) if k < 2000 else (-3.0, 0.5)
        gen.step(1e-3, [push[0] * frame.u[i] + push[1] * frame.p[i] for i in range(2)])
        lowest = min(lowest, gen.work)
    assert abs(gen.energy_residual()) < 1e-9 * (gen.dissipated + v_start)
    assert lowest >= -v_start - 1e-12
    assert gen.dissipated > 1.0


# -- tier 3 ----------------------------------------------------------------------------------------

def walls_2link(**kw):
    sc = scenario("2link")
    gains = dict(joint_zone=0.05, joint_stiffness=2e4, joint_damping=200.0, obstacle_zone=0.04,
                 obstacle_stiffness=2000.0, obstacle_damping=50.0)
    gains.update(kw)
    return ProtectiveWalls(make_arm("2link"), sc.limit_joints, sc.q_min, sc.q_max,
                           [(o.center, o.radius) for o in sc.obstacles], **gains)


def test_wall_springs_are_the_gradient_of_their_potential():
    walls = walls_2link(joint_damping=0.0, obstacle_damping=0.0)
    arm = walls.arm
    # q1 inside the joint zone; the tip 2 cm from the obstacle surface (inside its 4 cm zone)
    for q in ([math.pi / 16 + 0.02, 1.3], list(arm.ik_t((0.02, 1.65)))):
        tau = walls.torque(q, [0.0, 0.0])
        assert max(abs(t) for t in tau) > 0.0
        h = 1e-7
        for j in range(2):
            qp, qm = list(q), list(q)
            qp[j] += h
            qm[j] -= h
            grad = (walls.potential(qp) - walls.potential(qm)) / (2 * h)
            assert tau[j] == pytest.approx(-grad, rel=1e-5, abs=1e-6)
    assert walls.torque([1.0, 1.0], [3.0, -2.0]) == [0.0, 0.0]  # outside every zone: silent


def test_walls_are_passive_and_stop_the_arm_before_the_joint_limit():
    """Arm + walls only (no controller, no push), q1 driven at -0.3 rad/s into its lower wall:
    kinetic energy + wall potential never grows, and q1 turns back above q_min."""
    walls = walls_2link()
    arm = walls.arm
    q_min = math.pi / 16

    def rhs(_t, y):
        q, dq = y[:2], y[2:]
        return [*dq, *arm.acceleration_t(tuple(q), tuple(dq), tuple(walls.torque(q, dq)), (0.0, 0.0))]

    y0 = [q_min + 0.06, 1.3, -0.3, 0.0]
    sol = solve_ivp(rhs, (0.0, 1.5), y0, rtol=1e-10, atol=1e-12, max_step=1e-3, dense_output=True)
    t = np.linspace(0.0, 1.5, 3001)
    y = sol.sol(t)
    energy = np.array([arm.energy(tuple(y[:2, k]), tuple(y[2:, k])) + walls.potential(y[:2, k])
                       for k in range(len(t))])
    assert np.all(np.diff(energy) <= 1e-9)
    assert energy[-1] < 0.9 * energy[0]  # the damper took energy out
    assert y[0].min() > q_min
    assert y[2, -1] > 0.0  # bounced back


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_sampled_closed_loop_is_stable_over_the_arms_inertia_along_the_safe_path(kind, safe_tables):
    """The stability argument (docs/rehab_safe.md, fmus/rehab_controller/stability.py) for the
    safe gains at the 1 ms macro step: the linearised sampled loop of the whole arm (joint
    space, M(q), the controller through J, the walls on their joints and link points) at nodes
    along the safe path, walls off and touched; and it is a real bound: k_s = 3000 is unstable."""
    arm, sc, table, _, _ = safe_tables[kind]
    p = safe_parameters(kind)
    k, lam, dt = p["k_s"] + 1.0, p["lambda"], 1e-3
    m_low, m_high = task_space_inertia_range(arm, table.r[::20])
    assert 0.1 < m_low < m_high < 50.0
    for m in np.geomspace(m_low, m_high, 5):  # continuous time, one task-space axis
        assert routh_hurwitz_stable(m, k, lam)
        assert routh_hurwitz_stable(m, k, lam, p["wall_obstacle_stiffness"], p["wall_obstacle_damping"])
    joint_wall = (p["wall_joint_stiffness"], p["wall_joint_damping"])
    obstacle_wall = (p["wall_obstacle_stiffness"], p["wall_obstacle_damping"])
    worst = 0.0
    for r in table.r[::40]:
        q = arm.ik_t(tuple(r))
        for walls in ({}, {"joint_wall": joint_wall, "obstacle_wall": obstacle_wall}):
            radius = sampled_spectral_radius_arm(arm, q, k, lam, dt, sc.limit_joints, **walls)
            worst = max(worst, radius)
    assert worst < 1.0
    q = arm.ik_t(tuple(table.r[0]))
    assert sampled_spectral_radius_arm(arm, q, 3001.0, lam, dt, sc.limit_joints) > 1.0


def test_actuators_saturate_at_tau_max_and_not_without_it():
    arm = make_arm("2link")
    q0 = [0.6, 1.2, 0.0]
    inputs = {"tau_q": [250.0, -40.0, 0.0], "F": [0.0, 0.0, 0.0]}
    limited = ArmPlant(arm, q0, [0.0, 0.0, 0.0], tau_max=[100.0, 100.0, 0.0])
    free = ArmPlant(arm, q0, [0.0, 0.0, 0.0])
    clipped = ArmPlant(arm, q0, [0.0, 0.0, 0.0])
    limited.step(0.0, 1e-3, inputs)
    free.step(0.0, 1e-3, inputs)
    assert limited.outputs(1e-3, inputs)["tau_applied"][:2] == [100.0, -40.0]
    assert free.outputs(1e-3, inputs)["tau_applied"][:2] == [250.0, -40.0]
    clipped.step(0.0, 1e-3, dict(inputs, tau_q=[100.0, -40.0, 0.0]))
    assert limited.q == clipped.q and limited.dq == clipped.dq
    assert free.dq != limited.dq
    with pytest.raises(ValueError, match="tau_max"):
        ArmPlant(arm, q0, [0.0, 0.0, 0.0], tau_max=[-1.0, 0.0])


# -- the thesis systems leave every mechanism off ----------------------------------------------------

NEW_CONTROLLER = ("min_turn_radius", "plan_obstacle_margin", "plan_joint_margin", "a_max", "F_ref",
                  "a_tangential_max", "lambda", "feedforward", "wall_joint_zone", "wall_joint_stiffness",
                  "wall_joint_damping", "wall_obstacle_zone", "wall_obstacle_stiffness",
                  "wall_obstacle_damping")


def test_thesis_systems_and_defaults_leave_the_safe_mechanisms_off():
    from fmus.arm_plant.fmu import arm_plant
    from fmus.rehab_controller.fmu import rehab_controller

    for kind in ("2link", "3link"):
        with (SYSTEMS / f"rehab_{kind}.toml").open("rb") as fh:
            source = tomllib.load(fh)
        assert not set(NEW_CONTROLLER) & set(source["components"]["rehab_controller"]["parameters"])
        assert "tau_max" not in source["components"]["arm_plant"]["parameters"]
    params = {v.name: (list(v.start) if isinstance(v.start, tuple) else v.start)
              for v in rehab_controller.VARIABLES if v.causality == "parameter"}
    model = rehab_controller.make_model(None, params)
    assert model.walls is None and not model.feedforward and model.lam == 1.0
    assert model.generator.damping_u is None and model.generator.max_acceleration == 0.0
    assert model.contour.table.period == pytest.approx(2 * math.pi)  # the thesis's path table
    plant_params = {v.name: v.start for v in arm_plant.VARIABLES if v.causality == "parameter"}
    assert list(plant_params["tau_max"]) == [0.0, 0.0, 0.0]
