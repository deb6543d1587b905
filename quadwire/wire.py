"""The wire contract between the plant process and the flight-controller process.

One module for every message that crosses between the two halves of the split SITL, its
binary encoding, and every Zenoh key expression it travels on. Pure: no zenoh, no sockets,
no clock. Both shells (`sitl.plant_process`, `autopilot.shells.fc_process`), the launcher, the tools
and the tests import it; nothing else defines a key or a byte layout.

Encoding
--------
Little-endian, fixed layouts packed with `struct`; every float is an IEEE float64, so the
bits the plant computes are the bits the controller reads (the split run reproduces the
in-process run to the bit). Every message starts with the same 24-byte header

    offset  size  field
    0       1     version   WIRE_VERSION (a different one is dropped)
    1       1     type      MsgType
    2       2     flags     per type (below)
    4       4     run       run id of the plant run the message belongs to (0: none yet / any)
    8       8     k         step counter (meaning per type)
    16      8     tag       message authentication tag (u64, little-endian): SipHash-2-4 under
                            the run's 128-bit key (k0, k1 its little-endian halves) of the whole
                            message with these 8 bytes read as zeros (`quadwire.mac`); 0 from a
                            process without a key (checked by no one then)

so the float64 payload that follows starts 8-byte aligned (at OFF_PAYLOAD = 24). A receiver
with the key checks the tag before anything acts on a message (the compiled cycles inside
the compiled call) and drops, counts and reports (reason "tag") one that does not carry it.
Sizes are exact: a message whose length is not the one its type (and, for the variable types,
its own counts) implies is dropped. Decoders raise `WireError` (a ValueError with a `reason`); the shells catch it,
count it with `BadMessages`, report each kind once, and carry on.

Messages (type, size in bytes, k, payload)
-------------------------------------------
SAMPLE   104  step k of the plant   the sensor sample of step k, layout
                                    `quadwire.signals.SENSOR_FIELDS` (t [s] first, then angles
                                    [rad], position [m], velocity [m/s]); flag RETRANSMIT
COMMAND  56   the step it answers   (F_t [N], tau_phi, tau_theta, tau_psi [N m])
FAULT    96   a nonce (random per   t_on [s], d_F_t [N], d_tau x3 [N m], rotor efficiency x4
              fault; the plant      [-]; flags IMMEDIATE (t_on ignored: from the next step),
              applies each nonce    EFFICIENCY (apply the efficiencies too), KEEP_ADDITIVE
              once a run: a replay  (leave the additive fault as it is: efficiencies only)
              is refused)
TRUTH    32+n*144  first step k0    n_rows (u32), n_cols (u32, = 18), then n rows of
                                    `TRUTH_FIELDS`: t, the 12 states, the acting wrench (4,
                                    faults included) and omega_d of steps k0 .. k0+n-1
STATUS   86+len    sender's step    t [s], speed (f64), source, state, clock, mode (u8
                                    each), late, missing, dropped, retransmits, n_steps (u32
                                    each), Ts [s], omega_max [rad/s] (f64 each), plant flags
                                    (u8: ROTOR_LIMITS, GROUND, SENSORS), 1 spare byte, text length
                                    (u16), world length (u16), UTF-8 text, then the world: the
                                    plant's whole configuration as JSON
                                    (`quadwire.plant_config.PlantConfig.to_json`; in the
                                    plant's HANDSHAKE, empty otherwise). The plant's vehicle
                                    facts (mode, Ts, rotor limits) are fields, not text: its
                                    handshake carries them, the autopilot reads them, and
                                    checks the world with `PlantConfig.from_json`.
SENSORS  296  step k of the plant   the raw sensors of step k, layout
                                    `quadwire.signals.RAW_SENSOR_FIELDS` (IMU, mag, baro, GNSS;
                                    core frame), published after the SAMPLE of the same step
SENSOR_FAULT 40  a nonce (as FAULT)  unit (u8, SensorUnit), failure (u8, SensorFailure),
                                    satellites (u8), 5 spare bytes, t_on [s] (f64; flag
                                    IMMEDIATE: from the next step); flag SATELLITES (unit GPS,
                                    failure OK, IMMEDIATE): the GNSS receiver's satellites used become
                                    `satellites` (PX4 SIH's SIM_GPS_USED: a 3D fix from 4, no
                                    fix below), its failure left as it is
WAKE     24   0                     local only (never leaves a session): wakes a shell that
                                    blocks on its inbox; flags TICK, PEER_ALIVE, PEER_LOST

Key expressions (under ``quadpilot/<vehicle>``; one publisher each)
--------------------------------------------------------------------
=====================  ==========================  =====================================
key                    publisher                   subscribers
=====================  ==========================  =====================================
sitl/sample            plant                       flight controller, loggers
fc/command             flight controller           plant
sitl/fault             flight controller (vehicle  plant
                       mode: MAVLink fault
                       commands), tools, tests
sitl/truth             plant                       loggers, tests
sitl/sensors           plant                       flight controller (vehicle), loggers
sitl/sensor_fault      flight controller (vehicle  plant
                       mode), tools, tests
sitl/status            plant                       flight controller, launcher, tools
fc/status              flight controller           plant, tools
alive/sitl, alive/fc   liveliness tokens of the    the other process: a hint only (an
                       two processes               outsider may hold a token on the same
                                                   key); the plant is lost when its signed
                                                   samples stop (real time, 1.5 s)
=====================  ==========================  =====================================

Anyone on the bus may subscribe to any of these keys, so every one is published with drop
congestion control (`quadwire.transport`): none needs BLOCK, because the one link whose losses
matter, lockstep's sample/command pair, already recovers a lost message by retransmitting the
sample (the answer to a repeat is the same command), and a blocking put would hand the loop to
whichever subscriber reads slowest. STATUS messages act only when fresh (`quadwire.step_sync.
status_fresh`: no older than the newest taken from their sender, within 2,000 steps of the
receiver's step), as SAMPLE/COMMAND act only for their step and FAULT once per nonce.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from quadwire.signals import COMMAND_FIELDS, RAW_SENSOR_FIELDS, SENSOR_FIELDS, STATE_FIELDS

WIRE_VERSION = 8
"""Version byte of every message; bump it when any layout below changes (2: the STATUS
carries the plant's vehicle facts as fields: mode, rotor limits, omega_max, Ts, ground; 3: the
header carries an authentication tag at OFF_TAG, FAULT's k is a nonce; 4: the STATUS carries the
plant's configuration, `quadwire.plant_config.PlantConfig.to_json`, after its text; 5: SENSORS and
SENSOR_FAULT, the STATUS plant flag SENSORS; 6: SENSORS carries the integrated IMU window,
dt_ang, dang, dt_vel, dvel; 7: SENSOR_FAULT's failure may be SensorFailure.DRIFT (8), which a
version-6 plant refuses as content; 8: SENSOR_FAULT's flag SATELLITES and its satellites byte, the
GNSS degraded at runtime (SIM_GPS_USED))."""

ROOT = "quadpilot"
"""First chunk of every key expression."""

HEADER = struct.Struct("<BBHIQ8x")
"""version, type, flags, run, k, then the tag (packed as zeros: `quadwire.mac` signs) (24 bytes)."""
HEADER_SIZE = HEADER.size
OFF_VERSION, OFF_TYPE, OFF_FLAGS, OFF_RUN, OFF_K, OFF_TAG = 0, 1, 2, 4, 8, 16
"""Byte offsets of the header's fields (the table above): every reader of a header in place
(the compiled cycles, the shells' fast paths) names them, never a literal."""
SIZE_FLAGS, SIZE_RUN, SIZE_K, SIZE_TAG = 2, 4, 8, 8
"""Sizes of the header's fields [bytes] (flags u16, run u32, k u64, tag u64)."""
OFF_PAYLOAD = HEADER_SIZE
"""Where every message's payload starts (8-byte aligned)."""
HEADER_FLAGS = struct.Struct("<H")
"""flags, at OFF_FLAGS."""
HEADER_RUN_K = struct.Struct("<IQ")
"""run and k, at OFF_RUN (for the 1 kHz paths)."""
HEADER_K = struct.Struct("<Q")
"""k, at OFF_K."""
assert HEADER.size == OFF_TAG + SIZE_TAG and OFF_K + SIZE_K == OFF_TAG
assert OFF_RUN + SIZE_RUN == OFF_K and OFF_FLAGS + SIZE_FLAGS == OFF_RUN


class MsgType(IntEnum):
    SAMPLE = 1
    COMMAND = 2
    FAULT = 3
    TRUTH = 4
    STATUS = 5
    WAKE = 6
    SENSORS = 7
    SENSOR_FAULT = 8


# Flags, per message type.
SAMPLE_RETRANSMIT = 1
"""The plant sent this sample again (lockstep: no answer came within the retransmit period)."""
FAULT_IMMEDIATE = 1
"""Apply the fault from the plant's next step on; t_on is ignored."""
FAULT_EFFICIENCY = 2
"""Set the per-rotor efficiencies as well (effective with rotor limits)."""
FAULT_KEEP_ADDITIVE = 4
"""Leave the plant's additive fault as it is (with EFFICIENCY: an efficiency-only fault)."""
SENSOR_FAULT_SATELLITES = 2
"""SENSOR_FAULT: set the GNSS receiver's satellites used to the message's `satellites` (unit
GPS, failure OK; the GNSS failure is left as it is)."""
MAX_SATELLITES = 50
"""Most GNSS satellites used a SENSOR_FAULT may set (PX4's SIM_GPS_USED range: 0-50)."""
WAKE_TICK = 0
WAKE_PEER_ALIVE = 1
WAKE_PEER_LOST = 2

N_SENSOR = len(SENSOR_FIELDS)
N_COMMAND = len(COMMAND_FIELDS)
SAMPLE_SIZE = HEADER_SIZE + 8 * N_SENSOR
COMMAND_SIZE = HEADER_SIZE + 8 * N_COMMAND
_FAULT_BODY = struct.Struct("<9d")
FAULT_SIZE = HEADER_SIZE + _FAULT_BODY.size
WAKE_SIZE = HEADER_SIZE
N_RAW_SENSOR = len(RAW_SENSOR_FIELDS)
SENSORS_SIZE = HEADER_SIZE + 8 * N_RAW_SENSOR
_SENSOR_FAULT_BODY = struct.Struct("<BBB5xd")
SENSOR_FAULT_SIZE = HEADER_SIZE + _SENSOR_FAULT_BODY.size

TRUTH_FIELDS = ("t",) + STATE_FIELDS + ("F_t", "tau_phi", "tau_theta", "tau_psi", "omega_d")
"""Columns of a ground-truth row: time [s], state (STATE_FIELDS), acting wrench [N, N m]
(faults included), gyroscopic rotor speed sum [rad/s]."""
N_TRUTH = len(TRUTH_FIELDS)
TRUTH_T, TRUTH_STATE, TRUTH_WRENCH, TRUTH_OMEGA_D = 0, 1, 1 + len(STATE_FIELDS), 1 + len(STATE_FIELDS) + N_COMMAND
"""Columns of a truth row: t, the first of the 12 states, the first of the 4 wrench entries, omega_d."""
assert TRUTH_FIELDS[TRUTH_WRENCH] == "F_t" and TRUTH_FIELDS[TRUTH_OMEGA_D] == "omega_d"
_TRUTH_COUNTS = struct.Struct("<II")
TRUTH_MAX_ROWS = 4096
"""Most rows in one ground-truth message (the plant sends far fewer)."""

_STATUS_BODY = struct.Struct("<ddBBBBIIIIIddBBHH")
STATUS_MIN_SIZE = HEADER_SIZE + _STATUS_BODY.size
STATUS_MAX_TEXT = 1024
"""Longest status text [bytes of UTF-8]; longer texts are cut."""
STATUS_MAX_WORLD = 16384
"""Longest plant configuration a STATUS carries [bytes of UTF-8 JSON]; a longer one is refused."""


class Source(IntEnum):
    """Which process sent a status."""

    PLANT = 1
    FC = 2


class State(IntEnum):
    """Process states carried by STATUS messages.

    STARTING   session open, not yet in contact with the other process
    HANDSHAKE  plant: offering a run, waiting for the controller to accept it
    READY      controller: accepted the run (echoes its run id), waiting for samples
    RUNNING    stepping
    WAITING    plant, lockstep: no command for the current step for a while
    FAILSAFE   controller: sensor samples missing (real time) or the plant is gone
    THRUST_CUT plant, real time: the controller was silent longer than the hold time
    DONE       the run completed
    STOPPED    interrupted (Ctrl-C, SIGTERM)
    ERROR      failed; the text says why
    """

    STARTING = 1
    HANDSHAKE = 2
    READY = 3
    RUNNING = 4
    WAITING = 5
    FAILSAFE = 6
    THRUST_CUT = 7
    DONE = 8
    STOPPED = 9
    ERROR = 10


class Clock(IntEnum):
    """How the plant steps: after each command (lockstep) or on the wall clock."""

    UNKNOWN = 0
    LOCKSTEP = 1
    REALTIME = 2


class PlantMode(IntEnum):
    """What the plant flies (STATUS field `mode`; the controller's shell reads it in the handshake)."""

    UNKNOWN = 0
    VEHICLE = 1
    """The MAVLink vehicle's plant (`sitl plant`): ground at z = 0, until stopped."""
    SCENARIO = 2
    """A paper flight's plant (`gcs_tools.split_paper_flight`): no ground, the scenario's duration."""


STATUS_ROTOR_LIMITS = 1
"""STATUS plant flag: the commanded wrench is realised by rotor speeds saturated to [0, omega_max]
(motor efficiency faults act)."""
STATUS_GROUND = 2
"""STATUS plant flag: the vehicle rests on flat ground at z = 0."""
STATUS_SENSORS = 4
"""STATUS plant flag: the plant publishes its raw sensors (SENSORS) and takes SENSOR_FAULTs."""


class SensorUnit(IntEnum):
    """A sensor of the plant, numbered as MAVLink's FAILURE_UNIT (MAV_CMD_INJECT_FAILURE param1)."""

    GYRO = 0
    ACCEL = 1
    MAG = 2
    BARO = 3
    GPS = 4


class SensorFailure(IntEnum):
    """A sensor failure, numbered as MAVLink's FAILURE_TYPE (MAV_CMD_INJECT_FAILURE param2)."""

    OK = 0
    OFF = 1
    STUCK = 2
    GARBAGE = 3
    WRONG = 4
    SLOW = 5
    DELAYED = 6
    INTERMITTENT = 7
    DRIFT = 8
    """A bias that grows at a constant rate from the onset (`sitl.sensors.DRIFT_RATE`);
    MAVLink's FAILURE_TYPE_DRIFT (newer than pymavlink's common.xml here)."""


class WireError(ValueError):
    """A message that does not follow this contract.

    Attributes
    ----------
    reason : str
        "version", "size", "type" or "content": what counting and reporting key on.
    """

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


# --------------------------------------------------------------------------- keys

_FORBIDDEN_IN_VEHICLE = set("/*$?#@ ")


def check_vehicle(vehicle: str) -> str:
    """Return the vehicle name if it can be one chunk of a key expression, else raise."""
    if not vehicle or _FORBIDDEN_IN_VEHICLE & set(vehicle):
        raise ValueError(f"vehicle name {vehicle!r} must be non-empty and free of '/*$?#@' and spaces")
    return vehicle


@dataclass(frozen=True)
class Keys:
    """Every key expression of one vehicle (see the module docstring for who publishes).

    Attributes
    ----------
    vehicle : str
        The vehicle's name, one key chunk.
    """

    vehicle: str = "quad0"

    def __post_init__(self):
        check_vehicle(self.vehicle)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.vehicle}"

    @property
    def sample(self) -> str:
        return f"{self.prefix}/sitl/sample"

    @property
    def command(self) -> str:
        return f"{self.prefix}/fc/command"

    @property
    def fault(self) -> str:
        return f"{self.prefix}/sitl/fault"

    @property
    def truth(self) -> str:
        return f"{self.prefix}/sitl/truth"

    @property
    def sensors(self) -> str:
        return f"{self.prefix}/sitl/sensors"

    @property
    def sensor_fault(self) -> str:
        return f"{self.prefix}/sitl/sensor_fault"

    @property
    def plant_status(self) -> str:
        return f"{self.prefix}/sitl/status"

    @property
    def fc_status(self) -> str:
        return f"{self.prefix}/fc/status"

    @property
    def plant_alive(self) -> str:
        return f"{self.prefix}/alive/sitl"

    @property
    def fc_alive(self) -> str:
        return f"{self.prefix}/alive/fc"

    @property
    def everything(self) -> str:
        """Matches every key of this vehicle (for loggers)."""
        return f"{self.prefix}/**"

    def all(self) -> dict[str, str]:
        """Name -> key expression, for listings and tests."""
        names = ("sample", "command", "fault", "truth", "sensors", "sensor_fault", "plant_status", "fc_status",
                 "plant_alive", "fc_alive")
        return {name: getattr(self, name) for name in names}


