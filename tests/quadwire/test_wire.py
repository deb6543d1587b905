"""The wire contract: layouts, bit-exact round trips, keys, and what happens to bad messages."""
import math
import struct

import numpy as np
import pytest

from quadwire import wire
from quadwire.signals import COMMAND_FIELDS, SENSOR_FIELDS
from quadwire.wire import Clock, FaultCommand, Keys, MsgType, Source, State, Status, WireError

# Values whose bits a text or float32 encoding would lose.
AWKWARD = [0.1, -0.0, 5e-324, 1.7976931348623157e308, math.pi, -1 / 3, math.inf, -math.inf, 2.0 ** -1074 * 3, 1e-300]


def bits(a):
    return np.asarray(a, dtype="<f8").view("<u8")


def test_sizes_are_the_documented_ones():
    assert wire.HEADER_SIZE == 24
    assert wire.SAMPLE_SIZE == 24 + 8 * len(SENSOR_FIELDS) == 104
    assert wire.COMMAND_SIZE == 24 + 8 * len(COMMAND_FIELDS) == 56
    assert wire.FAULT_SIZE == 96
    assert wire.STATUS_MIN_SIZE == 86
    assert wire.WAKE_SIZE == 24
    assert wire.SENSORS_SIZE == 24 + 8 * 34 == 296  # wire 6: the IMU window (dt_ang, dang, dt_vel, dvel)
    assert wire.SENSOR_FAULT_SIZE == 40
    assert wire.N_TRUTH == 18
    assert len(wire.encode_truth(1, 0, np.zeros((3, 18)))) == 32 + 3 * 144


def test_header_layout():
    buf = wire.encode_sample(0xDEADBEEF, 123456789012, np.zeros(10), flags=wire.SAMPLE_RETRANSMIT)
    version, kind, flags, run, k, tag = struct.unpack_from("<BBHIQQ", buf)
    assert (version, kind, flags, run, k, tag) == (wire.WIRE_VERSION, MsgType.SAMPLE, 1, 0xDEADBEEF, 123456789012, 0)
    assert wire.WIRE_VERSION == 8
    # numba's cache of step_sync is keyed on that file only: a version bump must edit it too.
    from quadwire import step_sync
    assert step_sync.COMPILED_FOR_WIRE_VERSION == wire.WIRE_VERSION
    assert wire.HEADER_RUN_K.unpack_from(buf, wire.OFF_RUN) == (0xDEADBEEF, 123456789012)
    assert (wire.OFF_VERSION, wire.OFF_TYPE, wire.OFF_FLAGS, wire.OFF_RUN, wire.OFF_K, wire.OFF_TAG,
            wire.OFF_PAYLOAD) == (0, 1, 2, 4, 8, 16, 24)
    assert wire.HEADER_FLAGS.unpack_from(buf, wire.OFF_FLAGS)[0] == wire.SAMPLE_RETRANSMIT
    assert wire.HEADER_K.unpack_from(buf, wire.OFF_K)[0] == 123456789012


def test_sample_round_trip_is_bit_exact():
    x = np.array(AWKWARD)
    buf = wire.encode_sample(7, 42, x)
    run, k, flags, y = wire.decode_sample(buf)
    assert (run, k, flags) == (7, 42, 0)
    assert np.array_equal(bits(x), bits(y))
    nan = np.frombuffer(struct.pack("<Q", 0x7FF8_0000_DEAD_BEEF), "<f8")  # a NaN payload
    x[3] = nan[0]
    assert np.array_equal(bits(wire.decode_sample(wire.encode_sample(7, 42, x))[3]), bits(x))


def test_command_round_trip_is_bit_exact():
    c = np.array([4.905, -0.0, 5e-324, -1 / 3])
    run, k, y = wire.decode_command(wire.encode_command(3, 99, c))
    assert (run, k) == (3, 99)
    assert np.array_equal(bits(c), bits(y))


