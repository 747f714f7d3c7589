"""FMI shell of the rig's sensors and CAN path (equations in :mod:`.model`)."""

from __future__ import annotations

from typing import Any

from ..shell import ShellSlave, Var, enumeration_parameter
from .model import SbwSensors, SensorParameters

_D = SensorParameters()
_STATES = ("theta_1", "dtheta_1", "theta_2", "dtheta_2")


def _param(name: str, unit: str, description: str, type: str = "Real", infinite: bool = False) -> Var:
    return Var(name, "parameter", unit, description, start=getattr(_D, name), type=type, infinite=infinite)


class sbw_sensors(ShellSlave):
    description = (
        "The steer-by-wire rig between plant and controller: quantised encoders (counts_per_turn, 0 = ideal) "
        "with velocity from differenced counts through a low-pass, quantised torque sensors, and the CAN "
        "command path (clamp, rate limit, signal resolution, transport delays); see docs/sbw_rig.md."
    )

    VARIABLES = (
        Var("theta_1", "input", "rad", "feedback assembly angle (plant state)"),
        Var("dtheta_1", "input", "rad/s", "feedback assembly velocity (used only with ideal encoders)"),
        Var("theta_2", "input", "rad", "drive assembly angle (plant state)"),
        Var("dtheta_2", "input", "rad/s", "drive assembly velocity (used only with ideal encoders)"),
        Var("tau_sw", "input", "N.m", "driver torque on the steering wheel"),
        Var("tau_road", "input", "N.m", "road torque acting on the drive assembly"),
        Var("T_1_request", "input", "N.m", "controller's feedback motor torque request"),
        Var("T_2_request", "input", "N.m", "controller's drive motor torque request"),
        Var("tau_road_request", "input", "N.m", "bench road-load request (the reference's aligning torque)"),
        Var("T_1_demand", "input", "N.m", "controller's feedback torque demand before its own clamp "
            "(the safety layer's demand check)"),
        Var("T_2_demand", "input", "N.m", "controller's drive torque demand before its own clamp "
            "(the safety layer's demand check)"),
        Var("theta_1_reading", "input", "rad", "steering-wheel angle the safety layer watches (the encoder "
            "reading: sbw_sensors.theta_1_meas)"),
        Var("theta_2_reading", "input", "rad", "drive angle the safety layer watches (the encoder reading: "
            "sbw_sensors.theta_2_meas)"),
        Var("theta_1_meas", "output", "rad", "steering-wheel angle from the encoder counts",
            depends_on=_STATES),
        Var("dtheta_1_meas", "output", "rad/s", "steering-wheel velocity from differenced counts, low-passed",
            depends_on=_STATES),
        Var("theta_2_meas", "output", "rad", "drive angle from the encoder counts", depends_on=_STATES),
        Var("dtheta_2_meas", "output", "rad/s", "drive velocity from differenced counts, low-passed",
            depends_on=_STATES),
        Var("counts_1", "output", "1", "steering-wheel encoder counts", depends_on=_STATES),
        Var("counts_2", "output", "1", "drive encoder counts", depends_on=_STATES),
        Var("tau_sw_meas", "output", "N.m", "driver torque sensor reading", depends_on=("tau_sw",)),
        Var("tau_road_meas", "output", "N.m", "road torque sensor reading", depends_on=("tau_road",)),
        Var("tau_sw_filtered", "output", "N.m", "last cycle's driver torque reading through the low-pass"),
        Var("dtau_sw_filtered", "output", "N.m/s", "slope of tau_sw_filtered"),
        Var("T_1", "output", "N.m", "feedback motor torque on the bus (limited, command_delay cycles late)"),
        Var("T_2", "output", "N.m", "drive motor torque on the bus (limited, command_delay cycles late)"),
        Var("road_load", "output", "N.m", "road-load setpoint on the bus (clamped, signal resolution)",
            depends_on=("tau_road_request",)),
        Var("fault", "output", "1", "safety fault latched first (hil.safety.Fault code; 0: none)",
            start=0, type="Integer"),
        Var("faults", "output", "1", "every safety fault latched, bit 1 << code (hil.safety.fault_bit)",
            start=0, type="Integer"),
        Var("safe_state", "output", "1", "1 in the safe state: torques ramped to zero, motors disabled",
            start=0, type="Integer"),
        _param("cycle_time", "s", "the rig's control cycle (must equal the macro step)"),
        _param("counts_per_turn", "1", "encoder counts per turn (0: ideal angles and velocities)", "Integer"),
        _param("velocity_cutoff_hz", "Hz", "low-pass of the velocity from counts"),
        _param("tau_sw_range", "N.m", "driver torque sensor range", infinite=True),
        _param("tau_sw_resolution", "N.m", "driver torque sensor resolution (0: not rounded)"),
        _param("tau_road_range", "N.m", "road torque sensor range", infinite=True),
        _param("tau_road_resolution", "N.m", "road torque sensor resolution (0: not rounded)"),
        _param("torque_filter_hz", "Hz", "low-pass of the driver torque reading for the reference (0: raw)"),
        enumeration_parameter("torque_estimator", (
            ("crossings", "the reading's level crossings (exact samples), within the reading's cell"),
            ("reading", "the quantised reading itself"),
        ), "driver torque for the reference, before the low-pass", start=_D.torque_estimator),
        _param("torque_hold_time", "s", "the level-crossing estimate relaxes to the reading once the torque "
               "stays in one cell this long since its last crossing: a held torque (0: never)"),
        _param("T_1_limit", "N.m", "safety layer clamp of T_1", infinite=True),
        _param("T_2_limit", "N.m", "safety layer clamp of T_2", infinite=True),
        _param("T_1_rate", "N.m", "safety layer rate limit of T_1 per cycle", infinite=True),
        _param("T_2_rate", "N.m", "safety layer rate limit of T_2 per cycle", infinite=True),
        _param("T_1_resolution", "N.m", "CAN signal resolution of T_1 (0: exact)"),
        _param("T_2_resolution", "N.m", "CAN signal resolution of T_2 (0: exact)"),
        _param("road_load_resolution", "N.m", "CAN signal resolution of the road-load setpoint (0: exact)"),
        _param("measurement_delay", "1", "cycles of transport delay on the measurements", "Integer"),
        _param("command_delay", "1", "cycles of transport delay on the commands", "Integer"),
        _param("max_tracking_error", "rad", "safety: |theta_1 - theta_2| beyond this for max_tracking_time "
               "latches TRACKING (inf: off)", infinite=True),
        _param("max_tracking_time", "s", "safety: how long the tracking error may stay beyond its bound",
               infinite=True),
        _param("speed_range_1", "rad/s", "safety: the steering-wheel encoder's range (OVERSPEED beyond it)",
               infinite=True),
        _param("speed_range_2", "rad/s", "safety: the drive encoder's range (OVERSPEED beyond it)",
               infinite=True),
        _param("speed_window_cycles", "1", "safety: cycles the speed check averages over", "Integer"),
        _param("max_demand_time", "s", "safety: how long a demand may stay beyond its motor's limit "
               "(DEMAND_SATURATED)", infinite=True),
        _param("ramp_down_time", "s", "safety: after a loss-of-control fault the torques reach 0 "
               "within this"),
        _param("max_saturated_cycles", "1", "safety: requests beyond a limit this many cycles in a row latch "
               "COMMAND_SATURATED (0: off)", "Integer"),
        _param("drive_limit", "N.m", "injected fault: the drive delivers at most this torque "
               "(70: its motor)", infinite=True),
        _param("drive_stop_time", "s", "injected fault: the drive applies no torque from this time on "
               "(negative: never)"),
    )

    def make_model(self, params: dict[str, Any]) -> SbwSensors:
        return SbwSensors(SensorParameters.from_mapping(params))
