"""Outgoing MAVLink messages: what the vehicle says about itself (pure).

Module-level builders take plain values (so the commander and the navigator can send a
HEARTBEAT or MISSION_CURRENT when their state changes); :class:`MessageBuilder` reads the
vehicle's parts and answers "message `mid` now" for telemetry streams and
MAV_CMD_REQUEST_MESSAGE.

Frames: the core's (x East, y North, z Up) in, MAVLink's NED / FRD out, through
:mod:`autopilot.frames`. Times: time_boot_ms is the sample's simulation time [ms].
"""
from __future__ import annotations

import hashlib
import math
import sys
from importlib import metadata

import numpy as np

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.component_metadata import component_metadata_message
from autopilot.mavlink.dialect import MAVLink_protocol_version_message, Mode, heartbeat_message  # noqa: F401  (re-exported)
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.event_messages import MAVLINK_MSG_ID_COMPONENT_METADATA
from autopilot.vehicle.batteries import Batteries, own_battery
from autopilot.vehicle.failure_detector import canonical_euler
from autopilot.vehicle.ground_truth import GroundTruth
from autopilot.vehicle.sensor_readings import TIMEOUT_S
from quadwire import signals as sig
from quadwire.mixing import rotor_speeds
from quadwire.signals import (
    S_PHI,
    S_PSI,
    S_T,
    S_THETA,
    S_VX,
    S_VY,
    S_VZ,
    S_X,
    S_Y,
    S_Z,
)

__all__ = ["FLIGHT_SW_VERSION", "SENSORS", "VERSION", "MessageBuilder", "FlightRecord", "heartbeat_message",
           "autopilot_version_message", "home_position_message", "mission_current_message",
           "sys_status_message", "protocol_version_message", "encode_version", "pressure_hpa", "timesync_reply"]


def _package_version() -> str:
    """quadpilot's version as installed (pyproject's ``version``); "0.1.0" if not installed."""
    try:
        return metadata.version("quadpilot")
    except metadata.PackageNotFoundError:
        return "0.1.0"


def encode_version(text: str, release_type: int = 0xFF) -> int:
    """"major.minor.patch" -> PX4's uint32 (major << 24 | minor << 16 | patch << 8 | type);
    type 0xFF is FIRMWARE_VERSION_TYPE_OFFICIAL (a release), as PX4 encodes its tags."""
    parts = [int("".join(c for c in x if c.isdigit()) or 0) for x in text.split(".")[:3]]
    parts += [0] * (3 - len(parts))
    major, minor, patch = (min(p, 255) for p in parts)
    return (major << 24) | (minor << 16) | (patch << 8) | (release_type & 0xFF)


VERSION = _package_version()
"""quadpilot's version (the package metadata, from pyproject.toml)."""
FLIGHT_SW_VERSION = encode_version(VERSION)
"""AUTOPILOT_VERSION.flight_sw_version: the package version PX4-encoded (0.1.0 -> 0x000100FF)."""
OS_SW_VERSION = encode_version(".".join(str(v) for v in sys.version_info[:3]))
"""AUTOPILOT_VERSION.os_sw_version: the Python interpreter the vehicle runs on."""
VENDOR_ID, PRODUCT_ID = 0x5150, 0x0001
"""AUTOPILOT_VERSION vendor / product ids: "QP", product 1 (quadpilot SITL); not USB ids."""


def _hash8(text: str) -> bytes:
    return hashlib.sha1(text.encode()).digest()[:8]


def _pymavlink_version() -> str:
    try:
        return metadata.version("pymavlink")
    except metadata.PackageNotFoundError:
        return "unknown"


SPEC_VERSION_HASH = _hash8("common:" + ",".join(f"{k}:{v.crc_extra}" for k, v in sorted(M.mavlink_map.items())))
"""PROTOCOL_VERSION.spec_version_hash: first 8 bytes of the SHA-1 of the common dialect's
(message id, CRC extra) table (pymavlink carries no git hash of the definitions)."""
LIBRARY_VERSION_HASH = _hash8("pymavlink " + _pymavlink_version())
"""PROTOCOL_VERSION.library_version_hash: first 8 bytes of the SHA-1 of the pymavlink release."""

ISA_P0_HPA, ISA_T0_C = 1013.25, 15.0
"""Sea-level pressure [hPa] and temperature [deg C] of the standard atmosphere (ISA)."""
MAG_NED_GAUSS = (0.21, 0.015, 0.43)
"""The Earth's field at the home position [gauss] (NED; roughly Zurich's, PX4 SITL's home)."""

SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL |
           M.MAV_SYS_STATUS_SENSOR_3D_MAG | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE |
           M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION |
           M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL |
           M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_AHRS)
