"""The real-time plant's wait for a lagging autopilot (`sitl.plant_loops.FlightLoops._await_answer`,
issue 22): the plant's clock stretches while the autopilot's newest command is more than `max_lag`
behind, and a silent autopilot still gets its thrust cut after the hold time."""
from __future__ import annotations

import os
import re
import time
import types

import numpy as np

from quadwire import mac, routing, step_sync, transport, wire
from sitl.plant_loops import WAIT_RETRANSMIT_S, FlightLoops
from sitl.plant_process import PlantRunConfig

RUN = 0x5EED


def _shell(key, arrivals, max_lag=0.015, hold_time=0.1):
    """A plant shell without a session whose hot ring delivers `arrivals`: (wall seconds after its
    first read, message bytes), a tick every 5 ms in between (the ticker's WAKE)."""
    class Shell(FlightLoops, routing.InboxRouting):
        HOT_TYPE = wire.MsgType.COMMAND

    shell = Shell()
    shell.key, shell.run_id, shell.bad, shell.said = key, RUN, wire.BadMessages(), []
    shell.say = shell.said.append
    shell.cfg = PlantRunConfig(None, wire.Clock.REALTIME, hold_time=hold_time, max_lag=max_lag)
    shell.plant = types.SimpleNamespace(config=types.SimpleNamespace(Ts=1e-3))
    shell.late = shell.stale = shell.retransmits = shell.waits = 0
    shell.waited_s = 0.0
    shell.sent = []
    shell.pub_sample = types.SimpleNamespace(put=shell.sent.append)
    shell._retransmit_bytes = lambda: b"sample k again"
    shell._tick = lambda: None
    start = []
    queue = sorted(arrivals, key=lambda a: a[0])
    tick = wire.encode_wake(wire.WAKE_TICK)
    step_sync.message_sync(tick, wire.MsgType.COMMAND, wire.COMMAND_SIZE, RUN, 0, key.words)  # loaded

    def recv():
        start[:] = start or [time.perf_counter()]
        now = time.perf_counter() - start[0]
        if queue and queue[0][0] <= now:
            return types.SimpleNamespace(payload=types.SimpleNamespace(to_bytes=lambda b=queue.pop(0)[1]: b),
                                         key_expr="t/command", attachment=None)
        time.sleep(0.005)
        return types.SimpleNamespace(payload=types.SimpleNamespace(to_bytes=lambda: tick), key_expr="t/command",
                                     attachment=types.SimpleNamespace(to_bytes=lambda: b"local"))
    shell.inbox = types.SimpleNamespace(recv=recv, key="t/command", origin=lambda m: str(m.key_expr),
                                        is_local=lambda m: m.attachment is not None)
    return shell


def _command(key, k, thrust):
    return key.sign(wire.encode_command(RUN, k, np.array([thrust, 0.0, 0.0, 0.0])))


def test_the_plant_waits_for_an_answer_within_max_lag():
    """Step 1000, the newest command of step 980 (20 behind, max_lag 15): the plant waits; an
    unsigned flood message and a command of step 984 (16 behind) do not end the wait, the command
    of step 990 does, 40 ms in: it is the one held, and the wall seconds waited are what the
    caller stretches its clock by."""
    key = mac.BusKey(os.urandom(16))
    shell = _shell(key, [(0.01, wire.encode_command(RUN, 999, np.zeros(4))),
                                (0.02, _command(key, 984, 5.0)), (0.04, _command(key, 990, 7.0))])
    held = np.zeros(4)
    start = time.perf_counter()
    latest_k, last_heard, waited = shell._await_answer(1000, 980, start, memoryview(held).cast("B"))
    assert latest_k == 990 and held[0] == 7.0
    assert 0.04 <= waited < 0.08 and last_heard - start >= 0.04
    assert shell.waits == 1 and shell.waited_s == waited
    assert shell.late == 2 and shell.bad.counts == {("t/command", "tag"): 1}
    assert 1 <= len(shell.sent) <= 0.04 / WAIT_RETRANSMIT_S  # the awaited sample sent again every 20 ms


