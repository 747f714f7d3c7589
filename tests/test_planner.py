"""Tier-1 planner (spec rehab.md section 3): measures, grad Psi, the planned contour, the path table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.rehab_common.arms import make_arm
from fmus.rehab_common.path_table import PathTable, frenet
from fmus.rehab_common.planner import (
    MeasureField,
    PlanningError,
    clearance,
    grad_Psi,
    measures,
    nominal_measures,
    plan,
    planned_table,
)
from fmus.rehab_common.scenarios import (
    ContourError,
    ExpressionContour,
    Obstacle,
    TableContour,
    parse_contour,
    scenario,
)

ARMS = ["2link", "3link"]


@pytest.fixture(scope="module")
def tables() -> dict[str, PathTable]:
    """Two laps of each spec scenario (planned once for the module)."""
    out = {}
    for kind in ARMS:
        out[kind] = plan(make_arm(kind), scenario(kind))
    return out


def points_near_contour(kind: str, count: int, rng) -> list[np.ndarray]:
    arm, sc = make_arm(kind), scenario(kind)
    out = []
    while len(out) < count:
        s = rng.uniform(0, 2 * math.pi)
        r = np.array(sc.contour.point(s)) + rng.normal(scale=0.1, size=arm.dim)
        if abs(arm._ik_cos(r)) < 0.95:
            out.append(r)
    return out


@pytest.mark.parametrize("kind", ARMS)
def test_grad_Psi_against_finite_differences_of_Psi(kind):
    arm, sc = make_arm(kind), scenario(kind)
    field = MeasureField(arm, sc)
    rng = np.random.default_rng(3)
    checked = 0
    for r in points_near_contour(kind, 60, rng):
        psi1, psi2, psi3, value = field.measures(r)
        if -sc.gamma[1] * psi1 * psi2 * psi3 > 20:  # deep in the negative region: steep, skip
            continue
        g = field.grad_Psi(r)
        h = 1e-6
        g_fd = np.array([
            (field.measures(r + h * e)[3] - field.measures(r - h * e)[3]) / (2 * h) for e in np.eye(arm.dim)
        ])
        assert np.allclose(g, g_fd, rtol=1e-5, atol=1e-9 * max(1.0, value)), (r, g, g_fd)
        checked += 1
    assert checked > 30
    # the written-out fast path is the generic computation
    for r in points_near_contour(kind, 50, rng):
        fast, ref = field.evaluate(r), field.evaluate_reference(r)
        assert np.allclose(fast[:4], ref[:4], rtol=1e-12)
        assert np.allclose(fast[4], ref[4], rtol=1e-9, atol=1e-300)
    # the module-level helpers agree with the field
    r = points_near_contour(kind, 1, rng)[0]
    assert np.allclose(grad_Psi(arm, sc, r), field.grad_Psi(r))
    assert measures(arm, sc, r) == field.measures(r)


def test_measures_match_their_definitions():
    """psi1 = det(J J^T), psi2 and psi3 from the spec's products at a hand-checked point."""
    arm, sc = make_arm("2link"), scenario("2link")
    r = np.array([1.6, 1.5])
    q = arm.ik(r)
    J = arm.jacobian(q)
    psi1, psi2, psi3, value = measures(arm, sc, r)
    assert psi1 == pytest.approx(np.linalg.det(J @ J.T), rel=1e-12)
    qmin, qmax = math.pi / 16, 2 * math.pi
    expected2 = (1 * (1 - q[0] / qmax) * (q[0] / qmin - 1)) * (4 * (1 - q[1] / qmax) * (q[1] / qmin - 1))
    assert psi2 == pytest.approx(expected2, rel=1e-12)
    O, R = np.array([-0.5, 1.65]), 0.5
    elbow = np.array([1.5 * math.cos(q[0]), 1.5 * math.sin(q[0])])
    expected3 = (np.sum((elbow - O) ** 2) - R**2) * (np.sum((r - O) ** 2) - R**2)
    assert psi3 == pytest.approx(expected3, rel=1e-12)
    assert value == pytest.approx(0.1 * math.exp(-0.5 * psi1 * psi2 * psi3), rel=1e-12)