def test_encoders_refuse_wrong_layouts():
    with pytest.raises(ValueError):
        wire.encode_sample(1, 0, np.zeros(9))
    with pytest.raises(ValueError):
        wire.encode_command(1, 0, np.zeros(5))
    with pytest.raises(ValueError):
        wire.encode_truth(1, 0, np.zeros((2, 17)))
    with pytest.raises(ValueError):
        wire.encode_fault(FaultCommand(efficiency=(1.0, 1.0)))


def test_fault_round_trip():
    f = FaultCommand(22.0, -6.0, 0.0, -10.0, -13.0)
    run, g = wire.decode_fault(wire.encode_fault(f))
    assert run == 0 and g == f
    f = FaultCommand(d_thrust=1.5, immediate=True, efficiency=(1.0, 0.5, 1.0, 0.25))
    run, g = wire.decode_fault(wire.encode_fault(f, run=9))
    assert run == 9 and g == f and g.immediate and g.efficiency == (1.0, 0.5, 1.0, 0.25)


def test_truth_round_trip_is_bit_exact():
    rows = np.random.default_rng(1).standard_normal((100, 18)) * 1e3
    rows[5, 3] = -0.0
    rows[7, 9] = 5e-324
    run, k0, back = wire.decode_truth(wire.encode_truth(11, 5000, rows))
    assert (run, k0) == (11, 5000)
    assert back.shape == (100, 18)
    assert np.array_equal(bits(rows), bits(back))
    assert wire.decode_truth(wire.encode_truth(1, 0, np.zeros((0, 18))))[2].shape == (0, 18)


def test_status_round_trip():
    s = Status(Source.PLANT, State.WAITING, run=5, k=1234, t=1.234, clock=Clock.LOCKSTEP, speed=2.5,
               late=1, missing=2, dropped=3, retransmits=4, n_steps=10000, text="waiting for step 1234 ✈")
    assert wire.decode_status(wire.encode_status(s)) == s
    handshake = Status(Source.PLANT, State.HANDSHAKE, run=9, text="offering a run", mode=wire.PlantMode.VEHICLE,
                       Ts=1e-3, omega_max=1000.0, rotor_limits=True, ground=True)
    assert wire.decode_status(wire.encode_status(handshake)) == handshake
    paper = Status(Source.PLANT, State.HANDSHAKE, mode=wire.PlantMode.SCENARIO, Ts=1e-3)
    back = wire.decode_status(wire.encode_status(paper))
    assert back == paper and back.omega_max == math.inf and not back.rotor_limits and not back.ground
    assert Status(Source.FC, State.READY).mode == wire.PlantMode.UNKNOWN
    long = Status(Source.FC, State.FAILSAFE, text="x" * 5000)
    assert len(wire.decode_status(wire.encode_status(long)).text) == wire.STATUS_MAX_TEXT


def test_status_fields_are_where_the_docstring_says():
    buf = wire.encode_status(Status(Source.PLANT, State.HANDSHAKE, mode=wire.PlantMode.SCENARIO, Ts=2e-3,
                                    omega_max=900.0, rotor_limits=True, text="ab"))
    assert len(buf) == wire.STATUS_MIN_SIZE + 2
    assert buf[wire.OFF_PAYLOAD + 16 + 3] == wire.PlantMode.SCENARIO  # source, state, clock, mode
    assert struct.unpack_from("<dd", buf, wire.OFF_PAYLOAD + 40) == (2e-3, 900.0)
    assert buf[wire.OFF_PAYLOAD + 56] == wire.STATUS_ROTOR_LIMITS
    bad_mode = bytearray(buf)
    bad_mode[wire.OFF_PAYLOAD + 19] = 77
    with pytest.raises(WireError) as e:
        wire.decode_status(bytes(bad_mode))
    assert e.value.reason == "content"


