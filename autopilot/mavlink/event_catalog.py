"""The events quadpilot raises, and the libevents metadata that names them (pure).

One table (:data:`EVENTS`, :data:`ENUMS`) gives each event's name, message, log levels and
arguments; from it come the ids the vehicle sends (:func:`encode`) and the events JSON a ground
station decodes them with (:func:`events_json`, served over MAVLink FTP by
`autopilot.mavlink.component_metadata`), so the two cannot disagree.

The format is libevents' (https://github.com/mavlink/libevents, as MAVSDK's Events plugin and
QGroundControl parse it): ``{"version": 2, "components": {"1": {"namespace": "px4", "enums":
{...}, "event_groups": {"default": {"events": {"<sub id>": {...}}}}}}}``. An event's id is
``component id << 24 | sub id``; the sub id is PX4's ``events::ID(name)``, the 32-bit FNV-1a
hash of the name masked to 24 bits, so an event PX4 also has keeps PX4's id. Messages use
libevents' ``{N}`` placeholders (1-based argument index); an enum argument shows its entry's
description. MAVSDK shows an event only if its group is "default" and its external log level
is Emergency..Debug.

Where PX4 raises the same event the name, message, levels and arguments are PX4's (commander's
``commander_arm_denied_resolve_failures`` and failsafe ``commander_failsafe_enter*``
(``src/modules/commander/failsafe/framework.cpp``), navigator's ``navigator_geofence_violation``)
and the enums are PX4's (``src/lib/events/enums.json``); quadpilot's additions are marked
below: PX4's arming denial names no reason (its health and arming check protocol does), so
``commander_arm_denied_reason`` says the reason in the message ("Arming denied: Emergency
geofence breach"); ``failsafe_cause_t`` gains the causes PX4 1.15's enum lacks (the
geofences', offboard and sensor loss); ``geofence_violation_reason_t`` the contingency
geofence's reasons.
"""
from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field

from autopilot.mavlink.dialect import Mode

__all__ = ["EventDef", "EnumDef", "EVENTS", "ENUMS", "COMPONENT_ID", "NAMESPACE", "event_id", "sub_id",
           "encode", "events_json", "LOG", "ARMING_REASONS", "describe"]

COMPONENT_ID = 1
"""MAV_COMP_ID_AUTOPILOT1: the component the events come from."""
NAMESPACE = "px4"
"""The namespace of component 1's events (quadpilot stands in for PX4 on the wire)."""

LOG = {"emergency": 0, "alert": 1, "critical": 2, "error": 3, "warning": 4, "notice": 5, "info": 6,
       "debug": 7, "protocol": 8, "disabled": 9}
"""libevents' log levels (events::Log): EVENT.log_levels = internal << 4 | external."""

_FORMATS = {"uint8_t": "B", "int8_t": "b", "uint16_t": "H", "int16_t": "h", "uint32_t": "I", "int32_t": "i",
            "uint64_t": "Q", "int64_t": "q", "float": "f"}


@dataclass(frozen=True)
class EnumDef:
    """A libevents enum: its base type and entries value -> (name, description)."""

    type: str
    description: str
    entries: dict[int, tuple[str, str]]
    bitfield: bool = False   # a value is an OR of entries (libevents' "is_bitfield")

    def check(self, value: int) -> bool:
        """`value` is an entry (a bitfield: an OR of entries)."""
        if self.bitfield:
            return value & ~sum(self.entries) == 0
        return value in self.entries

    def value_of(self, name: str) -> int:
        for value, (entry, _) in self.entries.items():
            if entry == name:
                return value
        raise KeyError(f"no entry {name!r}")


@dataclass(frozen=True)
class EventDef:
    """One event: ``arguments`` are (name, type) with type a base type or an enum's name."""

    message: str
    external: str
    internal: str
    arguments: tuple[tuple[str, str], ...] = ()
    description: str = ""
    group: str = "default"
    ours: bool = False   # quadpilot's, not PX4's
    extra: dict = field(default_factory=dict)   # e.g. "type": "append_health_and_arming_messages"


