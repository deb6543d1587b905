"""Manual control (pure): MANUAL_CONTROL (QGC's virtual joystick) flown in POSCTL / ALTCTL.

The sticks are a velocity in the heading frame, flown by the navigator's jerk-limited velocity
legs, and a yaw rate of the flight controller's heading reference. Their link's loss is a
failsafe (`autopilot.vehicle.failsafes`).
"""
from __future__ import annotations

import math

from autopilot import parameters as P
from autopilot.mavlink.dialect import LinkTimer
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.stick_override import StickMotion

__all__ = ["ManualControl", "shaped", "MANUAL_REPLAN_DV", "MANUAL_REPLAN_DT", "TAKEOFF_STICK"]

MANUAL_REPLAN_DV = 0.05
"""A stick velocity this far [m/s] from the one being flown is re-planned (finer changes wait)..."""
MANUAL_REPLAN_DT = 0.05
"""... at most once per this much simulation time [s] (a re-plan costs ~2 ms of Python)."""
TAKEOFF_STICK = 0.3
"""On the ground, a throttle stick above this (zero-centred, [-1, 1]: 65 % throttle) takes
off, as PX4's FlightTaskManualAltitude::_checkTakeoff."""


def shaped(stick: float, dead_zone: float) -> float:
    """A stick in [-1, 1] without its dead zone (MPC_HOLD_DZ), rescaled to reach 1 at full
    deflection."""
    if abs(stick) <= dead_zone:
        return 0.0
    return math.copysign((abs(stick) - dead_zone) / (1.0 - dead_zone), stick)


class ManualControl:
    """The sticks of one vehicle.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    controller : ControllerAssembly
        Its flight controller's heading reference takes the yaw stick.
    navigator : Navigator
        Flies the stick velocity.

    Attributes
    ----------
    link : LinkTimer
        When the last MANUAL_CONTROL arrived (both clocks).
    lost : bool
        The manual-control link is lost (set by the failsafes, cleared by the next message).
    sticks : tuple of 4 float
        The latest sticks (x forward, y right, throttle, r yaw right), each in [-1, 1]
        (throttle 0: hold the altitude).
    motion : StickMotion
        The sticks' filtered rates of change, for the stick override (`autopilot.vehicle.stick_override`).
    """

    def __init__(self, params, status, controller, navigator):
        self.params = params
        self.status = status
        self.controller = controller
        self.navigator = navigator
        self.link = LinkTimer()
        self.lost = False
        self.sticks = (0.0, 0.0, 0.0, 0.0)
        self.motion = StickMotion()
        self._flown = None
        self._yawing = False
        self._t_plan = -math.inf

    def on_manual_control(self, msg, t_sim: float, t_wall: float) -> None:
        """MANUAL_CONTROL: x forward, y right, r yaw right in [-1000, 1000], z throttle in
        [0, 1000] (500: hold the altitude); flown in POSCTL / ALTCTL (`update`)."""
        def unit(v):
            return max(-1.0, min(float(v) / 1000.0, 1.0)) if math.isfinite(v) else 0.0
        self.sticks = (unit(msg.x), unit(msg.y), unit(2.0 * msg.z - 1000.0), unit(msg.r))
        self.motion.update(self.sticks, t_sim)
        self.link.mark(t_sim, t_wall)
        if self.lost:
            self.lost = False
            self.status.text(M.MAV_SEVERITY_NOTICE, "Manual control regained")

    def wants_takeoff(self) -> bool:
        """The throttle stick asks for a take-off (live link, above TAKEOFF_STICK)."""
        return self.link.seen and not self.lost and self.sticks[2] > TAKEOFF_STICK

    def takeoff(self, t: float) -> bool:
        """Leave the ground on the sticks at time t [s] (`wants_takeoff`): the navigator starts
        flying from where the vehicle stands and `update` flies the sticks from there. False if
        the controller cannot be built."""
        self.release()
        if not self.navigator.start_flying(t):
            return False
        self.update(t)
        return True

    def fly_yaw(self, yaw: float) -> None:
        """The yaw stick `yaw` [-1, 1] (right positive) as the heading reference's rate, up to
        MPC_MAN_Y_MAX; back at 0 the turn stops and the heading reached is kept."""
        fc, p = self.controller.fc, self.params
        if yaw != 0.0:
            fc.set_yaw_limits(math.radians(p[P.MPC_MAN_Y_MAX]), math.radians(p[P.QP_MAN_Y_ACC]))
            fc.set_yaw_rate(-yaw * math.radians(p[P.MPC_MAN_Y_MAX]))  # r right = clockwise = psi decreasing
            self._yawing = True
        elif self._yawing:
            fc.set_yaw_rate(0.0)
            self._yawing = False

    def release(self) -> None:
        """Forget the velocity and yaw rate being flown (a mode change or a failsafe took over)."""
        self._flown = None
        self._yawing = False

    def update(self, t: float) -> None:
        """POSCTL / ALTCTL in the air: the sticks as a velocity in the heading frame (x forward
        and y right at MPC_VEL_MANUAL, throttle up / down at MPC_Z_VEL_MAX_UP / _DN) flown by
        the navigator's jerk-limited velocity legs; centred sticks brake and hold the position
        and altitude; r turns at up to MPC_MAN_Y_MAX. Both modes fly the same (the cascade has
        no attitude input: ALTCTL holds position too). A descent is flown to the ground, where
        the land detector lands the vehicle."""
        nav, fc, p = self.navigator, self.controller.fc, self.params
        if fc is None or not self.link.seen or self.lost:
            return
        fwd, right, thr, yaw = (shaped(s, p[P.MPC_HOLD_DZ]) for s in self.sticks)
        # the heading frame: forward (cos psi, sin psi), right (sin psi, -cos psi) in the core's ENU
        c, sn = math.cos(fc.heading), math.sin(fc.heading)
        vh = p[P.MPC_VEL_MANUAL]
        v = (vh * (fwd * c + right * sn), vh * (fwd * sn - right * c),
             thr * (p[P.MPC_Z_VEL_MAX_UP] if thr > 0 else p[P.MPC_Z_VEL_MAX_DN]))
        self.fly_yaw(yaw)
        if all(x == 0.0 for x in v):
            if self._flown is not None:
                nav.hold(t)
                self._flown = None
            return
        flown = self._flown
        if flown is None or (max(abs(a - b) for a, b in zip(v, flown)) > MANUAL_REPLAN_DV
                             and t - self._t_plan >= MANUAL_REPLAN_DT):
            nav.fly_velocity(t, v)
            self._flown = v
            self._t_plan = t
        else:
            nav.velocity_update(t)
