"""The scenario's ground station: MAVLink bytes in, MAVLink bytes out, no clock of its own.

It packs what it sends with pymavlink (system 255, component 190, MAVLink 2) and parses what
the vehicle sends; it never touches the vehicle's objects, so the same station drives the
embedded backend (bytes handed over at step boundaries) and the split one (bytes over UDP).
Time is the simulation time the backend says it is (``tick(t)``); retries and the 1 Hz GCS
heartbeat run on it.

Transactions (command with COMMAND_ACK, PARAM_SET with PARAM_VALUE, mission upload) are small
state machines advanced by incoming messages and by ``tick``; their outcomes land in
``events`` with their times, which the checks read.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.mavlink.dialect import QP_CMD_ADDITIVE_FAULT  # noqa: E402
from autopilot.mavlink.params import decode_value, encode_value, param_type_of  # noqa: E402
from autopilot.parameters import PARAMETERS, REAL32  # noqa: E402
from gcs_tools.link import PlanItem, mode_name, parse_mode  # noqa: E402
from quadwire.wire import SensorFailure  # noqa: E402

_PARAM_TYPES = {spec.name: spec.type for spec in PARAMETERS}

__all__ = ["GroundStation", "Record"]

_IGNORE_POS, _IGNORE_VEL, _IGNORE_ACC = 0b111, 0b111 << 3, 0b111 << 6 | 1 << 9   # (bit 9: acceleration is force)
_IGNORE_YAW, _IGNORE_YAW_RATE = 1 << 10, 1 << 11
_V2, _V2_HEADER = M.PROTOCOL_MARKER_V2, 10
_ROW_SIZE = M.MAVLink_attitude_message.unpacker.size
_ROWS = {M.MAVLINK_MSG_ID_ATTITUDE: M.MAVLink_attitude_message.unpacker.unpack,
         M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: M.MAVLink_local_position_ned_message.unpacker.unpack}
"""The streams `receive_frames` takes from the payload: (time_boot_ms, six floats) in field order."""
assert all(M.mavlink_map[m].unpacker.format == "<Iffffff" and M.mavlink_map[m].orders == list(range(7))
           for m in _ROWS)


def setpoint_message(sp, time_boot_ms: int, target: int):
    """SET_POSITION_TARGET_LOCAL_NED of a scenario setpoint: its type_mask ignores what the
    setpoint does not give (position, velocity, acceleration, yaw, yaw rate)."""
    mask = _IGNORE_POS | _IGNORE_VEL | _IGNORE_ACC | _IGNORE_YAW | _IGNORE_YAW_RATE
    n = e = d = vn = ve = vd = an = ae = ad = yaw = yaw_rate = 0.0
    if sp.position is not None:
        (n, e, alt), mask = sp.position, mask & ~_IGNORE_POS
        d = -alt
    if sp.velocity is not None:
        (vn, ve, vup), mask = sp.velocity, mask & ~_IGNORE_VEL
        vd = -vup
    if sp.acceleration is not None:
        (an, ae, aup), mask = sp.acceleration, mask & ~_IGNORE_ACC
        ad = -aup
    if sp.yaw_deg is not None:
        yaw, mask = math.radians(sp.yaw_deg), mask & ~_IGNORE_YAW
    elif sp.yaw_rate_deg_s is not None:
        yaw_rate, mask = math.radians(sp.yaw_rate_deg_s), mask & ~_IGNORE_YAW_RATE
    return M.MAVLink_set_position_target_local_ned_message(time_boot_ms & 0xFFFFFFFF, target, 1,
                                                          M.MAV_FRAME_LOCAL_NED, mask, n, e, d, vn, ve, vd,
                                                          an, ae, ad, yaw, yaw_rate)


@dataclass
class Record:
    """What the station saw, as arrays of rows (simulation time first)."""
    attitude: list = field(default_factory=list)      # (t, roll, pitch, yaw, p, q, r)
    position: list = field(default_factory=list)      # (t, north, east, down, vn, ve, vd)
    reached: list = field(default_factory=list)       # (t, seq)
    texts: list = field(default_factory=list)         # (t, severity, text)
    modes: list = field(default_factory=list)         # (t, mode name) on change
    armed: list = field(default_factory=list)         # (t, armed) on change
    landed: list = field(default_factory=list)        # (t, MAV_LANDED_STATE) on change
    system_status: list = field(default_factory=list)  # (t, MAV_STATE) on change
    events: list = field(default_factory=list)        # (t, what, detail)


class _Txn:
    """One request with retries in simulation time."""

    def __init__(self, what: str, timeout: float = 1.0, retries: int = 3):
        self.what = what
        self.timeout = timeout
        self.retries = retries
        self.sent_at = None
        self.tries = 0
        self.done = False
        self.result = None

    def start(self, gs, t):
        self.sent_at = t
        self.tries += 1
        self.send(gs, t)

    def tick(self, gs, t):
        if not self.done and self.sent_at is not None and t - self.sent_at >= self.timeout:
            if self.tries > self.retries:
                self.finish(gs, t, "timeout")
            else:
                self.start(gs, t)

    def finish(self, gs, t, result):
        self.done = True
        self.result = result
        gs.record.events.append((round(t, 3), self.what, result))

    def send(self, gs, t):  # pragma: no cover - abstract
        raise NotImplementedError

    def on_message(self, gs, msg, t):
        pass


class _Command(_Txn):
    def __init__(self, what, command, params, use_int=False, frame=0):
        super().__init__(what)
        self.command = command
        self.params = list(params) + [0.0] * (7 - len(params))
        self.use_int = use_int
        self.frame = frame

    def send(self, gs, t):
        p = self.params
        if self.use_int:
            gs.send(M.MAVLink_command_int_message(gs.target, 1, self.frame, self.command, 0, 0, p[0], p[1], p[2],
                                                  p[3], int(p[4]), int(p[5]), p[6]))
        else:
            gs.send(M.MAVLink_command_long_message(gs.target, 1, self.command, self.tries - 1, *p))

    def on_message(self, gs, msg, t):
        if msg.get_type() == "COMMAND_ACK" and msg.command == self.command:
            if msg.result == M.MAV_RESULT_IN_PROGRESS:
                return
            name = M.enums["MAV_RESULT"][msg.result].name.removeprefix("MAV_RESULT_") \
                if msg.result in M.enums["MAV_RESULT"] else str(msg.result)
            self.finish(gs, t, name)


class _ParamSet(_Txn):
    def __init__(self, name, value):
        super().__init__(f"param {name}={value:g}")
        self.name = name
        self.value = float(value)

    def send(self, gs, t):
        # The parameter's own type (the vehicle refuses another one, as PX4 does).
        spec_type = _PARAM_TYPES.get(self.name, REAL32)
        gs.send(M.MAVLink_param_set_message(gs.target, 1, self.name.encode(),
                                            encode_value(self.value, spec_type), param_type_of(spec_type)))

    def on_message(self, gs, msg, t):
        if msg.get_type() == "PARAM_VALUE" and msg.param_id.rstrip("\x00") == self.name:
            got = decode_value(msg.param_value, msg.param_type)
            ok = math.isclose(got, self.value, rel_tol=1e-6, abs_tol=1e-6)
            self.finish(gs, t, "ACCEPTED" if ok else f"value {got:g}")



class _MissionUpload(_Txn):
    def __init__(self, items: list[PlanItem]):
        super().__init__(f"mission upload ({len(items)} items)", timeout=1.0, retries=5)
        self.items = items

    def send(self, gs, t):
        gs.send(M.MAVLink_mission_count_message(gs.target, 1, len(self.items), 0))

    def on_message(self, gs, msg, t):
        tp = msg.get_type()
        if tp in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.seq < len(self.items):
            self.sent_at = t
            gs.send(self.items[msg.seq].to_message(msg.seq, gs.target, 1))
        elif tp == "MISSION_ACK":
            name = M.enums["MAV_MISSION_RESULT"][msg.type].name.removeprefix("MAV_MISSION_")
            self.finish(gs, t, name)


class GroundStation:
    """A MAVLink ground station without sockets: ``receive(bytes, t)``, ``take_output() -> bytes``."""

    STREAMS_HZ = {M.MAVLINK_MSG_ID_ATTITUDE: 50.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 50.0,
                  M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0, M.MAVLINK_MSG_ID_HEARTBEAT: 2.0}
    """What the checks read, at the rates they need [Hz of simulation time]."""
    STREAMS_OFF = (M.MAVLINK_MSG_ID_ODOMETRY, M.MAVLINK_MSG_ID_HIGHRES_IMU, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                   M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_VFR_HUD, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                   M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
                   M.MAVLINK_MSG_ID_SCALED_PRESSURE, M.MAVLINK_MSG_ID_ALTITUDE, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS,
                   M.MAVLINK_MSG_ID_ATTITUDE_TARGET, M.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT,
                   M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, M.MAVLINK_MSG_ID_VIBRATION, M.MAVLINK_MSG_ID_BATTERY_STATUS)
    """Streams nobody here reads (a GCS turns them off to save the link; MAVLink 2 drops the
    unknown ones with a DENIED ack, which is harmless)."""

    READS = frozenset((M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_HEARTBEAT,
                       M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_MISSION_ITEM_REACHED,
                       M.MAVLINK_MSG_ID_STATUSTEXT, M.MAVLINK_MSG_ID_COMMAND_ACK, M.MAVLINK_MSG_ID_PARAM_VALUE,
                       M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, M.MAVLINK_MSG_ID_MISSION_REQUEST,
                       M.MAVLINK_MSG_ID_MISSION_ACK))
    """The ids `dispatch` and the transactions read (the record's and `on_message`'s types)."""

    def __init__(self, sysid: int = 255, compid: int = 190):
        self.tx = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.target = 1
        self.out = bytearray()
        self.record = Record()
        self.link_up = True
        self.t = 0.0
        self.txns: list[_Txn] = []
        self.queue: list[_Txn] = []   # sequential setup transactions
        self.vehicle_seen = False
        self.armed = False
        self.mode = ""
        self.landed_state = M.MAV_LANDED_STATE_UNDEFINED
        self.t_armed = None
        self.last_position = None
        self._last_hb = -1e9
        self._offboard = None   # (t_start, rate_hz, setpoints)
        self._last_sp = -1e9

    # -- bytes ------------------------------------------------------------------------------
    def send(self, msg) -> None:
        if not self.link_up:
            return
        self.out += msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) % 256

    def take_output(self) -> bytes:
        data = bytes(self.out)
        self.out.clear()
        return data

    def receive(self, data: bytes, t: float) -> None:
        """Parse the vehicle's bytes. While the link is cut the station's logic (transactions)
        hears nothing, but the record (the test's oracle, a logger on the vehicle's side of the
        cut) still does: a failsafe's STATUSTEXT is what the checks must see."""
        if not data:
            return
        for msg in self.rx.parse_buffer(data) or []:
            self.dispatch(msg, t)

    def receive_frames(self, frames, t: float) -> None:
        """`receive` of whole frames one at a time (the embedded backend packs them): decoded
        without the byte parser's framing, which cost as much again as the decoding; a frame
        that does not decode is BAD_DATA, as the parser makes it.

        `dispatch` reads few messages (`READS`); a MAVLink 2 frame of another id is dropped
        unread, as `dispatch` would drop it decoded (the vehicle's SYS_STATUS, SYSTEM_TIME,
        EVENTs ... are on the wire and in the log, but nothing here reads them), and the two
        streams the checks read at 50 Hz (`_ROWS`) go to the record from the payload's bytes,
        as `decode` and `dispatch` put them there (tests/autopilot/mavlink/test_boundary.py
        compares the records with this method's plain decoding)."""
        decode = self.rx.decode
        rows, reads, target = _ROWS, self.READS, self.target
        for frame in frames:
            if frame[0] == _V2 and len(frame) > _V2_HEADER:
                mid = frame[7] | frame[8] << 8 | frame[9] << 16
                row = rows.get(mid)
                if row is not None and frame[5] == target:
                    self._row(row, mid, frame)
                    continue
                if mid not in reads:
                    continue
            frame = bytearray(frame)          # as the parser hands it (decode appends to a copy)
            try:
                msg = decode(frame)
            except M.MAVError as reason:
                msg = M.MAVLink_bad_data(frame, reason.message)
            self.dispatch(msg, t)

    def _row(self, unpack, mid: int, frame) -> None:
        """ATTITUDE or LOCAL_POSITION_NED of our own MAVLink 2 `frame` into the record (the
        payload zero-padded where MAVLink 2 cut its trailing zeros, as `decode` pads it)."""
        payload = frame[_V2_HEADER:_V2_HEADER + frame[1]]
        ms, a, b, c, d, e, f = unpack(payload + bytes(_ROW_SIZE - len(payload)))
        row = (ms * 1e-3, a, b, c, d, e, f)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            self.record.attitude.append(row)
        else:
            self.record.position.append(row)
            self.last_position = row

    # -- incoming ---------------------------------------------------------------------------
    def dispatch(self, msg, t: float) -> None:
        tp = msg.get_type()
        if tp == "BAD_DATA" or msg.get_srcSystem() != self.target:
            return
        r = self.record
        if tp == "ATTITUDE":
            r.attitude.append((msg.time_boot_ms * 1e-3, msg.roll, msg.pitch, msg.yaw, msg.rollspeed,
                               msg.pitchspeed, msg.yawspeed))
        elif tp == "LOCAL_POSITION_NED":
            row = (msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
            r.position.append(row)
            self.last_position = row
        elif tp == "HEARTBEAT":
            self.vehicle_seen = True
            armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = mode_name(msg.custom_mode)
            if mode != self.mode:
                self.mode = mode
                r.modes.append((t, mode))
            if armed != self.armed:
                self.armed = armed
                r.armed.append((t, armed))
                if armed:
                    self.t_armed = t
            if not r.system_status or r.system_status[-1][1] != msg.system_status:
                r.system_status.append((t, msg.system_status))
        elif tp == "EXTENDED_SYS_STATE":
            if msg.landed_state != self.landed_state:
                self.landed_state = msg.landed_state
                r.landed.append((t, msg.landed_state))
        elif tp == "MISSION_ITEM_REACHED":
            if not r.reached or r.reached[-1][1] != msg.seq:
                r.reached.append((t, msg.seq))
        elif tp == "STATUSTEXT":
            r.texts.append((t, msg.severity, msg.text))
        for txn in list(self.txns) if self.link_up else ():
            if not txn.done:
                txn.on_message(self, msg, t)

    # -- time -------------------------------------------------------------------------------
    def tick(self, t: float) -> None:
        """Heartbeat at 1 Hz, offboard stream, retries, the next setup step."""
        self.t = t
        if t - self._last_hb >= 1.0:
            self._last_hb = t
            self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
        if self._offboard is not None:
            t0, rate, sps = self._offboard
            if t - self._last_sp >= 1.0 / rate - 1e-9:
                self._last_sp = t
                sp = sps[0]
                for s in sps:
                    if s.t <= t - t0:
                        sp = s
                self.send(setpoint_message(sp, int(t * 1000), self.target))
        for txn in self.txns:
            txn.tick(self, t)
        self.txns = [x for x in self.txns if not x.done]
        if self.queue and (not self.txns or self.queue[0] is not self.txns[0]):
            if not any(x in self.txns for x in self.queue):
                nxt = self.queue.pop(0)
                self.start(nxt, t)

    @property
    def setup_done(self) -> bool:
        return not self.queue and not self.txns

    def start(self, txn: _Txn, t: float) -> _Txn:
        self.txns.append(txn)
        txn.start(self, t)
        return txn

    # -- requests ---------------------------------------------------------------------------
    def enqueue(self, txn: _Txn) -> None:
        self.queue.append(txn)

    def setup(self, params: dict[str, float], items: list[PlanItem] | None) -> None:
        """Streams, parameters, mission: one after another (each waits for its answer)."""
        for mid, hz in self.STREAMS_HZ.items():
            self.enqueue(_Command(f"stream {mid} at {hz:g} Hz", M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                  [mid, 1e6 / hz]))
        for mid in self.STREAMS_OFF:
            self.enqueue(_Command(f"stream {mid} off", M.MAV_CMD_SET_MESSAGE_INTERVAL, [mid, -1]))
        for name, value in params.items():
            self.enqueue(_ParamSet(name, value))
        if items:
            self.enqueue(_MissionUpload(items))

    def command(self, what: str, command: int, *params: float, use_int=False, frame=0) -> None:
        self.start(_Command(what, command, params, use_int, frame), self.t)

    def param(self, name: str, value: float) -> None:
        self.start(_ParamSet(name, value), self.t)

    def arm(self, arm: bool = True) -> None:
        self.command("arm" if arm else "disarm", M.MAV_CMD_COMPONENT_ARM_DISARM, 1 if arm else 0)

    def set_mode(self, name: str) -> None:
        main, sub = parse_mode(name).value
        self.command(f"mode {name}", M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def takeoff(self, alt: float) -> None:
        """MAV_CMD_NAV_TAKEOFF as COMMAND_INT, altitude above home (COMMAND_LONG's param7 is AMSL),
        straight up (x, y INT32_MAX: unset)."""
        self.command(f"takeoff {alt:g}", M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 2**31 - 1, 2**31 - 1, alt,
                     use_int=True, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

    def land(self) -> None:
        self.command("land", M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def rtl(self) -> None:
        self.command("rtl", M.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def goto(self, lat: float, lon: float, rel_alt: float, what: str) -> None:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT, altitude above home)."""
        self.command(what, M.MAV_CMD_DO_REPOSITION, -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan,
                     round(lat * 1e7), round(lon * 1e7), rel_alt, use_int=True,
                     frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

    def additive_fault(self, thrust, tau_phi, tau_theta, tau_psi, at) -> None:
        self.command(f"fault additive {thrust:g} {tau_phi:g} {tau_theta:g} {tau_psi:g}", QP_CMD_ADDITIVE_FAULT,
                     thrust, tau_phi, tau_theta, tau_psi, math.nan if at is None else at)

    def motor_fault(self, instance: int, fraction: float) -> None:
        ftype = (M.FAILURE_TYPE_OFF if fraction == 0 else M.FAILURE_TYPE_OK if fraction == 1
                 else M.FAILURE_TYPE_SLOW)
        self.command(f"fault motor {instance} {fraction:g}", M.MAV_CMD_INJECT_FAILURE,
                     M.FAILURE_UNIT_SYSTEM_MOTOR, ftype, instance, fraction)

    def sensor_fault(self, unit: str, failure: str) -> None:
        """MAV_CMD_INJECT_FAILURE on a raw sensor: `unit` gyro/accel/mag/baro/gps, `failure`
        a FAILURE_TYPE name (ok, off, stuck, ...), instance 0 (all)."""
        unit_id = getattr(M, f"FAILURE_UNIT_SENSOR_{unit.upper()}")
        failure_id = int(SensorFailure[failure.upper()])  # MAVLink's FAILURE_TYPE numbers (DRIFT 8 too)
        self.command(f"fault {unit} {failure}", M.MAV_CMD_INJECT_FAILURE, unit_id, failure_id, 0)

    def clear_faults(self) -> None:
        self.command("fault clear", QP_CMD_ADDITIVE_FAULT, 0, 0, 0, 0, math.nan)
        self.command("fault clear motors", M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR,
                     M.FAILURE_TYPE_OK, 0)

    def start_offboard(self, rate_hz: float, setpoints) -> None:
        """Stream the setpoints, then (a second of stream later, as PX4 asks) switch to OFFBOARD."""
        self._offboard = (self.t, rate_hz, setpoints)
        self._last_sp = -1e9

    def cut_link(self) -> None:
        self.link_up = False
        self.out.clear()

    def restore_link(self) -> None:
        self.link_up = True
        self._last_hb = -1e9
