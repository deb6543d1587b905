"""Landing in every mode: PX4's land detector run in the air, the landed state, a crash (pure).

PX4's commander reads its land detector whatever the mode (vehicle_land_detected): the
detector (`autopilot.vehicle.land_detector`) says ground contact, maybe landed and landed from
the height, the velocity, the thrust and whether a descent is commanded; this part feeds it
each boundary in the air, acts on its verdict (from touchdown, the ground-contact condition, no
corrections, the integrals held at 0, the attitude filter restarted; landed: on the ground,
"Landing detected", the navigator told) and keeps EXTENDED_SYS_STATE's landed state to the leg
flown (TAKEOFF and LANDING only during their legs). From a take-off until the vehicle is
LIFTOFF_DZ up, the inner loop's fault estimate and the integral are held at 0 (issue 23:
the ground's reaction integrated as a fault tipped the default vehicle 16 deg as it lifted
off). After a flight termination the vehicle
falls unpowered: the crash landing is detected at rest (`crash_update`).
"""
from __future__ import annotations

import math
from collections.abc import Callable

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.land_detector import GROUND_HEIGHT

__all__ = ["Landing", "DESCENT_VZ", "DESCENT_DZ"]

DESCENT_VZ = 0.1
"""A reference sinking faster than this [m/s] commands a descent (the land detector's)."""
DESCENT_DZ = 0.1
"""... as does a reference this far [m] below the vehicle (a landing leg's end under the ground)."""
LIFTOFF_DZ = 0.05
"""A take-off has lifted off once the vehicle is this far [m] above where it left the ground
from (`Landing._hold_before_liftoff`); below, the loops are held as on the ground."""


