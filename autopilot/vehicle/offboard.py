"""Offboard control: SET_POSITION_TARGET_* targets and the liveness of their stream (pure).

As in PX4, OFFBOARD needs a setpoint stream before it can be entered, and the commander falls
back (COM_OBL_ACT) when the stream stops for COM_OF_LOSS_T on both clocks. Position targets
are flown as Bernstein legs by the navigator; velocity targets as a jerk-limited change of
velocity then constant velocity (`Navigator.fly_velocity`); both start from the current
reference state, so switching between them (or into OFFBOARD) keeps the reference continuous.
Acceleration targets, alone or as a velocity target's feed-forward, are integrated into the
reference (:mod:`autopilot.vehicle.offboard_acceleration`); with a position target the
acceleration is accepted and, like its velocity, not used (the leg plans its own). As PX4, an
acceleration flagged as a force (POSITION_TARGET_TYPEMASK_FORCE_SET) is refused.

Frames: MAVLink NED in, the core's (x East, y North, z Up) inside [m, m/s]; the type_mask
bits follow their components (:func:`swap_xy_mask`).
"""
from __future__ import annotations

import math

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.dialect import LinkTimer, Mode
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.navigator import position_error
from autopilot.vehicle.offboard_acceleration import MAX_TARGET_ACCEL, AccelerationTargets
from autopilot.vehicle.offboard_attitude import AttitudeTargets
from quadwire.signals import S_PSI

__all__ = ["Offboard", "swap_xy_mask", "MAX_TARGET_SPEED"]

MAX_TARGET_SPEED = 20.0
"""Largest offboard velocity target accepted [m/s] (also the largest DO_REPOSITION speed)."""
MAX_YAW_RATE = 4.0 * math.pi
"""Largest offboard yaw-rate target kept [rad/s] (the reference is capped at MPC_YAWRAUTO_MAX)."""
VELOCITY_REPLAN_TOL = 0.05
"""A velocity target closer than this [m/s] (per axis) to the one flown keeps its leg. A
body-frame target (MAVSDK's set_velocity_body) is rotated by the measured heading, whose
jitter (~0.5 deg) moves a 1 m/s target by ~0.01 m/s from one message to the next; re-planned
at each (10-20 Hz), every new segment started from the last one's accelerating reference and
the vehicle ran away to ~10 m/s, in any direction (test_by_hand's body-frame flight)."""
REJECT_TEXT_INTERVAL = 1.0
"""At most one "target refused" STATUSTEXT per this much simulation time [s]: a bad stream
at 50 Hz must not flood the link."""

_IGNORE_POS = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_Z_IGNORE
_IGNORE_VEL = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
_IGNORE_ACC = M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
_GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL,
                  M.MAV_FRAME_GLOBAL_RELATIVE_ALT)
_LOCAL_FRAMES = (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                 M.MAV_FRAME_BODY_OFFSET_NED)
"""SET_POSITION_TARGET_LOCAL_NED frames PX4's mavlink receiver accepts."""
_RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT)


def swap_xy_mask(mask: int) -> int:
    """type_mask with the x/y (and vx/vy, ax/ay) ignore bits swapped: NED's x is North, the
    core's x is East, so the bits must follow the components they describe."""
    out = mask & ~0b111111111
    for base in (0, 3, 6):
        bx, by, bz = (mask >> base) & 1, (mask >> (base + 1)) & 1, (mask >> (base + 2)) & 1
        out |= (by << base) | (bx << (base + 1)) | (bz << (base + 2))
    return out


