"""Offboard attitude targets: SET_ATTITUDE_TARGET flown as the outer loop's command (pure).

As PX4's offboard attitude control, a SET_ATTITUDE_TARGET gives an attitude (quaternion, FRD
body to NED) and a normalised collective thrust in [0, 1], or, when its type_mask ignores the
attitude, body rates. The cascade here has no rate loop: the inner loop (7) tracks angle
set-points. So the target becomes what the outer loop would have commanded (`FlightController
.set_attitude`): roll and pitch set-points, the heading through the heading reference
(rate- and acceleration-limited, MPC_YAWRAUTO_*), and the thrust F = thrust m g / MPC_THR_HOVER.
Body rates are integrated into the roll / pitch set-points at the poll rate (small angles:
the Euler-angle rates are the body rates) and the yaw rate is the heading reference's rate. The
outer loop's tilt (MPC_TILTMAX_AIR), angle-rate (QP_ATT_SP_RATE) and thrust (QP_THR_MAX)
limits still apply.

Frames: MAVLink's FRD / NED in; the core's (phi, theta, psi; ENU / FLU) inside.
"""
from __future__ import annotations

import math

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.land_detector import LOW_THRUST
from autopilot.vehicle.navigator import Leg

__all__ = ["AttitudeTargets", "MAX_BODY_RATE", "QUATERNION_NORM_TOL"]

MAX_BODY_RATE = 4.0 * math.pi
"""Largest body rate accepted [rad/s]."""
QUATERNION_NORM_TOL = 0.1
"""A quaternion whose norm is further than this from 1 is refused."""

_THRUST_BODY_SET = 32
"""ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET (MAVLink's newer bit, not in this dialect): refused."""
_IGNORE_RATES = (M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                 | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)


class AttitudeTargets:
    """The latest attitude target of one vehicle and how it is flown.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    navigator : Navigator
        Its controller flies the target; its leg is "attitude" meanwhile.

    Attributes
    ----------
    active : bool
        The latest offboard target is an attitude target.
    angles : tuple of 2 float or None
        Roll and pitch set-points (core phi, theta [rad]) given, None when rates are given.
    psi : float
        Heading target (core psi [rad]), NaN if none.
    rates : tuple of 3 float or None
        Body rates (core phi_dot, theta_dot, psi_dot [rad/s]) when the attitude is ignored.
    thrust : float
        Normalised collective thrust [0, 1].
    """

    def __init__(self, params, status, navigator):
        self.params = params
        self.status = status
        self.navigator = navigator
        self.active = False
        self.angles = None
        self.psi = math.nan
        self.rates = None
        self.thrust = 0.0
        self._flown = (0.0, 0.0)
        self._t_last = None

    def target(self, msg) -> str:
        """Check and keep a SET_ATTITUDE_TARGET; returns why it is refused ("" if accepted)."""
        mask = int(msg.type_mask)
        use_att = not mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        use_rates = (mask & _IGNORE_RATES) != _IGNORE_RATES
        if mask & _THRUST_BODY_SET:
            return "thrust_body unsupported"
        if not use_att and not use_rates:
            return "empty type_mask"
        thrust = self.thrust
        if not mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
            thrust = float(msg.thrust)
            if not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
                return "thrust out of range"
        if use_att:
            q = [float(c) for c in msg.q]
            norm = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else math.nan
            if not abs(norm - 1.0) <= QUATERNION_NORM_TOL:
                return "quaternion not a unit quaternion"
            roll, pitch, yaw = frames.euler_from_quaternion(*(c / norm for c in q))
            phi, theta, psi = frames.euler_frd_to_core(roll, pitch, yaw)
            self.angles, self.psi, self.rates = (phi, theta), psi, None
        else:
            r = [0.0 if mask & (1 << i) else float(v) for i, v in
                 enumerate((msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate))]
            if not all(math.isfinite(v) and abs(v) <= MAX_BODY_RATE for v in r):
                return "body rate out of range"
            self.rates, self.angles, self.psi = (r[0], -r[1], -r[2]), None, math.nan  # FRD -> FLU
        self.thrust = thrust
        self.active = True
        return ""

    def thrust_newton(self) -> float:
        """The thrust target [N]: thrust m g / MPC_THR_HOVER."""
        quad = self.navigator.controller.quad
        return self.thrust * quad.m * quad.g / self.params[P.MPC_THR_HOVER]

    def apply(self, t: float, new: bool = False) -> None:
        """Fly the target at time t [s]. On the ground a thrust above the land detector's low
        thrust takes off (lower: the vehicle stays on the ground, motors idle)."""
        nav, st = self.navigator, self.status
        quad = nav.controller.quad
        if not st.flying:
            if self.thrust_newton() <= LOW_THRUST * quad.m * quad.g or not nav.start_flying(t):
                return
            self._flown = (0.0, 0.0)
            new = True
        fc = nav.controller.fc
        if new or nav.leg is None or nav.leg.kind != "attitude":
            nav.traj = None
            nav.leg = Leg(st.position, math.inf, "attitude")
            self._t_last = t
            if fc.attitude_target is not None:
                self._flown = fc.attitude_target[:2]
        if self.angles is not None:
            self._flown = self.angles
            self._t_last = t   # body rates that follow integrate from here
            if math.isfinite(self.psi):
                nav.heading.turn(self.psi)
        else:
            nav.heading.auto_yaw_limits()
            fc.set_yaw_rate(self.rates[2])
        fc.set_attitude(self._flown[0], self._flown[1], self.thrust_newton())

    def update(self, t: float) -> None:
        """Body-rate targets: integrate the roll / pitch rates into the set-points (within
        MPC_TILTMAX_AIR) since the last update at time t [s]."""
        nav = self.navigator
        if not self.active or self.rates is None or nav.leg is None or nav.leg.kind != "attitude":
            return
        dt = 0.0 if self._t_last is None else max(t - self._t_last, 0.0)
        self._t_last = t
        tilt_max = math.radians(self.params[P.MPC_TILTMAX_AIR])
        phi = min(max(self._flown[0] + self.rates[0] * dt, -tilt_max), tilt_max)
        theta = min(max(self._flown[1] + self.rates[1] * dt, -tilt_max), tilt_max)
        self._flown = (phi, theta)
        nav.controller.fc.set_attitude(phi, theta, self.thrust_newton())