def test_wake_round_trip():
    for what in (wire.WAKE_TICK, wire.WAKE_PEER_ALIVE, wire.WAKE_PEER_LOST):
        assert wire.decode_wake(wire.encode_wake(what)) == what


@pytest.mark.parametrize("mangle, reason", [
    (lambda b: bytes([wire.WIRE_VERSION + 1]) + b[1:], "version"),
    (lambda b: bytes([0]) + b[1:], "version"),
    (lambda b: b[:-1], "size"),
    (lambda b: b + b"\0", "size"),
    (lambda b: b[:10], "size"),
    (lambda b: b"", "size"),
    (lambda b: b[:1] + bytes([200]) + b[2:], "type"),
    (lambda b: b[:1] + bytes([MsgType.COMMAND]) + b[2:], "type"),
])
def test_bad_samples_raise_wire_error_with_a_reason(mangle, reason):
    good = wire.encode_sample(1, 2, np.zeros(10))
    with pytest.raises(WireError) as e:
        wire.decode_sample(mangle(good))
    assert e.value.reason == reason
    assert isinstance(e.value, ValueError)


def test_bad_variable_length_messages():
    truth = wire.encode_truth(1, 0, np.zeros((4, 18)))
    with pytest.raises(WireError, match="expected") as e:
        wire.decode_truth(truth[:-8])
    assert e.value.reason == "size"
    lying = truth[:24] + struct.pack("<II", 5, 18) + truth[32:]
    with pytest.raises(WireError):
        wire.decode_truth(lying)
    wrong_cols = truth[:24] + struct.pack("<II", 4, 17) + truth[32:]
    with pytest.raises(WireError) as e:
        wire.decode_truth(wrong_cols)
    assert e.value.reason == "content"
    status = wire.encode_status(Status(Source.FC, State.READY, text="hello"))
    with pytest.raises(WireError):
        wire.decode_status(status[:-1])
    bad_state = bytearray(status)
    bad_state[wire.OFF_PAYLOAD + 16 + 1] = 99  # the state byte
    with pytest.raises(WireError) as e:
        wire.decode_status(bytes(bad_state))
    assert e.value.reason == "content"
    with pytest.raises(WireError):
        wire.decode_fault(wire.encode_fault(FaultCommand())[:-8])


def test_bad_messages_are_counted_and_reported_once_per_kind():
    bad = wire.BadMessages()
    v = WireError("version", "wire version 9")
    s = WireError("size", "95 bytes")
    first = bad.note("quadpilot/q/fc/command", v)
    assert first is not None and "quadpilot/q/fc/command" in first and "version" in first
    assert bad.note("quadpilot/q/fc/command", v) is None
    assert bad.note("quadpilot/q/fc/command", v) is None
    assert bad.note("quadpilot/q/fc/command", s) is not None
    assert bad.note("quadpilot/q/sitl/sample", v) is not None
    assert bad.total == 5
    assert bad.counts[("quadpilot/q/fc/command", "version")] == 3


def test_keys_live_under_the_vehicle_prefix():
    keys = Keys("alpha")
    names = keys.all()
    assert names == {
        "sample": "quadpilot/alpha/sitl/sample",
        "command": "quadpilot/alpha/fc/command",
        "fault": "quadpilot/alpha/sitl/fault",
        "truth": "quadpilot/alpha/sitl/truth",
        "sensors": "quadpilot/alpha/sitl/sensors",
        "sensor_fault": "quadpilot/alpha/sitl/sensor_fault",
        "plant_status": "quadpilot/alpha/sitl/status",
        "fc_status": "quadpilot/alpha/fc/status",
        "plant_alive": "quadpilot/alpha/alive/sitl",
        "fc_alive": "quadpilot/alpha/alive/fc",
    }
    assert len(set(names.values())) == len(names)
    assert all(k.startswith(keys.prefix + "/") for k in names.values())
    assert keys.everything == "quadpilot/alpha/**"
    assert Keys().prefix == "quadpilot/quad0"


