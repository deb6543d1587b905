"""MAV_CMD_RUN_PREARM_CHECKS and PX4's health and arming check report over the events
protocol (issue 20), on the lockstep vehicle (pymavlink framing, no sockets).

Each EVENT is decoded here from the vehicle's own events JSON by libevents' rules (the id's
component and sub id in any event group, arguments unpacked by their types, a bitfield enum as
its value) and the report reassembled as libevents' HealthAndArmingChecks parser does: the
arming summary, the checks, the health summary. MAVSDK 3.x's Events plugin reading the same:
tests/system/test_mavlink_mavsdk.py.
"""
import json
import struct

from mavlink_helpers import Driver, M, item_int, upload, wait_for_health

from autopilot.mavlink import event_catalog as C
from autopilot.mavlink.dialect import Mode
from autopilot.vehicle.health_report import MIN_INTERVAL_S

DOC = json.loads(C.events_json())
COMP = DOC["components"]["1"]
FMT = {"uint8_t": "B", "int8_t": "b", "uint16_t": "H", "uint32_t": "I", "float": "f"}
HOME = (47.397742, 8.545594)


def _definition(event_id):
    for group, g in COMP["event_groups"].items():
        ev = g["events"].get(str(event_id & 0xFFFFFF))
        if ev is not None:
            return group, ev
    raise KeyError(event_id)


def _decode(msg):
    """(group, type, name, [argument values], message text) of an EVENT."""
    assert msg.id >> 24 == 1
    group, ev = _definition(msg.id)
    raw, offset, values, text = bytes(msg.arguments), 0, [], ev["message"]
    for k, arg in enumerate(ev.get("arguments", []), start=1):
        enum = COMP["enums"].get(arg["type"])
        fmt = FMT[enum["type"] if enum else arg["type"]]
        (value,) = struct.unpack_from("<" + fmt, raw, offset)
        offset += struct.calcsize(fmt)
        values.append(value)
        if enum and not enum.get("is_bitfield"):
            text = text.replace(f"{{{k}}}", enum["entries"][str(value)]["description"])
    return group, ev.get("type", ""), ev["name"], values, text


def _group_bit(mode):
    """The mode group of `mode` as a client finds it: its custom_mode in navigation_mode_groups."""
    (index,) = [int(g) for g, modes in COMP["navigation_mode_groups"]["groups"].items() if mode.custom_mode in modes]
    return 1 << index


def _reports(msgs):
    """The complete reports in `msgs`: dicts of can_arm, can_run, error, checks [(text, modes,
    component index)], is_present, in libevents' order (a stray event resets)."""
    out, current = [], None
    for m in msgs:
        if m.get_type() != "EVENT":
            continue
        group, kind, _name, values, text = _decode(m)
        if group == "arming_check" and kind == "summary":
            current = {"can_arm": values[3], "can_run": values[4], "error": values[1], "checks": []}
        elif current is not None and group in ("arming_check", "health") and kind == "":
            current["checks"].append((text, values[0], values[1]))
        elif current is not None and group == "health" and kind == "summary":
            current["is_present"] = values[1]
            out.append(current)
            current = None
    return out


def _health_bit(name):
    return next(int(v) for v, e in COMP["enums"]["health_component_t"]["entries"].items() if e["name"] == name)


def test_metadata_names_the_protocol_its_mode_groups_and_px4_s_summary_ids():
    assert COMP["supported_protocols"] == ["health_and_arming_check"]
    groups = COMP["navigation_mode_groups"]["groups"]
    assert groups["4"] == [Mode.LOITER.custom_mode] and groups["3"] == [Mode.MISSION.custom_mode]
    assert len(groups) == len(Mode)
    # PX4's names hash to the ids libevents' own test definitions use
    assert C.sub_id("commander_arming_check_summary") == 11047904
    assert C.sub_id("commander_health_summary") == 1914663
    assert COMP["enums"]["navigation_mode_group_t"]["is_bitfield"] is True
    assert _health_bit("gps") == 8 and _health_bit("mission") == 1 << 18   # PX4's bit positions


