"""ULog (.ulg) files, PX4's published log format, written as the vehicle flies (pure: no clock).

Two layers:

* :class:`ULogWriter`, the format (docs.px4.io, "ULog File Format"): the 16-byte header (magic,
  version 1, start timestamp [us]), the flag bits 'B' first, then the definitions (formats 'F',
  info 'I', multi-info 'M', parameters 'P') and the data section (subscriptions 'A', data 'D'
  whose first field is ``uint64_t timestamp`` [us], logged strings 'L', parameter changes 'P',
  sync 'S', dropouts 'O'). It writes to a binary file object it is given; every time is the
  caller's (simulation time), never a clock's.
* :class:`FlightRecorder`, the vehicle's log: the 1 kHz rows of one flight copied into blocks
  and written a block at a time as PX4's topics (``vehicle_local_position``,
  ``vehicle_attitude``, ``vehicle_angular_velocity``, ``actuator_outputs``, the ``*_groundtruth``
  topics of PX4 SITL, ``vehicle_status``, ``vehicle_land_detected``) in NED/FRD, and quadpilot's
  own (``quadpilot_truth``, ``quadpilot_reference``, ``quadpilot_wrench``,
  ``quadpilot_fault_estimate``, ``quadpilot_fault``) in the core frame of the paper.

Flushing and SIGKILL
--------------------
Bytes are collected in memory and handed to the file object by :meth:`ULogWriter.flush`,
which also calls the file's ``flush()``: from then on they are in the operating system, and a
SIGKILL of the process loses nothing of them (only a power cut could; that would need fsync).
The writer flushes when the log time has advanced ``flush_interval_us`` (100 ms) since the
last flush, or ``flush_bytes`` are pending; the recorder flushes after every block, a block
being at most 100 ms of flight. So a killed process loses less than 100 ms of simulated
flight, and the file ends at a message boundary of the last flush; a reader (pyulog) reads it
up to there. Messages are written whole, so a cut can only fall inside the pending bytes.

Frames: PX4 topics in PX4's frames, local NED and body FRD, quaternions Hamilton (w, x, y, z)
rotating FRD into NED, by :mod:`autopilot.frames` itself (its maps are compiled, and the
block conversion's kernels call them). quadpilot_* topics in the paper's core
frame (x East, y North, z Up, ZYX Euler angles, Euler-angle rates): float32 at 50 Hz by
default (a log a user keeps: a few MB a flight, as PX4's), double at every step with
``full_precision`` (QP_LOG_FULL 1), so that the paper's figures come out of a log exactly.
"""
from __future__ import annotations

import math
import re
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import BinaryIO

import numba
import numpy as np

from autopilot.frames import (
    GeodeticOrigin,
    body_rates_frd,
    enu_to_ned,
    euler_core_to_frd,
    quaternion_from_euler,
    yaw_ned_from_psi,
)
from autopilot.logs.sensor_topics import SENSOR_TOPICS, SensorLog
from autopilot.mavlink.dialect import Mode
from quadwire.compiled import bound
from quadwire.log_row import (
    ROW_COMMAND,
    ROW_ROTORS,
    ROW_SAMPLE,
    ROW_SETPOINTS,
    ROW_STATE,
    ROW_T,
    ROW_WRENCH,
)
from quadwire.log_row import WIDTH as ROW_WIDTH
from quadwire.mixing import rotor_speeds
from quadwire.signals import COMMAND_FIELDS, SENSOR_FIELDS, STATE_FIELDS

__all__ = ["ULOG_MAGIC", "SYNC_MAGIC", "CTYPES", "LOG_LEVELS", "Field", "Topic", "ULogWriter",
           "PX4_TOPICS", "QUADPILOT_TOPICS", "NAV_STATE", "ARMING_STATE_DISARMED", "ARMING_STATE_ARMED",
           "FlightRecorder", "PX4_LOG_INTERVAL_MS", "QUADPILOT_LOG_INTERVAL_MS", "LOG_INTERVAL_MS",
           "QUADPILOT_TOPICS_FULL"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
"""The file magic (7 bytes); the version byte (1) and the start timestamp follow."""
ULOG_VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
"""Payload of a sync message 'S'."""

CTYPES = {"int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4",
          "uint32_t": "<u4", "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8",
          "bool": "u1", "char": "S1"}
"""ULog's C types and their numpy (little-endian) equivalents; bool is one byte 0/1."""
_STRUCT = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
           "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c"}

LOG_LEVELS = {"EMERG": 0, "ALERT": 1, "CRIT": 2, "ERR": 3, "WARNING": 4, "NOTICE": 5, "INFO": 6, "DEBUG": 7}
"""Syslog levels, the numbers of MAV_SEVERITY as well; 'L' messages carry them as ASCII '0'..'7'."""

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_HEADER = struct.Struct("<HB")
_MSG_DATA = ord("D")


# =============================================================================================
# Topics
# =============================================================================================
@dataclass(frozen=True)
class Field:
    """One field of a topic: its name, C type (a key of :data:`CTYPES`) and array length."""

    name: str
    ctype: str
    count: int = 1

    def __post_init__(self):
        if not _NAME.match(self.name):
            raise ValueError(f"field name {self.name!r}: letters, digits and _ only")
        if self.ctype not in CTYPES:
            raise ValueError(f"field {self.name}: unknown C type {self.ctype!r} (known: {', '.join(CTYPES)})")
        if not 1 <= self.count <= 65535:
            raise ValueError(f"field {self.name}: count must be 1..65535, got {self.count}")

    @classmethod
    def parse(cls, text: str) -> Field:
        """A field from its ULog spelling: ``"float x"``, ``"float[4] q"``."""
        m = re.fullmatch(r"\s*(\w+)(?:\[(\d+)\])?\s+(\w+)\s*", text)
        if not m:
            raise ValueError(f"field {text!r}: expected 'type name' or 'type[n] name'")
        return cls(m.group(3), m.group(1), int(m.group(2) or 1))

    @property
    def spelling(self) -> str:
        """``"float[4] q"``, as the format message writes it."""
        return f"{self.ctype}[{self.count}] {self.name}" if self.count > 1 else f"{self.ctype} {self.name}"