# --------------------------------------------------------------------------- header

def message_type(buf) -> MsgType:
    """Check the version and the header and return the type; raise WireError otherwise."""
    n = len(buf)
    if n < HEADER_SIZE:
        raise WireError("size", f"{n} bytes is shorter than the {HEADER_SIZE}-byte header")
    if buf[OFF_VERSION] != WIRE_VERSION:
        raise WireError("version", f"wire version {buf[OFF_VERSION]}, expected {WIRE_VERSION}")
    try:
        return MsgType(buf[OFF_TYPE])
    except ValueError:
        raise WireError("type", f"unknown message type {buf[OFF_TYPE]}") from None


def _expect(buf, msg_type: MsgType, size: int | None = None) -> tuple[int, int, int]:
    got = message_type(buf)
    if got != msg_type:
        raise WireError("type", f"expected a {msg_type.name} message, got {got.name}")
    if size is not None and len(buf) != size:
        raise WireError("size", f"{msg_type.name} of {len(buf)} bytes, expected {size}")
    _v, _t, flags, run, k = HEADER.unpack_from(buf)
    return flags, run, k


# --------------------------------------------------------------------------- sample / command

_SAMPLE_HEAD = HEADER.pack(WIRE_VERSION, MsgType.SAMPLE, 0, 0, 0)[:2]
_COMMAND_HEAD = HEADER.pack(WIRE_VERSION, MsgType.COMMAND, 0, 0, 0)[:2]
_TAIL = struct.Struct("<HIQ8x")