"""SYS_STATUS sensor bits present, enabled and (unless failed) healthy."""
_HIGHRES_FIELDS = ((sig.VALID_ACCEL, 0x7), (sig.VALID_GYRO, 0x38), (sig.VALID_MAG, 0x1C0), (sig.VALID_BARO, 0x1A00))
"""HIGHRES_IMU fields_updated bits of each raw sensor (acc, gyro, mag; abs pressure, pressure alt, temperature)."""
CONTROL = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION |
           M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
"""The bits a control failure clears (the loop that makes the rotor commands)."""

_IGNORE_VEL = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_VZ_IGNORE
_IGNORE_ACC = M.POSITION_TARGET_TYPEMASK_AX_IGNORE | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
_POSITION_ONLY = _IGNORE_VEL | _IGNORE_ACC | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | \
    M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


# -- builders from plain values ------------------------------------------------------------------
def autopilot_version_message(sysid: int):
    """AUTOPILOT_VERSION: the capabilities ground stations look for, quadpilot's version
    (:data:`FLIGHT_SW_VERSION`, also as middleware version), Python's as the OS version, the
    vendor / product ids, a stable non-zero uid ("QP" + system id) and uid2 ("quadpilot" + the
    system id). The custom-version (git hash) fields are zeros: the pure core does not read the
    repository, and an installed package has none."""
    caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT |
            M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE |
            M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED |
            M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET |
            M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_FTP)
    uid = 0x5150_0000_0000_0000 | sysid  # "QP" + system id: stable per vehicle
    uid2 = list(b"quadpilot") + [0] * 8 + [sysid & 0xFF]
    return M.MAVLink_autopilot_version_message(caps, FLIGHT_SW_VERSION, FLIGHT_SW_VERSION, OS_SW_VERSION, 0,
                                               [0] * 8, [0] * 8, [0] * 8, VENDOR_ID, PRODUCT_ID, uid, uid2)


def protocol_version_message():
    """PROTOCOL_VERSION: MAVLink 2 (version 200), min 100, max 200, with the spec / library hashes.

    min_version 100 says MAVLink 1 framing is understood by the protocol; whether the endpoint
    accepts MAVLink 1 frames is the endpoint's business (see MAVLINK.md)."""
    return MAVLink_protocol_version_message(200, 100, 200, SPEC_VERSION_HASH, LIBRARY_VERSION_HASH)


def home_position_message(origin: frames.GeodeticOrigin, home, yaw_ned: float = math.nan, time_usec: int = 0):
    """HOME_POSITION of `home` (core frame [m]): global [deg x 1e7, mm AMSL], local NED [m], the
    quaternion of the take-off heading `yaw_ned` [rad] (level ground; identity if unknown) and
    time_usec (time since boot [us] when home was set)."""
    lat, lon, alt = origin.to_global(*home)
    n, e, d = frames.enu_to_ned(*home)
    q = list(frames.quaternion_from_euler(0.0, 0.0, yaw_ned)) if math.isfinite(yaw_ned) else [1.0, 0.0, 0.0, 0.0]
    return M.MAVLink_home_position_message(int(round(lat * 1e7)), int(round(lon * 1e7)),
                                           int(round(alt * 1000)), n, e, d, q,
                                           0.0, 0.0, 0.0, int(time_usec))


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


def sys_status_message(motor_failure: bool, sensor_lost: bool, armable: bool, fence_breached: bool = False,
                       control_failure: bool = False, logging: bool | None = None, sensors_unhealthy: int = 0):
    """SYS_STATUS: sensor health, the pre-arm-check bit MAVSDK reads as is_armable, the battery
    (present, enabled, healthy: no battery model, a full pack), the geofence (the navigator's
    MIS_DIST_MAX / QP_ALT_MAX limits and the uploaded fence: present and enabled, unhealthy while
    outside them) and,
    on a control failure the process shell reports (a stall the plant cut the thrust for, a
    non-finite controller output), rate control, attitude stabilisation and motor outputs
    unhealthy; with a flight logger (`logging` not None) the logging bit, unhealthy while the
    log cannot be written (PX4's MAV_SYS_STATUS_LOGGING); `sensors_unhealthy`: the bits of raw
    sensors that are off, failed or silent (`SensorReadings.unhealthy_bits`)."""
    health = SENSORS & ~sensors_unhealthy
    if motor_failure:
        health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    if control_failure:
        health &= ~CONTROL
    if sensor_lost:
        health &= ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_AHRS)
    present = SENSORS | M.MAV_SYS_STATUS_PREARM_CHECK
    if armable:
        health |= M.MAV_SYS_STATUS_PREARM_CHECK
    present |= M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_GEOFENCE
    health |= M.MAV_SYS_STATUS_SENSOR_BATTERY | (0 if fence_breached else M.MAV_SYS_STATUS_GEOFENCE)
    if logging is not None:
        present |= M.MAV_SYS_STATUS_LOGGING
        health |= M.MAV_SYS_STATUS_LOGGING if logging else 0
    # No battery model: a full 4S pack (16.2 V), current unknown.
    return M.MAVLink_sys_status_message(present, present, health, 100, 16200, -1, 100,
                                        0, 0, 0, 0, 0, 0)