@dataclass(frozen=True)
class Topic:
    """A logged message type: a name and fields, the first ``uint64_t timestamp`` [us].

    Fields are packed in order without alignment padding (ULog's layout); :attr:`dtype` is the
    matching numpy structured type (arrays as sub-arrays) and :attr:`format` the 'F' text.
    """

    name: str
    fields: tuple[Field, ...]

    def __post_init__(self):
        if not _NAME.match(self.name):
            raise ValueError(f"topic name {self.name!r}: letters, digits and _ only")
        fields = tuple(Field.parse(f) if isinstance(f, str) else f for f in self.fields)
        object.__setattr__(self, "fields", fields)
        if not fields or (fields[0].name, fields[0].ctype, fields[0].count) != ("timestamp", "uint64_t", 1):
            raise ValueError(f"topic {self.name}: the first field must be 'uint64_t timestamp'")
        names = [f.name for f in fields]
        if len(set(names)) != len(names):
            raise ValueError(f"topic {self.name}: repeated field names")
        object.__setattr__(self, "_dtype", np.dtype([
            (f.name, f"S{f.count}") if f.ctype == "char" else (f.name, CTYPES[f.ctype]) if f.count == 1
            else (f.name, CTYPES[f.ctype], (f.count,)) for f in fields]))

    @classmethod
    def of(cls, name: str, *fields: str | Field) -> Topic:
        """``Topic.of("vehicle_attitude", "uint64_t timestamp", "float[4] q")``."""
        return cls(name, tuple(fields))

    @property
    def dtype(self) -> np.dtype:
        """Packed little-endian structured dtype of one row (char[n] as one S<n> field)."""
        return self._dtype

    @property
    def format(self) -> str:
        """The format message's text: ``name:type field;type[n] field;...``."""
        return self.name + ":" + "".join(f.spelling + ";" for f in self.fields)

    @property
    def struct_format(self) -> str:
        """:mod:`struct` format of one row (without the byte-order prefix)."""
        return "".join(f"{f.count}s" if f.ctype == "char" else _STRUCT[f.ctype] * f.count for f in self.fields)


def _fixed(name: str, *fields: str) -> Topic:
    return Topic(name, ("uint64_t timestamp", *fields))


# PX4 topics (msg/*.msg of PX4), the fields quadpilot fills, in PX4's types and frames.
VEHICLE_LOCAL_POSITION = _fixed(
    "vehicle_local_position", "uint64_t timestamp_sample", "float x", "float y", "float z", "float vx", "float vy",
    "float vz", "float heading", "double ref_lat", "double ref_lon", "float ref_alt", "bool xy_valid",
    "bool z_valid", "bool v_xy_valid", "bool v_z_valid")
"""Measured position [m] and velocity [m/s] in local NED, heading [rad] from North; reference
(origin) latitude and longitude [deg], altitude [m]."""
VEHICLE_ATTITUDE = _fixed("vehicle_attitude", "uint64_t timestamp_sample", "float[4] q")
"""Measured attitude: quaternion (w, x, y, z) rotating FRD into NED."""
VEHICLE_ANGULAR_VELOCITY = _fixed("vehicle_angular_velocity", "uint64_t timestamp_sample", "float[3] xyz")
"""Body rates (roll, pitch, yaw) in FRD [rad/s] (of the true state: the vehicle has no gyro)."""
ACTUATOR_OUTPUTS = _fixed("actuator_outputs", "uint32_t noutputs", "float[16] output")
"""Demanded rotor speeds [rad/s] in outputs 0..3 (the paper's rotor order), the rest 0."""
VEHICLE_LOCAL_POSITION_GROUNDTRUTH = Topic("vehicle_local_position_groundtruth", VEHICLE_LOCAL_POSITION.fields)
VEHICLE_ATTITUDE_GROUNDTRUTH = Topic("vehicle_attitude_groundtruth", VEHICLE_ATTITUDE.fields)
VEHICLE_ANGULAR_VELOCITY_GROUNDTRUTH = Topic("vehicle_angular_velocity_groundtruth", VEHICLE_ANGULAR_VELOCITY.fields)
VEHICLE_STATUS = _fixed("vehicle_status", "uint8_t arming_state", "uint8_t nav_state", "bool failsafe",
                        "uint8_t vehicle_type", "bool is_rotary_wing")
"""Arming (1 disarmed, 2 armed) and navigation state (PX4's NAVIGATION_STATE_* numbers)."""
VEHICLE_LAND_DETECTED = _fixed("vehicle_land_detected", "bool freefall", "bool ground_contact",
                               "bool maybe_landed", "bool landed")
ESTIMATOR_STATUS = _fixed("estimator_status", "uint64_t timestamp_sample", "float vel_test_ratio",
                          "float pos_test_ratio", "float hgt_test_ratio", "float hdg_test_ratio",
                          "float pos_horiz_accuracy", "float pos_vert_accuracy", "uint16_t solution_status_flags",
                          "uint16_t innovation_check_flags", "uint8_t reset_count_pos_ne", "uint8_t reset_count_pos_d",
                          "uint8_t reset_count_quat")
"""The navigation EKF (PX4's estimator_status, the fields quadpilot fills): test ratios, 1-sigma
accuracies [m], ESTIMATOR_STATUS's solution flags, EKF2's innovation-check bits, reset counts;
every 200 ms while the plant publishes sensors (PX4's logger interval)."""
ESTIMATOR_STATUS_INTERVAL_US = 200_000

PX4_TOPICS = (VEHICLE_LOCAL_POSITION, VEHICLE_ATTITUDE, VEHICLE_ANGULAR_VELOCITY, ACTUATOR_OUTPUTS,
              VEHICLE_LOCAL_POSITION_GROUNDTRUTH, VEHICLE_ATTITUDE_GROUNDTRUTH,
              VEHICLE_ANGULAR_VELOCITY_GROUNDTRUTH, VEHICLE_STATUS, VEHICLE_LAND_DETECTED, ESTIMATOR_STATUS)
PX4_SENSOR_TOPICS = tuple(_fixed(name, *fields) for name, fields in SENSOR_TOPICS.items())
"""The plant's raw sensors (`autopilot.logs.sensor_topics`): sensor_combined, sensor_gps,
vehicle_gps_position, vehicle_air_data, vehicle_magnetometer; rows only with raw sensors."""

# quadpilot's own, core frame: float32 at 50 Hz by default, double at every step in full
# (QP_LOG_FULL 1: the paper's figures from a log to the bit).
def _quadpilot_topics(real: str) -> tuple[Topic, ...]:
    """The quadpilot_* topics with their real fields in `real` ("float" or "double")."""
    return (
        _fixed("quadpilot_truth", *(f"{real} {n}" for n in STATE_FIELDS)),
        _fixed("quadpilot_sensor", *(f"{real} {n}" for n in SENSOR_FIELDS[1:])),
        _fixed("quadpilot_reference", *(f"{real} {n}" for n in ("phi_d", "theta_d", "psi_d", "x_d", "y_d", "z_d",
                                                               "vx_d", "vy_d", "vz_d"))),
        _fixed("quadpilot_wrench", *(f"{real} {n}" for n in COMMAND_FIELDS),
               *(f"{real} {n}_applied" for n in COMMAND_FIELDS)),
        _fixed("quadpilot_fault_estimate", f"{real}[6] x_hat", f"{real}[3] d_hat"),
        _fixed("quadpilot_fault", "double thrust", "double tau_phi", "double tau_theta", "double tau_psi",
               "float[4] motor_efficiency"))