def encode_sample(run: int, k: int, sample: np.ndarray, flags: int = 0) -> bytes:
    """SAMPLE of step k: `sample` is a float64 array of the SENSOR_FIELDS layout."""
    body = sample.tobytes()
    if len(body) != 8 * N_SENSOR:
        raise ValueError(f"a sensor sample has {N_SENSOR} float64 values")
    return _SAMPLE_HEAD + _TAIL.pack(flags, run, k) + body


def decode_sample(buf) -> tuple[int, int, int, np.ndarray]:
    """(run, k, flags, sample) of a SAMPLE; `sample` is a read-only float64 view of buf."""
    flags, run, k = _expect(buf, MsgType.SAMPLE, SAMPLE_SIZE)
    return run, k, flags, np.frombuffer(buf, dtype="<f8", count=N_SENSOR, offset=HEADER_SIZE)


def encode_command(run: int, k: int, command: np.ndarray) -> bytes:
    """COMMAND answering step k: (F_t, tau_phi, tau_theta, tau_psi) float64."""
    body = command.tobytes()
    if len(body) != 8 * N_COMMAND:
        raise ValueError(f"an actuator command has {N_COMMAND} float64 values")
    return _COMMAND_HEAD + _TAIL.pack(0, run, k) + body


def decode_command(buf) -> tuple[int, int, np.ndarray]:
    """(run, k answered, command) of a COMMAND; `command` is a read-only view of buf."""
    _flags, run, k = _expect(buf, MsgType.COMMAND, COMMAND_SIZE)
    return run, k, np.frombuffer(buf, dtype="<f8", count=N_COMMAND, offset=HEADER_SIZE)