ENUMS: dict[str, EnumDef] = {
    "failsafe_cause_t": EnumDef("uint8_t", "Cause for entering failsafe", {
        0: ("generic", ""),
        1: ("manual_control_loss", "manual control loss"),
        2: ("gcs_connection_loss", "GCS connection loss"),
        3: ("low_battery_level", "low battery level"),
        4: ("critical_battery_level", "critical battery level"),
        5: ("emergency_battery_level", "emergency battery level"),
        6: ("low_remaining_flight_time", "low remaining flight time"),
        # quadpilot's (PX4 1.15's enum ends at 6)
        7: ("emergency_geofence_breach", "Emergency geofence breach"),
        8: ("contingency_geofence_breach", "Contingency geofence breach"),
        9: ("offboard_loss", "offboard setpoints lost"),
    }),
    "failsafe_action_t": EnumDef("uint8_t", "failsafe action", {
        0: ("none", ""), 1: ("warn", "warning"), 2: ("fallback_posctrl", "fallback to position control"),
        3: ("fallback_altctrl", "fallback to altitude control"), 4: ("fallback_stabilized", "fallback to stabilized"),
        5: ("hold", "hold"), 6: ("rtl", "RTL"), 7: ("land", "land"), 8: ("descend", "descend"),
        9: ("disarm", "disarm"), 10: ("terminate", "terminate"),
    }),
    "geofence_violation_reason_t": EnumDef("uint8_t", "Reason for geofence violation", {
        0: ("dist_to_home_exceeded", "maximum distance to Home exceeded"),
        1: ("max_altitude_exceeded", "maximum altitude exceeded"),
        2: ("fence_violation", "approaching or outside geofence"),
        # quadpilot's: the contingency geofence's reasons
        3: ("cont_dist_to_home", "within GF_CONT_H_MARGIN of the maximum distance to Home"),
        4: ("cont_fence", "within GF_CONT_H_MARGIN of the geofence"),
    }),
    # quadpilot's: the arming checks' reasons (PX4 reports them through its health and arming
    # check events instead)
    "arming_check_t": EnumDef("uint8_t", "Why arming is refused", {
        0: ("emergency_geofence_breach", "Emergency geofence breach"),
        1: ("contingency_geofence_breach", "Contingency geofence breach"),
        2: ("no_sensor_data", "no sensor data"),
        3: ("sensor_data_lost", "sensor data lost"),
        4: ("not_landed", "vehicle not landed"),
        5: ("no_mission", "no mission"),
        6: ("no_offboard_setpoints", "no offboard setpoints"),
        7: ("no_local_position", "No valid local position estimate"),
        8: ("no_altitude", "No valid altitude estimate"),
        9: ("follow_target_takeoff", "AUTO.FOLLOW_TARGET does not arm: take off first"),
        # the estimator checks (`Navigation.prearm_failures`, QP_NAV_SRC 1)
        10: ("ekf_not_aligned", "ekf2 not aligned (no IMU)"),
        11: ("no_position_estimate", "no position estimate (no GNSS)"),
        12: ("no_height_estimate", "no height estimate"),
        13: ("no_heading_estimate", "no heading estimate (no mag)"),
        14: ("mission_rejected", "Mission rejected"),
        15: ("controller_not_built", "Flight controller not built"),
    }),
    # PX4's (src/lib/events/enums.json): the health and arming check protocol's bitfields. A
    # mode group is one PX4 nav_state (bit 1 << vehicle_status.nav_state).
    "navigation_mode_group_t": EnumDef(
        "uint32_t", "Navigation/flight mode group bits. All modes within a group share the same arming "
        "checks. For now we directly map group == mode.", {
            1 << 0: ("manual", "Fully manual mode (w/o any controller support)"),
            1 << 1: ("altctl", "Altitude mode"), 1 << 2: ("posctl", "Position mode"),
            1 << 3: ("mission", "Mission mode"), 1 << 4: ("loiter", "Loiter"), 1 << 5: ("rtl", "RTL"),
            1 << 10: ("acro", "Acro"), 1 << 14: ("offboard", "Offboard"), 1 << 15: ("stab", "Stabilized"),
            1 << 17: ("takeoff", "Takeoff"), 1 << 18: ("land", "Land"),
            1 << 19: ("follow_target", "Follow Target"), 1 << 20: ("precland", "Precision Land"),
            1 << 21: ("orbit", "Orbit"), 1 << 22: ("vtol_takeoff", "VTOL Takeoff"),
        }, bitfield=True),
    "health_component_t": EnumDef("uint32_t", "Bitfield for subsystems & components", {
        1 << k: entry for k, entry in enumerate((
            ("none", "None"), ("absolute_pressure", "Absolute pressure"),
            ("differential_pressure", "Differential pressure"), ("gps", "GPS"), ("optical_flow", "Optical flow"),
            ("vision_position", "Vision position estimate"), ("distance_sensor", "Distance sensor"),
            ("remote_control", "Remote Control (RC or Joystick)"), ("motors_escs", "Motors/ESCs"),
            ("utm", "UTM"), ("logging", "Logging"), ("battery", "Battery"),
            ("communication_links", "Communication links"), ("rate_controller", "Rate controller"),
            ("attitude_controller", "Attitude controller"), ("position_controller", "Position controller"),
            ("attitude_estimate", "Attitude estimate"), ("local_position_estimate", "Local position estimate"),
            ("mission", "Mission"), ("avoidance", "Avoidance"), ("system", "System"), ("camera", "Camera"),
            ("gimbal", "Gimbal"), ("payload", "Payload"), ("global_position_estimate", "Global position estimate"),
            ("storage", "Storage"), ("parachute", "Parachute"), ("magnetometer", "Magnetometer"),
            ("accel", "Accelerometer"), ("gyro", "Gyroscope"), ("open_drone_id", "Open Drone ID system")))
    }, bitfield=True),
}