QUADPILOT_TOPICS = _quadpilot_topics("float")
"""quadpilot's own topics, default profile (float32; rates :data:`QUADPILOT_LOG_INTERVAL_MS`):

* ``quadpilot_truth``: plant ground truth (quadwire.signals.STATE_FIELDS): position [m],
  velocity [m/s], ZYX Euler angles [rad], Euler-angle rates [rad/s], core frame (x East, y North, z Up);
* ``quadpilot_sensor``: the sensor sample the controller saw (SENSOR_FIELDS without t), core frame;
* ``quadpilot_reference``: set-points (autopilot.control.flight_controller.SETPOINT_FIELDS): angles
  [rad], position reference [m], velocity set-point [m/s], core frame;
* ``quadpilot_wrench``: demanded wrench (the command: F_t [N], torques [N m] of eq. (1)) and the
  wrench that acted on the plant (rotor limits and faults included);
* ``quadpilot_fault_estimate``: inner-loop estimate z^ = [x^ (angles, Euler rates); d^ (torque
  faults [N m])], eq. (6), at each call of `FlightRecorder.estimate` (the outer rate);
* ``quadpilot_fault``: the true fault, the additive fault of eq. (1) [N, N m] (double) and each
  rotor's thrust efficiency, when it changes.

float32 keeps 7 significant digits: 0.01 mm at 100 m, 1e-7 rad; the time is each row's
uint64 timestamp [us], exact either way."""
QUADPILOT_TOPICS_FULL = _quadpilot_topics("double")
"""The same topics in double precision (QP_LOG_FULL 1, every step)."""
QUADPILOT_TRUTH, QUADPILOT_SENSOR, QUADPILOT_REFERENCE, QUADPILOT_WRENCH, QUADPILOT_FAULT_ESTIMATE, \
    QUADPILOT_FAULT = QUADPILOT_TOPICS

PX4_LOG_INTERVAL_MS = {"vehicle_local_position": 100, "vehicle_attitude": 50, "vehicle_angular_velocity": 20,
                       "actuator_outputs": 100, "vehicle_local_position_groundtruth": 20,
                       "vehicle_attitude_groundtruth": 10, "vehicle_angular_velocity_groundtruth": 10}
"""PX4's default logger intervals of the 1 kHz PX4 topics [ms] (src/modules/logger/logged_topics.cpp,
add_default_topics and its SITL/HITL ground-truth block): a row is logged when the interval has
passed since the last one logged."""
QUADPILOT_LOG_INTERVAL_MS = {"quadpilot_truth": 20, "quadpilot_sensor": 20, "quadpilot_reference": 20,
                             "quadpilot_wrench": 20}
"""Default intervals of quadpilot's 1 kHz topics [ms]: 50 Hz, PX4's rate for its ground-truth
position (vehicle_local_position_groundtruth) and 2.5 samples a period of the fastest closed-loop
mode (~10 rad/s); the 145 s demo flight's log is then ~4.4 MB instead of 55 MB (bench/log_size.py;
100 Hz would make it ~5.9 MB, at the issue's 6 MB bound). QP_LOG_FULL 1 logs every step."""
LOG_INTERVAL_MS = {**PX4_LOG_INTERVAL_MS, **QUADPILOT_LOG_INTERVAL_MS}
"""The default profile: every 1 kHz topic's interval [ms]."""

NAV_STATE = {mode.name: mode.nav_state for mode in Mode}
"""PX4's vehicle_status NAVIGATION_STATE_* by the name of a Mode (the mode table's column)."""
ARMING_STATE_DISARMED = 1
ARMING_STATE_ARMED = 2
VEHICLE_TYPE_ROTARY_WING = 1


# =============================================================================================
# The format
# =============================================================================================
def _value_bytes(value, ctype: str | None) -> tuple[str, bytes]:
    """(type spelling, little-endian bytes) of an info / parameter value."""
    if ctype is None:
        if isinstance(value, str):
            ctype = f"char[{len(value.encode())}]"
        elif isinstance(value, bool | int | np.integer):
            ctype = "int32_t"
        else:
            ctype = "float"
    if ctype.startswith("char"):
        data = value.encode() if isinstance(value, str) else bytes(value)
        return f"char[{len(data)}]", data
    if ctype not in _STRUCT:
        raise ValueError(f"unknown C type {ctype!r}")
    return ctype, struct.pack("<" + _STRUCT[ctype], value)


