"""What the navigation estimate is good for (pure): the flags PX4's commander decides on.

PX4's estimator publishes `vehicle_local_position.{xy_valid, z_valid, v_xy_valid, v_z_valid}`
and `heading_good_for_control`; the commander's failsafes (position loss -> land or altitude
mode, height loss, ...), its pre-arm checks and LOCAL_POSITION_NED read them. quadpilot's
estimator (issue 21) produces one `EstimateValidity` a boundary; the commander, the failsafes,
telemetry and the log read it, never the estimator's internals.

The paper's measurement model (exact position and velocity, noisy angles) is valid in every
field: `PERFECT`.

Without an estimator running, `from_sensor_health` derives the flags from the raw sensors'
health (`SensorReadings`) the way EKF2 would lose them, so the commander's failsafes act on a
sensor failure before the estimator exists (the vehicle still flies on the sample then):

* horizontal position and velocity: EKF2 dead-reckons on the IMU after its last GNSS fix and
  declares them invalid after EKF2_NOAID_TOUT (5 s) without aiding: GNSS unhealthy (off, no fix,
  stale) longer than that -> xy_valid, v_xy_valid False;
* height and vertical velocity: EKF2 falls back from its height reference (EKF2_HGT_REF) to the
  other source (baro <-> GNSS height), so they stay valid while either is healthy and become
  invalid once both have been lost longer than EKF2_NOAID_TOUT;
* heading: without the mag EKF2 keeps the yaw it has (gyro integration) and observes it from
  GNSS velocity in flight (its yaw estimator, EKF-GSF), so heading stays valid while either the
  mag or the GNSS is healthy (or lost for less than EKF2_NOAID_TOUT);
* IMU faults do not invalidate the estimate here: the vehicle's attitude comes from the paper's
  angle measurement, not from the gyro (EKF2's reaction to a bad IMU is the estimator's);
* GARBAGE and WRONG values that still arrive fresh are not detected here (that takes the
  estimator's innovation checks).
"""
from __future__ import annotations

from dataclasses import dataclass

from autopilot.mavlink.dialect import mavlink2 as M
from quadwire import signals as sig

__all__ = ["EstimateValidity", "PERFECT", "from_sensor_health", "FUSED_SENSORS"]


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


FUSED_SENSORS = ((sig.VALID_GNSS, M.MAV_SYS_STATUS_SENSOR_GPS),
                 (sig.VALID_BARO, M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE),
                 (sig.VALID_MAG, M.MAV_SYS_STATUS_SENSOR_3D_MAG))
"""(valid bit, MAV_SYS_STATUS_SENSOR bit) of the sensors a position estimate fuses."""


def from_sensor_health(readings, t: float, noaid_tout_s: float) -> EstimateValidity:
    """The estimate's validity from the raw sensors' health, without an estimator (module notes).

    Parameters
    ----------
    readings : SensorReadings
        The raw sensors as last received; `PERFECT` without any (the paper's plant).
    t : float
        Simulation time [s].
    noaid_tout_s : float
        EKF2_NOAID_TOUT [s]: how long the estimate stays valid without aiding.
    """
    if not readings.present:
        return PERFECT
    gnss = readings.lost_for(sig.VALID_GNSS, t)
    baro = readings.lost_for(sig.VALID_BARO, t)
    mag = readings.lost_for(sig.VALID_MAG, t)
    xy = gnss <= noaid_tout_s
    z = min(gnss, baro) <= noaid_tout_s
    rejected = 0
    for bit, status_bit in FUSED_SENSORS:
        if not readings.healthy(bit, t):
            rejected |= status_bit
    return EstimateValidity(xy_valid=xy, z_valid=z, v_xy_valid=xy, v_z_valid=z,
                            heading_valid=mag <= noaid_tout_s or xy, rejected_sensors=rejected)