def timesync_reply(msg, t_sim: float) -> list:
    """TIMESYNC: a request (tc1 = 0) is answered with tc1 = our time [ns] (simulation time) and
    the request's ts1; a reply to someone else's request (tc1 != 0) is not answered."""
    if msg.tc1 != 0:
        return []
    return [M.MAVLink_timesync_message(int(round(t_sim * 1e9)), msg.ts1)]


def pressure_hpa(alt_amsl: float) -> float:
    """Static pressure [hPa] of the standard atmosphere (ISA troposphere) at `alt_amsl` [m]."""
    return ISA_P0_HPA * (1.0 - 2.25577e-5 * alt_amsl) ** 5.25588


def pressure_altitude(p_hpa: float) -> float:
    """Altitude [m] of the ISA troposphere at static pressure `p_hpa` (`pressure_hpa` inverted;
    NaN for a pressure that is not positive)."""
    if not p_hpa > 0.0:
        return math.nan
    return (1.0 - (p_hpa / ISA_P0_HPA) ** (1.0 / 5.25588)) / 2.25577e-5


def _milli(value: float) -> int:
    """value x 1000 as an int16 field, 0 for NaN (a sensor without a value), clipped to the range."""
    if value != value:
        return 0
    return max(-32768, min(32767, int(round(value * 1000))))


def _cm(v: float) -> int:
    """Velocity [m/s] -> int16 [cm/s], saturated."""
    return max(-32768, min(32767, int(round(v * 100))))


def _time_boot_ms(t: float) -> int:
    return int(t * 1000.0) & 0xFFFFFFFF


