"""arm_plant: the plain model against an independent integration, its physics, and the FMU."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmus.arm_plant.model import ArmPlant, ArmPlantError
from fmus.rehab_common.arms import make_arm

ROOT = Path(__file__).resolve().parents[1]
Q0 = {"2link": [0.20630075, 1.25443439, 0.0], "3link": [math.pi / 3, 5.3904, 1.9462]}
INPUTS = {
    "2link": {"tau_q": [1.5, -0.8, 99.0], "F": [2.0, -1.0, 99.0]},  # element 3 must be ignored
    "3link": {"tau_q": [0.7, 30.0, 1.5], "F": [2.0, 1.0, -0.5]},
}


def run_model(kind: str, inputs: dict, t_end: float, dt: float = 1e-3, **kw) -> ArmPlant:
    plant = ArmPlant(make_arm(kind), Q0[kind], [0.0, 0.0, 0.0], **kw)
    for i in range(round(t_end / dt)):
        plant.step(i * dt, dt, inputs)
    return plant


#: (integrator, max_substep): the default, and RK4 as the thesis systems had it before issue 16
SCHEMES = [("rk6", 1e-3), ("rk4", 2.5e-4)]


@pytest.mark.parametrize(("integrator", "max_substep"), SCHEMES)
@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_model_matches_an_independent_tight_integration(kind, integrator, max_substep):
    """Constant inputs for 1 s: the sub-steps vs DOP853 at rtol 1e-13 on M ddq = tau + J^T F - C dq - G,
    the port work integrated as an extra state W' = dq . tau + (J dq) . F."""
    arm = make_arm(kind)
    n = arm.n
    inputs = INPUTS[kind]
    tau, F = np.array(inputs["tau_q"][:n]), np.array(inputs["F"][: arm.dim])

    def rhs(t, y):
        q, dq = y[:n], y[n : 2 * n]
        rhs_q = tau + arm.jacobian(q).T @ F - arm.coriolis(q, dq) @ dq - arm.gravity(q)
        ddq = np.linalg.solve(arm.mass(q), rhs_q)
        return np.concatenate([dq, ddq, [dq @ tau + (arm.jacobian(q) @ dq) @ F]])

    sol = solve_ivp(rhs, (0, 1.0), np.concatenate([Q0[kind][:n], np.zeros(n), [0.0]]), method="DOP853",
                    rtol=1e-13, atol=1e-15)
    plant = run_model(kind, inputs, 1.0, integrator=integrator, max_substep=max_substep)
    assert np.allclose(plant.q, sol.y[:n, -1], atol=1e-8)
    assert np.allclose(plant.dq, sol.y[n : 2 * n, -1], atol=1e-7)
    assert np.ptp(sol.y[:n], axis=1).max() > 0.1  # it really moved
    # the work monitor: RK6's own quadrature of the stage powers (6th order), RK4's trapezoid (2nd)
    work_error = abs(plant.work_in - sol.y[-1, -1])
    assert work_error < (1e-9 if integrator == "rk6" else 1e-4) * abs(sol.y[-1, -1])


@pytest.mark.parametrize(("integrator", "max_substep"), SCHEMES)
@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_free_motion_conserves_energy_and_forced_motion_balances_it(kind, integrator, max_substep):
    scheme = {"integrator": integrator, "max_substep": max_substep}
    plant = ArmPlant(make_arm(kind), Q0[kind], [1.0, -1.5, 0.8], **scheme)
    zero = {"tau_q": [0.0] * 3, "F": [0.0] * 3}
    e0 = plant.outputs(0.0, zero)["energy"]
    for i in range(2000):
        plant.step(i * 1e-3, 1e-3, zero)
    e1 = plant.outputs(2.0, zero)["energy"]
    kinetic0 = 0.5 * np.array([1.0, -1.5, 0.8][: plant.arm.n]) @ plant.arm.mass(Q0[kind][: plant.arm.n]) @ \
        np.array([1.0, -1.5, 0.8][: plant.arm.n])
    assert abs(e1 - e0) / kinetic0 < 1e-9
    assert plant.work_in == 0.0
    forced = run_model(kind, INPUTS[kind], 1.0, **scheme)
    out = forced.outputs(1.0, INPUTS[kind])
    e_start = ArmPlant(make_arm(kind), Q0[kind], [0, 0, 0]).outputs(0.0, INPUTS[kind])["energy"]
    # energy gained = work done through tau_q and F (RK4: trapezoid monitor, O(h^2); RK6: its own
    # quadrature of the stage powers, O(h^6))
    rel = 1e-12 if integrator == "rk6" else 1e-5
    assert out["energy"] - e_start == pytest.approx(forced.work_in, rel=rel, abs=1e-6 * rel)


