"""FMU shell of the rehab controller (tier 2 generator + tier 3 controller); equations elsewhere.

The planned path table travels as parameters: ``make_model`` plans it from the
scenario parameters (``PLANNER_VARS``) at initialization, with a disk cache
(see ``rehab_common.path_table``), or loads the CSV named by ``path_table``.
So an SSP alone runs it, in any FMI host.
"""

from __future__ import annotations

from typing import Any

from ..rehab_common.fmu_parameters import (
    ARM_VARS,
    PLANNER_VARS,
    SAFE_PATH_VARS,
    arm_from_parameters,
    scenario_from_parameters,
)
from ..rehab_common.path_smoothing import safe_table
from ..rehab_common.path_table import PathTable
from ..rehab_common.planner import MeasureField, planned_table, points_clearance
from ..shell import ShellSlave, UnitStepError, Var, enumeration_parameter
from .model import RehabController
from .walls import ProtectiveWalls

_MEASURED = ("q", "dq")
_ALL_IN = ("q", "dq", "F_meas")


class rehab_controller(ShellSlave):
    description = (
        "Passive resistance therapy robot: tier 2 desired trajectory generator (virtual mass on the "
        "planned path, constrained or full mode) and tier 3 robust controller; plans its path table "
        "from its parameters; outputs the passivity observer W and the energy balance (2.21)"
    )
    VARIABLES = (
        Var("q", "input", "rad", "measured joint angles (2-link: elements 1, 2)", size=3),
        Var("dq", "input", "rad/s", "measured joint velocities", size=3),
        Var("F_meas", "input", "N", "measured user force at the tip, inertial frame", size=3),
        # tier 2
        Var("s", "output", "1", "path parameter of the desired point on the planned contour"),
        Var("lap", "output", "1", "lap of the planned contour the desired point is on (0 = first)"),
        Var("v_d", "output", "m/s", "desired velocity in Frenet components (u, p, b)", size=3),
        Var("x_d", "output", "m", "desired tip position", size=3),
        Var("dx_d", "output", "m/s", "desired tip velocity", size=3),
        Var("u", "output", "1", "unit tangent of the planned contour at s", size=3),
        Var("p", "output", "1", "unit normal (planar: u rotated +90 deg)", size=3),
        Var("b", "output", "1", "unit binormal (planar: e_z)", size=3),
        Var("kappa", "output", "1/m", "curvature at s (signed in the plane)"),
        Var("psi1_d", "output", "1", "planned contour at s: singularity measure det(J J^T)"),
        Var("psi2_d", "output", "1", "planned contour at s: joint-limit measure"),
        Var("psi3_d", "output", "1", "planned contour at s: obstacle measure"),
        # tier 3
        Var("e_1", "output", "m", "tracking error x_d - x", size=3, depends_on=("q",)),
        Var("e_2", "output", "m/s", "filtered error de_1 + e_1", size=3, depends_on=_MEASURED),
        Var("tau_bar", "output", "N", "task-space control force -F_meas + tau_a", size=3,
            depends_on=_ALL_IN),
        Var("tau_q", "output", "N.m", "joint torques J^T tau_bar", size=3, depends_on=_ALL_IN),
        # passivity observer and the actual arm's measures
        Var("W", "output", "J", "work of the user on the robot, int F^T dx dt (2.26)", depends_on=("q",)),
        Var("W_d", "output", "J", "generator: int F^T dx_d dt (2.21 left side)"),
        Var("V_d", "output", "J", "generator: kinetic energy m_d/2 |v_d|^2"),
        Var("D_d", "output", "J", "generator: dissipated energy int v_d^T B v_d dt "
            "(the residual W_d - (V_d - V_d(t0)) - D_d of (2.21) is zero up to integration error)"),
        Var("psi1", "output", "1", "actual arm: singularity measure det(J J^T) of q", depends_on=("q",)),
        Var("psi2", "output", "1", "actual arm: joint-limit measure of q", depends_on=("q",)),
        Var("psi3", "output", "1", "actual arm: obstacle measure of q", depends_on=("q",)),
        Var("clearance", "output", "m",
            "actual arm: smallest distance of a link end point to the obstacle surface (< 0: inside; "
            "1e6 without obstacle)",
            depends_on=("q",)),
        # parameters
        *ARM_VARS,
        *PLANNER_VARS,
        *SAFE_PATH_VARS,
        enumeration_parameter("mode", (
            ("constrained", "x_d on the path, thesis 2.17"),
            ("full", "anisotropic mass-damper; drifts off the path under a sideways push"),
        ), "generator mode", "constrained"),
        Var("m_d", "parameter", "kg", "virtual mass of the generator", start=0.1),
        Var("B", "parameter", "N.s/m", "damping B_u, B_p, B_b in the Frenet frame (2-link: 1, 2)",
            start=(1.0, 1000.0, 1000.0), size=3, variability="tunable", minimum=0.0, maximum=1e5),
        Var("a_max", "parameter", "m/s2",
            "curvature speed limit: v_d1 <= sqrt(a_max/|kappa|), braking ahead (0 = off, thesis)",
            start=0.0),
        Var("F_ref", "parameter", "N",
            "curvature speed limit: B_u(s) = max(B_u, F_ref/v_lim(s)), the push it is designed for",
            start=2.0),
        Var("a_tangential_max", "parameter", "m/s2",
            "largest tangential acceleration |dv_d1/dt| of the virtual mass, what the arm can follow "
            "(0 = off, thesis); a limited braking is paid from the energy dissipated so far (passive)",
            start=0.0),
        Var("k_s", "parameter", "1", "control gain k_s of (2.36)", start=99.0, variability="tunable",
            minimum=0.0, maximum=1e4),
        Var("lambda", "parameter", "1/s", "e_2 = de_1 + lambda e_1 (thesis: 1)", start=1.0,
            variability="tunable", minimum=1e-3, maximum=1e3),
        Var("feedforward", "parameter", "1",
            "add the model-based torque of the desired motion, M J^-1 (a_d - dJ dq) + C dq + G (thesis: off)",
            start=False, type="Boolean"),
        Var("wall_joint_zone", "parameter", "rad",
            "joint-limit wall: acts within this distance of a limit (0 = off, thesis)", start=0.0),
        Var("wall_joint_stiffness", "parameter", "N.m/rad", "joint-limit wall spring", start=0.0),
        Var("wall_joint_damping", "parameter", "N.m.s/rad", "joint-limit wall damper (at full depth)",
            start=0.0),
        Var("wall_obstacle_zone", "parameter", "m",
            "obstacle wall: acts on a link end point within this distance of the surface (0 = off)",
            start=0.0),
        Var("wall_obstacle_stiffness", "parameter", "N/m", "obstacle wall spring", start=0.0),
        Var("wall_obstacle_damping", "parameter", "N.s/m", "obstacle wall damper (at full depth)", start=0.0),
        Var("beta", "parameter", "1", "beta1 + beta2 of (2.36)", start=1.0, variability="tunable",
            minimum=0.0, maximum=1e3),
        Var("eps", "parameter", "m/s", "sgn(e_2) -> tanh(e_2/eps); 0 = discontinuous sign", start=1e-4),
        Var("s0", "parameter", "1", "initial path parameter s(0)", start=0.0),
        Var("max_turn", "parameter", "rad", "generator sub-step: largest turn of the Frenet frame",
            start=0.02),
        Var("max_ds", "parameter", "1", "generator sub-step: largest advance in s", start=0.01),
        Var("max_stretch", "parameter", "1",
            "generator sub-step: largest relative change of |r_d'(s)|", start=0.01),
    )

    def make_model(self, params: dict[str, Any]) -> RehabController:
        arm = arm_from_parameters(params)
        scenario = scenario_from_parameters(params, arm)
        # the state pickles the table as this recipe, not its megabytes of samples
        table = path_table_of(params).with_recipe(path_table_of, dict(params))
        arm_measures = ArmMeasures(params)
        return _CheckedController(
            arm, table,
            mass=params["m_d"], damping=params["B"], k_s=params["k_s"], beta=params["beta"],
            eps=params["eps"], mode=str(params["mode"]).strip(), s0=params["s0"],
            max_turn=params["max_turn"], max_ds=params["max_ds"], max_stretch=params["max_stretch"],
            arm_measures=arm_measures,
            period=getattr(table, "period", scenario.contour.period),
            lam=float(params["lambda"]),
            walls=ProtectiveWalls(
                arm, scenario.limit_joints, scenario.q_min, scenario.q_max,
                [(o.center, o.radius) for o in scenario.obstacles],
                joint_zone=params["wall_joint_zone"], joint_stiffness=params["wall_joint_stiffness"],
                joint_damping=params["wall_joint_damping"], obstacle_zone=params["wall_obstacle_zone"],
                obstacle_stiffness=params["wall_obstacle_stiffness"],
                obstacle_damping=params["wall_obstacle_damping"],
            ),
            feedforward=bool(params["feedforward"]),
            a_max=float(params["a_max"]), F_ref=float(params["F_ref"]),
            a_tangential_max=float(params["a_tangential_max"]),
        )