@pytest.mark.parametrize("name", ["", "a/b", "a*", "$x", "a b", "q?", "#1", "@v"])
def test_vehicle_names_that_would_break_key_expressions_are_refused(name):
    with pytest.raises(ValueError):
        Keys(name)


def test_message_type_peeks_without_decoding():
    assert wire.message_type(wire.encode_command(1, 2, np.zeros(4))) == MsgType.COMMAND
    assert wire.message_type(wire.encode_wake()) == MsgType.WAKE
    with pytest.raises(WireError):
        wire.message_type(b"\x01")


def test_an_efficiency_only_fault_keeps_the_additive_flag_off():
    f = FaultCommand(t_on=3.0, efficiency=(1.0, 0.5, 1.0, 1.0), additive=False)
    buf = wire.encode_fault(f, run=5)
    assert wire.HEADER.unpack_from(buf)[2] == wire.FAULT_EFFICIENCY | wire.FAULT_KEEP_ADDITIVE
    run, g = wire.decode_fault(buf)
    assert run == 5 and g == f and not g.additive
    assert wire.decode_fault(wire.encode_fault(FaultCommand(d_thrust=1.0)))[1].additive


def test_fault_carries_its_nonce_as_k():
    buf = wire.encode_fault(FaultCommand(immediate=True, d_thrust=1.0), 7, 0x1234_5678_9ABC)
    assert wire.HEADER_RUN_K.unpack_from(buf, wire.OFF_RUN) == (7, 0x1234_5678_9ABC)
    assert wire.decode_fault(buf)[0] == 7


def test_sensors_round_trip_is_bit_exact_and_checked():
    raw = np.arange(wire.N_RAW_SENSOR, dtype=float) * 0.1
    raw[-1] = 31.0  # every sensor valid
    raw[1] = math.nan  # values of a sensor that has not sampled may be NaN
    buf = wire.encode_sensors(7, 42, raw)
    assert len(buf) == wire.SENSORS_SIZE and buf[wire.OFF_TYPE] == MsgType.SENSORS
    run, k, back = wire.decode_sensors(buf)
    assert (run, k) == (7, 42)
    np.testing.assert_array_equal(bits(back), bits(raw))
    for i, bad in ((0, math.nan), (wire.N_RAW_SENSOR - 1, 32.0)):
        mangled = raw.copy()
        mangled[i] = bad
        with pytest.raises(WireError) as e:
            wire.decode_sensors(wire.encode_sensors(7, 42, mangled))
        assert e.value.reason == "content"
    with pytest.raises(WireError) as e:
        wire.decode_sensors(buf[:-8])
    assert e.value.reason == "size"


def test_sensor_fault_round_trip_and_checks():
    f = wire.SensorFaultCommand(wire.SensorUnit.GPS, wire.SensorFailure.OFF)
    buf = wire.encode_sensor_fault(f, run=3, nonce=99)
    assert len(buf) == wire.SENSOR_FAULT_SIZE and buf[wire.OFF_PAYLOAD:wire.OFF_PAYLOAD + 2] == bytes([4, 1])
    assert wire.decode_sensor_fault(buf) == (3, f)
    assert wire.HEADER_K.unpack_from(buf, wire.OFF_K)[0] == 99
    later = wire.SensorFaultCommand(wire.SensorUnit.BARO, wire.SensorFailure.STUCK, t_on=12.5, immediate=False)
    assert wire.decode_sensor_fault(wire.encode_sensor_fault(later))[1] == later
    drift = wire.SensorFaultCommand(wire.SensorUnit.GYRO, wire.SensorFailure.DRIFT)  # version 7
    assert wire.decode_sensor_fault(wire.encode_sensor_fault(drift))[1] == drift
    for offset, value in ((0, 9), (1, 9)):  # no such unit, no such failure
        bad = bytearray(buf)
        bad[wire.OFF_PAYLOAD + offset] = value
        with pytest.raises(WireError) as e:
            wire.decode_sensor_fault(bytes(bad))
        assert e.value.reason == "content"
    with pytest.raises(WireError):
        wire.decode_sensor_fault(wire.encode_sensor_fault(wire.SensorFaultCommand(
            wire.SensorUnit.GYRO, wire.SensorFailure.OFF, t_on=math.nan, immediate=False)))