@pytest.mark.parametrize("kind", ARMS)
def test_guard_keeps_Psi_finite_where_the_product_is_negative(kind):
    """On the nominal contour psi3 < 0 (it passes through the obstacle): no overflow, no NaN."""
    arm, sc = make_arm(kind), scenario(kind)
    field = MeasureField(arm, sc)
    s = np.linspace(0, 2 * math.pi, 721)
    nominal = nominal_measures(arm, sc, s)
    assert np.all(np.isfinite(nominal))
    product = nominal[:, 0] * nominal[:, 1] * nominal[:, 2]
    assert product.min() < 0
    for si in s[product < 0][::10]:
        values = field.evaluate(sc.contour.point(si))
        assert all(math.isfinite(v) for v in values[:4])
        assert all(math.isfinite(v) for v in values[4])


@pytest.mark.parametrize("kind", ARMS)
def test_planned_contour_keeps_measures_positive_while_nominal_psi3_goes_negative(kind, tables):
    arm, sc = make_arm(kind), scenario(kind)
    table = tables[kind]
    # every node of both laps
    assert table.psi[:, :3].min() > 0, table.psi[:, :3].min(axis=0)
    nominal = nominal_measures(arm, sc, np.linspace(0, 2 * math.pi, 1441))
    assert nominal[:, 2].min() < 0  # the nominal contour passes through the obstacle
    # the stored measures are those of the stored contour
    for i in range(0, len(table.s), 997):
        assert np.allclose(table.psi[i], measures(arm, sc, table.r[i]), rtol=1e-12)
    # it rejoins the nominal contour away from the obstacle/limits: somewhere within 1 mm
    distance = [
        np.linalg.norm(table.r[i] - np.array(sc.contour.point(table.s[i])))
        for i in range(0, len(table.s), 50)
    ]
    assert min(distance[len(distance) // 2:]) < 1e-3
    assert max(distance) > 0.1  # and it really veers off it


@pytest.mark.parametrize("kind", ARMS)
def test_obstacle_clearance_of_every_link_end_point(kind, tables):
    arm, sc = make_arm(kind), scenario(kind)
    table = tables[kind]
    worst = min(clearance(arm, sc, arm.ik_t(table.r[i])) for i in range(0, len(table.s), 4))
    assert worst > 0.01, f"closest link end point {worst:.4f} m from the obstacle surface"
    # while the nominal contour's tip enters it
    nominal = min(
        clearance(arm, sc, arm.ik_t(sc.contour.point(s))) for s in np.linspace(0, 2 * math.pi, 721)
    )
    assert nominal < 0


def test_planning_is_accurate(tables):
    """Tangents converge (spec: ~1e-5 at ds = 2.5e-4).  How long planning takes is a figure of
    benchmarks/timing_figures.py, not an assertion: a loaded machine gives any time."""
    arm, sc = make_arm("2link"), scenario("2link")
    fine = plan(arm, sc, s_end=2 * math.pi + 0.1, ds=1.25e-4)
    s = np.linspace(0, 2 * math.pi, 4001)
    u = np.array([tables["2link"].lookup(x).u for x in s])
    u_fine = np.array([fine.lookup(x).u for x in s])
    assert np.abs(u - u_fine).max() < 1e-4


def test_2link_sharp_turns_as_the_spec_describes(tables):
    """Spec: ~167 deg within 3 mm near s = 4.50 + 2 pi k, |r'| ~ 0.006, curvature ~ 3e4 1/m."""
    table = tables["2link"]
    frames = table.frames()
    for k in (0, 1):
        window = (table.s > 4.2 + 2 * math.pi * k) & (table.s < 4.8 + 2 * math.pi * k)
        i = np.flatnonzero(window)[np.argmin(frames["speed"][window])]
        assert table.s[i] == pytest.approx(4.50 + 2 * math.pi * k, abs=0.02)
        assert 0.003 < frames["speed"][i] < 0.01
        assert 1e4 < abs(frames["kappa"][i]) < 1e5
        arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(table.r[window], axis=0), axis=1))])
        j = i - np.flatnonzero(window)[0]
        near = (arc > arc[j] - 1.5e-3) & (arc < arc[j] + 1.5e-3)
        u = frames["u"][window][near]
        turn = math.degrees(math.acos(np.clip(u[0] @ u[-1], -1, 1)))
        assert 150 < turn < 180


