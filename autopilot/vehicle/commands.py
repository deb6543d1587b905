"""The command table: COMMAND_LONG / COMMAND_INT id -> a small handler with its own checks (pure).

Every command gets a COMMAND_ACK; an id not in :data:`COMMANDS` gets MAV_RESULT_UNSUPPORTED
at once, so clients do not wait for retries. A handler is

    handler(v, p, frame, t, t_wall) -> (MAV_RESULT, text, extra replies)

with `v` the :class:`~autopilot.vehicle.vehicle.Vehicle` (its parts: commander, navigator, offboard,
failures, messages, telemetry), `p` the seven parameters as floats (COMMAND_INT's global x/y
already in degrees, NaN where unset), `frame` the MAV_FRAME (MAV_FRAME_GLOBAL for
COMMAND_LONG), t and t_wall simulation and wall-clock time [s]. A non-empty text goes out as
STATUSTEXT after the ACK (WARNING if refused, INFO if accepted).
"""
from __future__ import annotations

import math

from autopilot import frames
from autopilot import parameters as P
from autopilot.mavlink.command_params import COMMAND_SLOTS, first_unused_slot_set
from autopilot.mavlink.dialect import QP_CMD_ADDITIVE_FAULT, Mode, command_ack, mode_from_custom, statustext
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.mission import SCALED_XY_COMMANDS, scaled_param
from autopilot.vehicle.commander import ATTITUDE_MODES_REFUSED, PX4_ATTITUDE_MAIN_MODES
from autopilot.vehicle.messages import autopilot_version_message, protocol_version_message
from autopilot.vehicle.navigator import position_error
from autopilot.vehicle.offboard import MAX_TARGET_SPEED

__all__ = ["COMMANDS", "ARM_FORCE_MAGIC", "handle_command", "command_params", "unused_param"]

ARM_FORCE_MAGIC = 21196.0
"""param2 of COMPONENT_ARM_DISARM that skips the checks (PX4 and ArduPilot convention)."""