class Landing:
    """The land detection of one vehicle in the air.

    Parameters
    ----------
    status : VehicleStatus
        Its flying and landed_state fields are written here.
    controller : ControllerAssembly
    navigator : Navigator
    land_detector : LandDetector
    manual : ManualControl
        Released at touchdown.
    quad : QuadrotorParams
        Mass and gravity (the detector's thrust threshold, the IMU at rest).
    flies_on_estimate : callable
        ``() -> bool``: the samples carry the EKF's estimate.
    """

    def __init__(self, status, controller, navigator, land_detector, manual, quad,
                 flies_on_estimate: Callable[[], bool]):
        self.status = status
        self.controller = controller
        self.navigator = navigator
        self.land_detector = land_detector
        self.manual = manual
        self.quad = quad
        self.flies_on_estimate = flies_on_estimate
        self._touching = False
        self.on_ground = lambda: None
        """``() -> None``: called once at touchdown, the first boundary the loops are held on the
        ground (the attitude source's filter restart, `AttitudeSource.on_ground`, set by the vehicle)."""

    def update(self, t: float) -> None:
        """One boundary in the air at `t` [s]: the detector, then the landed state."""
        self._hold_before_liftoff(t)
        self._detect_landing(t)
        self._update_landed_state()

    def _hold_before_liftoff(self, t: float) -> None:
        """Between spool-up and lift-off the ground holds the vehicle level whatever torque is
        commanded, and the inner loop's estimator (QP_TUNING 3's fault estimates in 0.1-0.3 s)
        integrates that reaction as a fault: armed 2 s after the plant started (seed 0), its
        rate estimates ran to 1.4 rad/s and its roll/pitch faults to 2.2 N m in the 0.4 s to
        lift-off, and the vehicle left the ground tilting 16 deg (issue 23). So, as PX4 holds
        its rate integrator while landed, the fault estimate and the PI integral are zeroed each
        boundary (`FlightController.hold_before_liftoff`; the attitude and rate estimates kept:
        restarting them each boundary, as at touchdown, kicked the vehicle, 10-21 deg) until the
        vehicle is LIFTOFF_DZ above the height it left the ground from (`Navigator.liftoff_z`),
        or flies an attitude target (offboard: PX4's attitude control has no take-off), or
        descends again."""
        nav = self.navigator
        z0 = nav.liftoff_z
        if z0 is None:
            return
        fc = self.controller.fc
        z = self.status.position[2]
        if z >= z0 + LIFTOFF_DZ or fc.attitude_target is not None or self.descending(t, z):
            nav.liftoff_z = None
            return
        fc.hold_before_liftoff()

    def crash_update(self, t: float) -> None:
        """After a flight termination, until landed: on the ground once at rest."""
        st = self.status
        if self.flies_on_estimate():
            # A tumble takes the EKF's attitude past recovery (it then dead-reckons metres off
            # while the vehicle lies still), so after a termination the IMU says it: at rest.
            landed = self.land_detector.update_at_rest(t, st.sensors.at_rest(self.quad.g))
        else:
            vx, vy, vz = st.velocity
            landed = self.land_detector.update_unpowered(t, st.position[2], math.sqrt(vx * vx + vy * vy + vz * vz))
        if landed:
            self.land_detector.t_landed = t
            st.landed_state = M.MAV_LANDED_STATE_ON_GROUND
            st.text(M.MAV_SEVERITY_CRITICAL, "Crash: on the ground")

    def descending(self, t: float, z: float) -> bool:
        """A descent is commanded: the reference moves down or lies below the vehicle at `z`
        [m] (PX4's "in descend" of its trajectory set-point)."""
        if self.controller.fc.attitude_target is not None:
            return True   # no climb-rate control (attitude targets): PX4 needs no commanded descent
        p, v, _, _ = self.navigator.ref_state(t)
        return float(v[2]) < -DESCENT_VZ or float(p[2]) < z - DESCENT_DZ

    def _detect_landing(self, t: float) -> None:
        """PX4's land detector (`autopilot.vehicle.land_detector`) in every mode."""
        fc, st, det = self.controller.fc, self.status, self.land_detector
        z = st.position[2]
        if z >= GROUND_HEIGHT:
            det.reset()
            fc.ground_contact = self._touching = False
            return
        vx, vy, vz = st.velocity
        if not st.estimate_validity.v_xy_valid:
            vx = vy = 0.0   # PX4: no horizontal-movement check without a valid horizontal velocity
        verdict = det.update(t, z, (vx, vy, vz), fc.command[0], self.quad.m * self.quad.g,
                             lambda: self.descending(t, z))   # asked only when it decides
        # Touchdown: the ground-contact condition holds (low, still, low thrust, a descent
        # commanded), from the boundary after the vehicle sits down, before PX4's hysteresis
        # (LNDMC_TRIG_TIME / 3) says ground contact. The inner loop's estimator integrates the
        # ground's reaction as a fault from the first step (QP_TUNING 3's in 0.1-0.3 s: its rate
        # estimate ran to 123 deg/s, its torque to 10 N m, the vehicle hopped; docs/fault_tilt.md
        # sec. 6), so the loops are held from touchdown; the verdicts keep PX4's times.
        touching = bool(verdict) or det.ground_contact.since is not None
        # PX4's mc_pos_control on ground contact: no corrections (level, thrust floor, integral
        # held at 0), so the loops do not push against the ground with the estimate's error.
        fc.ground_contact = touching and fc.attitude_target is None
        if touching:
            # On the ground: keep the estimator from integrating the ground's reaction.
            fc.reset_integrators()
            if not self._touching:
                self.on_ground()
        self._touching = touching
        if verdict == "landed":
            self._on_landed(t)

    def _on_landed(self, t: float) -> None:
        st = self.status
        st.flying = False
        self.land_detector.t_landed = t
        st.landed_state = M.MAV_LANDED_STATE_ON_GROUND
        st.text(M.MAV_SEVERITY_INFO, "Landing detected")
        self.manual.release()
        self.navigator.on_landed(t)

    def _update_landed_state(self) -> None:
        """TAKEOFF and LANDING last only as long as their leg (PX4 reports them for an automatic
        take-off or landing set-point): any other leg (a go-to during the take-off, a hold during
        a landing, offboard, sticks) is IN_AIR."""
        st = self.status
        if not st.flying:
            return
        leg = self.navigator.leg
        kind = None if leg is None else leg.kind
        if (st.landed_state == M.MAV_LANDED_STATE_TAKEOFF and kind != "takeoff") or \
                (st.landed_state == M.MAV_LANDED_STATE_LANDING and kind != "land"):
            st.landed_state = M.MAV_LANDED_STATE_IN_AIR