def path_table_of(params: dict[str, Any]) -> PathTable:
    """The desired path table the parameters name: the CSV ``path_table``, or planned (cached)."""
    table_file = str(params.get("path_table", "")).strip()
    if table_file:
        return PathTable.from_csv(table_file)
    arm = arm_from_parameters(params)
    scenario = scenario_from_parameters(params, arm)
    radius = float(params["min_turn_radius"])
    if radius > 0.0:  # the curvature-bounded path of the safe systems (issue 14)
        laps = max(2, int(params["plan_laps"]))
        table, _, _ = safe_table(arm, scenario, laps, radius, float(params["plan_obstacle_margin"]),
                                 float(params["plan_joint_margin"]), ds=float(params["plan_ds"]))
        return table
    laps = max(1, int(params["plan_laps"]))
    return planned_table(arm, scenario, s_end=laps * scenario.contour.period, ds=float(params["plan_ds"]))


class ArmMeasures:
    """q -> (psi1, psi2, psi3, obstacle clearance) of the actual arm.

    Pickles as its parameter values (the scenario's contour holds compiled expressions), so
    the FMU state can be serialized.
    """

    def __init__(self, params: dict[str, Any]) -> None:
        self._build(params)

    def _build(self, params: dict[str, Any]) -> None:
        self.params = dict(params)
        self.arm = arm_from_parameters(params)
        self.scenario = scenario_from_parameters(params, self.arm)
        self.field = MeasureField(self.arm, self.scenario)
        self._last_q: tuple[float, ...] | None = None
        self._last = (0.0, 0.0, 0.0, 0.0)

    def __getstate__(self) -> dict[str, Any]:
        return {"params": self.params}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._build(state["params"])

    def __call__(self, q: Any) -> tuple[float, float, float, float]:
        key = tuple(q)
        if key == self._last_q:
            return self._last
        if self.scenario.obstacles:
            points = self.arm.link_points_t(q)  # once for psi3 and the clearance
            psi1, psi2, psi3 = self.field.values_q(q, points)
            gap = points_clearance(points, self.scenario)
        else:
            psi1, psi2, psi3 = self.field.values_q(q)
            gap = 1e6
        self._last_q, self._last = key, (psi1, psi2, psi3, gap)
        return self._last


class _CheckedController(RehabController):
    """A generator that cannot finish its step becomes the shell's step error."""

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        try:
            super().step(t, dt, inputs)
        except RuntimeError as exc:
            raise UnitStepError(str(exc)) from None
