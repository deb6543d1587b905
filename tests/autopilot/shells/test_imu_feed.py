"""The split vehicle's gyro feed (autopilot/shells/imu_feed.py): before SAMPLE(k) the raw sensors
of a checked SENSORS(k - 1) reach the attitude filter, nothing else does, and the messages the
boundaries hand the navigation EKF stay where they were, in order."""
from __future__ import annotations

import collections
import math
import os

import numpy as np
import pytest

from autopilot import parameters as P
from autopilot.parameters import ParameterRegistry
from autopilot.shells import imu_feed
from autopilot.shells.imu_feed import OLDER, OTHER, USED, ImuFeed, raw_before
from autopilot.vehicle.vehicle import Vehicle
from quadwire import mac, transport, wire
from quadwire.signals import R_GYRO, R_T_IMU, R_VALID, VALID_ACCEL, VALID_GYRO

RUN = 0x5EED
KEY = mac.BusKey(os.urandom(mac.KEY_SIZE))


def raw_of(k: int, gyro=(0.1, -0.2, 0.3), valid=VALID_GYRO | VALID_ACCEL) -> np.ndarray:
    raw = np.full(wire.N_RAW_SENSOR, math.nan)   # an invalid sensor's values may be NaN
    raw[R_T_IMU], raw[R_GYRO:R_GYRO + 3], raw[R_VALID] = k * 1e-3, gyro, valid
    return raw


def sensors(k: int, run: int = RUN, key: mac.BusKey = KEY, **kw) -> bytes:
    return key.sign(wire.encode_sensors(run, k, raw_of(k, **kw)))


def check(buf: bytes, k_before: int, out=None) -> int:
    out = np.zeros(wire.N_RAW_SENSOR) if out is None else out
    return raw_before(KEY.words, out, np.frombuffer(buf, np.uint8), RUN, k_before)


def test_only_a_checked_sensors_message_of_the_step_before_is_copied():
    out = np.zeros(wire.N_RAW_SENSOR)
    assert check(sensors(41), 41, out) == USED
    assert out.tobytes() == raw_of(41).tobytes()                # NaN of the invalid sensors too
    assert check(sensors(42), 41) == OTHER                      # SENSORS(k): a later step's
    assert check(sensors(40), 41) == OLDER
    assert check(sensors(41, run=RUN + 1), 41) == OTHER          # another run
    assert check(sensors(41, key=mac.BusKey(os.urandom(16))), 41) == OTHER   # not signed with the run key
    assert check(sensors(41)[:-8], 41) == OTHER                 # short
    assert check(sensors(41, gyro=(0.0, math.nan, 0.0)), 41) == OTHER      # a valid gyro that is not finite
    assert check(sensors(41, gyro=(0.0, math.inf, 0.0), valid=VALID_ACCEL), 41) == USED  # an invalid one may be
    bad = raw_of(41)
    bad[R_T_IMU] = math.nan
    assert check(KEY.sign(wire.encode_sensors(RUN, 41, bad)), 41) == OTHER
    bad = raw_of(41, valid=32)
    assert check(KEY.sign(wire.encode_sensors(RUN, 41, bad)), 41) == OTHER
    garbage = bytearray(sensors(41))
    garbage[wire.OFF_VERSION] ^= 0xFF
    assert check(bytes(garbage), 41) == OTHER


def _feed(ring: list, refused: list | None = None, capacity: int = 32):
    vehicle = Vehicle(ParameterRegistry(overrides={P.QP_ATT_SRC: 1}))
    vehicle.attitude.expect_imu_before()
    held = collections.deque(maxlen=capacity)
    ring = collections.deque(ring)
    refuse = None if refused is None else refused.append
    feed = ImuFeed(lambda: ring.popleft() if ring else None, held, vehicle.attitude, KEY.words, capacity, refuse)
    return feed, held, vehicle


