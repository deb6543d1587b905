"""Outgoing MAVLink messages: what the vehicle says about itself (pure).

Module-level builders take plain values (so the commander and the navigator can send a
HEARTBEAT or MISSION_CURRENT when their state changes); :class:`MessageBuilder` reads the
vehicle's parts and answers "message `mid` now" for telemetry streams and
MAV_CMD_REQUEST_MESSAGE.

Frames: the core's (x East, y North, z Up) in, MAVLink's NED / FRD out, through
:mod:`autopilot.frames`. Times: time_boot_ms is the sample's simulation time [ms].
"""
from __future__ import annotations

import math

from autopilot import frames
from autopilot.mavlink.dialect import Mode
from autopilot.mavlink.dialect import mavlink2 as M
from quadwire.signals import S_PHI, S_PSI, S_THETA, S_VX, S_VY, S_VZ, S_X, S_Y, S_Z

__all__ = ["FLIGHT_SW_VERSION", "SENSORS", "MessageBuilder", "heartbeat_message", "autopilot_version_message",
           "home_position_message", "mission_current_message", "sys_status_message"]

FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 0xFF
"""AUTOPILOT_VERSION.flight_sw_version: 0.1.0, release type 0xFF (official)."""

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
           M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
           M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION |
           M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS)
"""SYS_STATUS sensor bits present, enabled and (unless failed) healthy."""

_IGNORE_VEL = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
_IGNORE_ACC = M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
_POSITION_ONLY = _IGNORE_VEL | _IGNORE_ACC | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


# -- builders from plain values ------------------------------------------------------------------
def heartbeat_message(mode: Mode, armed: bool, system_status: int):
    """HEARTBEAT of a PX4 quadrotor in `mode` (MAVLink 2, mavlink_version 3)."""
    base = mode.base_mode_flags | (M.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                       mode.custom_mode, system_status, 3)


def autopilot_version_message(sysid: int):
    """AUTOPILOT_VERSION with the capabilities ground stations look for and a stable uid."""
    caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT |
            M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE |
            M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED |
            M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT |
            M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT)
    uid = 0x5150_0000_0000_0000 | sysid  # "QP" + system id: stable per vehicle
    return M.MAVLink_autopilot_version_message(caps, FLIGHT_SW_VERSION, 0, 0, 0, [0] * 8, [0] * 8,
                                               [0] * 8, 0, 0, uid, [0] * 18)


def home_position_message(origin: frames.GeodeticOrigin, home):
    """HOME_POSITION of `home` (core frame [m]): global [deg x 1e7, mm AMSL] and local NED [m]."""
    lat, lon, alt = origin.to_global(*home)
    n, e, d = frames.enu_to_ned(*home)
    return M.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                           int(round(alt * 1000)), n, e, d, [1.0, 0.0, 0.0, 0.0],
                                           0.0, 0.0, 0.0, 0)


def mission_current_message(n_items: int, phase: str, seq: int, mode: Mode, armed: bool):
    """MISSION_CURRENT: item `seq` of `n_items`, mission state from the navigator's `phase`."""
    if n_items == 0:
        state = M.MISSION_STATE_NO_MISSION
    elif phase == "done":
        state = M.MISSION_STATE_COMPLETE
    elif mode == Mode.MISSION and armed:
        state = M.MISSION_STATE_ACTIVE
    elif phase == "idle" and seq == 0:
        state = M.MISSION_STATE_NOT_STARTED
    else:
        state = M.MISSION_STATE_PAUSED
    return M.MAVLink_mission_current_message(seq, n_items, state, 1 if mode == Mode.MISSION else 2)


def sys_status_message(motor_failure: bool, sensor_lost: bool, armable: bool):
    """SYS_STATUS: sensor health, and the pre-arm-check bit MAVSDK reads as is_armable."""
    health = SENSORS
    if motor_failure:
        health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    if sensor_lost:
        health &= ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS)
    present = SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
    if armable:
        health |= M.MAV_SYS_STATUS_PREARM_CHECK
    # No battery model: a full 4S pack (16.2 V), current unknown.
    return M.MAVLink_sys_status_message(present, present, health, 100, 16200, -1, 100,
                                        0, 0, 0, 0, 0, 0)


def _battery_status():
    # No battery model: four cells at 4.05 V, temperature and current unknown, 100 %.
    return M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO,
                                            32767, [4050] * 4 + [65535] * 6, -1, -1, -1, 100)


def _cm(v: float) -> int:
    """Velocity [m/s] -> int16 [cm/s], saturated."""
    return max(-32768, min(32767, int(round(v * 100))))


def _time_boot_ms(t: float) -> int:
    return int(t * 1000.0) & 0xFFFFFFFF