class Offboard:
    """The latest offboard target and its stream.

    Parameters
    ----------
    params : ParameterRegistry
    status : VehicleStatus
    navigator : Navigator

    Attributes
    ----------
    link : LinkTimer
        When the last accepted target arrived (both clocks).
    position : tuple of 3 float or None
        The position target (core frame [m]), None if the target is a velocity.
    velocity : tuple of 3 float or None
        The velocity target (core frame [m/s]), None if the target is a position.
    acceleration : tuple of 3 float or None
        The acceleration target (core frame [m/s^2]), None if the target has none.
    rejected_targets : int
        Targets refused so far.
    """

    def __init__(self, params, status, navigator):
        self.params = params
        self.status = status
        self.navigator = navigator
        self.link = LinkTimer()
        self.position = None
        self.velocity = None
        self.acceleration = None
        self.accel_targets = AccelerationTargets(params, navigator)
        self.attitude = AttitudeTargets(params, status, navigator)
        """SET_ATTITUDE_TARGET's attitude or body rates and thrust (`offboard_attitude`)."""
        self.mask = 0
        self.yaw = math.nan
        """Heading target (core psi [rad]), NaN if none."""
        self.yaw_rate = math.nan
        """Yaw-rate target (core, counter-clockwise [rad/s]), NaN if none."""
        self.rejected_targets = 0
        self._flown_velocity = (math.nan,) * 3
        self._t_last_reject_text = -math.inf

    def alive(self, t_sim: float, t_wall: float | None) -> bool:
        """A target arrived within COM_OF_LOSS_T [s] (on both clocks; t_wall None: simulation
        time only)."""
        if not self.link.seen:
            return False
        timeout = self.params[P.COM_OF_LOSS_T]
        if t_wall is None:
            return (t_sim - self.link.t_sim) <= timeout
        return not self.link.expired(t_sim, t_wall, timeout)

    # -- incoming targets -------------------------------------------------------------------------
    def on_local_ned(self, msg, t_sim: float, t_wall: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED in the frames PX4 accepts: LOCAL_NED; LOCAL_OFFSET_NED
        (position relative to the vehicle's, velocity NED); BODY_NED (position LOCAL_NED,
        velocity in the heading's frame: forward, right, down; MAVSDK's set_velocity_body);
        BODY_OFFSET_NED (position relative to the vehicle's and velocity, both in the heading's
        frame)."""
        f = msg.coordinate_frame
        x, y, z = msg.x, msg.y, msg.z
        vx, vy = msg.vx, msg.vy
        ax, ay = msg.afx, msg.afy
        if f in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            yaw = frames.yaw_ned_from_psi(float(self.status.sample[S_PSI])) if self.status.sample is not None else 0.0
            c, s = math.cos(yaw), math.sin(yaw)
            vx, vy = c * msg.vx - s * msg.vy, s * msg.vx + c * msg.vy
            ax, ay = c * msg.afx - s * msg.afy, s * msg.afx + c * msg.afy
            if f == M.MAV_FRAME_BODY_OFFSET_NED:
                x, y = c * msg.x - s * msg.y, s * msg.x + c * msg.y
        if f in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_OFFSET_NED):
            n, e, d = frames.enu_to_ned(*self.status.position)
            x, y, z = x + n, y + e, z + d
        pos = frames.ned_to_enu(x, y, z)
        vel = frames.ned_to_enu(vx, vy, msg.vz)
        mask = swap_xy_mask(msg.type_mask)
        self.target(t_sim, t_wall, mask, pos, vel, f in _LOCAL_FRAMES, msg.yaw, msg.yaw_rate,
                    acceleration=frames.ned_to_enu(ax, ay, msg.afz))

    def on_global_int(self, msg, t_sim: float, t_wall: float) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT (global frames, AMSL or above home)."""
        ok = msg.coordinate_frame in _GLOBAL_FRAMES
        lat, lon = msg.lat_int * 1e-7, msg.lon_int * 1e-7
        pos = (math.nan,) * 3  # refused by the position check unless it converts
        if ok and abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(msg.alt):
            alt = msg.alt + (self.status.home_alt_amsl if msg.coordinate_frame in _RELATIVE_FRAMES else 0.0)
            pos = self.status.origin.to_local(lat, lon, alt)
        vel = frames.ned_to_enu(msg.vx, msg.vy, msg.vz)
        self.target(t_sim, t_wall, swap_xy_mask(msg.type_mask), pos, vel, ok, msg.yaw, msg.yaw_rate,
                    acceleration=frames.ned_to_enu(msg.afx, msg.afy, msg.afz))

    def on_attitude_target(self, msg, t_sim: float, t_wall: float) -> None:
        """SET_ATTITUDE_TARGET: an attitude (or body rates) and a thrust, flown through the
        outer loop's attitude command (`autopilot.vehicle.offboard_attitude`)."""
        why = self.attitude.target(msg)
        if why:
            self._reject(t_sim, why)
            return
        self.position = self.velocity = self.acceleration = None
        self.link.mark(t_sim, t_wall)
        if self.status.mode == Mode.OFFBOARD and self.status.armed:
            self.apply(t_sim)

    def target(self, t_sim, t_wall, mask: int, position, velocity, frame_ok: bool,
               yaw_ned: float = math.nan, yaw_rate_ned: float = math.nan, acceleration=None) -> None:
        """A target in the core frame (unused fields as the core-frame `mask` says); `yaw_ned`
        [rad] and `yaw_rate_ned` [rad/s] are MAVLink's (from North, clockwise), used as the yaw
        bits of `mask` say: a yaw is flown as a heading, else a yaw rate, else the heading is
        kept. `acceleration` (core frame [m/s^2]) is used as the acceleration bits say."""
        if not frame_ok:
            self._reject(t_sim, "frame unsupported")
            return
        use_pos = (mask & _IGNORE_POS) != _IGNORE_POS
        use_vel = (mask & _IGNORE_VEL) != _IGNORE_VEL
        use_acc = (mask & _IGNORE_ACC) != _IGNORE_ACC and acceleration is not None
        if not use_pos and not use_vel and not use_acc:
            self._reject(t_sim, "empty type_mask")
            return
        acc = None
        if use_acc:
            if mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:   # PX4's answer, word for word
                self._reject(t_sim, "force not supported")
                return
            acc = tuple(0.0 if mask & (64 << i) else float(acceleration[i]) for i in range(3))
            if not all(math.isfinite(c) for c in acc) or math.sqrt(sum(c * c for c in acc)) > MAX_TARGET_ACCEL:
                self._reject(t_sim, "acceleration out of range")
                return
        if use_pos:
            # Ignored components keep the reference's (in the air) or the position's.
            base = self.navigator.here(t_sim)
            p = tuple(base[i] if mask & (1 << i) else position[i] for i in range(3))
            why = position_error(p, self.params)
            if why:
                self._reject(t_sim, why)
                return
            self.position, self.velocity = p, None
        elif not use_vel:
            self.position = self.velocity = None
        else:
            v = tuple(0.0 if mask & (8 << i) else velocity[i] for i in range(3))
            if not all(math.isfinite(c) for c in v) or math.sqrt(sum(c * c for c in v)) > MAX_TARGET_SPEED:
                self._reject(t_sim, "velocity out of range")
                return
            self.velocity, self.position = v, None
        self.acceleration = acc
        self.attitude.active = False
        self.mask = mask
        self.yaw = self.yaw_rate = math.nan
        if not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE and math.isfinite(yaw_ned):
            self.yaw = frames.psi_from_yaw_ned(yaw_ned)
        elif not mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE and math.isfinite(yaw_rate_ned):
            self.yaw_rate = max(-MAX_YAW_RATE, min(-yaw_rate_ned, MAX_YAW_RATE))
        self.link.mark(t_sim, t_wall)
        if self.status.mode == Mode.OFFBOARD and self.status.armed:
            self.apply(t_sim)

    def _reject(self, t: float, why: str) -> None:
        self.rejected_targets += 1
        if t - self._t_last_reject_text >= REJECT_TEXT_INTERVAL:
            self._t_last_reject_text = t
            self.status.text(M.MAV_SEVERITY_WARNING, f"target refused: {why}")

    # -- flying them ------------------------------------------------------------------------------
    def apply(self, t: float, new: bool = False) -> None:
        """Fly the target (`new`: just entered OFFBOARD or armed in it, re-plan even if the same).

        A position target at least 0.3 m up takes off from the ground; a velocity or
        acceleration target only acts in the air.
        """
        nav = self.navigator
        if self.attitude.active:
            self.attitude.apply(t, new)
            return
        if self.acceleration is None and self.status.flying:
            self.accel_targets.drop_feedforward(t)
        if self.position is not None:
            p = self.position
            if not self.status.flying:
                if p[2] < 0.3 or not nav.start_flying(t):
                    return
            if new or nav.leg is None or max(abs(a - b) for a, b in zip(p, nav.leg.target)) > 0.01:
                # as PX4's position controller flies a bare position set-point: at up to the
                # velocity limits, not the mission cruise speed
                prm = self.params
                nav.fly_through([p], t, "offboard",
                                speeds=(prm[P.MPC_XY_VEL_MAX], prm[P.MPC_Z_VEL_MAX_UP], prm[P.MPC_Z_VEL_MAX_DN]))
        elif self.acceleration is not None and self.status.flying:
            self.accel_targets.fly(t, self.acceleration, self.velocity, new)
            self._flown_velocity = (math.nan,) * 3
        elif self.velocity is not None and self.status.flying:
            if new or nav.leg is None or nav.leg.kind != "velocity" or \
                    max(abs(a - b) for a, b in zip(self.velocity, self._flown_velocity)) > VELOCITY_REPLAN_TOL:
                nav.fly_velocity(t, self.velocity)
                self._flown_velocity = self.velocity
        self._apply_yaw()

    def _apply_yaw(self) -> None:
        """The target's heading (shortest way, MPC_YAWRAUTO_* limits) or yaw rate (capped at
        MPC_YAWRAUTO_MAX); neither: keep the heading."""
        fc, nav = self.navigator.controller.fc, self.navigator
        if fc is None or not self.status.flying:
            return
        if math.isfinite(self.yaw):
            nav.heading.turn(self.yaw)
        elif math.isfinite(self.yaw_rate):
            nav.heading.auto_yaw_limits()
            fc.set_yaw_rate(self.yaw_rate)
        else:
            nav.heading.keep()

    def update(self, t: float) -> None:
        """Keep a velocity or acceleration target's leg going (`Navigator.velocity_update`,
        `AccelerationTargets.update`) at time t [s]."""
        if self.attitude.active:
            self.attitude.update(t)
        elif self.position is None and self.acceleration is not None:
            self.accel_targets.update(t)
        elif self.velocity is not None:
            self.navigator.velocity_update(t)
