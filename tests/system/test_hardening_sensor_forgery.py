"""Issue 13 (nothing from outside is trusted), the raw-sensor key: a third Zenoh session
publishes one forged SENSORS message on ``sitl/sensors`` during a lockstep split vehicle's
flight (QP_NAV_SRC 1: the navigation EKF fuses those messages at every boundary). Its step
number is far ahead (2^31, 2^63 - 1, a million steps on): it must not be held in front of the
real ones (that froze the EKF). Unsigned, of another run, truncated, or signed with the run key
(a key holder) but for a step outside the window: refused, counted, said once, and the
vehicle's estimate equals the one-process vehicle's at every time, to the bit.

Before the fix (65f1ae6) each kind here, published once at step 1000, was held in front: the
boundaries routed no SENSORS for 0.25 s (26 boundaries, TUNING_1; 0.14 s with TUNING_3, whose
1 kHz feed fills the held queue sooner), until the held queue's depth pushed it out, and every
LOCAL_POSITION_NED after 1.1 s differed from the one-process one; one forgery every 0.1 s kept
the EKF without SENSORS at 180 of the 200 boundaries from 1 s to the end (90 %)."""
from __future__ import annotations

import sys
import time

import numpy as np
import pytest
from sitl_process import MavlinkReceiver, free_port
from test_hardening_split import Attacker
from test_sensor_stream import local_positions, one_process_positions
from test_split import START_TIMEOUT, spawn  # noqa: F401  (the fixture: launched processes, always killed)

from gcs_tools.fault_delay import TUNING_3
from quadwire import mac, transport, wire

SEED, DURATION, AT_K = 5, 3.0, 1000


def _forgery(kind: str, run: int, k: int, key: mac.BusKey) -> bytes:
    raw = np.zeros(wire.N_RAW_SENSOR)
    raw[0] = k * 1e-3  # t_imu: a valid-looking message
    if kind == "unsigned 2^63-1":
        return wire.encode_sensors(run, 2**63 - 1, raw)
    if kind == "unsigned 2^31":
        return wire.encode_sensors(run, 2**31, raw)
    if kind == "other run":
        return mac.BusKey(b"\x01" * 16).sign(wire.encode_sensors(run ^ 0x5A5A5A5A, 2**62, raw))
    if kind == "truncated":
        return wire.encode_sensors(run, 2**62, raw)[:wire.HEADER_SIZE + 8]
    if kind == "key holder, k + 10^6":
        return key.sign(wire.encode_sensors(run, k + 10**6, raw))
    raise ValueError(kind)


KINDS = ["unsigned 2^63-1", "key holder, k + 10^6",
         # slow: the same path (refused before its step is read); tests/autopilot/shells/test_imu_feed.py has them all
         *(pytest.param(k, marks=pytest.mark.slow) for k in ("unsigned 2^31", "other run", "truncated"))]


def _fly(spawn, params: dict, kind: str | None):
    """The split lockstep vehicle at rest for DURATION s; `kind` forged once at step AT_K.
    Returns (LOCAL_POSITION_NED by time, the launcher's output, the autopilot's dropped count)."""
    port, gcs = transport.free_port_pair(), free_port()
    vehicle = f"f{port}"
    rx = MavlinkReceiver(gcs, 0.05)
    argv = [sys.executable, "-m", "gcs_tools.launcher", "up", "--speed", "1", "--port", str(port),
            "--vehicle", vehicle, "--seed", str(SEED), "--duration", str(DURATION), "--gcs", f"127.0.0.1:{gcs}",
            "--api", f"127.0.0.1:{free_port()}", "--no-log",
            *[a for p, v in params.items() for a in ("--param", f"{p}={v:g}")]]
    up = spawn(argv)
    att = Attacker(port, vehicle, up.bus_key())
    pub = att.session.declare_publisher(att.keys.sensors)
    sent = None
    try:
        end = time.monotonic() + START_TIMEOUT + 60
        while up.proc.poll() is None and time.monotonic() < end:
            if kind is not None and sent is None and att.run and att.k >= AT_K:
                sent = att.k
                pub.put(_forgery(kind, att.run, att.k, up.bus_key()))  # signed (or not) as made
            rx.poll()
        assert up.wait(30) == 0, up.output
        dropped = att.fc_status[-1].dropped if att.fc_status else None
    finally:
        rx.close()
        att.close()
    assert kind is None or sent is not None, "the forgery was not sent"
    return local_positions(rx.got), up.output, dropped, sent


def _check(spawn, params, kind):
    split, out, dropped, sent = _fly(spawn, params, kind)
    one = one_process_positions(params, SEED, DURATION)
    common = sorted(set(split) & set(one))
    after = [t for t in common if t > sent]
    assert len(common) > 20 and len(after) > 10, (len(split), len(one), len(after), sent)
    diff = [t for t in common if split[t] != one[t]]
    frozen = [t for t in after if split[t] == split[after[0]]]
    print(f"{kind}: sent at step {sent}; {len(diff)} of {len(common)} LOCAL_POSITION_NED differ "
          f"(first {diff[:1]} ms, last {diff[-1:]} ms), {len(frozen)} of {len(after)} after it equal to the first "
          f"after it ({frozen[:1]}..{frozen[-1:]} ms)")
    if diff:
        t = diff[-1]
        print(f"  at {t} ms: split x, y, z {split[t][:3]} vx, vy, vz {split[t][3:]}; one process {one[t]}")
    assert diff == [], [(t, split[t], one[t]) for t in diff[:3]]
    lines = [line for line in out.splitlines() if "[autopilot] dropped a bad message on" in line
             and "/sitl/sensors (" in line]
    assert len(lines) == 1, out
    print(lines[0])
    assert dropped is not None and dropped >= 1
    return lines[0]


@pytest.mark.parametrize("kind", KINDS)
def test_a_forged_sensors_message_far_ahead_leaves_the_estimate_bit_identical(spawn, kind):
    line = _check(spawn, {"QP_NAV_SRC": 1}, kind)
    reason = {"unsigned 2^63-1": "tag", "unsigned 2^31": "tag", "other run": "tag", "truncated": "size",
              "key holder, k + 10^6": "step"}[kind]
    assert f"({reason}:" in line, line


def test_a_forged_sensors_message_far_ahead_with_tuning_3(spawn):
    """TUNING_3 (QP_ATT_SRC 1: the attitude filter takes SENSORS(k - 1) before every sample)."""
    _check(spawn, {**TUNING_3, "QP_NAV_SRC": 1}, "unsigned 2^63-1")