def test_a_silent_autopilot_ends_the_wait_after_the_hold_time():
    """No answer: the wait ends once the autopilot has been silent for the hold time (0.1 s
    wall, at most a tick later); the thrust is cut once it is silent that long on the
    simulation's clock too (`_hold_or_cut`: the plant runs on after the wait), and applied
    again at its next command."""
    shell = _shell(mac.BusKey(os.urandom(16)), [])
    shell._cut, shell.publish_status = False, lambda *a: None
    start = time.perf_counter()
    latest_k, last_heard, waited = shell._await_answer(1000, 980, start, memoryview(np.zeros(4)).cast("B"))
    assert latest_k == 980 and last_heard == start
    assert 0.1 <= waited < 0.12
    assert shell._hold_or_cut(1000, time.perf_counter() - last_heard, latest_k)  # 20 steps: not on both clocks
    assert not shell._hold_or_cut(1081, time.perf_counter() - last_heard, latest_k)
    # the smaller of the two silences: 0.101 s simulated, or the wall's, just past 0.1 s (0.100 printed)
    assert re.match(r"autopilot silent for 0\.1\d\d s \(> hold time 0\.1 s\): thrust cut at t = 1\.081 s \(",
                    shell.said[-1]), shell.said[-1]
    assert shell._hold_or_cut(1082, 0.0, 1081) and "commands applied again" in shell.said[-1]


def test_an_autopilot_repeating_an_old_answer_does_not_hold_the_plant_in_its_wait():
    """Found in the real-time stall test (SIGSTOP 0.3 s in a hover): the autopilot, back, jumped past
    the sample the plant waited at (`FcShell._refused`: on to the step after it) and answered each of
    its retransmits with its last answer, of an older step (a REPEAT); each such answer counted as
    heard, so the wait never passed the hold time and the plant stood at that step until the
    autopilot gave up on it (FAILSAFE: plant lost). Only a newer command than the one held is
    progress: the wait ends the hold time after the last one (at most a tick later)."""
    key = mac.BusKey(os.urandom(16))
    repeats = [(0.01 * i, _command(key, 980, 5.0)) for i in range(1, 40)]
    shell = _shell(key, repeats)
    start = time.perf_counter()
    latest_k, last_heard, waited = shell._await_answer(1000, 980, start, memoryview(np.zeros(4)).cast("B"))
    assert latest_k == 980 and last_heard == start
    assert 0.1 <= waited < 0.12
    assert shell.late >= 9  # the repeats still counted late


def _endless(message, limit):
    """A ring that never runs dry (a flood faster than the reader): `message` on every read, and
    an AssertionError once read more than `limit` times (the reader would never have stopped)."""
    reads = []

    def try_recv():
        reads.append(1)
        assert len(reads) <= limit, f"read {len(reads)} messages in one step"
        return message
    return try_recv, reads


def test_a_flood_faster_than_the_plant_reads_does_not_hold_its_step():
    """Noticed in session 22: the real-time step read its hot ring until it ran dry, so a flood
    faster than the reader (on any key the ring takes) would keep the 1 kHz loop in that read.
    A step reads at most the ring's depth (`transport.INBOX_CAPACITY`) and flies on; the rest
    waits for the next step (the ring keeps the newest)."""
    key = mac.BusKey(os.urandom(16))
    shell = _shell(key, [])
    message = types.SimpleNamespace(payload=types.SimpleNamespace(to_bytes=lambda: _command(key, 999, 5.0)),
                                    key_expr="t/command", attachment=None)
    shell.inbox.try_recv, reads = _endless(message, 10 * transport.INBOX_CAPACITY)
    shell._take_fault = lambda: None
    shell.missing = 0
    held = np.zeros(4)
    heard, latest_k = shell._take_commands(1000, 998, memoryview(held).cast("B"))
    assert len(reads) == transport.INBOX_CAPACITY
    assert heard and latest_k == 999 and held[0] == 5.0


def test_a_fault_flood_does_not_hold_the_plant_step():
    """The same for the fault key: a step takes at most `transport.FORWARD_CAPACITY` faults."""
    shell = _shell(mac.BusKey(os.urandom(16)), [])
    taken = []
    shell._take_fault, _ = _endless(b"fault", 10 * transport.FORWARD_CAPACITY)
    shell._fault_in = taken.append
    shell.inbox.try_recv = lambda: None
    shell.missing = 0
    shell._take_commands(1000, 998, memoryview(np.zeros(4)).cast("B"))
    assert len(taken) == transport.FORWARD_CAPACITY


def test_a_forwarded_ring_of_other_types_is_read_at_most_its_depth():
    """`transport.first_of_type` (a forwarded key's `take`): messages of another type are refused
    and counted, but at most `budget` are read in one call, so a flood of them cannot hold the
    caller (the 1 kHz loop takes its fault keys at every step)."""
    wrong = bytearray(wire.HEADER_SIZE)
    wrong[wire.OFF_TYPE] = wire.MsgType.COMMAND.value
    message = types.SimpleNamespace(payload=types.SimpleNamespace(to_bytes=lambda: bytes(wrong)))
    try_recv, reads = _endless(message, 100)
    taken = transport.first_of_type(try_recv, wire.MsgType.FAULT.value, 16, wire.HEADER_SIZE, wire.OFF_TYPE)
    assert taken == (None, 16)
    assert len(reads) == 16