def test_2link_mode_uses_elements_1_and_2():
    plant = run_model("2link", INPUTS["2link"], 0.2)
    out = plant.outputs(0.2, INPUTS["2link"])
    for name in ("q", "dq", "x", "dx", "F_meas"):
        assert len(out[name]) == 3 and out[name][2] == 0.0
    assert out["F_meas"] == [2.0, -1.0, 0.0]
    assert np.allclose(out["x"][:2], plant.arm.fk(plant.q))
    assert np.allclose(out["dx"][:2], plant.arm.jacobian(plant.q) @ plant.dq)
    other = run_model("2link", {"tau_q": [1.5, -0.8, -5.0], "F": [2.0, -1.0, 7.0]}, 0.2)
    assert other.q == plant.q


def test_statics_gravity_compensation_and_force_balance():
    """tau_q = G(q) - J^T F holds the arm still; without it the 3-link arm's elbow falls."""
    arm = make_arm("3link")
    q0 = np.array(Q0["3link"])
    F = np.array([1.0, -2.0, 0.5])
    tau = arm.gravity(q0) - arm.jacobian(q0).T @ F
    plant = run_model("3link", {"tau_q": list(tau), "F": list(F)}, 0.5)
    assert np.allclose(plant.q, q0, atol=1e-12) and np.allclose(plant.dq, 0.0, atol=1e-12)
    falling = run_model("3link", {"tau_q": [0.0] * 3, "F": [0.0] * 3}, 0.3)
    assert arm.fk(falling.q)[2] < arm.fk(q0)[2] - 0.01


def test_substep_refinement_converges():
    rk4 = {"integrator": "rk4"}
    coarse = run_model("2link", INPUTS["2link"], 0.5, max_substep=1e-3, **rk4)
    fine = run_model("2link", INPUTS["2link"], 0.5, max_substep=1e-4, **rk4)
    thesis = run_model("2link", INPUTS["2link"], 0.5, max_substep=2.5e-4, **rk4)
    err_thesis = np.abs(np.subtract(thesis.q, fine.q)).max()
    err_coarse = np.abs(np.subtract(coarse.q, fine.q)).max()
    assert err_thesis < 1e-10
    assert err_thesis < err_coarse / 10  # RK4: 4x shorter steps, ~256x smaller error
    # RK6 at the default one sub-step per 1 ms: as close to the fine RK4 as RK4's 4 sub-steps are
    default = run_model("2link", INPUTS["2link"], 0.5)
    assert np.abs(np.subtract(default.q, fine.q)).max() <= err_thesis


def _rooted_trees(order: int) -> list[tuple]:
    """The rooted trees with ``order`` nodes, each the sorted tuple of its subtrees."""
    if order == 1:
        return [()]
    trees = set()

    def forests(nodes: int, largest: int):  # multisets of subtrees with ``nodes`` nodes in all
        if nodes == 0:
            yield ()
            return
        for size in range(min(nodes, largest), 0, -1):
            for tree in _rooted_trees(size):
                for rest in forests(nodes - size, size):
                    yield (tree, *rest)

    for forest in forests(order - 1, order - 1):
        trees.add(tuple(sorted(forest)))
    return sorted(trees)


