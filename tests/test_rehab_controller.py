"""Tier 3 controller (spec section 5) and the controller unit's model, without FMUs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmus.rehab_common.arms import make_arm
from fmus.rehab_controller.analytic_contour import circle, line, skewed_circle
from fmus.rehab_controller.controller import (
    RobustController,
    WorkObserver,
    smooth_sign,
    tracking_errors,
)
from fmus.rehab_controller.model import RehabController


def test_smooth_sign_is_tanh_and_exact_sign_without_eps():
    assert smooth_sign(1e-4, 1e-4) == pytest.approx(math.tanh(1.0))
    assert smooth_sign(-0.3, 1e-4) == pytest.approx(-1.0)
    assert smooth_sign(0.0, 1e-4) == 0.0
    assert smooth_sign(0.0, 0.0) == 0  # sgn(0) = 0
    assert smooth_sign(-2.0, 0.0) == -1 and smooth_sign(3.0, 0.0) == 1


def test_tracking_errors_definitions():
    e1, e2 = tracking_errors([1.0, 2.0], [0.5, -0.5], [0.25, 2.5], [0.0, 1.0])
    assert e1 == [0.75, -0.5]
    assert e2 == [0.5 + 0.75, -1.5 - 0.5]


def test_auxiliary_control_closed_form_for_constant_error():
    """tau_a(t) = (k_s+1)(e_2 - e_2(t0)) + t [(k_s+1) e_2 + beta tanh(e_2/eps)], tau_a(t0) = 0."""
    ctl = RobustController(2, k_s=99.0, beta=1.5, eps=1e-4)
    e2_start = [0.01, -0.02]
    assert ctl.task_torque(e2_start, [0.0, 0.0]) == [0.0, 0.0]
    ctl.advance(1e-3, e2_start)
    e2 = [0.03, -0.001]
    for _ in range(499):
        ctl.advance(1e-3, e2)
    t = 0.5
    expected = [
        100.0 * (e - e0) + 1e-3 * (100.0 * e0 + 1.5 * math.tanh(e0 / 1e-4))
        + (t - 1e-3) * (100.0 * e + 1.5 * math.tanh(e / 1e-4))
        for e, e0 in zip(e2, e2_start, strict=True)
    ]
    force = [0.7, -2.0]
    got = ctl.task_torque(e2, force)
    assert got == pytest.approx([a - f for a, f in zip(expected, force, strict=True)], rel=1e-12)


def test_work_observer_is_exact_for_held_force():
    obs = WorkObserver()
    xs = [[0.0, 0.0], [0.1, 0.05], [0.3, -0.1], [0.2, 0.4]]
    forces = [[2.0, 1.0], [-1.0, 3.0], [0.5, 0.5], [9.0, 9.0]]
    expected = 0.0
    for k, (x, f) in enumerate(zip(xs, forces, strict=True)):
        if k:
            expected += np.dot(forces[k - 1], np.subtract(x, xs[k - 1]))
        assert obs.value(x) == pytest.approx(expected)
        obs.advance(x, f)


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_joint_torque_is_jacobian_transpose_of_task_torque(kind):
    """tau_q = J^T tau_bar: equal power tau_q . dq = tau_bar . (J dq) (the listing's J*taux is not)."""
    arm = make_arm(kind)
    rng = np.random.default_rng(3)
    contour = circle((0.6, 1.5), 1.0) if kind == "2link" else skewed_circle()
    model = RehabController(arm, contour, 0.1, (1.0, 100.0, 100.0), 99.0, 1.0)
    for _ in range(5):
        q = rng.uniform(0.3, 2.5, size=3)
        dq = rng.normal(size=3)
        force = rng.normal(size=3)
        out = model.outputs(0.0, {"q": list(q), "dq": list(dq), "F_meas": list(force)})
        n, dim = arm.n, arm.dim
        jac = arm.jacobian(q[:n])
        power_joint = np.dot(out["tau_q"][:n], dq[:n])
        power_task = np.dot(out["tau_bar"][:dim], jac @ dq[:n])
        assert power_joint == pytest.approx(power_task, rel=1e-10)
        # at t0 tau_a = 0: the controller only cancels the measured user force
        assert out["tau_bar"][:dim] == pytest.approx(list(-force[:dim]))


# -- closed loop with the plain arm dynamics ---------------------------------------------------

def rk4_arm(arm, q, dq, tau, force, dt, substeps=8):
    """The plant eq. (2.3) integrated here by RK4, independent of the arm_plant unit."""
    h = dt / substeps
    q, dq = np.array(q, float), np.array(dq, float)

    def f(qq, dd):
        return dd, np.array(arm.acceleration_t(tuple(qq), tuple(dd), tau, force))

    for _ in range(substeps):
        k1 = f(q, dq)
        k2 = f(q + h / 2 * k1[0], dq + h / 2 * k1[1])
        k3 = f(q + h / 2 * k2[0], dq + h / 2 * k2[1])
        k4 = f(q + h * k3[0], dq + h * k3[1])
        q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        dq = dq + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return q, dq


def closed_loop(arm, contour, q0, push, stop, dt=1e-3, **controller):
    """Patient (push in the Frenet frame) -> arm <- controller, Gauss-Seidel at step dt."""
    params = dict(mass=0.1, damping=(1.0, 1000.0, 1000.0), k_s=99.0, beta=1.0)
    params.update(controller)
    model = RehabController(arm, contour, **params)
    n, dim = arm.n, arm.dim
    q, dq = np.array(q0, float), np.zeros(n)
    pad = lambda v: list(v) + [0.0] * (3 - len(v))  # noqa: E731
    rows = []
    for k in range(int(round(stop / dt))):
        t = k * dt
        frame = model.outputs(t, {"q": pad(q), "dq": pad(dq), "F_meas": [0.0] * 3})
        axes = [frame["u"], frame["p"], frame["b"]]
        force = [sum(c * a[i] for c, a in zip(push, axes, strict=False)) for i in range(dim)]
        inputs = {"q": pad(q), "dq": pad(dq), "F_meas": pad(force)}
        out = model.outputs(t, inputs)
        rows.append((t, np.linalg.norm(out["e_1"]), np.linalg.norm(out["e_2"]), out["W"], out["W_d"],
                     out["V_d"], np.abs(out["tau_q"]).max(),
                     np.abs(np.subtract(out["e_2"], out["e_1"])).sum(), np.linalg.norm(force)))
        model.step(t, dt, inputs)
        q, dq = rk4_arm(arm, q, dq, tuple(out["tau_q"][:n]), tuple(force), dt)
    return np.array(rows), model


def test_errors_decay_with_the_two_one_second_poles():
    """No push, x_d at rest, tip started 5 cm off (de_1 = 0, so e_2(0) = e_1(0)).  tau_a' =
    (k_s+1) r + beta sgn(e_2) with r = de_2 + e_2: the controller drives r to ~0 within tens of
    ms (gain k_s+1 over the task-space inertia), after which e_2 = e_2(0) exp(-t) and e_1, which
    follows e_2 with a 1 s time constant, is e_1(0) (1 + t) exp(-t).  Checked within 3 % with
    beta = 0 (beta sgn(e_2) adds a drift of beta/(k_s+1) per component towards 0)."""
    arm = make_arm("2link")
    contour = line((1.6, 1.5), (1.0, 0.0))
    q0 = arm.ik_t((1.6 - 0.04, 1.5 + 0.03))
    rows, _ = closed_loop(arm, contour, q0, push=(0.0, 0.0), stop=2.01, beta=0.0)
    t, e1, e2 = rows[:, 0], rows[:, 1], rows[:, 2]
    assert e1[0] == pytest.approx(0.05, rel=1e-6) and e2[0] == pytest.approx(0.05, rel=1e-6)
    for when in (0.5, 1.0, 2.0):
        k = np.searchsorted(t, when - 1e-9)
        assert e2[k] / e2[0] == pytest.approx(math.exp(-when), rel=0.03)
        assert e1[k] / e1[0] == pytest.approx((1 + when) * math.exp(-when), rel=0.03)


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_pushed_robot_tracks_the_contour_and_stays_passive(kind):
    """The thesis's loop on an exact contour (no planner), a gentle push (0.5 N along the path), the
    tip started 5 cm off: e_1 shrinks after the transient, the
    torques stay bounded, and W(t) = int F^T dx dt never falls below -c_2 with
    c_2 = V_d(t0) + sup|F| int |de_1|_1 dt (2.45, 2.46), while W_d obeys (2.21)."""
    arm = make_arm(kind)
    if kind == "2link":
        contour = circle((1.0, 1.2), 0.5)
        start = contour.lookup(0.0).r
        q0 = arm.ik_t((start[0] - 0.04, start[1] + 0.03))
        push, k_s, beta = (0.5, 0.5), 99.0, 1.0
    else:
        contour = skewed_circle(center=(0.0, 0.0, 1.0), radius=1.0)
        start = contour.lookup(0.0).r
        q0 = arm.ik_t((start[0] - 0.04, start[1] + 0.03, start[2]))
        push, k_s, beta = (0.5, 0.25, 0.5), 149.0, 15.0
    rows, model = closed_loop(arm, contour, q0, push=push, stop=3.0, k_s=k_s, beta=beta,
                              damping=(1.0, 100.0, 100.0))
    t, e1 = rows[:, 0], rows[:, 1]
    late = t > 2.0
    assert e1[late].max() < 0.35 * e1[0]  # (1 + t) exp(-t) = 0.2 at 3 s, plus tracking lag
    assert np.isfinite(rows).all() and rows[:, 6].max() < 500.0
    gen = model.generator
    assert abs(gen.energy_residual()) < 1e-5 * gen.dissipated
    assert (rows[:, 4] >= -1e-12).all()  # W_d >= -V_d(t0) = 0
    work = rows[:, 3]
    assert work[-1] > 0.5  # the user pushed the robot along (0.5 N at ~0.5 m/s for 3 s)
    c2 = rows[0, 5] + rows[:, 8].max() * rows[:, 7].sum() * 1e-3
    assert work.min() >= -c2
    assert 0.0 < c2 < 1.0  # a finite bound of the size of the transient (de_1 is L1)


def test_controller_fmu_state_round_trip_restores_generator_and_integrals(tmp_path):
    """FMI get/set and (de)serialize FMU state on the built FMU: the hidden state (s, v_d, the
    integral of (2.36), the work observer) comes back exactly."""
    import shutil
    from pathlib import Path

    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from cosim.export.fmu_build import build_unit

    fmu = build_unit(Path(__file__).parents[1] / "fmus" / "rehab_controller", tmp_path)
    md = read_model_description(str(fmu))
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    vr = {v.name: v.valueReference for v in md.modelVariables}
    where = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=where, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="ctl")
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.exitInitializationMode()
        slave.setReal([vr["q[1]"], vr["q[2]"], vr["F_meas[1]"], vr["F_meas[2]"]],
                      [0.2, 1.3, 1.0, 2.0])
        t = 0.0
        for _ in range(100):
            slave.doStep(t, 1e-3)
            t += 1e-3
        state = slave.getFMUstate()
        blob = slave.serializeFMUstate(state)
        watched = [vr[n] for n in ("s", "v_d[1]", "tau_q[1]", "tau_q[2]", "W", "W_d", "D_d")]

        def advance(start):
            for k in range(50):
                slave.doStep(start + k * 1e-3, 1e-3)
            return slave.getReal(watched)

        first = advance(t)
        slave.setFMUstate(state)
        again = advance(t)
        slave.setFMUstate(slave.deSerializeFMUstate(blob))
        restored = advance(t)
        assert first == again == restored
        assert first[0] > 0.0 and first[5] > 0.0  # it moved: the state is not trivial
        slave.terminate()
    finally:
        slave.freeInstance()
        shutil.rmtree(where, ignore_errors=True)


