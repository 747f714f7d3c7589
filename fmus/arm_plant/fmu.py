"""FMU shell of the arm plant (the equations are in model.py)."""

from __future__ import annotations

from typing import Any

from ..rehab_common.fmu_parameters import ARM_VARS, arm_from_parameters
from ..shell import ShellSlave, UnitStepError, Var, enumeration_parameter
from .model import INTEGRATORS, ArmPlant, ArmPlantError

# IK(x_d(0)) of the 2-link scenario (1 ulp off the full double): rehab_2link's on_path start, so a host that
# applies no SSP parameter bindings starts the arm where the system does
_Q0_2LINK = (0.2063007463269915, 1.254434386795145, 0.0)  # 16 digits: the model description states it so


class arm_plant(ShellSlave):
    description = (
        "Therapy robot arm, M(q) ddq + C(q,dq) dq + G(q) = tau_q + J^T F (2-link planar or 3-link elbow "
        "arm, parameter 'arm'); 3-vectors, the 2-link arm uses elements 1, 2"
    )
    VARIABLES = (
        Var("tau_q", "input", "N.m", "joint torques from the controller", size=3),
        Var("F", "input", "N", "force the user applies at the tip, inertial frame", size=3),
        Var("q", "output", "rad", "joint angles", size=3),
        Var("dq", "output", "rad/s", "joint velocities", size=3),
        Var("x", "output", "m", "tip position (forward kinematics)", size=3),
        Var("dx", "output", "m/s", "tip velocity J(q) dq", size=3),
        Var("F_meas", "output", "N", "force measured at the tip (= F; in-plane part for the 2-link arm)",
            size=3, depends_on=("F",)),
        Var("tau_applied", "output", "N.m", "joint torques that acted over the last step: tau_q clipped "
            "to +-tau_max", size=3),
        Var("energy", "output", "J", "total energy 1/2 dq^T M dq + V(q)"),
        Var("work_in", "output", "J", "work done on the arm through tau_q and F since the start"),
        *ARM_VARS,
        Var("q0", "parameter", "rad", "initial joint angles", start=_Q0_2LINK, size=3),
        Var("dq0", "parameter", "rad/s", "initial joint velocities", start=(0.0, 0.0, 0.0), size=3),
        enumeration_parameter("integrator", INTEGRATORS, "integration scheme of (q, dq) on each sub-step",
                              "rk6"),
        Var("max_substep", "parameter", "s", "longest sub-step inside a macro step (1e-3: one rk6 step per "
            "1 ms; the rk4 runs before issue 16 used 2.5e-4)", start=1e-3),
        Var("tau_max", "parameter", "N.m", "actuator torque limit per joint (0 = none, thesis)",
            start=(0.0, 0.0, 0.0), size=3),
    )

    def make_model(self, params: dict[str, Any]) -> ArmPlant:
        return _CheckedArmPlant(
            arm_from_parameters(params), params["q0"], params["dq0"], params["max_substep"],
            tau_max=params["tau_max"], integrator=str(params["integrator"]).strip(),
        )


class _CheckedArmPlant(ArmPlant):
    """Turns a blow-up into the shell's step error (the master reports unit, time)."""

    def step(self, t: float, dt: float, inputs: dict[str, Any]) -> None:
        try:
            super().step(t, dt, inputs)
        except ArmPlantError as exc:
            raise UnitStepError(str(exc)) from None