def test_generator_lookups_are_lookups_bit_for_bit(tables):
    """frame_values, tangent and measures: parts of lookup(s), the same bits (also past the
    end, where the table repeats its last lap, and before the start, where it clamps)."""
    rng = np.random.default_rng(16)
    for table in tables.values():
        for s in [-0.5, 0.0, table.s_end, *rng.uniform(0.0, 1.5 * table.s_end, 400)]:
            pt = table.lookup(s)
            r, speed, u, p, b, kappa, tau, dspeed = table.frame_values(s)
            assert (r, speed, u, p, kappa, tau) == (pt.r, pt.speed, pt.u, pt.p, pt.kappa, pt.tau)
            assert b == (pt.b if pt.b is not None else ())
            assert dspeed == sum(a * c for a, c in zip(pt.u, pt.ddr, strict=True))
            assert table.tangent(s) == (pt.u, pt.speed)
            assert table.measures(s) == (pt.psi1, pt.psi2, pt.psi3, pt.Psi)


def test_lookup_derivatives_are_consistent(tables):
    """Finite differences of lookup(s).r, .dr, .ddr give .dr, .ddr, .dddr (smooth interpolation)."""
    for table in tables.values():
        h = 1e-5
        for s in np.linspace(0.3, table.s_end - 0.3, 37):
            a, b, c = table.lookup(s - h), table.lookup(s), table.lookup(s + h)
            scale = 1.0 + np.abs(b.ddr).max()
            assert np.allclose((np.array(c.r) - a.r) / (2 * h), b.dr, atol=1e-6 * scale)
            assert np.allclose((np.array(c.dr) - a.dr) / (2 * h), b.ddr, atol=1e-4 * scale)
            scale3 = 1.0 + np.abs(b.dddr).max()
            assert np.allclose((np.array(c.ddr) - a.ddr) / (2 * h), b.dddr, rtol=1e-2, atol=1e-2 * scale3)
        # at the nodes lookup returns the stored values
        i = len(table.s) // 3
        node = table.lookup(table.s[i])
        assert np.allclose(node.r, table.r[i], atol=1e-13)
        assert np.allclose(node.dr, table.dr[i], atol=1e-12)


@pytest.mark.parametrize("kind", ARMS)
def test_frenet_frame_of_the_table_is_orthonormal(kind, tables):
    table = tables[kind]
    for s in np.linspace(0, table.s_end, 101):
        pt = table.lookup(s)
        u, p = np.array(pt.u), np.array(pt.p)
        assert u @ u == pytest.approx(1.0) and p @ p == pytest.approx(1.0)
        assert abs(u @ p) < 1e-12
        assert np.allclose(u, np.array(pt.dr) / pt.speed)
        if kind == "2link":
            assert pt.b is None and pt.tau == 0.0
            assert np.allclose(p, [-u[1], u[0]])
        else:
            assert np.allclose(pt.b, np.cross(u, p))


def test_frenet_formulas_on_a_helix():
    """Helix (a cos s, a sin s, c s): kappa = a/(a^2+c^2), tau = c/(a^2+c^2), exact r' samples."""
    a, c, ds = 0.8, 0.3, 1e-3
    s = np.arange(0, 7.0, ds)
    r = np.c_[a * np.cos(s), a * np.sin(s), c * s]
    dr = np.c_[-a * np.sin(s), a * np.cos(s), np.full_like(s, c)]
    table = PathTable.from_samples(ds, r, dr, np.ones((len(s), 4)), period=2 * math.pi)
    for x in (0.5, 2.0, 3.3333, 6.0):
        pt = table.lookup(x)
        assert pt.kappa == pytest.approx(a / (a * a + c * c), rel=1e-6)
        assert pt.tau == pytest.approx(c / (a * a + c * c), rel=1e-5)
        assert np.allclose(pt.p, [-math.cos(x), -math.sin(x), 0.0], atol=1e-6)  # towards the axis
        assert np.allclose(pt.r, [a * math.cos(x), a * math.sin(x), c * x], atol=1e-12)
    # planar: signed curvature, clockwise circle has kappa = -1/R
    u, p, b, kappa, tau, speed = frenet((0.0, -2.0), (-2.0, 0.0), (0.0, 2.0))
    assert kappa == pytest.approx(-0.5) and b is None and p == pytest.approx((2.0 / 2.0, 0.0))