# -- the vehicle's messages ------------------------------------------------------------------------
class MessageBuilder:
    """Message `mid` about the vehicle now (telemetry streams and MAV_CMD_REQUEST_MESSAGE).

    Parameters
    ----------
    status : VehicleStatus
    commander : Commander
    navigator : Navigator
    controller : ControllerAssembly
    quad : QuadrotorParams
        Mass and gravity: VFR_HUD's throttle is thrust over twice the hover thrust.
    sysid : int
    """

    def __init__(self, status, commander, navigator, controller, quad, sysid: int):
        self.status = status
        self.commander = commander
        self.navigator = navigator
        self.controller = controller
        self.quad = quad
        self.sysid = sysid
        # Messages about the vehicle's state (no sample needed) and about its motion.
        self._state_builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.commander.heartbeat,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self.navigator.mission_current,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: _battery_status,
        }
        self._motion_builders = {
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target,
        }

    def build(self, mid: int, t: float, requested: bool = False):
        """The message `mid` at simulation time t [s], or None (not available / nothing to say).

        `requested`: asked for by MAV_CMD_REQUEST_MESSAGE (POSITION_TARGET_LOCAL_NED is then
        sent outside OFFBOARD too).
        """
        make = self._state_builders.get(mid)
        if make is not None:
            return make()
        s = self.status.sample
        make = self._motion_builders.get(mid)
        if s is None or make is None:
            return None
        return make(mid, s, t, requested)

    def autopilot_version(self):
        return autopilot_version_message(self.sysid)

    def home_position(self):
        return home_position_message(self.status.origin, self.status.home)

    def sys_status(self):
        c = self.commander
        return sys_status_message(c.motor_failure, c.sensor_lost, c.armable)

    def extended_sys_state(self):
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.status.landed_state)

    # -- from the sample ------------------------------------------------------------------------
    def _attitude(self, mid, s, t, requested):
        """ATTITUDE or ATTITUDE_QUATERNION (FRD body, NED world) [rad, rad/s]."""
        phi, theta, psi = float(s[S_PHI]), float(s[S_THETA]), float(s[S_PSI])
        fc = self.controller.fc
        if fc is not None and self.status.flying:
            # Rates from the observer's estimate (the sample carries angles only).
            est = fc.inner.estimate
            rates = frames.body_rates_frd(phi, theta, float(est[1]), float(est[3]), float(est[5]))
        else:
            rates = (0.0, 0.0, 0.0)
        roll, pitch, yaw = frames.euler_core_to_frd(phi, theta, psi)
        tb = _time_boot_ms(float(s[0]))
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            return M.MAVLink_attitude_message(tb, roll, pitch, yaw, *rates)
        q = frames.quaternion_from_euler(roll, pitch, yaw)
        return M.MAVLink_attitude_quaternion_message(tb, *q, *rates, [0.0, 0.0, 0.0, 0.0])

    def _local_position(self, mid, s, t, requested):
        """LOCAL_POSITION_NED [m, m/s]."""
        n, e, d = frames.enu_to_ned(float(s[S_X]), float(s[S_Y]), float(s[S_Z]))
        vn, ve, vd = frames.enu_to_ned(float(s[S_VX]), float(s[S_VY]), float(s[S_VZ]))
        return M.MAVLink_local_position_ned_message(_time_boot_ms(float(s[0])), n, e, d, vn, ve, vd)

    def _geodetic(self, s):
        """(lat [deg], lon [deg], alt [m AMSL], heading [deg from North], (vn, ve, vd) [m/s])."""
        lat, lon, alt = self.status.origin.to_global(float(s[S_X]), float(s[S_Y]), float(s[S_Z]))
        heading = math.degrees(frames.yaw_ned_from_psi(float(s[S_PSI]))) % 360.0
        return lat, lon, alt, heading, frames.enu_to_ned(float(s[S_VX]), float(s[S_VY]), float(s[S_VZ]))

    def _global_position(self, mid, s, t, requested):
        """GLOBAL_POSITION_INT: [deg x 1e7], [mm] AMSL and above home, [cm/s], [cdeg]."""
        lat, lon, alt, heading, (vn, ve, vd) = self._geodetic(s)
        z = float(s[S_Z])
        return M.MAVLink_global_position_int_message(
            _time_boot_ms(float(s[0])), int(round(lat * 1e7)), int(round(lon * 1e7)), int(round(alt * 1000)),
            int(round((z - self.status.home[2]) * 1000)), _cm(vn), _cm(ve), _cm(vd),
            int(round(heading * 100)) % 36000)

    def _gps_raw(self, mid, s, t, requested):
        """GPS_RAW_INT: a 3D fix with 12 satellites; course over ground unknown below 0.2 m/s."""
        lat, lon, alt, _heading, (vn, ve, _vd) = self._geodetic(s)
        ground = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) if ground > 0.2 else 65535
        return M.MAVLink_gps_raw_int_message(
            int(float(s[0]) * 1e6), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
            int(round(lon * 1e7)), int(round(alt * 1000)), 80, 120, int(round(ground * 100)),
            cog, 12, int(round(alt * 1000)), 300, 500, 100, 0, 0)

    def _vfr_hud(self, mid, s, t, requested):
        """VFR_HUD: speeds [m/s], heading [deg], throttle [%] of twice the hover thrust."""
        _lat, _lon, alt, heading, (vn, ve, vd) = self._geodetic(s)
        ground = math.hypot(vn, ve)
        quad = self.quad
        throttle = int(round(100 * min(self.controller.fc.command[0] / (2 * quad.m * quad.g), 1.0))) \
            if self.status.flying else 0
        return M.MAVLink_vfr_hud_message(ground, ground, int(round(heading)) % 360, throttle, alt, -vd)

    def _position_target(self, mid, s, t, requested):
        """POSITION_TARGET_LOCAL_NED: the position reference now (streamed in OFFBOARD only)."""
        if self.status.mode != Mode.OFFBOARD and not requested:
            return None
        tx, ty, tz = self.navigator.ref(t) if self.status.flying else self.status.position
        tn, te, td = frames.enu_to_ned(tx, ty, tz)
        return M.MAVLink_position_target_local_ned_message(
            _time_boot_ms(float(s[0])), M.MAV_FRAME_LOCAL_NED, _POSITION_ONLY, tn, te, td,
            0, 0, 0, 0, 0, 0, 0, 0)