def test_rk6_tableau_meets_the_order_conditions_to_order_6():
    """sum_i b_i Phi_i(t) = 1 / gamma(t) on every rooted tree t with up to 6 nodes (37 trees; Butcher's
    conditions, in exact rationals: the floats of the tableau are the nearest doubles), not at 7."""
    from fractions import Fraction

    from fmus.arm_plant import model

    stages = len(model._RK6_A)
    a = [[Fraction(0)] * stages for _ in range(stages)]
    for i, row in enumerate(model._RK6_A):
        for j, value in row:
            a[i][j] = Fraction(value).limit_denominator(1000)
    b = [Fraction(0)] * stages
    for j, value in model._RK6_B:
        b[j] = Fraction(value).limit_denominator(1000)

    def phi(tree):
        out = [Fraction(1)] * stages
        for sub in tree:
            inner = phi(sub)
            out = [out[i] * sum(a[i][j] * inner[j] for j in range(stages)) for i in range(stages)]
        return out

    def size(tree):
        return 1 + sum(size(sub) for sub in tree)

    def gamma(tree):
        return size(tree) * math.prod(gamma(sub) for sub in tree)

    def defect(tree):
        return sum(bi * p for bi, p in zip(b, phi(tree), strict=True)) - Fraction(1, gamma(tree))

    assert sum(len(_rooted_trees(k)) for k in range(1, 7)) == 37
    for k in range(1, 7):
        assert all(defect(t) == 0 for t in _rooted_trees(k)), k
    assert any(defect(t) != 0 for t in _rooted_trees(7))
    for i, row in enumerate(model._RK6_A):  # the floats are the rationals, rounded
        assert all(value == float(a[i][j]) for j, value in row)


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_rk6_is_sixth_order(kind):
    """Macro steps of 20 ms: halving RK6's sub-step cuts the error ~64x (2^6; RK4's would be 16x)."""
    def q_end(max_substep):
        return np.array(run_model(kind, INPUTS[kind], 0.4, dt=0.02, max_substep=max_substep).q)
    fine = q_end(0.02 / 16)
    err_1, err_2 = (np.abs(q_end(h) - fine).max() for h in (0.02, 0.01))
    assert err_1 > 1e-12  # resolved above rounding
    assert 40 < err_1 / err_2 < 100


@pytest.mark.parametrize("integrator", ["rk4", "rk6"])
@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_written_out_substeps_are_the_generic_ones_bit_for_bit(kind, integrator):
    """The written-out sub-steps (the arm's dynamics inlined) give the generic scheme's bits."""
    from fmus.arm_plant import model

    arm = make_arm(kind)
    n = arm.n
    written_out = model._SUBSTEPS[(integrator, n, arm.dim)]
    generic = model._GENERIC[integrator]
    rng = np.random.default_rng(16)
    for _ in range(300):
        q, dq = rng.uniform(-3.5, 3.5, n).tolist(), rng.uniform(-30.0, 30.0, n).tolist()
        tau, force = rng.uniform(-500.0, 500.0, n).tolist(), rng.uniform(-20.0, 20.0, n).tolist()
        substeps = int(rng.integers(1, 5))
        expected = generic(arm, q, dq, tau, force, 2.5e-4, substeps)
        assert written_out(arm, q, dq, tau, force, 2.5e-4, substeps) == expected


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_written_out_output_kinematics_and_energy_are_the_generic_ones_bit_for_bit(kind):
    """x, J dq and the energy of the outputs: the written-out form gives the arm methods' bits
    (signs of zeros included: the CSV shows them)."""
    from fmus.arm_plant import model

    arm = make_arm(kind)
    n = arm.n
    written_out = model._KINEMATICS_ENERGY[(n, arm.dim)]
    rng = np.random.default_rng(17)
    for k in range(500):
        q, dq = rng.uniform(-7.0, 7.0, n).tolist(), rng.uniform(-30.0, 30.0, n).tolist()
        dq[k % n] = (0.0, -0.0, dq[k % n])[k % 3]
        x, dx, energy = model._kinematics_energy_any(arm, q, dq)
        x2, dx2, energy2 = written_out(arm, q, dq)
        assert [repr(v) for v in (*x, *dx, energy)] == [repr(v) for v in (*x2, *dx2, energy2)]


@pytest.mark.parametrize("kind", ["2link", "3link"])
def test_tip_torques_are_the_jacobian_transpose_of_the_force(kind):
    arm = make_arm(kind)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, force = rng.uniform(-3.5, 3.5, arm.n), rng.uniform(-20.0, 20.0, arm.dim)
        assert np.allclose(arm.tip_torques_t(q.tolist(), force.tolist()), arm.jacobian(q).T @ force,
                           rtol=1e-13, atol=1e-13)