class ULogWriter:
    """Streams one ULog file to a binary file object.

    Parameters
    ----------
    file : binary file object
        Written with ``write`` and ``flush`` only (a file, a pipe, io.BytesIO); not closed here.
    start_us : int
        The header's timestamp [us] (PX4: time since boot at the start of logging).
    flush_interval_us : int or None
        Flush when a data message's timestamp is this far past the last flush [us of log time];
        None: only when `flush_bytes` are pending or :meth:`flush` is called.
    flush_bytes : int
        Flush when this many bytes are pending.
    sync : bool
        Write a sync message 'S' at every flush of the data section (a reader that finds a
        corrupt spot can resynchronise there).

    Notes
    -----
    Definitions (:meth:`info`, :meth:`multi_info`, :meth:`parameter`, :meth:`add_topic`) come
    first; the first :meth:`subscribe` or :meth:`log` starts the data section, after which only
    parameters may still be written (as changes). A topic is written with :meth:`write` (one
    row, struct) or :meth:`write_rows` (a batch, numpy; the fast path).
    """

    def __init__(self, file: BinaryIO, start_us: int = 0, *, flush_interval_us: int | None = 100_000,
                 flush_bytes: int = 1 << 20, sync: bool = True):
        self.file = file
        self.flush_interval_us = math.inf if flush_interval_us is None else int(flush_interval_us)
        self.flush_bytes = int(flush_bytes)
        self.sync_on_flush = sync
        self._buf = bytearray(ULOG_MAGIC + bytes((ULOG_VERSION,)) + struct.pack("<Q", int(start_us)))
        # Flag bits: no compat / incompat flags, no appended data.
        self._message("B", bytes(16) + bytes(24))
        self._in_data = False
        self._topics: dict[str, Topic] = {}
        self._subs: list[tuple[Topic, struct.Struct, int, np.dtype]] = []
        self._sub_ids: dict[tuple[str, int], int] = {}
        self._names: list[frozenset] = []
        self._param_types: dict[str, str] = {}
        self._flushed_at_us = -math.inf
        self._last_us = 0
        self.bytes_written = 0
        """Bytes handed to the file so far."""
        self.closed = False

    # -- definitions -------------------------------------------------------------------------
    def _message(self, kind: str, payload: bytes) -> None:
        if len(payload) > 0xFFFF:
            raise ValueError(f"ULog message '{kind}' of {len(payload)} bytes: at most 65535")
        self._buf += _HEADER.pack(len(payload), ord(kind))
        self._buf += payload

    def _definitions_only(self, what: str) -> None:
        if self._in_data:
            raise RuntimeError(f"{what}: the definitions section is over (data already written)")

    def _key_value(self, key: str, value, ctype: str | None) -> bytes:
        if not _NAME.match(key):
            raise ValueError(f"key {key!r}: letters, digits and _ only")
        spelling, data = _value_bytes(value, ctype)
        k = f"{spelling} {key}".encode()
        if len(k) > 255:
            raise ValueError(f"key {key!r} too long")
        return bytes((len(k),)) + k + data

    def info(self, key: str, value, ctype: str | None = None) -> None:
        """Information message 'I' (``sys_name``, ``ver_sw``, ...): str -> char[n], int ->
        int32_t, float -> float, unless `ctype` is given ("uint32_t", "double", ...)."""
        self._definitions_only(f"info {key}")
        self._message("I", self._key_value(key, value, ctype))

    def multi_info(self, key: str, values: Sequence, ctype: str | None = None) -> None:
        """Multi information message 'M': `values` in order, the later ones marked continued."""
        self._definitions_only(f"multi info {key}")
        for i, v in enumerate(values):
            self._message("M", bytes((int(i > 0),)) + self._key_value(key, v, ctype))

    def parameter(self, name: str, value, ctype: str | None = None, timestamp_us: int | None = None) -> None:
        """Parameter 'P' (``int32_t`` or ``float``, by `ctype` or the value's type).

        In the data section this is a change; `timestamp_us` (optional) only feeds the flush
        policy, the format gives parameters no time.
        """
        ctype = self._param_types.get(name, ctype)
        if ctype is None:
            ctype = "int32_t" if isinstance(value, bool | int | np.integer) else "float"
        if ctype not in ("int32_t", "float"):
            raise ValueError(f"parameter {name}: ULog parameters are int32_t or float, not {ctype}")
        if ctype == "int32_t" and float(value) != int(value):
            raise ValueError(f"parameter {name} is int32_t, got {value}")
        self._param_types[name] = ctype
        self._message("P", self._key_value(name, int(value) if ctype == "int32_t" else float(value), ctype))
        if timestamp_us is not None:
            self._maybe_flush(int(timestamp_us))

    def add_topic(self, topic: Topic) -> None:
        """Format message 'F' of a topic (once per name)."""
        have = self._topics.get(topic.name)
        if have is not None:
            if have != topic:
                raise ValueError(f"topic {topic.name}: defined twice with different fields")
            return
        self._definitions_only(f"topic {topic.name}")
        self._message("F", topic.format.encode())
        self._topics[topic.name] = topic

    # -- data --------------------------------------------------------------------------------
    def subscribe(self, topic: Topic | str, multi_id: int = 0) -> int:
        """Subscription 'A' of a topic instance; returns its msg_id for :meth:`write`.

        A Topic not defined yet is defined first (only while in the definitions section).
        """
        if isinstance(topic, str):
            if topic not in self._topics:
                raise KeyError(f"topic {topic}: not defined")
            topic = self._topics[topic]
        self.add_topic(topic)
        key = (topic.name, int(multi_id))
        if key in self._sub_ids:
            return self._sub_ids[key]
        msg_id = len(self._subs)
        if msg_id > 0xFFFF:
            raise ValueError("more than 65536 subscriptions")
        self._in_data = True
        self._message("A", struct.pack("<BH", multi_id, msg_id) + topic.name.encode())
        st = struct.Struct("<HBH" + topic.struct_format)
        frame = np.dtype([("size", "<u2"), ("kind", "u1"), ("msg_id", "<u2"), ("row", topic.dtype)])
        self._subs.append((topic, st, st.size - 3, frame))
        self._names.append(frozenset(topic.dtype.names))
        self._sub_ids[key] = msg_id
        return msg_id

    def write(self, msg_id: int, timestamp_us: int, *values) -> None:
        """One data row: the timestamp [us] and the other fields' values in order (arrays
        flattened, char fields as bytes); floats are rounded to the field's type."""
        _topic, st, size, _frame = self._subs[msg_id]
        self._buf += st.pack(size, _MSG_DATA, msg_id, timestamp_us, *values)
        self._maybe_flush(timestamp_us)

    def write_rows(self, msg_id: int, rows) -> None:
        """Many rows of one subscription at once.

        `rows` is a structured array of the topic's dtype, or a mapping of every field name to
        a column (scalars broadcast; sub-array fields as (n, count)); the timestamps [us] in
        the ``timestamp`` column.
        """
        topic, _st, size, frame_dtype = self._subs[msg_id]
        if isinstance(rows, Mapping):
            if rows.keys() != self._names[msg_id]:
                missing = set(topic.dtype.names) - set(rows)
                extra = set(rows) - set(topic.dtype.names)
                raise ValueError(f"topic {topic.name}: missing fields {sorted(missing)}, unknown {sorted(extra)}")
            n = len(np.atleast_1d(rows["timestamp"]))
            frame = np.empty(n, frame_dtype)
            row = frame["row"]
            for name, col in rows.items():
                row[name] = col
        else:
            rows = np.asarray(rows)
            if rows.dtype != topic.dtype:
                rows = rows.astype(topic.dtype)
            n = len(rows)
            frame = np.empty(n, frame_dtype)
            row = frame["row"]
            row[...] = rows
        if n == 0:
            return
        frame["size"] = size
        frame["kind"] = _MSG_DATA
        frame["msg_id"] = msg_id
        self._buf += frame.tobytes()
        self._maybe_flush(int(row["timestamp"][-1]))

    def frames(self, msg_id: int, n: int) -> np.ndarray:
        """A structured array of `n` data messages of subscription `msg_id`, headers filled,
        rows zero: fill ``out["row"]`` (constants once, the rest per batch) and hand a slice
        to :meth:`write_frames` (the batch path without per-call field checks)."""
        _topic, _st, size, frame_dtype = self._subs[msg_id]
        out = np.zeros(n, frame_dtype)
        out["size"] = size
        out["kind"] = _MSG_DATA
        out["msg_id"] = msg_id
        return out

    def write_frames(self, frames: np.ndarray) -> None:
        """Data messages from :meth:`frames` (a slice of it), as they are."""
        if len(frames):
            self._buf += frames.tobytes()
            self._maybe_flush(int(frames["row"]["timestamp"][-1]))

    def write_matrix(self, msg_id: int, timestamps_us, values) -> None:
        """Many rows of a topic whose fields after the timestamp all have one C type, from a
        (n, k) array (k = the number of scalars, arrays flattened): one strided copy, the
        fastest path."""
        topic, _st, size, frame_dtype = self._subs[msg_id]
        types = {f.ctype for f in topic.fields[1:]}
        if len(types) != 1 or "char" in types:
            raise ValueError(f"topic {topic.name}: write_matrix needs one C type after the timestamp")
        base = np.dtype(CTYPES[types.pop()])
        ts = np.asarray(timestamps_us)
        n, k = len(ts), sum(f.count for f in topic.fields[1:])
        frame = np.empty(n, frame_dtype)
        frame["size"] = size
        frame["kind"] = _MSG_DATA
        frame["msg_id"] = msg_id
        frame["row"]["timestamp"] = ts
        view = np.ndarray((n, k), dtype=base, buffer=frame, offset=13, strides=(frame_dtype.itemsize, base.itemsize))
        view[...] = values
        if n:
            self._buf += frame.tobytes()
            self._maybe_flush(int(ts[-1]))

    def log(self, level: int | str, text: str, timestamp_us: int) -> None:
        """Logged string 'L' (level 0..7 or its name, :data:`LOG_LEVELS`; MAV_SEVERITY numbers
        are the same), e.g. the vehicle's STATUSTEXT."""
        lvl = LOG_LEVELS[level] if isinstance(level, str) else int(level)
        if not 0 <= lvl <= 7:
            raise ValueError(f"log level {level}: 0..7")
        self._in_data = True
        self._message("L", struct.pack("<BQ", ord("0") + lvl, int(timestamp_us)) + text.encode("utf-8", "replace"))
        self._maybe_flush(int(timestamp_us))

    def dropout(self, duration_ms: int) -> None:
        """Dropout 'O': `duration_ms` of data were lost (e.g. a gap in lockstep)."""
        self._in_data = True
        self._message("O", struct.pack("<H", min(int(duration_ms), 0xFFFF)))

    def sync(self) -> None:
        """Sync message 'S'."""
        self._message("S", SYNC_MAGIC)

    # -- flushing ----------------------------------------------------------------------------
    def _maybe_flush(self, t_us: int) -> None:
        if t_us > self._last_us:
            self._last_us = t_us
        if t_us - self._flushed_at_us >= self.flush_interval_us or len(self._buf) >= self.flush_bytes:
            self.flush()

    @property
    def pending(self) -> int:
        """Bytes not yet handed to the file."""
        return len(self._buf)

    def flush(self) -> None:
        """Hand the pending bytes to the file and flush it (they survive a SIGKILL from here)."""
        if self.closed:
            return
        if self._in_data and self.sync_on_flush and self._buf:
            self.sync()
        if self._buf:
            self.file.write(self._buf)
            self.bytes_written += len(self._buf)
            self._buf = bytearray()
        self.file.flush()
        self._flushed_at_us = self._last_us

    def close(self) -> None:
        """Flush; the file object stays open (it is the caller's)."""
        self.flush()
        self.closed = True

    def __enter__(self) -> ULogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# =============================================================================================