ARMING_REASONS = {desc: name for name, desc in ENUMS["arming_check_t"].entries.values()}
"""An arming refusal's text -> its arming_check_t entry (a refusal not here is sent as PX4's
``commander_arm_denied_resolve_failures``)."""

_MODE = ("mode", "uint32_t")   # PX4's first failsafe argument: the user's intended custom_mode

EVENTS: dict[str, EventDef] = {
    "commander_arm_denied_resolve_failures": EventDef(
        "Arming denied: Resolve system health failures first", "critical", "info"),
    "commander_arm_denied_reason": EventDef(
        "Arming denied: {1}", "critical", "info", (("reason", "arming_check_t"),), ours=True,
        description="A pre-arm check failed; the STATUSTEXT \"Preflight Fail: <reason>\" says the same."),
    "commander_failsafe_enter_warn": EventDef(
        "Failsafe warning: {2}", "warning", "warning", (_MODE, ("cause", "failsafe_cause_t")),
        description="No action is triggered."),
    "commander_failsafe_enter": EventDef(
        "{3}: switching to {2}", "critical", "warning",
        (_MODE, ("action", "failsafe_action_t"), ("cause", "failsafe_cause_t"))),
    "commander_failsafe_enter_hold": EventDef(
        "{4}: switching to {2} in {3} seconds", "critical", "warning",
        (_MODE, ("action", "failsafe_action_t"), ("delay", "uint16_t"), ("cause", "failsafe_cause_t"))),
    "commander_failsafe_enter_autopilot_disengaged": EventDef(
        "Failsafe activated: Autopilot disengaged, switching to {2}", "critical", "warning",
        (_MODE, ("action", "failsafe_action_t")),
        description="Failsafe actions that disengage the autopilot (remove position control)"),
    "navigator_geofence_violation": EventDef(
        "Geofence violation: {1}", "warning", "info", (("reason", "geofence_violation_reason_t"),)),
    # The health and arming check protocol (PX4's HealthAndArmingChecks/Common.cpp Report::report;
    # libevents' parse/health_and_arming_checks): the arming summary, one event per failing
    # check, the health summary, in that order (`autopilot.vehicle.health_report`).
    "commander_arming_check_summary": EventDef(
        "Arming check summary event", "protocol", "protocol",
        (("chunk_idx", "uint8_t"), ("error", "health_component_t"), ("warning", "health_component_t"),
         ("can_arm", "navigation_mode_group_t"), ("can_run", "navigation_mode_group_t")),
        group="arming_check", extra={"type": "summary"}),
    "commander_arming_check_failed": EventDef(
        "{3}", "error", "info",
        (("modes", "navigation_mode_group_t"), ("health_component_index", "uint8_t"), ("reason", "arming_check_t")),
        description="A pre-arm check fails for the modes named (the same reason as the STATUSTEXT "
                    "\"Preflight Fail: <reason>\" when arming).",
        group="arming_check", ours=True),
    "commander_health_summary": EventDef(
        "Health report summary event", "protocol", "protocol",
        (("chunk_idx", "uint8_t"), ("is_present", "health_component_t"), ("error", "health_component_t"),
         ("warning", "health_component_t")),
        group="health", extra={"type": "summary"}),
}


