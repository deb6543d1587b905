"""The split vehicle's 1 kHz gyro: the raw sensors of SENSORS(k - 1) to the attitude filter
before SAMPLE(k) is answered (QP_ATT_SRC 1; `autopilot.vehicle.attitude`, docs/fault_tilt.md sec. 2).

The plant publishes SAMPLE(k), then SENSORS(k), every step (`sitl/plant_loops.py`), on one
session and one link at one priority, so in lockstep SENSORS(k - 1) is in this process's
SENSORS ring before SAMPLE(k) is (Zenoh delivers one link's messages of one priority in
order). `ImuFeed` never waits for it: what waits in the ring moves, in order, to the messages
the vehicle shell holds for its boundaries (`VehicleShell._sensors_held`), so the navigation
EKF is handed the windows it is handed without this (`_take_sensor_messages`), and the newest
of step k - 1 that passes `raw_before`'s checks is copied into `AttitudeSource.before`. At the
step of a boundary that message is the one the boundary routed (`routed`). None there: the
filter holds the gyro it kept (`AttitudeSource.apply`).
"""
from __future__ import annotations

import numba
import numpy as np

from quadwire import mac, wire
from quadwire.compiled import bound
from quadwire.routing import tag_checker
from quadwire.signals import R_GYRO, R_T_IMU, R_VALID, VALID_GYRO

__all__ = ["ImuFeed", "raw_before", "USED", "OTHER", "OLDER"]

USED, OTHER, OLDER = 1, 0, -1
"""`raw_before`: copied; not the one (another run or step, or not a checked SENSORS); a checked
SENSORS of this run older than the step sought (none of it further back in arrival order)."""
_SENSORS = int(wire.MsgType.SENSORS)
_HEADER_K, _OFF_K = wire.HEADER_K, wire.OFF_K
_FOUND = 2
"""`ImuFeed.offer`: SENSORS(k - 1) found where it is when the steps came one each."""
COMPILED_FOR_WIRE_VERSION = 8
"""The wire version `raw_before` was last edited for: numba freezes `wire.WIRE_VERSION` and the
offsets into its machine code and keys its cache on this file only (`quadwire.step_sync`'s
constant of the same name says more); bump it with the wire (tests/autopilot/shells/test_imu_feed.py)."""


@numba.njit(cache=True)
def raw_before(key, out, msg, run_id, k_before):
    """USED if `msg` (uint8 array) is SENSORS(`k_before`) of run `run_id`, of this wire version and
    size, tagged under `key` (uint64[2]; empty: not checked), with t_imu finite, the valid mask
    one of VALID_* bits (`wire.decode_sensors`'s rule) and, with its VALID_GYRO bit, a finite
    gyro: its raw sensors copied into `out` (RAW_SENSOR_FIELDS). Else OLDER (a checked SENSORS of
    this run before `k_before`) or OTHER (nothing copied)."""
    if len(msg) != wire.SENSORS_SIZE or msg[wire.OFF_VERSION] != wire.WIRE_VERSION or msg[wire.OFF_TYPE] != _SENSORS:
        return OTHER
    run = np.int64(msg[wire.OFF_RUN:wire.OFF_RUN + wire.SIZE_RUN].view(np.uint32)[0])
    k = np.int64(msg[wire.OFF_K:wire.OFF_K + wire.SIZE_K].view(np.uint64)[0])
    if run != run_id or k > k_before or not mac.tag_ok(msg, key):
        return OTHER
    if k < k_before:
        return OLDER
    raw = msg[wire.OFF_PAYLOAD:].view(np.float64)
    valid = raw[R_VALID]
    if not (np.isfinite(raw[R_T_IMU]) and 0.0 <= valid < 32.0):
        return OTHER
    if int(valid) & VALID_GYRO and not (np.isfinite(raw[R_GYRO]) and np.isfinite(raw[R_GYRO + 1])
                                        and np.isfinite(raw[R_GYRO + 2])):
        return OTHER
    out[:] = raw
    return USED


class ImuFeed:
    """`offer(k, run_id)` before SAMPLE(k) of run `run_id` is answered (see the module docstring).

    Parameters
    ----------
    take : callable
        ``take()``: the next SENSORS message waiting (bytes) or None (`transport.Inbox.forward`).
    held : collections.deque
        The vehicle shell's messages held for its boundaries, oldest first.
    attitude : autopilot.vehicle.attitude.AttitudeSource
    key : numpy.ndarray
        The run key's words (`mac.BusKey.words`).
    capacity : int
        Most messages taken from the ring a step.
    refuse : callable, optional
        ``refuse(buf)``: a message taken that is not signed under `key`, never held (the shell
        counts it). `held` is as deep as the ring: unchecked, a flood of unsigned SENSORS moved
        into it pushed the real ones out (a SENSORS(k - 1) and its successors behind 200
        unsigned ones were gone from a `held` of 160; tests/autopilot/shells/test_imu_feed.py).
    """

    def __init__(self, take, held, attitude, key: np.ndarray, capacity: int = 32, refuse=None):
        self.take, self.held, self.attitude, self.capacity = take, held, attitude, capacity
        self.refuse = refuse or (lambda _buf: None)
        self._signed = tag_checker(key)
        self.routed = b""
        """The SENSORS message the last boundary routed (`VehicleShell._take_sensor_messages`)."""
        empty = np.frombuffer(b"", np.uint8)
        self._check = bound(raw_before, key, attitude.before, then=(empty, 0, 0))

    def offer(self, k: int, run_id: int) -> None:
        take, held, check, signed = self.take, self.held, self._check, self._signed
        for _ in range(self.capacity):
            buf = take()
            if buf is None:
                break
            if signed(buf):
                held.append(buf)
            else:
                self.refuse(buf)
        got = OTHER
        n = len(held)
        if n > 1 and len(held[-1]) >= wire.HEADER_SIZE:
            # Where SENSORS(k - 1) is when the plant's steps came one each since it (an autopilot
            # behind its plant holds up to SENSORS_CAPACITY: the scan below costs 3 us a message)
            i = n - 1 - (_HEADER_K.unpack_from(held[-1], _OFF_K)[0] - (k - 1))
            if 0 <= i < n - 1 and check(np.frombuffer(held[i], np.uint8), run_id, k - 1) == USED:
                got = _FOUND
        if got != _FOUND:
            for buf in reversed(held):   # newest first
                got = check(np.frombuffer(buf, np.uint8), run_id, k - 1)
                if got != OTHER:
                    break
            else:
                got = check(np.frombuffer(self.routed, np.uint8), run_id, k - 1)
        self.attitude.offer(got == USED or got == _FOUND)