# The vehicle's log
# =============================================================================================
# A block row is one step in the one step-row layout (`quadwire.log_row`, all its columns).
@numba.njit(cache=True)
def _row_due(block, clock, t_s):
    """Book a row at t_s [s] in `clock` (int64: rows, first row's [us], last row's [us],
    block span [us]); True when the block is to be written: full, or the next row (one step
    later) would make it span the block."""
    n = clock[0]
    t_us = np.int64(math.floor(t_s * 1e6 + 0.5))
    if n == 0:
        clock[1] = t_us
    n += 1
    clock[0] = n
    due = n == block.shape[0] or 2 * t_us - clock[2] - clock[1] >= clock[3]
    clock[2] = t_us
    return due


@numba.njit(cache=True)
def _add_row(block, clock, t_s, sample, state, command, wrench, setpoints, omega):
    """One step's arrays into the next block row (a compiled loop: ~0.6 us against ~4 us of
    slices); returns `_row_due`."""
    row = block[clock[0]]
    row[ROW_T] = t_s
    for c0, a in ((ROW_SAMPLE, sample), (ROW_STATE, state), (ROW_COMMAND, command), (ROW_WRENCH, wrench),
                  (ROW_SETPOINTS, setpoints), (ROW_ROTORS, omega)):
        for i in range(a.shape[0]):
            row[c0 + i] = a[i]
    return _row_due(block, clock, t_s)


@numba.njit(cache=True)
def _add_measured(block, clock, sample, command, setpoints, t_s):
    """`_add_row` of what the split vehicle has: sample, command, set-points (the state and
    applied-wrench columns keep their NaN)."""
    row = block[clock[0]]
    row[ROW_T] = t_s
    for i in range(sample.shape[0]):
        row[ROW_SAMPLE + i] = sample[i]
    for i in range(command.shape[0]):
        row[ROW_COMMAND + i] = command[i]
    for i in range(setpoints.shape[0]):
        row[ROW_SETPOINTS + i] = setpoints[i]
    return _row_due(block, clock, t_s)


@numba.njit(cache=True)
def _us_of(t_s):
    return np.int64(math.floor(t_s * 1e6 + 0.5))


@numba.njit(cache=True)
def _on_grid(b, n, iv, cell, ts, rows):
    """The block's first n rows a topic logs at its interval iv [us] (PX4's logger: the first
    row of each iv cell; iv <= 0: every row): their indices into `rows`, their times into
    `ts`; returns (how many, the last cell taken)."""
    m = 0
    for i in range(n):
        t = _us_of(b[i, 0])
        if iv > 0:
            c = t // iv
            if c == cell:
                continue
            cell = c
        rows[m] = i
        ts[m] = t
        m += 1
    return m, cell