# -- the vehicle's messages ------------------------------------------------------------------------
class FlightRecord:
    """Arming, take-off, landing and home changes seen at poll times (for FLIGHT_INFORMATION
    and HOME_POSITION). Times are simulation times [s]; None before the event.

    Attributes
    ----------
    t_armed, t_takeoff, t_landed : float or None
        The current (or last) flight's arming and take-off, the last landing.
    flights : int
        Armings since boot (the flight number in the uuid).
    t_home : float
        When home was last set, by arming, DO_SET_HOME or the GNSS once usable (0: the boot home).
    home_yaw : float
        NED yaw [rad] of the vehicle when home was last set (its take-off heading).
    """

    def __init__(self):
        self.t_armed = self.t_takeoff = self.t_landed = None
        self.flights = 0
        self.t_home = 0.0
        self.home_yaw = math.nan
        self._armed = False
        self._in_air = False
        self._home = None

    def observe(self, status, t: float) -> None:
        armed_now = status.armed and not self._armed
        if armed_now:  # PX4 sets home on arming (the commander does too)
            self.t_armed, self.t_takeoff = t, None
            self.flights += 1
        self._armed = status.armed
        in_air = status.landed_state in (M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_TAKEOFF,
                                         M.MAV_LANDED_STATE_LANDING)
        if in_air and not self._in_air and self.t_takeoff is None:
            self.t_takeoff = t
        if self._in_air and not in_air:
            self.t_landed = t
        self._in_air = in_air
        home = (status.home, status.home_valid)
        if home != self._home or armed_now:
            s = status.sample
            if s is not None:
                self.home_yaw = frames.yaw_ned_from_psi(float(s[S_PSI]))
            if self._home is not None:
                self.t_home = t
            self._home = home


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

    def __init__(self, status, commander, navigator, controller, quad, sysid: int, navigation=None, outputs=None):
        self.status = status
        self.outputs = outputs
        """The actuator outputs 5-8 (`autopilot.vehicle.actuator_outputs`); None: the motors only."""
        self.navigation = navigation
        """The navigation estimate (`autopilot.vehicle.navigation.Navigation`; None: the paper's
        exact state only): ESTIMATOR_STATUS, LOCAL_POSITION_NED's validity."""
        self.commander = commander
        self.navigator = navigator
        self.controller = controller
        self.quad = quad
        self.sysid = sysid
        self.withheld_nonfinite = 0
        """Messages of the vehicle's motion not sent because the sample held a NaN or an inf (a
        diverged flight): their integer fields have no value for it, and the vehicle flies on."""
        self.unix_epoch_s: float | None = None
        """Unix time [s] at simulation time 0, given by the shell (None: unknown, SYSTEM_TIME
        then says time_unix_usec = 0 and FLIGHT_INFORMATION's UTC times are 0)."""
        self.record = FlightRecord()
        self.batteries = Batteries(sysid, M.MAV_COMP_ID_AUTOPILOT1)
        """The own and the external batteries (BATTERY_STATUS from the vehicle's components)."""
        self.truth = GroundTruth(status, quad.g)
        """The plant's true state, from the shell (`Vehicle.ground_truth`): HIL_STATE_QUATERNION."""
        self._rotors = np.zeros(4)
        self._omega_ref = 2.0 * math.sqrt(quad.m * quad.g / (4.0 * quad.b))
        # Messages about the vehicle's state (no sample needed) and about its motion.
        self._state_builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self.commander.heartbeat,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            M.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self.navigator.missions.mission_current,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: own_battery,
            MAVLink_protocol_version_message.id: protocol_version_message,
        }
        # State messages that need the time.
        self._timed_builders = {
            M.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            M.MAVLINK_MSG_ID_FLIGHT_INFORMATION: self.flight_information,
            M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: lambda _t: self.truth.message(),
            MAVLINK_MSG_ID_COMPONENT_METADATA: component_metadata_message,   # where the events' metadata is
        }
        self._motion_builders = {
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self._position_target,
            M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: self._position_target_global,
            M.MAVLINK_MSG_ID_ODOMETRY: self._odometry,
            M.MAVLINK_MSG_ID_HIGHRES_IMU: self._highres_imu,
            M.MAVLINK_MSG_ID_SCALED_IMU: self._scaled_imu,
            M.MAVLINK_MSG_ID_SCALED_PRESSURE: self._scaled_pressure,
            M.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            M.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._estimator_status,
            M.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._attitude_target,
            M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self._nav_controller_output,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: self._actuator_output_status,
            M.MAVLINK_MSG_ID_VIBRATION: self._vibration,
        }

    def known(self, mid: int) -> bool:
        """True for a message id this builder can make (streams and REQUEST_MESSAGE)."""
        return mid in self._state_builders or mid in self._timed_builders or mid in self._motion_builders

    def build_stream(self, mid: int, t: float) -> list:
        """The messages one tick of stream `mid` sends at simulation time t [s]: one, or none,
        and for BATTERY_STATUS one a battery (`Batteries.messages`)."""
        if mid == M.MAVLINK_MSG_ID_BATTERY_STATUS:
            return self.batteries.messages(t)
        msg = self.build(mid, t)
        return [] if msg is None else [msg]

    def build(self, mid: int, t: float, requested: bool = False):
        """The message `mid` at simulation time t [s], or None (not available / nothing to say).

        `requested`: asked for by MAV_CMD_REQUEST_MESSAGE (POSITION_TARGET_LOCAL_NED is then
        sent outside OFFBOARD too).
        """
        make = self._state_builders.get(mid)
        if make is not None:
            return make()
        make = self._timed_builders.get(mid)
        if make is not None:
            return make(t)
        s = self.status.sample
        make = self._motion_builders.get(mid)
        if s is None or make is None:
            return None
        if not math.isfinite(sum(s.tolist())):   # a NaN or an inf anywhere shows (a list's sum: ~2x numpy's)
            self.withheld_nonfinite += 1
            return None
        return make(mid, s, t, requested)

    def observe(self, t: float) -> None:
        """Note arming, take-off, landing and home changes at simulation time t [s] (every poll)."""
        self.record.observe(self.status, t)

    def autopilot_version(self):
        return autopilot_version_message(self.sysid)

    def home_position(self):
        """HOME_POSITION, or None while home is unknown (`VehicleStatus.home_valid`)."""
        if not self.status.home_valid:
            return None
        r = self.record
        return home_position_message(self.status.origin, self.status.home, r.home_yaw, int(r.t_home * 1e6))

    def gps_global_origin(self):
        """GPS_GLOBAL_ORIGIN: the local NED frame's origin [deg x 1e7, mm] (PX4 sends it on
        request; MAVSDK's get_gps_global_origin asks with MAV_CMD_REQUEST_MESSAGE)."""
        o = self.status.origin
        return M.MAVLink_gps_global_origin_message(int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)),
                                                   int(round(o.alt_m * 1000)), 0)

    def sys_status(self):
        c = self.commander
        x, y, z = self.status.position
        p = self.navigator.params
        breached = math.hypot(x, y) > p[P.MIS_DIST_MAX] or z > p[P.QP_ALT_MAX] or bool(self.navigator.geofence.breached)
        readings, s = self.status.sensors, self.status.sample
        unhealthy = readings.unhealthy_bits(float(s[0])) if readings.present and s is not None else 0
        if readings.present and self.navigation is not None:
            unhealthy |= self.navigation.imu_noisy_bits()   # the EKF's IMU noise check, on either source
        v = self.status.estimate_validity
        unhealthy |= v.rejected_sensors  # the EKF refuses them (PX4: the estimator's sensor checks)
        if not v.heading_valid or not (v.xy_valid or v.z_valid):
            unhealthy |= M.MAV_SYS_STATUS_AHRS
        return sys_status_message(c.motor_failure or c.authority.saturated, c.sensor_lost, c.armable, breached,
                                  c.shell_alert, c.logging_healthy, unhealthy)

    def extended_sys_state(self):
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, self.status.landed_state)

    def unix_usec(self, t: float) -> int:
        """Unix time [us] at simulation time t [s]; 0 when the shell gave no origin."""
        return 0 if self.unix_epoch_s is None else int(round((self.unix_epoch_s + t) * 1e6))

    def system_time(self, t: float):
        """SYSTEM_TIME: unix time (the shell's origin + simulation time) and time since boot."""
        return M.MAVLink_system_time_message(self.unix_usec(t), _time_boot_ms(t))

    def flight_information(self, t: float):
        """FLIGHT_INFORMATION: UTC of arming and take-off [us] (0: not armed / not taken off in
        this flight, or no unix origin), a flight uuid (system id, boot unix time, flight
        number: unique per vehicle and boot) and landing_time [ms since boot] (0 before the
        first landing)."""
        r = self.record
        arm = self.unix_usec(r.t_armed) if r.t_armed is not None and self.unix_epoch_s is not None else 0
        tko = self.unix_usec(r.t_takeoff) if r.t_takeoff is not None and self.unix_epoch_s is not None else 0
        land = _time_boot_ms(r.t_landed) if r.t_landed is not None else 0
        uuid = (self.sysid << 56) | ((int(self.unix_epoch_s or 0) & 0xFFFFFFFF) << 16) | (r.flights & 0xFFFF)
        return M.MAVLink_flight_information_message(_time_boot_ms(t), arm, tko, uuid, land)

    # -- from the sample ------------------------------------------------------------------------
    def _attitude(self, mid, s, t, requested):
        """ATTITUDE or ATTITUDE_QUATERNION (FRD body, NED world) [rad, rad/s]."""
        t_s, phi, theta, psi = s[S_T:S_PSI + 1].tolist()   # adjacent in the sample: one conversion
        fc = self.controller.fc
        if fc is not None and self.status.flying:
            # Rates from the observer's estimate (the sample carries angles only).
            rates = frames.body_rates_frd(phi, theta, *fc.inner.estimate[1:6:2].tolist())   # x^ 1, 3, 5
        else:
            rates = (0.0, 0.0, 0.0)
        roll, pitch, yaw = frames.euler_core_to_frd(*canonical_euler(phi, theta, psi))  # wrapped after a flip
        tb = _time_boot_ms(t_s)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            return M.MAVLink_attitude_message(tb, roll, pitch, yaw, *rates)
        q = frames.quaternion_from_euler(roll, pitch, yaw)
        return M.MAVLink_attitude_quaternion_message(tb, *q, *rates, [0.0, 0.0, 0.0, 0.0])

    def _local_position(self, mid, s, t, requested):
        """LOCAL_POSITION_NED [m, m/s]: the position flown on (the EKF's with QP_NAV_SRC 1), not
        sent while its horizontal position or velocity is invalid (PX4's stream sends it only
        with xy_valid and v_xy_valid)."""
        v = self.status.estimate_validity
        if not (v.xy_valid and v.v_xy_valid):
            return None
        to_ned = frames.enu_to_ned.py_func   # a permutation and a sign: the compiled map's floats, no dispatch
        n, e, d = to_ned(*s[S_X:S_Z + 1].tolist())
        vn, ve, vd = to_ned(*s[S_VX:S_VZ + 1].tolist())
        return M.MAVLink_local_position_ned_message(_time_boot_ms(float(s[S_T])), n, e, d, vn, ve, vd)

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
        """GPS_RAW_INT: with the plant's raw sensors their GNSS (`_gnss_raw`); else a 3D fix with
        12 satellites at the measured position; course over ground unknown below 0.2 m/s."""
        readings = self.status.sensors
        if readings.present:
            return self._gnss_raw(readings, float(s[0]))
        lat, lon, alt, _heading, (vn, ve, _vd) = self._geodetic(s)
        ground = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) if ground > 0.2 else 65535
        return M.MAVLink_gps_raw_int_message(
            int(float(s[0]) * 1e6), M.GPS_FIX_TYPE_3D_FIX, int(round(lat * 1e7)),
            int(round(lon * 1e7)), int(round(alt * 1000)), 80, 120, int(round(ground * 100)),
            cog, 12, int(round(alt * 1000)), 300, 500, 100, 0, 0)

    def _gnss_raw(self, readings, t: float):
        """GPS_RAW_INT of the plant's GNSS: its fix type (0, NO_GPS, once it is off, failed or silent
        for `sensor_readings.TIMEOUT_S`, or with too few satellites for a fix, whose count it
        still reports, as PX4 SIH's SIM_GPS_USED below 4), satellites, eph / epv [cm], position
        (geodetic about the origin) and NED velocity at the fix's time."""
        r = readings.raw
        fix = readings.gnss_fix(t)
        x, y, z = _triple(r, sig.R_GNSS_POS)
        if not (fix and math.isfinite(x + y + z)):
            t_fix = float(r[sig.R_T_GNSS])
            talking = (t_fix == t_fix and t - t_fix <= TIMEOUT_S[sig.R_T_GNSS]
                       and math.isfinite(float(r[sig.R_SATELLITES])))
            sats = int(r[sig.R_SATELLITES]) if talking else 0
            return M.MAVLink_gps_raw_int_message(int(t * 1e6), M.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, 65535, 65535, 0,
                                                 65535, sats, 0, 0, 0, 0, 0, 0)
        lat, lon, alt = self.status.origin.to_global(x, y, z)
        vn, ve, _vd = frames.enu_to_ned(*_triple(r, sig.R_GNSS_VEL))
        ground = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) if ground > 0.2 else 65535
        eph, epv = (min(int(round(float(r[i]) * 100)), 65535) for i in (sig.R_EPH, sig.R_EPV))
        return M.MAVLink_gps_raw_int_message(
            int(float(r[sig.R_T_GNSS]) * 1e6), int(r[sig.R_FIX_TYPE]), int(round(lat * 1e7)), int(round(lon * 1e7)),
            int(round(alt * 1000)), eph, epv, int(round(ground * 100)), cog, int(r[sig.R_SATELLITES]),
            int(round(alt * 1000)), int(float(r[sig.R_EPH]) * 1000), int(float(r[sig.R_EPV]) * 1000), 300, 0, 0)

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

    # -- streams of issue 14 (from the sample and the controller) -------------------------------
    def _rates_frd(self, s):
        """Body rates (FRD) [rad/s]: the observer's estimate in flight, zero on the ground."""
        fc = self.controller.fc
        if fc is not None and self.status.flying:
            est = fc.inner.estimate
            return frames.body_rates_frd(float(s[S_PHI]), float(s[S_THETA]), float(est[1]), float(est[3]),
                                         float(est[5]))
        return (0.0, 0.0, 0.0)

    def _quaternion(self, s):
        """(w, x, y, z) of the attitude (NED <- FRD)."""
        return frames.quaternion_from_euler(*frames.euler_core_to_frd(float(s[S_PHI]), float(s[S_THETA]),
                                                                        float(s[S_PSI])))

    def _thrust(self) -> float:
        """Commanded total thrust F_t [N] (0 on the ground)."""
        fc = self.controller.fc
        return float(fc.command[0]) if fc is not None and self.status.flying else 0.0

    def _odometry(self, mid, s, t, requested):
        """ODOMETRY: position in LOCAL_NED, attitude quaternion, velocity in BODY_FRD (the NED
        velocity rotated by the attitude), body rates; covariances unknown (NaN)."""
        n, e, d = frames.enu_to_ned(float(s[S_X]), float(s[S_Y]), float(s[S_Z]))
        v_ned = frames.enu_to_ned(float(s[S_VX]), float(s[S_VY]), float(s[S_VZ]))
        q = self._quaternion(s)
        vb = _rotate_to_body(q, v_ned)
        nan21 = [math.nan] + [0.0] * 20
        return M.MAVLink_odometry_message(
            int(float(s[0]) * 1e6), M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, n, e, d, list(q), *vb,
            *self._rates_frd(s), nan21, list(nan21), 0, M.MAV_ESTIMATOR_TYPE_NAIVE, 100)

    def _imu_values(self, s):
        """(specific force FRD [m/s^2], rates FRD [rad/s], field FRD [gauss], pressure [hPa],
        altitude AMSL [m], temperature [deg C], HIGHRES_IMU fields_updated). With the plant's
        raw sensors (`_raw_imu_values`) theirs; else no accelerometer model: the specific force
        is the commanded thrust over the mass along body -z in flight, and -g (at rest) on the
        ground, the rates the observer's, the field and the pressure the models' at the
        measured attitude and altitude."""
        if self.status.sensors.present:
            return self._raw_imu_values(self.status.sensors.raw)
        quad = self.quad
        q = self._quaternion(s)
        if self.status.flying:
            acc = (0.0, 0.0, -self._thrust() / quad.m)
        else:
            acc = _rotate_to_body(q, (0.0, 0.0, -quad.g))
        mag = _rotate_to_body(q, MAG_NED_GAUSS)
        alt = self.status.origin.alt_m + float(s[S_Z])
        return acc, self._rates_frd(s), mag, pressure_hpa(alt), alt, ISA_T0_C - 0.0065 * alt, 0x1FFF

    @staticmethod
    def _raw_imu_values(r):
        """`_imu_values` of the plant's raw sensors (body FLU -> FRD); the pressure altitude of
        the ISA; fields_updated without the bits of sensors not valid (off, failed)."""
        acc = frames.flu_to_frd(*_triple(r, sig.R_ACCEL))
        gyro = frames.flu_to_frd(*_triple(r, sig.R_GYRO))
        mag = frames.flu_to_frd(*_triple(r, sig.R_MAG))
        p = float(r[sig.R_PRESSURE]) / 100.0
        valid = int(r[sig.R_VALID])
        updated = 0
        for bit, fields in _HIGHRES_FIELDS:
            if valid & bit:
                updated |= fields
        return acc, gyro, mag, p, pressure_altitude(p), float(r[sig.R_TEMPERATURE]), updated

    def _highres_imu(self, mid, s, t, requested):
        """HIGHRES_IMU: see `_imu_values`."""
        acc, gyro, mag, p, alt, temp, updated = self._imu_values(s)
        return M.MAVLink_highres_imu_message(int(float(s[0]) * 1e6), *acc, *gyro, *mag, p, 0.0, alt, temp,
                                             updated, 0)

    def _scaled_imu(self, mid, s, t, requested):
        """SCALED_IMU: the HIGHRES_IMU values in [mG], [mrad/s], [mgauss] (0 for a sensor not valid)."""
        acc, gyro, mag, _p, _alt, temp, _updated = self._imu_values(s)
        mg = [_milli(a / 9.80665) for a in acc]
        mr = [_milli(w) for w in gyro]
        mga = [_milli(m) for m in mag]
        return M.MAVLink_scaled_imu_message(_time_boot_ms(float(s[0])), *mg, *mr, *mga,
                                            int(round(temp * 100)) if temp == temp else 0)

    def _scaled_pressure(self, mid, s, t, requested):
        """SCALED_PRESSURE: the plant's barometer (pressure [hPa], temperature [cdeg C]) if it
        has raw sensors, else the ISA static pressure at the measured altitude; no airspeed sensor."""
        readings = self.status.sensors
        if readings.present:
            r = readings.raw
            p, temp = float(r[sig.R_PRESSURE]) / 100.0, float(r[sig.R_TEMPERATURE])
            if not int(r[sig.R_VALID]) & sig.VALID_BARO or not math.isfinite(p + temp):
                return None  # no barometer to report (off)
        else:
            alt = self.status.origin.alt_m + float(s[S_Z])
            p, temp = pressure_hpa(alt), ISA_T0_C - 0.0065 * alt
        return M.MAVLink_scaled_pressure_message(_time_boot_ms(float(s[0])), p, 0.0, int(round(temp * 100)), 0)

    def _altitude(self, mid, s, t, requested):
        """ALTITUDE [m]: AMSL, local (up from the origin), above home, above the flat ground."""
        z = float(s[S_Z])
        amsl = self.status.origin.alt_m + z
        return M.MAVLink_altitude_message(int(float(s[0]) * 1e6), amsl, amsl, z, z - self.status.home[2], z,
                                          max(z, 0.0))

    def _estimator_status(self, mid, s, t, requested):
        """ESTIMATOR_STATUS of the solution flown on: with QP_NAV_SRC 1 the EKF's solution flags,
        test ratios (innovation^2 / (gate^2 S), as EKF2's) and 1-sigma accuracies [m]; on the
        plant's exact state (QP_NAV_SRC 0, or no raw sensors) every flag good unless the sensors
        are lost, small ratios (the EKF that runs beside is in the log's estimator_status)."""
        nav = self.navigation
        tu = int(float(s[0]) * 1e6)
        if nav is None or not nav.flies_on_ekf:
            ok = not self.commander.sensor_lost
            flags = (M.ESTIMATOR_ATTITUDE | M.ESTIMATOR_VELOCITY_HORIZ | M.ESTIMATOR_VELOCITY_VERT |
                     M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_POS_VERT_ABS |
                     M.ESTIMATOR_PRED_POS_HORIZ_REL | M.ESTIMATOR_PRED_POS_HORIZ_ABS) if ok else M.ESTIMATOR_ATTITUDE
            return M.MAVLink_estimator_status_message(tu, flags, 0.1, 0.1, 0.1, 0.1, 0.1, 0.0, 0.8, 1.2)
        flags, vel, pos, hgt, mag, sigma_h, sigma_v = nav.solution(t)[:7]
        return M.MAVLink_estimator_status_message(tu, flags, vel, pos, hgt, mag, 0.0, 0.0, sigma_h, sigma_v)

    def _attitude_target(self, mid, s, t, requested):
        """ATTITUDE_TARGET: the set-point conversion's (10) angles (the outer loop's phi_d,
        theta_d, psi_d) and thrust over twice the hover thrust; rates ignored. On the ground
        the attitude now and thrust 0."""
        fc = self.controller.fc
        if fc is not None and self.status.flying:
            sp = fc.setpoints  # the heading reference, not the inner loop's psi~_d (lag-compensated)
            q = frames.quaternion_from_euler(*frames.euler_core_to_frd(float(sp[0]), float(sp[1]), fc.heading))
        else:
            q = self._quaternion(s)
        quad = self.quad
        thrust = min(self._thrust() / (2 * quad.m * quad.g), 1.0)
        mask = M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE \
            | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        return M.MAVLink_attitude_target_message(_time_boot_ms(float(s[0])), mask, list(q), 0.0, 0.0, 0.0, thrust)

    def _position_target_global(self, mid, s, t, requested):
        """POSITION_TARGET_GLOBAL_INT: where the navigator is taking the vehicle, in every mode
        (PX4's current position set-point: the leg's end or the hold point, not the reference
        moving along the leg; the measured position on the ground); altitude AMSL."""
        tx, ty, tz = self.navigator.hold_point if self.status.flying else self.status.position
        lat, lon, alt = self.status.origin.to_global(tx, ty, tz)
        return M.MAVLink_position_target_global_int_message(
            _time_boot_ms(float(s[0])), M.MAV_FRAME_GLOBAL_INT, _POSITION_ONLY, int(round(lat * 1e7)),
            int(round(lon * 1e7)), alt, 0, 0, 0, 0, 0, 0, 0, 0)

    def _nav_controller_output(self, mid, s, t, requested):
        """NAV_CONTROLLER_OUTPUT: desired roll / pitch / yaw of (10) [deg], bearing and distance
        to the leg's target [deg, m], altitude error to it [m]; zeros on the ground."""
        fc = self.controller.fc
        if fc is None or not self.status.flying:
            return M.MAVLink_nav_controller_output_message(0.0, 0.0, 0, 0, 0, 0.0, 0.0, 0.0)
        sp = fc.setpoints
        roll, pitch, yaw = frames.euler_core_to_frd(float(sp[0]), float(sp[1]), fc.heading)
        leg = self.navigator.leg
        tx, ty, tz = leg.target if leg is not None else self.navigator.hold_point
        x, y, z = float(s[S_X]), float(s[S_Y]), float(s[S_Z])
        dn, de = frames.enu_to_ned(tx - x, ty - y, 0.0)[:2]
        bearing = int(round(math.degrees(math.atan2(de, dn)))) % 360 if math.hypot(dn, de) > 0.1 else 0
        return M.MAVLink_nav_controller_output_message(
            math.degrees(roll), math.degrees(pitch), int(round(math.degrees(yaw))), bearing,
            min(int(round(math.hypot(dn, de))), 65535), tz - z, 0.0, 0.0)

    def _servo_output_raw(self, mid, s, t, requested):
        """SERVO_OUTPUT_RAW: outputs 1-4 the rotor speeds as PWM [us], 1000 + 1000 Omega /
        (2 Omega_hover) (hover at 1500), 900 when disarmed (PX4's PWM_DISARMED); outputs 5-8
        the actuator set's (`autopilot.vehicle.actuator_outputs`, 0 without a function).

        The vehicle does not see the plant's rotor speeds: these are eq. (4)
        (`quadwire.mixing.rotor_speeds`) applied to the commanded wrench, unsaturated, so a motor
        fault in the plant does not show here."""
        pwm = self._pwm() + self._spare_pwm()
        return M.MAVLink_servo_output_raw_message(int(float(s[0]) * 1e6) & 0xFFFFFFFF, 0, *pwm, *([0] * 8))

    def _spare_pwm(self) -> list[int]:
        return self.outputs.spare_pwm() if self.outputs is not None else [0] * 4

    def _pwm(self) -> list[int]:
        """The four motor outputs [us] of SERVO_OUTPUT_RAW (see there)."""
        if not self.status.armed:
            return [900] * 4
        if not self.status.flying:
            return [1000] * 4
        c = self.controller.fc.command
        rotor_speeds(float(c[0]), float(c[1]), float(c[2]), float(c[3]), self.quad.b, self.quad.d, math.inf,
                     self._rotors)
        return [max(1000, min(2000, int(round(1000 + 1000 * w / self._omega_ref)))) for w in self._rotors]

    def _actuator_output_status(self, mid, s, t, requested):
        """ACTUATOR_OUTPUT_STATUS (375, on request: MAVSDK's set_rate_actuator_output_status):
        the eight outputs of SERVO_OUTPUT_RAW [us]; active = the outputs in use (the motors and
        the spare ones up to the last with a function; PX4: the output count)."""
        pwm = self._pwm() + self._spare_pwm()
        active = self.outputs.active() if self.outputs is not None else 4
        return M.MAVLink_actuator_output_status_message(int(float(s[0]) * 1e6), active,
                                                        [float(v) for v in pwm] + [0.0] * 24)

    def _vibration(self, mid, s, t, requested):
        """VIBRATION: no vibration model (the plant's sensor noise is on angles and positions,
        not on an accelerometer): zero vibration and no clipping."""
        return M.MAVLink_vibration_message(int(float(s[0]) * 1e6), 0.0, 0.0, 0.0, 0, 0, 0)


def _rotate_to_body(q, v):
    """Vector `v` in NED -> body FRD, with the attitude quaternion q = (w, x, y, z) (NED <- FRD)."""
    return frames.rotate_ned_to_frd(q, v)


def _triple(raw, at: int) -> tuple[float, float, float]:
    """raw[at:at+3] as three floats (a vector of the raw sensors)."""
    return float(raw[at]), float(raw[at + 1]), float(raw[at + 2])