def test_past_the_end_the_table_repeats_its_last_lap(tables):
    table = tables["2link"]
    assert table.periodic_mismatch < 1e-8
    for x in (0.1, 1.7, 4.5, 6.0):
        later = table.lookup(table.s_end + x)
        same = table.lookup(table.lap_start + x)
        assert np.allclose(later.r, same.r, atol=1e-12) and later.s == table.s_end + x
        assert later.kappa == pytest.approx(same.kappa, rel=1e-6)
    # continuous across the seam
    before, after = table.lookup(table.s_end - 1e-7), table.lookup(table.s_end + 1e-7)
    assert np.allclose(before.r, after.r, atol=1e-8)
    assert np.allclose(before.u, after.u, atol=1e-6)
    # three laps and more: still on the periodic path
    assert np.allclose(table.lookup(5 * 2 * math.pi + 1.0).r, table.lookup(2 * math.pi + 1.0).r, atol=1e-8)
    assert table.lookup(-1.0).r == table.lookup(0.0).r


def test_csv_round_trip(tmp_path):
    table = plan(make_arm("3link"), scenario("3link"), s_end=2 * math.pi + 0.1, ds=1e-3)
    path = table.to_csv(tmp_path / "table.csv")
    back = PathTable.from_csv(path)
    assert back.dim == 3 and back.period == table.period and back.ds == table.ds
    for s in (0.0, 1.234, 6.0, 20.0):
        a, b = table.lookup(s), back.lookup(s)
        assert np.allclose(a.r, b.r, atol=1e-15) and np.allclose(a.dddr, b.dddr, rtol=1e-12)
    with open(path) as fh:
        fh.readline()
        header = fh.readline().strip().split(",")
    for name in ("s", "r_x", "dr_z", "dddr_y", "u_x", "p_z", "b_z", "kappa", "tau", "psi1", "psi3", "Psi"):
        assert name in header


def test_planned_table_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HAPTIC_COSIM_CACHE", str(tmp_path))
    arm = make_arm("2link")
    sc = scenario("2link").with_changes(contour=ExpressionContour(["0.6 + 0.9*cos(s)", "1.5 + 0.9*sin(s)"]))
    first = planned_table(arm, sc, s_end=2 * math.pi + 0.01, ds=1e-3)
    assert len(list(tmp_path.glob("2link_*.npz"))) == 1
    # the second call reads the cache: it plans nothing (a wall-time bound would fail under load)
    import fmus.rehab_common.planner as planner_module

    with monkeypatch.context() as patched:
        patched.setattr(planner_module, "plan", lambda *a, **k: pytest.fail("planned again"))
        second = planned_table(arm, sc, s_end=2 * math.pi + 0.01, ds=1e-3)
    assert np.array_equal(first.r, second.r)
    other = planned_table(arm, sc.with_changes(gamma=(0.1, 0.5, 4.0, 5.0)), s_end=2 * math.pi + 0.01, ds=1e-3)
    assert not np.array_equal(first.r, other.r)
    assert len(list(tmp_path.glob("2link_*.npz"))) == 2


def test_contours_from_expressions_and_tables():
    circle = parse_contour("0.6 + cos(s); 1.5 + sin(s)")
    assert circle.dim == 2 and circle.period == pytest.approx(2 * math.pi)
    assert circle.tangent(0.7) == pytest.approx((-math.sin(0.7), math.cos(0.7)), abs=1e-9)
    t = np.linspace(0, 2 * math.pi, 73)[:-1]
    table = parse_contour("points: " + "; ".join(f"{math.cos(a)},{math.sin(a)},1" for a in t))
    assert isinstance(table, TableContour) and table.dim == 3
    assert table.period == pytest.approx(2 * math.pi, rel=1e-3)  # chord length ~ arc length
    for s in np.linspace(0, 12, 25):
        p = np.array(table.point(s))
        assert np.hypot(p[0], p[1]) == pytest.approx(1.0, abs=1e-5) and p[2] == pytest.approx(1.0)
        assert np.linalg.norm(table.tangent(s)) == pytest.approx(1.0, abs=1e-3)
    for bad in ("cos(s); __import__('os')", "cos(s", "cos(s); sin(s); s; s", "points: 1,2; 3,4",
                "cos(s); [c.__class__ for c in (1,)][0]"):
        with pytest.raises(ContourError):
            parse_contour(bad)