@numba.njit(cache=True)
def _fill_position(b, rows, m, ts, cp, cpsi, tss, x, y, z, vx, vy, vz, heading):
    """vehicle_local_position of the chosen rows: core position and velocity at cp.., psi at
    cpsi, in NED (`autopilot.frames`)."""
    for j in range(m):
        i = rows[j]
        tss[j] = ts[j]
        x[j], y[j], z[j] = enu_to_ned(b[i, cp], b[i, cp + 1], b[i, cp + 2])
        vx[j], vy[j], vz[j] = enu_to_ned(b[i, cp + 3], b[i, cp + 4], b[i, cp + 5])
        heading[j] = yaw_ned_from_psi(b[i, cpsi])


@numba.njit(cache=True)
def _fill_attitude(b, rows, m, ts, ca, tss, q):
    """vehicle_attitude of the chosen rows: the quaternion (w, x, y, z) FRD -> NED of the core
    ZYX angles at ca.. (`autopilot.frames`)."""
    for j in range(m):
        i = rows[j]
        tss[j] = ts[j]
        roll, pitch, yaw = euler_core_to_frd(b[i, ca], b[i, ca + 1], b[i, ca + 2])
        q[j, 0], q[j, 1], q[j, 2], q[j, 3] = quaternion_from_euler(roll, pitch, yaw)


@numba.njit(cache=True)
def _fill_rates(b, rows, m, ts, cx, tss, xyz):
    """vehicle_angular_velocity of the chosen rows: FRD body rates of the true state at cx..
    (STATE_FIELDS; `autopilot.frames`)."""
    for j in range(m):
        i = rows[j]
        tss[j] = ts[j]
        xyz[j, 0], xyz[j, 1], xyz[j, 2] = body_rates_frd(b[i, cx + 6], b[i, cx + 7], b[i, cx + 9],
                                                                b[i, cx + 10], b[i, cx + 11])


@numba.njit(cache=True)
def _demanded_rotor_speeds(b, n, cc, co, rotors):
    """The rotor speeds the rows' commands (F_t, tau x3 at cc..) demand, eq. (4) saturated to
    [0, omega_max] (rotors = (b, d, omega_max)), into the omega columns co.. of rows 0..n-1."""
    for i in range(n):
        rotor_speeds(b[i, cc], b[i, cc + 1], b[i, cc + 2], b[i, cc + 3], rotors[0], rotors[1], rotors[2],
                     b[i, co:co + 4])


@numba.njit(cache=True)
def _fill_outputs(b, rows, m, ts, co, out):
    """actuator_outputs of the chosen rows: the 4 rotor speeds at co.. in outputs 0..3."""
    for j in range(m):
        for k in range(4):
            out[j, k] = b[rows[j], co + k]


@numba.njit(cache=True)
def _fill_matrix(b, rows, m, c0, values):
    """The chosen rows' columns c0 .. c0 + k of the block into a topic of reals (float32 or
    float64: the values are rounded to the topic's type)."""
    k = values.shape[1]
    for j in range(m):
        i = rows[j]
        for c in range(k):
            values[j, c] = b[i, c0 + c]