def test_mavlink_numbers_of_the_sensor_units_and_failures():
    from pymavlink.dialects.v20 import common as M

    for unit in wire.SensorUnit:
        assert getattr(M, f"FAILURE_UNIT_SENSOR_{unit.name}") == unit
    for failure in wire.SensorFailure:
        # FAILURE_TYPE_DRIFT (8) is newer than pymavlink's common.xml here: MAVLink's number.
        assert getattr(M, f"FAILURE_TYPE_{failure.name}", 8) == failure


def test_status_carries_the_sensors_flag():
    s = Status(Source.PLANT, State.HANDSHAKE, mode=wire.PlantMode.VEHICLE, Ts=1e-3, sensors=True)
    buf = wire.encode_status(s)
    assert buf[wire.OFF_PAYLOAD + 56] == wire.STATUS_SENSORS
    assert wire.decode_status(buf).sensors


def test_sensor_fault_carries_the_gnss_satellites_used():
    """Wire 8: SENSOR_FAULT's SATELLITES flag and byte set the receiver's satellites (SIM_GPS_USED);
    the byte without the flag, the flag on another unit or with a failure, or above 50 is refused."""
    sats = wire.SensorFaultCommand.gnss_satellites(7)
    buf = wire.encode_sensor_fault(sats, run=5, nonce=11)
    assert len(buf) == wire.SENSOR_FAULT_SIZE == 40
    assert wire.HEADER_FLAGS.unpack_from(buf, wire.OFF_FLAGS)[0] == wire.FAULT_IMMEDIATE | wire.SENSOR_FAULT_SATELLITES
    assert buf[wire.OFF_PAYLOAD:wire.OFF_PAYLOAD + 3] == bytes([4, 0, 7])
    assert wire.decode_sensor_fault(buf) == (5, sats) and sats.satellites == 7
    zero = wire.decode_sensor_fault(wire.encode_sensor_fault(wire.SensorFaultCommand.gnss_satellites(0)))[1]
    assert zero.satellites == 0   # 0 satellites is a value, not "no satellites field"
    plain = wire.encode_sensor_fault(wire.SensorFaultCommand(wire.SensorUnit.GPS, wire.SensorFailure.OFF))
    assert wire.decode_sensor_fault(plain)[1].satellites is None
    flags_at = wire.OFF_FLAGS
    bad_cases = []
    b = bytearray(plain)
    b[wire.OFF_PAYLOAD + 2] = 7            # a count without the flag
    bad_cases.append(b)
    b = bytearray(buf)
    b[wire.OFF_PAYLOAD] = int(wire.SensorUnit.BARO)   # the flag on another unit
    bad_cases.append(b)
    b = bytearray(buf)
    b[wire.OFF_PAYLOAD + 1] = int(wire.SensorFailure.OFF)   # the flag with a failure
    bad_cases.append(b)
    b = bytearray(buf)
    b[wire.OFF_PAYLOAD + 2] = wire.MAX_SATELLITES + 1
    bad_cases.append(b)
    bad_cases.append(wire.encode_sensor_fault(wire.SensorFaultCommand(   # a later t_on: not offered
        wire.SensorUnit.GPS, wire.SensorFailure.OK, t_on=3.0, immediate=False, satellites=4)))
    for bad in bad_cases:
        with pytest.raises(WireError) as e:
            wire.decode_sensor_fault(bytes(bad))
        assert e.value.reason == "content"
    assert flags_at == 2
