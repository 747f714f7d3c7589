"""FMI shell of the steer-by-wire plant (equations in :mod:`.model`)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var, enumeration_parameter
from .model import FRICTION_MODELS, TAU_ROAD_SOURCES, PlantParameters, SbwPlant

_D = PlantParameters()


def _param(name: str, unit: str, description: str, type: str = "Real", infinite: bool = False) -> Var:
    return Var(name, "parameter", unit, description, start=getattr(_D, name), type=type, infinite=infinite)


class sbw_plant(ShellSlave):
    description = (
        "Steer-by-wire plant (thesis eqs. 4.1, 4.2, 5.1; table 5.1 parameters): feedback assembly "
        "I1*ddtheta_1 + B1*dtheta_1 + K1*theta_1 + Tsc1*sgn(dtheta_1) = alpha1*tau_sw + T_1 and drive "
        "assembly I2*ddtheta_2 + B2*dtheta_2 + K2*theta_2 + Tsc2*sgn(dtheta_2) = alpha2*tau_road + T_2. "
        "Coulomb friction smoothed as Tsc*tanh(v/v_eps) (friction='tanh', v_eps default 1e-3 rad/s) or "
        "set-valued sign with stiction (friction='sign'). Inputs held over the macro step; L-stable TR-BDF2 "
        "sub-steps with the velocity solved implicitly, their length error-controlled (tol_theta, tol_omega, "
        "rtol_omega; exact linear solution where the tanh is saturated) or fixed (tol_theta = 0: "
        "max_substep). tau_road_source='drive_angle' replaces "
        "the tau_road input by the aligning torque -mz_sign*Mz(drive_to_road_wheel*theta_2). Motor torques "
        "clamped to +-T_1_max/T_2_max (default 5/70 N.m, inf: off) with optional first-order lags "
        "T_1_lag/T_2_lag."
    )

    VARIABLES = (
        Var("T_1", "input", "N.m", "feedback (steering-wheel) motor torque"),
        Var("T_2", "input", "N.m", "drive (road-wheel) motor torque"),
        Var("tau_sw", "input", "N.m", "driver torque on the steering wheel"),
        Var("tau_road", "input", "N.m", "road reaction torque on the drive assembly"),
        Var("theta_1", "output", "rad", "feedback assembly angle (encoder)"),
        Var("dtheta_1", "output", "rad/s", "feedback assembly angular velocity"),
        Var("theta_2", "output", "rad", "drive assembly angle (encoder)"),
        Var("dtheta_2", "output", "rad/s", "drive assembly angular velocity"),
        Var("tau_sw_meas", "output", "N.m", "measured driver torque (= tau_sw)", depends_on=("tau_sw",)),
        Var("tau_road_meas", "output", "N.m", "measured road torque acting on the drive assembly",
            depends_on=("tau_road",)),
        Var("T_1_motor", "output", "N.m", "feedback motor torque acting (mean over the last step)"),
        Var("T_2_motor", "output", "N.m", "drive motor torque acting (mean over the last step)"),
        _param("I1", "kg.m2", "feedback assembly inertia"),
        _param("B1", "N.m.s/rad", "feedback assembly viscous damping"),
        _param("K1", "N.m/rad", "feedback assembly stiffness"),
        _param("Tsc1", "N.m", "feedback assembly Coulomb friction"),
        _param("alpha1", "1", "driver torque gain on the feedback assembly"),
        _param("I2", "kg.m2", "drive assembly inertia"),
        _param("B2", "N.m.s/rad", "drive assembly viscous damping"),
        _param("K2", "N.m/rad", "drive assembly stiffness"),
        _param("Tsc2", "N.m", "drive assembly Coulomb friction"),
        _param("alpha2", "1", "road torque gain (gearing) on the drive assembly"),
        enumeration_parameter("friction", tuple(zip(FRICTION_MODELS, (
            "Tsc*tanh(v/v_eps), smoothed", "set-valued sign with stiction"), strict=True)),
            "Coulomb friction model", _D.friction),
        _param("v_eps", "rad/s", "velocity scale of the tanh friction smoothing"),
        _param("max_substep", "s", "sub-step of the fixed grid (used when tol_theta = 0)"),
        _param("tol_theta", "rad", "local error tolerance of the angles per sub-step; 0: fixed sub-steps"),
        _param("tol_omega", "rad/s", "absolute local error tolerance of the velocities per sub-step"),
        _param("rtol_omega", "1", "relative local error tolerance of the velocities per sub-step"),
        _param("theta_1_0", "rad", "initial feedback assembly angle"),
        _param("dtheta_1_0", "rad/s", "initial feedback assembly velocity"),
        _param("theta_2_0", "rad", "initial drive assembly angle"),
        _param("dtheta_2_0", "rad/s", "initial drive assembly velocity"),
        enumeration_parameter("tau_road_source", tuple(zip(TAU_ROAD_SOURCES, (
            "the tau_road input", "own aligning torque -mz_sign*Mz(drive_to_road_wheel*theta_2)"),
            strict=True)),
            "where the road torque comes from", _D.tau_road_source),
        _param("drive_to_road_wheel", "1", "road-wheel angle per drive angle (drive_angle mode; Rp/NL)"),
        _param("Mz0", "N.m", "aligning torque fit constant (drive_angle mode)"),
        _param("Mz1", "N.m", "aligning torque fit linear coefficient per angle unit (drive_angle mode)"),
        _param("Mz2", "N.m", "aligning torque fit quadratic coefficient per angle unit^2 (drive_angle mode)"),
        _param("Mz3", "N.m", "aligning torque fit cubic coefficient per angle unit^3 (drive_angle mode)"),
        enumeration_parameter("mz_angle_unit", ("deg", "rad"), "angle unit of the fit argument",
                              _D.mz_angle_unit),
        _param("mz_sign", "1", "sign of tau_fb = mz_sign*Mz; tau_road = -tau_fb"),
        _param("T_1_max", "N.m", "feedback motor torque limit (inf: none)", infinite=True),
        _param("T_2_max", "N.m", "drive motor torque limit (inf: none)", infinite=True),
        _param("T_1_lag", "s", "feedback motor torque time constant (0: ideal)"),
        _param("T_2_lag", "s", "drive motor torque time constant (0: ideal)"),
    )

    def make_model(self, params: dict[str, Any]) -> SbwPlant:
        return SbwPlant(PlantParameters.from_mapping(params))