def test_outputs_are_the_arms_kinematics_and_energy():
    """The plant's outputs: fk, J dq and the energy through the arm's own (numpy) methods."""
    for kind in ("2link", "3link"):
        plant = run_model(kind, INPUTS[kind], 0.05)
        arm, out = plant.arm, plant.outputs(0.05, INPUTS[kind])
        n, dim = arm.n, arm.dim
        assert out["x"][:dim] == pytest.approx(arm.fk(plant.q), abs=1e-15)
        assert out["dx"][:dim] == pytest.approx(arm.jacobian(plant.q) @ np.array(plant.dq), abs=1e-13)
        dq = np.array(plant.dq)
        assert out["energy"] == pytest.approx(0.5 * dq @ arm.mass(plant.q) @ dq + arm.potential(plant.q),
                                              rel=1e-14)
        assert out["q"][n:] == out["x"][dim:] == [0.0] * (3 - n)
        assert out["F_meas"] == [*INPUTS[kind]["F"][:dim], *[0.0] * (3 - dim)]


def test_bad_values_are_named():
    with pytest.raises(ValueError):
        ArmPlant(make_arm("2link"), [0.1, 0.2], [0.0, 0.0], max_substep=0.0)
    with pytest.raises(ValueError, match="integrator must be one of.*'rk5'"):
        ArmPlant(make_arm("2link"), [0.1, 0.2], [0.0, 0.0], integrator="rk5")
    plant = ArmPlant(make_arm("2link"), [0.1, 0.2], [0.0, 0.0])
    with pytest.raises(ArmPlantError, match="non-finite"):
        plant.step(0.0, 1e-3, {"tau_q": [math.inf, 0.0, 0.0], "F": [0.0] * 3})


# -- the FMU -----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm_plant_fmu() -> Path:
    fmu_build = pytest.importorskip("cosim.export.fmu_build")
    return fmu_build.build_unit(ROOT / "fmus" / "arm_plant", ROOT / "build" / "fmus")


@pytest.mark.parametrize(("kind", "integrator"), [("2link", "rk6"), ("3link", "rk6"), ("3link", "rk4")])
def test_fmu_in_fmpy_matches_the_plain_model(kind, integrator, arm_plant_fmu):
    from fmpy import read_model_description, simulate_fmu

    inputs = INPUTS[kind]
    declared = {v.name: v for v in read_model_description(str(arm_plant_fmu)).modelVariables}

    def item(name, value):
        return next(int(i.value) for i in declared[name].declaredType.items if i.name == value)

    scheme = {"integrator": integrator, "max_substep": dict(SCHEMES)[integrator]}
    start = {"arm": item("arm", kind), "integrator": item("integrator", integrator),
             "max_substep": scheme["max_substep"]}
    for i in range(3):
        start[f"q0[{i + 1}]"] = Q0[kind][i]
        start[f"tau_q[{i + 1}]"] = inputs["tau_q"][i]
        start[f"F[{i + 1}]"] = inputs["F"][i]
    names = [f"{v}[{i}]" for v in ("q", "dq", "x", "F_meas") for i in (1, 2, 3)] + ["energy", "work_in"]
    result = simulate_fmu(str(arm_plant_fmu), start_time=0.0, stop_time=0.3, output_interval=1e-3,
                          start_values=start, output=names)
    assert result["time"][-1] == pytest.approx(0.3)
    plant = run_model(kind, inputs, 0.3, **scheme)
    out = plant.outputs(0.3, inputs)
    assert result["work_in"][-1] == pytest.approx(out["work_in"], rel=1e-12)
    for i in range(3):
        assert result[f"q[{i + 1}]"][-1] == pytest.approx(out["q"][i], abs=1e-12)
        assert result[f"dq[{i + 1}]"][-1] == pytest.approx(out["dq"][i], abs=1e-12)
        assert result[f"x[{i + 1}]"][-1] == pytest.approx(out["x"][i], abs=1e-12)
        assert result[f"F_meas[{i + 1}]"][-1] == pytest.approx(out["F_meas"][i], abs=1e-12)
    assert result["energy"][-1] == pytest.approx(out["energy"], rel=1e-12)
    # the start of the run is the parameter q0 (initialization mode outputs)
    assert result["q[1]"][0] == pytest.approx(Q0[kind][0])