def test_the_feed_offers_step_k_minus_1_and_leaves_the_boundaries_their_messages():
    forged = mac.BusKey(os.urandom(16))
    msgs = [sensors(8), sensors(9), sensors(10), sensors(9, key=forged)]   # SENSORS(10) came, and a forgery
    refused = []
    feed, held, vehicle = _feed(msgs, refused)
    feed.offer(10, RUN)
    assert list(held) == msgs[:3]                               # moved, in order, for the boundary
    assert refused == msgs[3:]                                  # the forgery: never held, for the shell to count
    assert vehicle.attitude._have
    assert vehicle.attitude.before.tobytes() == raw_of(9).tobytes()
    feed.offer(11, RUN)                                          # SENSORS(10) had come early
    assert vehicle.attitude._have and vehicle.attitude.before.tobytes() == raw_of(10).tobytes()
    # Nothing of step 11 at step 12: not offered; the filter holds the gyro it kept.
    feed.offer(12, RUN)
    assert not vehicle.attitude._have
    # At a boundary's step the message of step k - 1 is the one it routed.
    held.clear()
    feed.routed = sensors(19)
    feed.offer(20, RUN)
    assert vehicle.attitude._have and vehicle.attitude.before.tobytes() == raw_of(19).tobytes()


def test_a_flood_of_unsigned_sensors_does_not_push_the_real_ones_out():
    """Issue 22: the feed moved every message of the SENSORS ring into the messages held for the
    boundaries unchecked, and those hold as many as the ring (SENSORS_CAPACITY, 160), the oldest
    dropped: 200 unsigned SENSORS (a flood on sitl/sensors, 1 in 5 of a round-robin flood's
    40,000) behind the real SENSORS(k - 1) pushed it and every real one out, the gyro of the step
    before was not found and the boundary had nothing to route. Unsigned ones are now refused as
    they are taken: the real ones stay, the flood is counted."""
    from autopilot.shells.vehicle_shell import SENSORS_CAPACITY

    unsigned = wire.encode_sensors(RUN, 999, raw_of(999))
    refused = []
    feed, held, vehicle = _feed([sensors(998), sensors(999)] + [unsigned] * 200, refused, SENSORS_CAPACITY)
    feed.offer(1000, RUN)
    feed.offer(1000, RUN)   # the ring is taken SENSORS_CAPACITY a step: the rest of the flood next
    assert vehicle.attitude._have and vehicle.attitude.before.tobytes() == raw_of(999).tobytes()
    assert [wire.decode_sensors(b)[1] for b in held] == [998, 999] and len(refused) == 200


def test_a_checked_older_message_ends_the_search():
    feed, held, vehicle = _feed([sensors(3), sensors(5)])
    feed.routed = sensors(6)                                     # never reached: 5 is older than 6
    feed.offer(7, RUN)
    assert not vehicle.attitude._have


@pytest.mark.parametrize("module", [imu_feed])
def test_the_compiled_check_was_edited_for_this_wire_version(module):
    assert module.COMPILED_FOR_WIRE_VERSION == wire.WIRE_VERSION


def _boundary_shell(take, held, feed, routed: list, refused: list):
    """What `VehicleShell._take_sensor_messages` uses of a shell: the routed SENSORS' steps in
    `routed`, the refusals' reasons in `refused`."""
    import types

    from autopilot.shells.vehicle_shell import VehicleShell

    shell = types.SimpleNamespace(_take_sensors=take, _sensors_held=held, imu_feed=feed, _sensors_now=False,
                                  keys=types.SimpleNamespace(sensors="sensors"), key=KEY, run_id=RUN,
                                  _note_bad=lambda _key, e: refused.append(e.reason),
                                  _route=lambda buf, _key, _routed: routed.append(wire.decode_sensors(buf)[1]))
    shell._sensor_step = lambda buf, k: VehicleShell._sensor_step(shell, buf, k)
    return shell