# --------------------------------------------------------------------------- fault

@dataclass(frozen=True)
class FaultCommand:
    """A fault for the plant to apply (`sitl.plant.ActuatorFault` plus rotor efficiencies).

    Attributes
    ----------
    t_on : float
        Simulation time from which the additive fault acts [s] (ignored if immediate).
    d_thrust, d_tau_phi, d_tau_theta, d_tau_psi : float
        Additive deviations of F_t [N] and of the torques [N m].
    immediate : bool
        Act from the plant's next step on, whatever its time.
    efficiency : tuple of 4 floats or None
        Per-rotor thrust efficiencies in [0, 1] to set from t_on on (None: leave them).
    additive : bool
        Replace the additive fault with this one (False: leave it, set only the efficiencies).
    """

    t_on: float = float("inf")
    d_thrust: float = 0.0
    d_tau_phi: float = 0.0
    d_tau_theta: float = 0.0
    d_tau_psi: float = 0.0
    immediate: bool = False
    efficiency: tuple | None = None
    additive: bool = True


def encode_fault(fault: FaultCommand, run: int = 0, nonce: int = 0) -> bytes:
    """FAULT message; run 0 addresses whatever run the plant is in. `nonce` (k): a value the
    sender never used before in this run (`quadwire.transport.fault_nonce`); an authenticated plant applies each
    nonce once, so a recorded FAULT replayed is refused."""
    flags = (FAULT_IMMEDIATE if fault.immediate else 0) | (FAULT_EFFICIENCY if fault.efficiency is not None else 0) \
        | (0 if fault.additive else FAULT_KEEP_ADDITIVE)
    eff = tuple(fault.efficiency) if fault.efficiency is not None else (1.0, 1.0, 1.0, 1.0)
    if len(eff) != 4:
        raise ValueError("efficiency needs four values, one per rotor")
    return HEADER.pack(WIRE_VERSION, MsgType.FAULT, flags, run, nonce) + _FAULT_BODY.pack(
        fault.t_on, fault.d_thrust, fault.d_tau_phi, fault.d_tau_theta, fault.d_tau_psi, *eff)