def test_planning_a_table_contour_and_leaving_the_workspace(tmp_path):
    arm = make_arm("2link")
    t = np.linspace(0, 2 * math.pi, 61)[:-1]
    csv = tmp_path / "ellipse.csv"
    csv.write_text("x,y\n" + "\n".join(f"{0.6 + 1.1 * math.cos(a)},{1.5 + 0.8 * math.sin(a)}" for a in t))
    contour = parse_contour(f"file: {csv}")
    sc = scenario("2link").with_changes(contour=contour, x_d0=contour.point(0.0))
    table = plan(arm, sc, s_end=contour.period + 0.01, ds=1e-3)
    assert table.psi[:, :3].min() > 0
    far = scenario("2link").with_changes(
        contour=ExpressionContour(["3*cos(s)", "3*sin(s)"]),
        x_d0=(2.6, 0.0),
        obstacles=(Obstacle((9.0, 9.0), 0.1),),
    )
    with pytest.raises(PlanningError):
        plan(arm, far, s_end=7.0, ds=1e-3)


def test_fmu_parameters_reproduce_the_spec_scenarios():
    """The shared FMU parameters (defaults / scenario_parameter_values) give the spec's scenarios."""
    from fmus.rehab_common.fmu_parameters import (
        ARM_VARS,
        PLANNER_VARS,
        arm_from_parameters,
        scenario_from_parameters,
        scenario_parameter_values,
    )

    defaults = {v.name: (list(v.start) if v.size else v.start) for v in ARM_VARS + PLANNER_VARS}
    arm2 = arm_from_parameters(defaults)
    assert repr(arm2) == repr(make_arm("2link"))
    assert scenario_from_parameters(defaults, arm2).planning_key() == scenario("2link").planning_key()
    three = dict(defaults, arm="3link")
    for scalar, value in scenario_parameter_values(scenario("3link")).items():
        name, index = scalar.rstrip("]").split("[") if "[" in scalar else (scalar, None)
        if index is None:
            three[name] = value
        else:
            three[name] = list(three[name])
            three[name][int(index) - 1] = value
    arm3 = arm_from_parameters(three)
    assert repr(arm3) == repr(make_arm("3link"))
    assert scenario_from_parameters(three, arm3).planning_key() == scenario("3link").planning_key()
    with pytest.raises(ValueError):
        arm_from_parameters(dict(defaults, arm="4link"))
    with pytest.raises(ValueError):  # a 3-D contour for the planar arm
        scenario_from_parameters(dict(defaults, contour="cos(s); sin(s); 1"), arm2)
    no_obstacle = scenario_from_parameters(dict(defaults, obstacle_radius=0.0), arm2)
    assert no_obstacle.obstacles == ()


def test_deepcopy_of_a_model_shares_the_read_only_table():
    """FMU get/set state deep-copies the model: the (large, read-only) table must not be copied."""
    import copy

    table = plan(make_arm("2link"), scenario("2link"), s_end=2 * math.pi + 0.01, ds=1e-3)
    holder = {"table": table, "s": 1.0}
    clone = copy.deepcopy(holder)
    assert clone["table"] is table and clone is not holder
    import pickle

    back = pickle.loads(pickle.dumps(holder))["table"]
    assert back is not table and back.lookup(3.3) == table.lookup(3.3)


def test_path_table_does_not_import_the_planner():
    """One direction (issue 13 item 5): planner imports path_table, path_table imports neither
    planner nor anything that imports it (the shared records live in path_table)."""
    import ast
    from pathlib import Path

    import fmus.rehab_common.path_table as module

    tree = ast.parse(Path(module.__file__).read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    imported |= {a.name for node in ast.walk(tree) if isinstance(node, ast.Import) for a in node.names}
    assert not any(name and name.split(".")[-1] == "planner" for name in imported)


@pytest.mark.parametrize("arm_name", ARMS)
def test_values_q_are_the_values_of_measures_q_bit_for_bit(arm_name: str) -> None:
    """The controller's psi outputs come from values_q (no gradients): the very numbers of measures_q,
    inside and outside the joint limits and the obstacles."""
    arm, sc = make_arm(arm_name), scenario(arm_name)
    field = MeasureField(arm, sc)
    rng = np.random.default_rng(16)
    for q in rng.uniform(-4.0, 4.0, size=(500, arm.n)).tolist():
        assert field.values_q(q) == field.measures_q(q)[:3]