def test_a_forged_sensors_message_far_ahead_does_not_hold_up_the_real_ones():
    """Issue 13: the boundary read a SENSORS message's step before checking it, so one unsigned
    SENSORS of step 2^63 - 1 in front of the real ones was held there, and every boundary after
    stopped at it: the navigation EKF fused nothing more (tests/system/test_hardening_sensor_forgery.py:
    the split vehicle's estimate off the one-process one's from then on). Each is now checked
    before its step orders anything: refused, counted by reason; a key holder's of a step
    within the window (k + 50) is held, in order, and does not hold up the real ones behind it."""
    from autopilot.shells.vehicle_shell import SENSORS_CAPACITY, VehicleShell

    other = mac.BusKey(os.urandom(mac.KEY_SIZE))
    forged = [wire.encode_sensors(RUN, 2**63 - 1, raw_of(0)),          # unsigned
              other.sign(wire.encode_sensors(RUN ^ 1, 2**62, raw_of(0))),  # another run's key
              sensors(2**62)[:wire.HEADER_SIZE + 8],                     # truncated
              sensors(990 + 10**6),                                      # a key holder's, far ahead
              sensors(990, run=RUN ^ 1),                                 # a key holder's, another run
              sensors(990 + 50)]                                         # a key holder's, in the window
    ring = collections.deque(forged, maxlen=SENSORS_CAPACITY)
    take = lambda: ring.popleft() if ring else None   # noqa: E731
    held = collections.deque(maxlen=SENSORS_CAPACITY)
    vehicle = Vehicle(ParameterRegistry())
    feed = ImuFeed(take, held, vehicle.attitude, KEY.words, SENSORS_CAPACITY)
    routed, refused = [], []
    shell = _boundary_shell(take, held, feed, routed, refused)
    for k in range(1000, 1100, 10):
        ring.extend(sensors(j) for j in range(k - 10, k + 1))  # up to SENSORS(k), as in lockstep
        VehicleShell._take_sensor_messages(shell, k)
    assert routed == list(range(999, 1099, 10))
    assert refused == ["tag", "tag", "size", "step", "run"]
    assert len(held) == 1 and wire.decode_sensors(held[0])[1] == 1090  # SENSORS(k): the forged 1040 was routed over


@pytest.mark.parametrize("behind", [40, transport.INBOX_CAPACITY - 1])
def test_an_autopilot_behind_its_plant_still_finds_the_sensors_of_the_step_before(behind):
    """Real time on a loaded host: the autopilot answers SAMPLE(k) while the plant already published
    SAMPLE and SENSORS up to k + `behind` (the SAMPLE ring holds transport.INBOX_CAPACITY, 128, so it
    answers them in order up to 127 steps behind). The SENSORS rings held 32: more than 32 behind, no
    SENSORS of a step before k was left, the boundaries routed none and the feed offered none, the
    navigation EKF and the attitude filter froze for as long (1.5 s and 3.9 s measured in the
    real-time split hovers at load 5, the vehicle climbing away on the frozen estimate or flipping).
    The rings hold the SAMPLE ring's depth and a boundary's more (vehicle_shell.SENSORS_CAPACITY)."""
    from autopilot.shells.vehicle_shell import SENSORS_CAPACITY, VehicleShell

    k = 1000
    ring = collections.deque((sensors(j) for j in range(k + behind + 1)), maxlen=SENSORS_CAPACITY)  # drops the oldest
    take = lambda: ring.popleft() if ring else None   # noqa: E731  (the zenoh ring's try_recv)
    held = collections.deque(maxlen=SENSORS_CAPACITY)
    vehicle = Vehicle(ParameterRegistry(overrides={P.QP_ATT_SRC: 1}))
    vehicle.attitude.expect_imu_before()
    feed = ImuFeed(take, held, vehicle.attitude, KEY.words, SENSORS_CAPACITY)
    routed = []
    shell = _boundary_shell(take, held, feed, routed, [])
    VehicleShell._take_sensor_messages(shell, k)   # the boundary before step k
    # SENSORS(k - 1), after the end of each IMU window still in the ring (the boundaries it
    # missed would have routed them: the EKF predicts at window ends only; issue 22)
    first = k - 1 - 10 * ((SENSORS_CAPACITY - behind - 1) // 10)
    assert routed == list(range(first, k, 10))
    feed.offer(k + 1, RUN)                          # then SAMPLE(k + 1): SENSORS(k) waits in `held`
    assert vehicle.attitude._have and vehicle.attitude.before.tobytes() == raw_of(k).tobytes()