FAULT_LIMIT = 1e4
"""Largest additive fault a FAULT may carry [N, N m] (the paper's are -6 N and -13 N m)."""


def decode_fault(buf) -> tuple[int, FaultCommand]:
    """(run, fault) of a FAULT message; WireError("content") unless its values are plausible:
    t_on >= 0 (inf: never) unless immediate, additive parts finite within +-FAULT_LIMIT,
    efficiencies in [0, 1]."""
    flags, run, _k = _expect(buf, MsgType.FAULT, FAULT_SIZE)
    v = _FAULT_BODY.unpack_from(buf, HEADER_SIZE)
    if not (flags & FAULT_IMMEDIATE or v[0] >= 0.0):  # NaN fails
        raise WireError("content", f"FAULT with t_on {v[0]!r} (must be >= 0 or inf)")
    if not all(-FAULT_LIMIT <= x <= FAULT_LIMIT for x in v[1:5]):
        raise WireError("content", f"FAULT with an additive part {v[1:5]} outside +-{FAULT_LIMIT:g}")
    if flags & FAULT_EFFICIENCY and not all(0.0 <= x <= 1.0 for x in v[5:9]):
        raise WireError("content", f"FAULT with rotor efficiencies {v[5:9]} outside [0, 1]")
    eff = tuple(v[5:9]) if flags & FAULT_EFFICIENCY else None
    return run, FaultCommand(v[0], v[1], v[2], v[3], v[4], bool(flags & FAULT_IMMEDIATE), eff,
                             not flags & FAULT_KEEP_ADDITIVE)