class FlightRecorder:
    """The vehicle's ULog: 1 kHz rows in blocks, events as they happen, flushed every block.

    Parameters
    ----------
    file : binary file object
        Where the .ulg goes (not closed here).
    parameters : iterable of (name, value, type)
        All parameters at the start; type "INT32" / "REAL32" (the registry's) or a ULog type.
    info : mapping, optional
        Extra 'I' messages (``ver_sw``, ``sys_uuid``, ...); ``sys_name`` is "quadpilot".
    origin : (lat_deg, lon_deg, alt_m), optional
        The local frame's geodetic origin, logged as vehicle_local_position's ref_*.
    start_us : int
        The header's timestamp [us].
    block_s : float
        Simulation time a block spans [s]; 0.1 s: a SIGKILL loses less than 100 ms.
    max_rows : int
        Rows a block holds at most (it is written when full, whatever it spans).
    intervals_ms : mapping of str to float, optional
        Logging interval of the 1 kHz topics [ms] (PX4's logger's add_topic intervals); default
        :data:`LOG_INTERVAL_MS` (PX4's, and quadpilot_* at 50 Hz), ``{}`` logs every topic at
        every step. Fewer rows is most of the block conversion saved (~0.5 us a step instead
        of ~3 us with all topics at 1 kHz).
    full_precision : bool
        quadpilot_* topics in double (:data:`QUADPILOT_TOPICS_FULL`) instead of float32; with
        ``intervals_ms={}`` this is QP_LOG_FULL 1.
    rotors : (b, d, omega_max), optional
        The plant's thrust and drag factors and rotor speed limit [rad/s] (inf: none):
        actuator_outputs are then the rotor speeds the logged command demands (eq. (4),
        saturated), as PX4 logs its mixer's outputs; None: the `omega` given to :meth:`step`.
    truth_in_rows : bool
        The true state comes with each :meth:`step` (one process). False: it comes apart
        through :meth:`truth` (the split vehicle), and the state given to :meth:`step` is
        ignored; vehicle_angular_velocity (of the true state: there is no gyro) then comes from
        the truth too.

    Notes
    -----
    :meth:`step` is the 1 kHz call: it copies the step's arrays into one row of a float64
    block (no conversion). When the next row would make the block span `block_s`, the block
    is converted to the topics with numpy, written as batches and flushed. Events
    (:meth:`status`, :meth:`land`, :meth:`statustext`, :meth:`parameter_changed`,
    :meth:`fault`, :meth:`estimate`) go to the writer at once and reach the file with the
    next block. Rows of different topics are not in one global time order in the file (PX4's
    logger does not promise that either); each topic's rows are.
    """

    def __init__(self, file: BinaryIO, parameters: Iterable[tuple[str, float, str]] = (), *,
                 info: Mapping | None = None, origin: tuple[float, float, float] | None = None,
                 start_us: int = 0, block_s: float = 0.1, max_rows: int = 1000,
                 intervals_ms: Mapping[str, float] | None = None, truth_in_rows: bool = True,
                 rotors: tuple[float, float, float] | None = None, full_precision: bool = False):
        self.block_us = int(round(block_s * 1e6))
        self.writer = ULogWriter(file, start_us, flush_interval_us=None)
        w = self.writer
        w.info("sys_name", "quadpilot")
        w.info("ver_hw", "SITL")
        for key, value in (info or {}).items():
            w.info(key, value)
        for name, value, ptype in parameters:
            w.parameter(name, value, {"INT32": "int32_t", "REAL32": "float"}.get(ptype, ptype))
        ours = QUADPILOT_TOPICS_FULL if full_precision else QUADPILOT_TOPICS
        self._real = "<f8" if full_precision else "<f4"
        topics = PX4_TOPICS + ours + PX4_SENSOR_TOPICS
        for topic in topics:
            w.add_topic(topic)
        self._id = {t.name: w.subscribe(t) for t in topics}
        w.flush()  # the definitions are on disk before the first row
        self.origin = origin or (math.nan, math.nan, math.nan)
        geodetic = GeodeticOrigin(*origin) if origin is not None and all(map(math.isfinite, origin)) else None
        self.sensor_log = SensorLog(w, {name: self._id[name] for name in SENSOR_TOPICS}, geodetic)
        """The raw-sensor topics (`raw_sensors`)."""
        iv = LOG_INTERVAL_MS if intervals_ms is None else intervals_ms
        self._interval_us = {name: int(round(ms * 1e3)) for name, ms in iv.items() if ms > 0}
        self._last_q = {t.name: -1 for t in PX4_TOPICS[:7] + ours[:4]}
        depth = max(max_rows, 4096)  # a block, or a TRUTH message of up to 4096 rows
        self._rows = np.zeros(depth, np.int64)
        """Indices of the block rows a topic logs (`_on_grid`), reused by every topic."""
        self._views = {t.name: self._field_views(t.name, depth) for t in PX4_TOPICS[:7] + QUADPILOT_TOPICS[:4]}
        self.truth_in_rows = truth_in_rows
        self._block = np.zeros((max_rows, ROW_WIDTH))
        if not truth_in_rows:
            self._block[:, ROW_STATE:ROW_STATE + len(STATE_FIELDS)] = np.nan
            self._block[:, ROW_WRENCH:ROW_WRENCH + len(COMMAND_FIELDS)] = np.nan
        self._no_omega = np.zeros(4)
        self._rotors = None if rotors is None else np.array(rotors, dtype=float)
        self._clock = np.array([0, 0, 0, self.block_us], np.int64)
        """Rows pending, first row's time, last row's time [us], block span [us] (`_row_due`)."""
        self._status: tuple | None = None
        self._land: tuple | None = None
        self._estimator_us = -10**18
        """When estimator_status was last written [us]."""

    # -- 1 kHz -------------------------------------------------------------------------------
    def step(self, t_s: float, sample: np.ndarray, state: np.ndarray, command: np.ndarray,
             wrench: np.ndarray, setpoints: np.ndarray, omega: np.ndarray | None = None) -> None:
        """One control step (copies; the arrays may be reused by the caller).

        Parameters
        ----------
        t_s : float
            Simulation time [s].
        sample, state, command : ndarray
            Sensor sample (SENSOR_FIELDS), true state (STATE_FIELDS) and the command that
            answered the sample (COMMAND_FIELDS), core frame.
        wrench : ndarray (4,)
            The wrench that acted on the plant in the step.
        setpoints : ndarray (9,)
            The controller's SETPOINT_FIELDS.
        omega : ndarray (4,), optional
            Demanded rotor speeds [rad/s] (actuator_outputs) when the recorder has no `rotors`
            to compute them from the command; zeros if not given.
        """
        if _add_row(self._block, self._clock, t_s, sample, state, command, wrench, setpoints,
                    self._no_omega if omega is None else omega):
            self.write_block()

    def step_measured(self, t_s: float, sample: np.ndarray, command: np.ndarray, setpoints: np.ndarray) -> None:
        """:meth:`step` without the true state and the applied wrench (``truth_in_rows=False``,
        the split vehicle: NaN in those columns, the truth comes through :meth:`truth`); the
        cheaper call (fewer arrays to hand over)."""
        if _add_measured(self._block, self._clock, sample, command, setpoints, t_s):
            self.write_block()

    def measured_rows(self, sample: np.ndarray, command: np.ndarray, setpoints: np.ndarray):
        """The split vehicle's 1 kHz path: ``add(t_s) -> due`` adding a :meth:`step_measured`
        row of these very arrays (read at each call) through the kernel's entry point
        (`quadwire.compiled.bound`: no type dispatch); when it returns True, call
        :meth:`write_block`."""
        return bound(_add_measured, self._block, self._clock, sample, command, setpoints, then=(0.0,))

    def _constant_fields(self, name: str, frames: np.ndarray) -> np.ndarray:
        row = frames["row"]
        if name.startswith("vehicle_local_position"):
            row["ref_lat"], row["ref_lon"], row["ref_alt"] = self.origin
            for f in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid"):
                row[f] = 1
        elif name == "actuator_outputs":
            row["noutputs"] = 4
        return frames

    def _field_views(self, name: str, n: int) -> tuple:
        """(frames, the views its fill kernel writes) of one topic, n messages deep."""
        frames = self._constant_fields(name, self.writer.frames(self._id[name], n))
        row = frames["row"]
        if name.startswith("quadpilot_"):
            k = len(row.dtype.names) - 1
            size = np.dtype(self._real).itemsize
            mat = np.ndarray((n, k), dtype=self._real, buffer=frames, offset=13, strides=(frames.itemsize, size))
            return frames, (row["timestamp"], mat)
        if name.startswith("vehicle_local_position"):
            return frames, tuple(row[f] for f in ("timestamp", "timestamp_sample", "x", "y", "z", "vx", "vy", "vz",
                                                  "heading"))
        if name == "actuator_outputs":
            return frames, (row["timestamp"], row["output"])
        last = "q" if name.startswith("vehicle_attitude") else "xyz"
        return frames, (row["timestamp"], row["timestamp_sample"], row[last])

    def _px4(self, name: str, kernel, b: np.ndarray, n: int, *cols) -> None:
        """One PX4 topic of the first n rows of `b` at its logger interval (`_on_grid`, then the
        topic's compiled fill of the rows chosen)."""
        frames, (ts, *views) = self._views[name]
        m, self._last_q[name] = _on_grid(b, n, self._interval_us.get(name, 0), self._last_q[name], ts, self._rows)
        kernel(b, self._rows, m, ts, *cols, *views)
        self.writer.write_frames(frames[:m])

    def _matrix(self, name: str, b: np.ndarray, n: int, c0: int, c1: int = -1) -> None:
        """One quadpilot_* topic of the first n rows of `b` at its interval, from column c0 on
        (with c1: its first half from c0.., its second half from c1..)."""
        frames, (ts, mat) = self._views[name]
        m, self._last_q[name] = _on_grid(b, n, self._interval_us.get(name, 0), self._last_q[name], ts, self._rows)
        if c1 < 0:
            _fill_matrix(b, self._rows, m, c0, mat)
        else:
            k = mat.shape[1] // 2
            _fill_matrix(b, self._rows, m, c0, mat[:, :k])
            _fill_matrix(b, self._rows, m, c1, mat[:, k:])
        self.writer.write_frames(frames[:m])

    def write_block(self) -> None:
        """Convert and write the pending rows (compiled fills into preallocated messages), then flush."""
        n = int(self._clock[0])
        if n == 0:
            return
        self._clock[0] = 0
        b = self._block
        # Measured (the sensor sample) and true, as PX4 SITL logs both.
        self._px4("vehicle_local_position", _fill_position, b, n, ROW_SAMPLE + 4, ROW_SAMPLE + 3)
        self._px4("vehicle_attitude", _fill_attitude, b, n, ROW_SAMPLE + 1)
        if self.truth_in_rows:
            self._write_truth(b, n, ROW_STATE)
        if self._rotors is not None:
            _demanded_rotor_speeds(b, n, ROW_COMMAND, ROW_ROTORS, self._rotors)
        self._px4("actuator_outputs", _fill_outputs, b, n, ROW_ROTORS)
        self._matrix("quadpilot_sensor", b, n, ROW_SAMPLE + 1)
        self._matrix("quadpilot_reference", b, n, ROW_SETPOINTS)
        self._matrix("quadpilot_wrench", b, n, ROW_COMMAND, ROW_WRENCH)
        self.writer.flush()

    def _write_truth(self, b: np.ndarray, n: int, cx: int) -> None:
        """The true-state topics of rows whose 12 states start at column cx."""
        self._px4("vehicle_local_position_groundtruth", _fill_position, b, n, cx, cx + 8)
        self._px4("vehicle_attitude_groundtruth", _fill_attitude, b, n, cx + 6)
        self._px4("vehicle_angular_velocity", _fill_rates, b, n, cx)
        self._px4("vehicle_angular_velocity_groundtruth", _fill_rates, b, n, cx)
        self._matrix("quadpilot_truth", b, n, cx)

    def truth(self, rows: np.ndarray) -> None:
        """Ground truth that came apart from the 1 kHz rows (``truth_in_rows=False``: the split
        vehicle, from the plant's ``sitl/truth``): rows (n, 18) of `quadwire.wire.TRUTH_FIELDS`
        (t [s], the 12 states, the acting wrench, omega_d) as quadpilot_truth and the
        ``*_groundtruth`` topics; written at once (they reach the file with the next block)."""
        rows = np.ascontiguousarray(rows, dtype=np.float64)
        if len(rows):
            self._write_truth(rows, len(rows), 1)

    # -- events ------------------------------------------------------------------------------
    @staticmethod
    def _us(t_s: float) -> int:
        return int(round(t_s * 1e6))

    def raw_sensors(self, t_s: float, raw: np.ndarray) -> None:
        """The plant's newest raw sensors (RAW_SENSOR_FIELDS, core frame) at a boundary (`SensorLog.write`)."""
        self.sensor_log.write(t_s, raw)

    def navigation(self, t_s: float, validity, solution: tuple | None) -> None:
        """The navigation estimate at a boundary: vehicle_local_position's validity flags from
        now on (the position it logs is the sample's: the EKF's with QP_NAV_SRC 1), and an
        estimator_status row every ESTIMATOR_STATUS_INTERVAL_US
        (`autopilot.vehicle.navigation.Navigation.solution`; None: no EKF runs)."""
        row = self._views["vehicle_local_position"][0]["row"]
        for f in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid"):
            row[f] = bool(getattr(validity, f))
        us = self._us(t_s)
        if solution is not None and us - self._estimator_us >= ESTIMATOR_STATUS_INTERVAL_US:
            self._estimator_us = us
            flags, vel, pos, hgt, hdg, sh, sv, checks, r_pos, r_hgt, r_yaw = solution
            self.writer.write(self._id["estimator_status"], us, us, vel, pos, hgt, hdg, sh, sv, flags & 0xFFFF,
                              checks, min(r_pos, 255), min(r_hgt, 255), min(r_yaw, 255))

    def estimate(self, t_s: float, z: np.ndarray) -> None:
        """The inner loop's estimate z^ = [x^ (6); d^ (3)] (e.g. at each outer step)."""
        self.writer.write(self._id["quadpilot_fault_estimate"], self._us(t_s), *(float(v) for v in z[:9]))

    def fault(self, t_s: float, additive: Sequence[float], motor_efficiency: Sequence[float] = (1, 1, 1, 1)) -> None:
        """The true fault from `t_s` on: additive (F [N], tau_phi, tau_theta, tau_psi [N m])
        and the four rotors' thrust efficiencies."""
        self.writer.write(self._id["quadpilot_fault"], self._us(t_s), *(float(v) for v in additive),
                          *(float(v) for v in motor_efficiency))

    def status(self, t_s: float, armed: bool, mode: str, failsafe: bool = False) -> None:
        """vehicle_status if arming, mode (a dialect Mode name: "MISSION", "OFFBOARD", ...) or
        failsafe changed since the last call (otherwise nothing is written)."""
        key = (bool(armed), mode, bool(failsafe))
        if key == self._status:
            return
        self._status = key
        self.writer.write(self._id["vehicle_status"], self._us(t_s),
                          ARMING_STATE_ARMED if armed else ARMING_STATE_DISARMED, NAV_STATE.get(mode, 255),
                          bool(failsafe), VEHICLE_TYPE_ROTARY_WING, True)

    def land(self, t_s: float, landed: bool, maybe_landed: bool = False, ground_contact: bool = False) -> None:
        """vehicle_land_detected if it changed since the last call."""
        key = (bool(landed), bool(maybe_landed), bool(ground_contact))
        if key == self._land:
            return
        self._land = key
        self.writer.write(self._id["vehicle_land_detected"], self._us(t_s), False, key[2], key[1], key[0])

    def statustext(self, t_s: float, severity: int, text: str) -> None:
        """A STATUSTEXT as a logged string (MAV_SEVERITY numbers are the syslog levels)."""
        self.writer.log(severity, text, self._us(t_s))

    def parameter_changed(self, t_s: float, name: str, value: float) -> None:
        """A parameter set in flight ('P' in the data section)."""
        self.writer.parameter(name, value, timestamp_us=self._us(t_s))

    def close(self) -> None:
        """Write the pending block and flush (the file stays open)."""
        self.write_block()
        self.writer.close()

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