def _fnv1a_32(text: str) -> int:
    h = 0x811C9DC5
    for b in text.encode():
        h = ((h ^ b) * 0x01000193) & 0xFFFFFFFF
    return h


def sub_id(name: str) -> int:
    """PX4's events::ID(name): FNV-1a 32 of the name, low 24 bits."""
    return _fnv1a_32(name) & 0xFFFFFF


def event_id(name: str) -> int:
    """The EVENT.id of `name`: component id << 24 | sub id."""
    if name not in EVENTS:
        raise KeyError(f"unknown event {name!r}")
    return COMPONENT_ID << 24 | sub_id(name)


def encode(name: str, *values) -> tuple[int, int, bytes]:
    """(id, log_levels, argument bytes) of event `name` with its arguments (an enum argument by
    entry name or value), little-endian as libevents reads them."""
    ev = EVENTS[name]
    if len(values) != len(ev.arguments):
        raise ValueError(f"{name} takes {len(ev.arguments)} arguments, got {len(values)}")
    packed = b""
    for (arg, kind), value in zip(ev.arguments, values):
        enum = ENUMS.get(kind)
        if enum is not None:
            value = enum.value_of(value) if isinstance(value, str) else int(value)
            if not enum.check(value):
                raise ValueError(f"{name}: {arg} = {value} is not a {kind}")
            kind = enum.type
        packed += struct.pack("<" + _FORMATS[kind], value)
    return event_id(name), LOG[ev.internal] << 4 | LOG[ev.external], packed


def describe(name: str, *values) -> str:
    """The message a ground station shows for the event (libevents' placeholder rule, without
    units or tags): what `tests/autopilot/mavlink/test_events.py` compares MAVSDK's text with."""
    ev = EVENTS[name]
    text = ev.message
    for k, ((_, kind), value) in enumerate(zip(ev.arguments, values), start=1):
        enum = ENUMS.get(kind)
        if enum is not None:
            value = enum.entries[enum.value_of(value) if isinstance(value, str) else int(value)][1]
        text = text.replace(f"{{{k}}}", str(value))
    return text.strip()


def events_json() -> bytes:
    """The libevents definitions of every event (deterministic bytes: its CRC names it)."""
    enums = {name: {"type": e.type, "description": e.description,
                    "entries": {str(v): {"name": n, "description": d} for v, (n, d) in e.entries.items()}}
             for name, e in ENUMS.items()}
    for name, e in ENUMS.items():
        if e.bitfield:
            enums[name]["is_bitfield"] = True
    groups: dict[str, dict] = {}
    for name, ev in EVENTS.items():
        entry = {"name": name, "message": ev.message}
        if ev.description:
            entry["description"] = ev.description
        if ev.arguments:
            entry["arguments"] = [{"name": a, "type": t} for a, t in ev.arguments]
        entry.update(ev.extra)
        groups.setdefault(ev.group, {"events": {}})["events"][str(sub_id(name))] = entry
    # The modes of each mode group (a group is PX4's nav_state): MAVSDK and QGC find the
    # heartbeat's custom_mode here to say whether the current mode can arm.
    mode_groups = {str(m.nav_state): [m.custom_mode] for m in sorted(Mode, key=lambda m: m.nav_state)}
    doc = {"version": 2, "components": {str(COMPONENT_ID): {
        "namespace": NAMESPACE, "enums": enums, "event_groups": groups,
        "supported_protocols": ["health_and_arming_check"],
        "navigation_mode_groups": {"groups": mode_groups}}}}
    return json.dumps(doc, indent=1, sort_keys=True).encode()