# --------------------------------------------------------------------------- sensors

_SENSORS_HEAD = HEADER.pack(WIRE_VERSION, MsgType.SENSORS, 0, 0, 0)[:2]


def encode_sensors(run: int, k: int, raw: np.ndarray) -> bytes:
    """SENSORS of step k: `raw` is a float64 array of the RAW_SENSOR_FIELDS layout."""
    body = np.ascontiguousarray(raw, dtype="<f8").tobytes()
    if len(body) != 8 * N_RAW_SENSOR:
        raise ValueError(f"a raw sensor sample has {N_RAW_SENSOR} float64 values")
    return _SENSORS_HEAD + _TAIL.pack(0, run, k) + body


def decode_sensors(buf) -> tuple[int, int, np.ndarray]:
    """(run, k, raw) of a SENSORS message; `raw` is a read-only float64 view of buf.
    WireError("content") unless t_imu is finite (the plant always stamps the IMU) and the
    valid mask is one of VALID_* bits (values of an invalid sensor may be NaN)."""
    _flags, run, k = _expect(buf, MsgType.SENSORS, SENSORS_SIZE)
    raw = np.frombuffer(buf, dtype="<f8", count=N_RAW_SENSOR, offset=HEADER_SIZE)
    if not math.isfinite(raw[0]) or not 0 <= raw[-1] < 32:
        raise WireError("content", f"SENSORS with t_imu {raw[0]!r}, valid mask {raw[-1]!r}")
    return run, k, raw


@dataclass(frozen=True)
class SensorFaultCommand:
    """A sensor failure for the plant's sensor model (`sitl.sensors.SensorModel.inject`), or
    the GNSS receiver's satellites used (`satellites`, `SensorModel.set_satellites`).

    Attributes
    ----------
    unit : SensorUnit
    failure : SensorFailure
        OK clears the unit's failure.
    t_on : float
        Simulation time from which it acts [s] (ignored if immediate).
    immediate : bool
        From the plant's next step on.
    satellites : int or None
        Not None: this message sets the satellites the GNSS receiver uses, 0..MAX_SATELLITES
        (unit GPS, failure OK, immediate: from the plant's next step; PX4 SIH's SIM_GPS_USED),
        and no failure.
    """

    unit: SensorUnit
    failure: SensorFailure
    t_on: float = 0.0
    immediate: bool = True
    satellites: int | None = None

    @classmethod
    def gnss_satellites(cls, n: int) -> SensorFaultCommand:
        """The GNSS receiver uses `n` satellites from the plant's next step on."""
        return cls(SensorUnit.GPS, SensorFailure.OK, satellites=int(n))


def encode_sensor_fault(fault: SensorFaultCommand, run: int = 0, nonce: int = 0) -> bytes:
    """SENSOR_FAULT message (run 0: whatever run the plant is in; nonce as `encode_fault`)."""
    flags = (FAULT_IMMEDIATE if fault.immediate else 0) | (SENSOR_FAULT_SATELLITES if fault.satellites is not None
                                                          else 0)
    return HEADER.pack(WIRE_VERSION, MsgType.SENSOR_FAULT, flags, run, nonce) + _SENSOR_FAULT_BODY.pack(
        int(fault.unit), int(fault.failure), fault.satellites or 0, fault.t_on)


