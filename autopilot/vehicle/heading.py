"""The heading of auto legs and offboard (pure): where the vehicle points while the navigator
flies its legs.

The flight controller owns the heading reference (a rate- and acceleration-limited turn to a
target, or a yaw rate); this part decides which target a leg, a mission item or an offboard
setpoint asks for, at the auto limits MPC_YAWRAUTO_MAX / _ACC.

Frames: the core heading psi [rad] is from East, counter-clockwise.
"""
from __future__ import annotations

import math

from autopilot import parameters as P

__all__ = ["Heading"]


class Heading:
    """The heading commands of the navigator and the offboard part.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
        Turns are commanded only while flying.
    controller : ControllerAssembly
        Its flight controller holds the heading reference.
    """

    def __init__(self, params, status, controller):
        self.params = params
        self.status = status
        self.controller = controller

    def auto_yaw_limits(self) -> None:
        """The heading reference's limits of auto modes and offboard (MPC_YAWRAUTO_MAX / _ACC)."""
        fc = self.controller.fc
        if fc is not None:
            p = self.params
            fc.set_yaw_limits(math.radians(p[P.MPC_YAWRAUTO_MAX]), math.radians(p[P.MPC_YAWRAUTO_ACC]))

    def turn(self, psi: float, direction: int = 0) -> None:
        """Turn to the core heading psi [rad] (from East, counter-clockwise) at the auto limits;
        direction 0 the shortest way, +1 counter-clockwise, -1 clockwise."""
        fc = self.controller.fc
        if fc is not None and self.status.flying and math.isfinite(psi):
            self.auto_yaw_limits()
            fc.set_heading(psi, direction)

    def keep(self) -> None:
        """Stop a yaw rate smoothly and keep the heading reached (a heading target stays)."""
        fc = self.controller.fc
        if fc is not None and self.status.flying and fc.heading_target is None:
            fc.set_yaw_rate(0.0)

    def for_leg(self, start, points, yaw) -> None:
        """The heading of a new leg from `start` through `points` [m]: `yaw` [rad, core] if
        finite; NaN keeps it; None: MPC_YAW_MODE (0: face the first point more than NAV_ACC_RAD
        away horizontally, 1: keep)."""
        if yaw is None:
            if self.params.get_int(P.MPC_YAW_MODE) != 0:
                return
            for b in points:
                dx, dy = b[0] - float(start[0]), b[1] - float(start[1])
                if math.hypot(dx, dy) > max(self.params[P.NAV_ACC_RAD], 1.0):
                    yaw = math.atan2(dy, dx)
                    break
            else:
                return
        if math.isfinite(yaw):
            self.turn(yaw)
