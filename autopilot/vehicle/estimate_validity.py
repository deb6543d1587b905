"""What the navigation estimate is good for (pure): the flags PX4's commander decides on.

PX4's estimator publishes `vehicle_local_position.{xy_valid, z_valid, v_xy_valid, v_z_valid}`
and `heading_good_for_control`; the commander's failsafes (position loss -> land or altitude
mode, height loss, ...), its pre-arm checks and LOCAL_POSITION_NED read them. quadpilot's
estimator (issue 21) produces one `EstimateValidity` a boundary; the commander, the failsafes,
telemetry and the log read it, never the estimator's internals.

The paper's measurement model (exact position and velocity, noisy angles) is valid in every
field: `PERFECT`.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["EstimateValidity", "PERFECT"]


@dataclass(frozen=True)
class EstimateValidity:
    """Validity of the navigation estimate at one boundary (PX4's names).

    Attributes
    ----------
    xy_valid, z_valid : bool
        Horizontal and vertical position estimates fit for control.
    v_xy_valid, v_z_valid : bool
        Horizontal and vertical velocity estimates fit for control.
    heading_valid : bool
        Yaw estimate fit for control (PX4's `heading_good_for_control`).
    rejected_sensors : int
        MAV_SYS_STATUS_SENSOR bits of the sensors whose data the estimator currently rejects
        (innovation check failed or timed out); 0 when all are fused.
    """

    xy_valid: bool = True
    z_valid: bool = True
    v_xy_valid: bool = True
    v_z_valid: bool = True
    heading_valid: bool = True
    rejected_sensors: int = 0

    @property
    def local_position_valid(self) -> bool:
        """Position and velocity valid in all axes (PX4's local_position_valid for the
        commander's position modes)."""
        return self.xy_valid and self.z_valid and self.v_xy_valid and self.v_z_valid


PERFECT = EstimateValidity()
"""The paper's measurement model: exact position and velocity, everything valid."""