def decode_sensor_fault(buf) -> tuple[int, SensorFaultCommand]:
    """(run, fault) of a SENSOR_FAULT; WireError("content") for an unknown unit or failure, a
    t_on that is not >= 0 (unless immediate), satellites set without the flag, or the flag on
    another unit than GPS, with a failure, or above MAX_SATELLITES."""
    flags, run, _k = _expect(buf, MsgType.SENSOR_FAULT, SENSOR_FAULT_SIZE)
    unit, failure, satellites, t_on = _SENSOR_FAULT_BODY.unpack_from(buf, HEADER_SIZE)
    try:
        u, f = SensorUnit(unit), SensorFailure(failure)
    except ValueError as e:
        raise WireError("content", f"SENSOR_FAULT with {e}") from None
    immediate = bool(flags & FAULT_IMMEDIATE)
    if not (immediate or (t_on >= 0.0 and math.isfinite(t_on))):
        raise WireError("content", f"SENSOR_FAULT with t_on {t_on!r}")
    if not flags & SENSOR_FAULT_SATELLITES:
        if satellites:
            raise WireError("content", f"SENSOR_FAULT with satellites {satellites} but no SATELLITES flag")
        return run, SensorFaultCommand(u, f, t_on, immediate)
    if u != SensorUnit.GPS or f != SensorFailure.OK or satellites > MAX_SATELLITES or not immediate:
        raise WireError("content", f"SENSOR_FAULT setting {satellites} satellites on {u.name} with {f.name} "
                                   f"(GPS, OK, at most {MAX_SATELLITES} and IMMEDIATE expected)")
    return run, SensorFaultCommand(u, f, t_on, immediate, int(satellites))


# --------------------------------------------------------------------------- truth

def encode_truth(run: int, k0: int, rows: np.ndarray) -> bytes:
    """TRUTH of steps k0 .. k0+n-1; rows is (n, N_TRUTH) float64 (TRUTH_FIELDS)."""
    rows = np.ascontiguousarray(rows, dtype="<f8")
    if rows.ndim != 2 or rows.shape[1] != N_TRUTH or rows.shape[0] > TRUTH_MAX_ROWS:
        raise ValueError(f"truth rows must be (n <= {TRUTH_MAX_ROWS}, {N_TRUTH})")
    return (HEADER.pack(WIRE_VERSION, MsgType.TRUTH, 0, run, k0)
            + _TRUTH_COUNTS.pack(rows.shape[0], N_TRUTH) + rows.tobytes())


def decode_truth(buf) -> tuple[int, int, np.ndarray]:
    """(run, k0, rows) of a TRUTH message; rows is a read-only (n, N_TRUTH) view."""
    _flags, run, k0 = _expect(buf, MsgType.TRUTH)
    head = HEADER_SIZE + _TRUTH_COUNTS.size
    if len(buf) < head:
        raise WireError("size", f"TRUTH of {len(buf)} bytes is shorter than its {head}-byte head")
    n, cols = _TRUTH_COUNTS.unpack_from(buf, HEADER_SIZE)
    if cols != N_TRUTH or n > TRUTH_MAX_ROWS:
        raise WireError("content", f"TRUTH with {n} rows of {cols} columns, expected at most "
                                   f"{TRUTH_MAX_ROWS} of {N_TRUTH}")
    if len(buf) != head + 8 * n * cols:
        raise WireError("size", f"TRUTH of {len(buf)} bytes, expected {head + 8 * n * cols} for {n} rows")
    return run, k0, np.frombuffer(buf, dtype="<f8", count=n * cols, offset=head).reshape(n, cols)


# --------------------------------------------------------------------------- status

@dataclass(frozen=True)
class Status:
    """What a process says about itself (STATUS message).

    Attributes
    ----------
    source : Source
    state : State
    run : int
        The plant run the sender belongs to (0: none yet).
    k : int
        The sender's current step.
    t : float
        Simulation time of that step [s].
    clock : Clock
    speed : float
        Plant: the pacing speed factor of a lockstep run (0: as fast as possible; 1 in real time).
    late, missing : int
        Plant: commands that came after their step's deadline, steps whose command did not
        come in time (real time). Controller: samples skipped (gaps in k).
    dropped : int
        Messages dropped for not following this contract.
    retransmits : int
        Plant, lockstep: samples sent again.
    n_steps : int
        Plant: steps of the run (0: unknown).
    text : str
        Human-readable detail (why a failsafe, what the plant waits for).
    mode : PlantMode
        Plant: what it flies (UNKNOWN from the controller).
    Ts : float
        Plant: its step [s] (0: unknown).
    omega_max : float
        Plant: its rotor speed limit [rad/s] (inf: none).
    rotor_limits : bool
        Plant: rotor speeds saturate to [0, omega_max] (motor faults act).
    ground : bool
        Plant: flat ground at z = 0.
    world : str
        Plant, HANDSHAKE: its configuration as JSON (`quadwire.plant_config.PlantConfig.to_json`;
        "" otherwise). Read it with `PlantConfig.from_json`, which checks it.
    sensors : bool
        Plant: publishes SENSORS and takes SENSOR_FAULTs.
    """

    source: Source
    state: State
    run: int = 0
    k: int = 0
    t: float = 0.0
    clock: Clock = Clock.UNKNOWN
    speed: float = 0.0
    late: int = 0
    missing: int = 0
    dropped: int = 0
    retransmits: int = 0
    n_steps: int = 0
    text: str = ""
    mode: PlantMode = PlantMode.UNKNOWN
    Ts: float = 0.0
    omega_max: float = math.inf
    rotor_limits: bool = False
    ground: bool = False
    world: str = ""
    sensors: bool = False