A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
_GLOBAL_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                  M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_RELATIVE_FRAMES = (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
_INT32_UNSET = 2**31 - 1
"""COMMAND_INT's "unset" value of x / y."""


def command_params(msg) -> tuple[list, int]:
    """(seven parameters, frame) of a COMMAND_LONG or COMMAND_INT (global x/y in degrees;
    DO_SET_ACTUATOR's x/y its actuators 5 and 6, NaN for INT32_MAX)."""
    if msg.get_type() == "COMMAND_INT":
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
        frame = msg.frame
        if frame in _GLOBAL_FRAMES:
            p[4] = math.nan if msg.x == _INT32_UNSET else msg.x * 1e-7
            p[5] = math.nan if msg.y == _INT32_UNSET else msg.y * 1e-7
        elif msg.command in SCALED_XY_COMMANDS:   # params 5, 6 x 1e7 whatever the frame (PX4)
            p[4], p[5] = scaled_param(msg.x), scaled_param(msg.y)
        return p, frame
    return [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7], M.MAV_FRAME_GLOBAL


def unused_param(msg) -> int:
    """The first parameter slot (1-7) the command does not use but that holds a value (0:
    none): PX4 denies such a command (:mod:`autopilot.mavlink.command_params`)."""
    mask = COMMAND_SLOTS.get(int(msg.command))
    if mask is None:
        return 0
    floats = (msg.param1, msg.param2, msg.param3, msg.param4)
    if msg.get_type() == "COMMAND_INT":
        return first_unused_slot_set(mask, floats, (msg.x, msg.y, msg.z))
    return first_unused_slot_set(mask, floats + (msg.param5, msg.param6, msg.param7))


def handle_command(v, msg, t_sim: float, t_wall: float) -> list:
    """COMMAND_ACK (to the sender), a STATUSTEXT if there is something to say, then any replies."""
    cmd = int(msg.command)
    p, frame = command_params(msg)
    handler = COMMANDS.get(cmd)
    slot = unused_param(msg)
    if slot:
        result, why, extra = D, f"command {cmd}: param{slot} is not used and must be 0 or NaN", []
    elif handler is None:
        result, why, extra = U, "", []
    else:
        result, why, extra = handler(v, p, frame, t_sim, t_wall)
    replies = [command_ack(cmd, result, msg.get_srcSystem(), msg.get_srcComponent())]
    if why:
        sev = M.MAV_SEVERITY_WARNING if result != A else M.MAV_SEVERITY_INFO
        replies.append(statustext(sev, why))
    replies.extend(extra)
    return replies


def _int_or(x: float, default: int) -> int:
    return int(x) if math.isfinite(x) else default


def global_to_core(v, lat, lon, alt, frame, t, fence: bool = True):
    """Command position (NaN: keep the current one) -> (core position [m], "") or (None, why).

    lat, lon [deg]; alt [m] AMSL, or above home in the relative frames; `fence`: a position
    outside the geofence is refused too.
    """
    st = v.status
    x, y, z = v.navigator.here(t)
    if math.isfinite(lat) and math.isfinite(lon):
        if not (-90 <= lat <= 90) or not (-180 <= lon <= 180):
            return None, "latitude/longitude out of range"
        if not (lat == 0 and lon == 0):  # 0/0 means "here" to MAVSDK and QGC
            x, y, _ = st.origin.to_local(lat, lon, st.origin.alt_m)
    elif math.isfinite(lat) != math.isfinite(lon):
        return None, "latitude and longitude must both be given"
    if math.isfinite(alt):
        z = alt + (st.home_alt_amsl if frame in _RELATIVE_FRAMES else 0.0) - st.origin.alt_m
    elif not (alt != alt):
        return None, "altitude not finite"
    why = position_error((x, y, z), v.params)
    if not why and fence and v.navigator.geofence.violation((x, y, z)):
        why = "Reposition is outside geofence"   # PX4's navigator refuses it too
    return ((x, y, z), "") if not why else (None, why)


# -- arming and modes ----------------------------------------------------------------------------
def _run_prearm_checks(v, p, frame, t, t_wall):
    """MAV_CMD_RUN_PREARM_CHECKS: accepted, armed or not, as PX4's commander does; the checks
    run again and their report (`autopilot.vehicle.health_report`) goes out as events."""
    v.health_report.request()
    return A, "", []


def _arm_disarm(v, p, frame, t, t_wall):
    force = p[1] == ARM_FORCE_MAGIC
    if p[0] == 1:
        r, why = v.commander.arm(t, force)
    elif p[0] == 0:
        r, why = v.commander.disarm(t, "command", force)
    else:
        r, why = D, "param1 must be 0 or 1"
    return r, why if r != A else "", []


def _set_mode(v, p, frame, t, t_wall):
    if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return U, "only PX4 custom modes are supported", []
    mode = mode_from_custom(int(p[1]), int(p[2]))
    if mode is None:
        if int(p[1]) in PX4_ATTITUDE_MAIN_MODES:
            return U, ATTITUDE_MODES_REFUSED, []
        return U, f"mode {int(p[1])}/{int(p[2])} unsupported", []
    r, why = v.commander.set_mode(mode, t, t_wall)
    return r, why, []


def _takeoff(v, p, frame, t, t_wall):
    home_z = v.status.home[2]
    alt = p[6]
    if alt != alt:
        z = home_z + v.params[P.MIS_TAKEOFF_ALT]
    elif not math.isfinite(alt):
        return D, "takeoff altitude not finite", []
    elif frame in _RELATIVE_FRAMES:
        z = alt + home_z
    else:  # COMMAND_LONG: AMSL, as PX4 reads param7
        z = alt - v.status.origin.alt_m
    if not (0.5 <= z - home_z <= v.params[P.QP_ALT_MAX]):
        return D, f"takeoff altitude {z - home_z:.1f} m out of range", []
    if v.status.flying:
        return D, "already flying", []
    why = v.commander.failsafes.estimate.refusal(Mode.TAKEOFF)
    if why:
        return D, why, []
    v.commander.takeoff(t, z)
    return A, "", []


def _land(v, p, frame, t, t_wall):
    r, why = v.commander.set_mode(Mode.LAND, t, t_wall)
    if r == A and not why:   # PX4's commander says so on every accepted NAV_LAND (also in LAND)
        why = LANDING_HERE
    return r, why, []


LANDING_HERE = "Landing at current position"


def _return_to_launch(v, p, frame, t, t_wall):
    # On the ground PX4 accepts it too (a mode change is always allowed while disarmed; landed,
    # RTL stays on the ground): the mode becomes RTL and nothing flies.
    r, why = v.commander.set_mode(Mode.RTL, t, t_wall)
    return r, why, []


# -- missions ------------------------------------------------------------------------------------
def _mission_start(v, p, frame, t, t_wall):
    nav = v.navigator
    n = len(nav.mission.items)
    if n == 0:
        return D, "no mission uploaded", []
    first = _int_or(p[0], 0)
    if not 0 <= first < n:
        return D, f"mission item {first} does not exist", []
    nav.missions.mission_seq = first
    nav.missions.mission_phase = "idle"
    r, why = v.commander.set_mode(Mode.MISSION, t, t_wall)
    return r, why, []


def _set_mission_current(v, p, frame, t, t_wall):
    seq = _int_or(p[0], -1)
    if not v.navigator.missions.set_current(seq, t):
        return D, f"mission item {seq} does not exist", []
    if p[1] == 1:  # param2: reset the DO_JUMP counters (PX4)
        v.navigator.missions.jumps = {}
    return A, "", [v.navigator.missions.mission_current()]


# -- navigation ----------------------------------------------------------------------------------
def _reposition(v, p, frame, t, t_wall):
    if not (v.status.armed and v.status.flying):
        return D, "reposition: not flying", []
    why = v.commander.failsafes.estimate.refusal(Mode.LOITER)
    if why:
        return D, why, []
    target, why = global_to_core(v, p[4], p[5], p[6], frame, t, fence=False)
    if target is None:
        return D, f"reposition refused: {why}", []
    fence, params = v.navigator.geofence, v.params
    if fence.path_violation(v.commander.fence_position(t), target, fence=fence.action >= 2,
                            margin=params.get_int(P.GF_CONT_ACTION) >= 2):
        # PX4: the commander accepts the Go-to and switches to Hold, the navigator refuses the
        # target (outside the fence or within its contingency margin, or across either) when
        # that breach would be held, returned or landed (GF_ACTION / GF_CONT_ACTION 2 and up)
        v.status.text(M.MAV_SEVERITY_CRITICAL, "Reposition is outside geofence")
        if v.status.mode != Mode.LOITER:
            v.commander.set_mode(Mode.LOITER, t, t_wall)
        return A, "", []
    if math.isfinite(p[0]) and p[0] > 0:  # param1: ground speed [m/s], -1 keeps it
        if p[0] > MAX_TARGET_SPEED:
            return D, "reposition speed out of range", []
        v.navigator.speed_xy = p[0]
    # param4: yaw (NED, from North, clockwise) in radians as PX4 reads it and MAVSDK's goto_location
    # sends it (the MAVLink text says degrees); NaN keeps the heading
    yaw = frames.psi_from_yaw_ned(p[3]) if math.isfinite(p[3]) else math.nan
    v.commander.goto(t, target, yaw)
    return A, "", []


def _condition_yaw(v, p, frame, t, t_wall):
    """DO_CONDITION_YAW (115): param1 angle [deg], param2 rate [deg/s] (0: MPC_YAWRAUTO_MAX,
    faster is capped at it), param3 direction (-1 counter-clockwise, 1 clockwise, 0 shortest),
    param4 0 absolute (NED yaw), 1 relative to the heading now."""
    fc = v.controller.fc
    if not (v.status.armed and v.status.flying) or fc is None:
        return D, "condition yaw: not flying", []
    angle, rate, direction, relative = p[0], p[1], p[2], p[3]
    if not math.isfinite(angle) or (not relative and not 0.0 <= angle <= 360.0) or abs(angle) > 360.0:
        return D, "condition yaw: angle out of range", []
    direction = _int_or(direction, 0)
    if direction not in (-1, 0, 1):
        return D, "condition yaw: direction must be -1, 0 or 1", []
    if not math.isfinite(rate) or rate < 0.0:
        return D, "condition yaw: rate out of range", []
    v.navigator.heading.auto_yaw_limits()
    rate_max = math.radians(v.params[P.MPC_YAWRAUTO_MAX])
    if rate > 0.0:
        fc.set_yaw_limits(min(math.radians(rate), rate_max), math.radians(v.params[P.MPC_YAWRAUTO_ACC]))
    # core psi turns counter-clockwise: NED clockwise (direction 1) is psi decreasing
    if relative == 1:
        delta = math.radians(angle) * (direction if direction != 0 else 1)
        fc.turn_to(fc.heading - delta)
    elif relative == 0:
        fc.set_heading(frames.psi_from_yaw_ned(math.radians(angle)), -direction)
    else:
        return D, "condition yaw: param4 must be 0 or 1", []
    return A, "", []


def _set_home(v, p, frame, t, t_wall):
    st = v.status
    if p[0] == 1:  # here
        x, y, z = st.position
        st.home = (x, y, max(z, 0.0))
    else:
        target, why = global_to_core(v, p[4], p[5], p[6], M.MAV_FRAME_GLOBAL, t)
        if target is None or not all(math.isfinite(c) for c in p[4:7]):
            return D, f"home refused: {why or 'position missing'}", []
        st.home = target
    st.home_valid = True
    v.messages.observe(t)  # the new home's time and heading
    st.send(v.messages.home_position())  # on change, to every link
    return A, "", []


def _change_speed(v, p, frame, t, t_wall):
    speed_ok = math.isfinite(p[1]) and (p[1] == -1 or 0 < p[1] <= MAX_TARGET_SPEED)
    if not speed_ok or int(p[0]) not in (0, 1, 2, 3):
        return D, "speed out of range", []
    v.navigator.change_speed(int(p[0]), p[1])
    return A, "", []


# -- telemetry -----------------------------------------------------------------------------------
def _set_message_interval(v, p, frame, t, t_wall):
    # Per link, as PX4 (one rate table per MAVLink instance): the link the command came on.
    if not v.telemetry.set_interval(_int_or(p[0], -1), p[1], t, getattr(v, "link", None)):
        return U, "", []
    return A, "", []


def _get_message_interval(v, p, frame, t, t_wall):
    mid = _int_or(p[0], -1)
    return A, "", [M.MAVLink_message_interval_message(mid, v.telemetry.interval_us(mid, getattr(v, "link", None)))]


def _request_message(v, p, frame, t, t_wall):
    mid = _int_or(p[0], -1)
    msg = v.messages.build(mid, t, requested=True)
    if msg is None and mid == M.MAVLINK_MSG_ID_HOME_POSITION:
        return D, _NO_HOME, []   # PX4: its HOME_POSITION stream has nothing to send yet
    if msg is None:
        return U, "", []
    return A, "", [msg]


_NO_HOME = "no home position yet (GNSS not usable)"


def _get_home_position(v, p, frame, t, t_wall):  # deprecated, still sent by MAVProxy
    msg = v.messages.home_position()
    return (A, "", [msg]) if msg is not None else (D, _NO_HOME, [])


def _request_protocol_version(v, p, frame, t, t_wall):  # 519: ACK, then PROTOCOL_VERSION
    return A, "", [protocol_version_message()]


def _request_flight_information(v, p, frame, t, t_wall):  # 528, deprecated for REQUEST_MESSAGE 264
    return A, "", [v.messages.flight_information(t)]


def _autopilot_capabilities(v, p, frame, t, t_wall):
    return A, "", [autopilot_version_message(v.sysid)]


# -- faults --------------------------------------------------------------------------------------
def _inject_failure(v, p, frame, t, t_wall):
    r, why = v.failures.inject_failure(p, t)
    return r, why, []


def _additive_fault(v, p, frame, t, t_wall):
    r, why = v.failures.additive(p, t)
    return r, why, []


# -- actuator outputs ---------------------------------------------------------------------------
def _set_actuator(v, p, frame, t, t_wall):
    """DO_SET_ACTUATOR (187): the actuator set's values (`autopilot.vehicle.actuator_outputs`)."""
    why = v.outputs.set_actuators(p)
    return (D, why, []) if why else (A, "", [])


COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
    M.MAV_CMD_RUN_PREARM_CHECKS: _run_prearm_checks,
    M.MAV_CMD_DO_SET_MODE: _set_mode,
    M.MAV_CMD_NAV_TAKEOFF: _takeoff,
    M.MAV_CMD_NAV_LAND: _land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: _return_to_launch,
    M.MAV_CMD_MISSION_START: _mission_start,
    M.MAV_CMD_DO_SET_MISSION_CURRENT: _set_mission_current,
    M.MAV_CMD_DO_REPOSITION: _reposition,
    M.MAV_CMD_DO_SET_HOME: _set_home,
    M.MAV_CMD_CONDITION_YAW: _condition_yaw,
    M.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: _request_message,
    M.MAV_CMD_GET_HOME_POSITION: _get_home_position,
    M.MAV_CMD_REQUEST_PROTOCOL_VERSION: _request_protocol_version,
    M.MAV_CMD_REQUEST_FLIGHT_INFORMATION: _request_flight_information,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _autopilot_capabilities,
    M.MAV_CMD_INJECT_FAILURE: _inject_failure,
    M.MAV_CMD_DO_SET_ACTUATOR: _set_actuator,
    QP_CMD_ADDITIVE_FAULT: _additive_fault,
}
"""Command id -> handler ``(v, p, frame, t, t_wall) -> (MAV_RESULT, text, extra replies)``."""