def test_run_prearm_checks_is_accepted_and_reports_per_mode_group_then_on_change():
    d = Driver()
    d.run(0.5)
    wait_for_health(d)
    d.run(MIN_INTERVAL_S)
    d.out.clear()
    (ack,) = [m for m in d.command(M.MAV_CMD_RUN_PREARM_CHECKS) if m.get_type() == "COMMAND_ACK"]
    assert (ack.command, ack.result) == (M.MAV_CMD_RUN_PREARM_CHECKS, M.MAV_RESULT_ACCEPTED)
    d.run(0.1)
    (report,) = _reports(d.out)
    hold, mission, offboard = _group_bit(Mode.LOITER), _group_bit(Mode.MISSION), _group_bit(Mode.OFFBOARD)
    assert report["can_arm"] & hold and not report["can_arm"] & mission and not report["can_arm"] & offboard
    checks = {text: (modes, index) for text, modes, index in report["checks"]}
    assert checks["no mission"] == (mission, 18)   # blocks Mission only; component Mission (1 << 18)
    assert checks["no offboard setpoints"] == (offboard, 0)
    assert report["error"] & _health_bit("mission")
    assert report["is_present"] & _health_bit("gps")
    # unchanged: nothing more without a request
    d.out.clear()
    d.run(2 * MIN_INTERVAL_S)
    assert _reports(d.out) == []
    # a mission clears "no mission": reported within the minimum interval, unasked
    lat, lon = HOME[0] + 5 / 111_200.0, HOME[1]
    upload(d, [item_int(0, *HOME, 3.0), item_int(1, lat, lon, 3.0)])
    d.run(MIN_INTERVAL_S + 0.6)
    (changed,) = _reports(d.out)
    assert changed["can_arm"] & mission and changed["can_arm"] & hold
    assert "no mission" not in [text for text, _, _ in changed["checks"]]


def test_reports_stay_bounded_under_a_command_flood_and_while_armed():
    d = Driver()
    d.run(0.5)
    wait_for_health(d)
    d.out.clear()
    for _ in range(50):   # 50 requests in 1 s: at most one report per 0.5 s
        d.command(M.MAV_CMD_RUN_PREARM_CHECKS)
        d.run(0.02)
    assert 1 <= len(_reports(d.out)) <= 3
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.run(0.6)
    d.out.clear()
    assert d.command(M.MAV_CMD_RUN_PREARM_CHECKS)[0].result == M.MAV_RESULT_ACCEPTED   # PX4: armed too
    d.run(0.6)
    (armed,) = _reports(d.out)
    hold = _group_bit(Mode.LOITER)
    assert armed["can_run"] & hold and armed["can_arm"] & hold


def test_boot_report_names_the_missing_gnss_position_then_clears_it():
    """At boot the EKF has no GNSS position yet: the first report (unasked: a change from
    nothing) says no mode can arm, the problem on the GPS component; once the estimate
    converges a new report says Hold can arm."""
    d = Driver()
    d.run(0.1)
    (boot,) = _reports(d.out)
    checks = {text: (modes, index) for text, modes, index in boot["checks"]}
    every = sum(_group_bit(m) for m in Mode)
    assert checks["no position estimate (no GNSS)"] == (every, 3)   # GPS: bit 3 of health_component_t
    assert boot["can_arm"] == 0 and boot["error"] & _health_bit("gps")
    wait_for_health(d)
    d.run(MIN_INTERVAL_S + 0.6)
    later = _reports(d.out)[-1]
    assert later["can_arm"] & _group_bit(Mode.LOITER)
    assert "no position estimate (no GNSS)" not in [text for text, _, _ in later["checks"]]


def test_checks_by_mode_are_each_modes_prearm_failures():
    """`prearm_failures_by_mode` (the report's, the mode-free checks made once) is
    `prearm_failures` of each mode, reasons in order: at boot (no estimate), converged without
    a mission, with one, armed and flying, with the vehicle above a 2 m fence (GF_ACTION 1: a warning)."""
    d = Driver()
    c = d.vehicle.commander

    def same():
        by_mode = c.prearm_failures_by_mode(d.t, Mode)
        assert by_mode == [c.prearm_failures(d.t, m) for m in Mode]
        return by_mode
    d.run(0.1)
    boot = same()
    assert all("no position estimate (no GNSS)" in r for r in boot)
    wait_for_health(d)
    assert "no mission" in same()[list(Mode).index(Mode.MISSION)]
    upload(d, [item_int(0, *HOME, 5.0, command=M.MAV_CMD_NAV_TAKEOFF), item_int(1, HOME[0] + 1e-4, HOME[1], 5.0)])
    assert "no mission" not in same()[list(Mode).index(Mode.MISSION)]
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.vehicle.params.set("GF_MAX_VER_DIST", 2.0)
    d.vehicle.params.set("GF_ACTION", 1)
    amsl = d.vehicle.status.origin.alt_m + 5.0
    assert d.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"), amsl)[0].result \
        == M.MAV_RESULT_ACCEPTED
    d.run(4.0)
    flying = same()
    assert all(r[:1] == ["vehicle not landed"] and "Emergency geofence breach" in r for r in flying)