def test_controller_runs_from_a_path_table_csv_like_from_its_own_plan(tmp_path):
    """``path_table`` = a CSV written by ``cosim plan -o``: the same desired trajectory as the
    table the controller plans from its parameters (to the CSV's precision)."""
    from fmus.rehab_common.fmu_parameters import arm_from_parameters, scenario_from_parameters
    from fmus.rehab_common.planner import planned_table
    from fmus.rehab_controller.fmu import rehab_controller

    params = {v.name: (list(v.start) if isinstance(v.start, tuple) else v.start)
              for v in rehab_controller.VARIABLES if v.causality == "parameter"}
    arm = arm_from_parameters(params)
    sc = scenario_from_parameters(params, arm)
    table = planned_table(arm, sc, s_end=params["plan_laps"] * sc.contour.period, ds=params["plan_ds"])
    csv = table.to_csv(tmp_path / "plan.csv")
    planned = rehab_controller.make_model(None, params)
    loaded = rehab_controller.make_model(None, dict(params, path_table=str(csv)))
    inputs = {"q": [0.2063, 1.2544, 0.0], "dq": [0.0, 0.0, 0.0], "F_meas": [0.0, 0.0, 0.0]}
    for k in range(400):
        a, b = planned.outputs(k * 1e-3, inputs), loaded.outputs(k * 1e-3, inputs)
        force = [2.0 * a["u"][i] + 2.0 * a["p"][i] for i in range(2)] + [0.0]
        inputs = dict(inputs, F_meas=force)
        planned.step(k * 1e-3, 1e-3, inputs)
        loaded.step(k * 1e-3, 1e-3, inputs)
    a, b = planned.outputs(0.4, inputs), loaded.outputs(0.4, inputs)
    assert a["s"] > 0.3
    assert b["s"] == pytest.approx(a["s"], abs=1e-8)
    assert b["x_d"] == pytest.approx(a["x_d"], abs=1e-8)