PLANT_OFFER = "offering a run"
"""The plant's HANDSHAKE status text starts with this (for people: after ": " what it flies);
what a controller acts on are the status fields (mode, rotor_limits, omega_max, Ts)."""


def encode_status(s: Status) -> bytes:
    text = s.text.encode("utf-8", "replace")[:STATUS_MAX_TEXT]
    world = s.world.encode("utf-8")
    if len(world) > STATUS_MAX_WORLD:
        raise ValueError(f"a plant configuration of {len(world)} bytes is longer than {STATUS_MAX_WORLD}")
    flags = (STATUS_ROTOR_LIMITS if s.rotor_limits else 0) | (STATUS_GROUND if s.ground else 0) \
        | (STATUS_SENSORS if s.sensors else 0)
    return (HEADER.pack(WIRE_VERSION, MsgType.STATUS, 0, s.run, s.k)
            + _STATUS_BODY.pack(s.t, s.speed, int(s.source), int(s.state), int(s.clock), int(s.mode),
                                s.late, s.missing, s.dropped, s.retransmits, s.n_steps, s.Ts, s.omega_max,
                                flags, 0, len(text), len(world))
            + text + world)


def decode_status(buf) -> Status:
    _flags, run, k = _expect(buf, MsgType.STATUS)
    if len(buf) < STATUS_MIN_SIZE:
        raise WireError("size", f"STATUS of {len(buf)} bytes is shorter than {STATUS_MIN_SIZE}")
    (t, speed, source, state, clock, mode, late, missing, dropped, retransmits, n_steps, Ts, omega_max,
     flags, _spare, n_text, n_world) = _STATUS_BODY.unpack_from(buf, HEADER_SIZE)
    if len(buf) != STATUS_MIN_SIZE + n_text + n_world or n_text > STATUS_MAX_TEXT or n_world > STATUS_MAX_WORLD:
        raise WireError("size", f"STATUS of {len(buf)} bytes, expected {STATUS_MIN_SIZE + n_text + n_world}")
    try:
        src, st, clk, md = Source(source), State(state), Clock(clock), PlantMode(mode)
    except ValueError as e:
        raise WireError("content", f"STATUS with {e}") from None
    if not (math.isfinite(t) and 0.0 <= speed <= 1e6 and 0.0 <= Ts <= 1.0 and omega_max > 0.0):  # NaN fails
        raise WireError("content", f"STATUS with t {t!r}, speed {speed!r}, Ts {Ts!r}, omega_max {omega_max!r}")
    text = bytes(buf[STATUS_MIN_SIZE:STATUS_MIN_SIZE + n_text]).decode("utf-8", "replace")
    world = bytes(buf[STATUS_MIN_SIZE + n_text:]).decode("utf-8", "replace")
    return Status(src, st, run, k, t, clk, speed, late, missing, dropped, retransmits, n_steps, text, md, Ts,
                  omega_max, bool(flags & STATUS_ROTOR_LIMITS), bool(flags & STATUS_GROUND), world,
                  bool(flags & STATUS_SENSORS))


# --------------------------------------------------------------------------- wake

def encode_wake(what: int = WAKE_TICK) -> bytes:
    """WAKE (local only): a tick, or a liveliness change of the other process."""
    return HEADER.pack(WIRE_VERSION, MsgType.WAKE, what, 0, 0)


def decode_wake(buf) -> int:
    flags, _run, _k = _expect(buf, MsgType.WAKE, WAKE_SIZE)
    return flags


# --------------------------------------------------------------------------- bad messages

class BadMessages:
    """Count messages dropped for breaking the contract; say so once per (key, reason).

    Pure bookkeeping: `note` returns the line to report the first time a kind of bad
    message shows up on a key, None afterwards; the shell prints it and carries on.
    """

    def __init__(self):
        self.counts: dict[tuple[str, str], int] = {}

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def note(self, key: str, error: WireError) -> str | None:
        kind = (key, error.reason)
        n = self.counts.get(kind, 0) + 1
        self.counts[kind] = n
        if n == 1:
            return (f"dropped a bad message on {key} ({error.reason}: {error}); "
                    f"further ones of this kind are counted, not reported")
        return None
