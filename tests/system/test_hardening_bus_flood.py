"""Issue 24, the Zenoh bus side: no reader, flood or replay on the bus can stall or fool the loop.

Real Zenoh sessions and real processes (`sitl up`); the attacker is a third Zenoh session (or a
process) on the vehicle's bus, as any local process can be:

* a flood of unsigned messages on every key the processes listen to (item 1): every input is a
  bounded ring that drops, nothing blocks Zenoh's thread or the loop;
* a subscriber that stops reading (item 2), also with the observer login of ``--secure``:
  every output has drop congestion control on the queued transport;
* a THRUST_CUT status recorded and replayed (item 8): statuses must be fresh;
* a liveliness token held on ``alive/sitl`` by an outsider (item 10): the absence of the
  plant's signed samples declares it lost;
* ``--secure`` credentials (item 11): one dictionary per role.
"""
from __future__ import annotations

import collections
import contextlib
import functools
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import types

import numpy as np
import pytest
import zenoh
from test_split import START_TIMEOUT, assert_bit_identical, reference, spawn  # noqa: F401  (fixture)

from quadwire import mac, routing, step_sync, transport, wire
from quadwire.transport import free_port_pair
from quadwire.wire import Source, State

PY = sys.executable
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _pair():
    """Two sessions of our builder on a fresh loopback port: (listener, connector)."""
    port = free_port_pair()
    a = transport.open_session(transport.make_config(transport.Endpoints(listen=(f"tcp/127.0.0.1:{port}",))))
    b = transport.open_session(transport.make_config(transport.Endpoints(connect=(f"tcp/127.0.0.1:{port}",))))
    return a, b


def _in_thread(fn, timeout: float):
    """Run fn() in a thread; (finished in time, its result)."""
    out = []
    t = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    t.start()
    t.join(timeout)
    return (not t.is_alive()), (out[0] if out else None)


# --------------------------------------------------------------------------- the causes, in one process

def test_a_subscriber_that_never_reads_never_holds_a_put():
    """Item 2 at its cause: a subscriber (FIFO of 4) that is never read, in another session. Its
    Zenoh thread blocks, its socket fills; our publishers' puts (control and data, 4 kB each,
    80 MB in all) still return at once. With the low-latency transport the first few hundred
    filled the socket and the put never returned."""
    a, b = _pair()
    sub = b.declare_subscriber("t/slow", zenoh.handlers.FifoChannel(4))
    try:
        pubs = [transport.control_publisher(a, "t/slow"), transport.data_publisher(a, "t/slow")]
        end = time.monotonic() + 10
        while sub.try_recv() is None:  # until the route is up (then never read again)
            assert time.monotonic() < end, "the subscriber got nothing"
            pubs[0].put(b"hello")
            time.sleep(0.02)
        payload = bytes(4096)

        def puts():
            worst = 0.0
            for i in range(20000):
                t0 = time.perf_counter()
                pubs[i % 2].put(payload)
                worst = max(worst, time.perf_counter() - t0)
            return worst
        done, worst = _in_thread(puts, 20.0)
        assert done, "a put blocked on a subscriber that does not read"
        assert worst < 0.2, worst
    finally:
        end = time.monotonic() + 1.0  # read again: the reader's Zenoh thread, blocked on its FIFO, is free
        while time.monotonic() < end:
            if sub.try_recv() is None:
                time.sleep(0.001)
        sub.undeclare()
        b.close()
        a.close()


def test_inbox_rings_drop_and_drain_a_bounded_number():
    """Item 1 at its cause: a flood into an inbox nobody reads (its hot key, a forwarded key)
    never blocks the publisher; the rings keep their newest messages only, `drain` takes at
    most FORWARD_BUDGET of each and counts what is of the wrong type."""
    a, b = _pair()
    try:
        inbox = transport.Inbox(b, "t/hot")
        take = inbox.forward("t/status", wire.MsgType.STATUS)
        time.sleep(1.0)
        hot, status = a.declare_publisher("t/hot"), a.declare_publisher("t/status")
        st = wire.encode_status(wire.Status(Source.PLANT, State.RUNNING))
        sample = wire.encode_sample(1, 0, np.zeros(wire.N_SENSOR))

        def flood():
            for i in range(20000):
                hot.put(sample)
                status.put(st if i % 2 else sample)  # half of the wrong type
        done, _ = _in_thread(flood, 30.0)
        assert done, "a flood into an unread inbox blocked the publisher"
        time.sleep(0.5)
        n_hot = 0
        while inbox.try_recv() is not None:
            n_hot += 1
        assert 0 < n_hot <= transport.INBOX_CAPACITY
        got = inbox.drain()
        assert 0 < len(got) <= transport.FORWARD_BUDGET
        assert all(k == "t/status" and b[wire.OFF_TYPE] == wire.MsgType.STATUS for k, b in got)
        assert inbox.refused > 0 and inbox.left_waiting == 1
        while take() is not None:
            pass
        assert inbox.drain() == []
        inbox.close()
    finally:
        a.close()
        b.close()


def _routing_shell():
    """An `InboxRouting` shell without a session: a hot key, a run key, its counts and what it said."""
    class Shell(routing.InboxRouting):
        HOT_TYPE = wire.MsgType.SAMPLE

    shell = Shell()
    shell.inbox = types.SimpleNamespace(key="t/hot", origin=lambda _m: "t/hot")
    shell.key, shell.bad, shell.said, shell.applied = mac.BusKey(os.urandom(16)), wire.BadMessages(), [], []
    shell.say = shell.said.append
    shell.routes = {wire.MsgType.FAULT: shell.applied.append}
    return shell


def _cpu_each(fn, n: int = 20000) -> float:
    """CPU seconds of this thread a call of fn() (the best of 3 rounds)."""
    best = math.inf
    for _ in range(3):
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        best = min(best, (time.thread_time() - t0) / n)
    return best


def test_an_unsigned_message_after_the_first_costs_a_count_not_a_refusal():
    """Issue 22, the real-time flood at its cause: an unsigned message on a hot key (SAMPLE,
    COMMAND) or on a key taken at every step (FAULT, SENSOR_FAULT) was refused in full each time:
    an origin string, an error, a report looked up (this harness at load 8.5: 5.1 us a hot-key
    message, 14.7 us a FAULT; with the recv and the sync, 12 us a hot-key message: 40 a
    millisecond of a 200k flood on each key were half of a core in each process, on top of the
    1 kHz loop). After the first of its key, only counted: a dictionary increment (1.25 us
    measured the same way) or the compiled tag check and the increment (3.0 us); the counts still
    add up, the first of each key is still said, a signed FAULT still acts."""
    shell = _routing_shell()
    shell._bad_tag(None)
    assert len(shell.said) == 1 and "dropped a bad message on t/hot (tag" in shell.said[0]
    hot = _cpu_each(lambda: shell._bad_tag(None))
    unsigned = wire.encode_fault(wire.FaultCommand(immediate=True, d_thrust=-5.0), 1, 7)
    shell._take_routed(unsigned, "t/fault")
    taken = _cpu_each(lambda: shell._take_routed(unsigned, "t/fault"))
    print(f"refusal after the first: hot key {hot * 1e6:.2f} us, taken key {taken * 1e6:.2f} us a message")
    assert shell.bad.counts == {("t/hot", "tag"): 1 + 3 * 20000, ("t/fault", "tag"): 1 + 3 * 20000}
    assert len(shell.said) == 2 and shell.applied == []
    signed = shell.key.sign(unsigned)
    shell._take_routed(signed, "t/fault")
    assert shell.applied == [signed]
    assert hot < 2.5e-6 and taken < 6e-6  # half of the full refusal's, measured at load 8.5


def test_real_time_takes_a_signed_sample_the_plants_clock_allows():
    """Issue 22: in real time a signed SAMPLE beyond the window (20 steps) is answered at once if
    the plant's wall clock can have reached it since the run's handshake (`FcShell._future_plausible`:
    a real-time plant starts after it and never runs ahead of the wall clock): a flood pushed the
    real samples out of the ring, and the RESYNC_AFTER consecutive ones lockstep's rule waits for
    never came (the ones before refused: the plant cut the thrust). A step past it, a key
    holder's 2^63 - 1, or any in lockstep: no."""
    from autopilot.shells.fc_shell import REALTIME_SLACK, FcShell

    shell = types.SimpleNamespace(clock=wire.Clock.REALTIME, Ts=1e-3, _run_wall=time.perf_counter() - 2.0)
    plausible = functools.partial(FcShell._future_plausible, shell)
    assert plausible(1500) and plausible(2000 + REALTIME_SLACK - 10)
    assert not plausible(2000 + REALTIME_SLACK + 50)
    assert not plausible(2**63 - 1)
    shell.clock = wire.Clock.LOCKSTEP
    assert not plausible(25)


def test_a_real_time_autopilot_behind_answers_the_newest_sample_waiting():
    """Issue 22: behind its plant (a stall, a loaded host, a flood), the real-time autopilot
    answered every sample waiting in order, 130-160 ms late (the plant holds the newest command
    it hears: far past the cascade's 30 ms margin), and never caught up. `_on_to_newest` takes
    the ring behind SAMPLE(k) at once: the newest signed sample of the chain (each within the
    window of the one before) is the one answered, the unsigned flood in between is counted,
    a tick is left for the loop, a key holder's far step refused; a gap past the window is
    jumped only where the plant's clock allows it. (Signed samples to refuse were left for the
    loop too at first: a queue without bound, answered in order, 10 s behind the plant.)"""
    from autopilot.shells.vehicle_shell import VehicleShell

    run, k = 0x5EED, 5000
    key = mac.BusKey(os.urandom(16))
    signed = [key.sign(wire.encode_sample(run, j, np.full(wire.N_SENSOR, float(j)))) for j in range(k, k + 60)]
    unsigned = wire.encode_sample(run, k + 5, np.zeros(wire.N_SENSOR))
    tick, far = wire.encode_wake(wire.WAKE_TICK), key.sign(wire.encode_sample(run, 2**62, np.zeros(wire.N_SENSOR)))

    def message(b):
        return types.SimpleNamespace(payload=types.SimpleNamespace(to_bytes=lambda: b))

    def shell_with(ring, allowed=lambda _k: False):
        shell = _routing_shell()
        ring = collections.deque(message(b) for b in ring)
        shell.key, shell._waiting, shell._future_plausible, shell.stale = key, collections.deque(), allowed, 0
        shell.inbox.try_recv = lambda: ring.popleft() if ring else None
        return shell, ring

    flood = [unsigned] * 20
    shell, ring = shell_with([*flood, signed[1], *flood, signed[2], tick, signed[4], far, *flood, signed[5]])
    buf, got = VehicleShell._on_to_newest(shell, signed[0], k, run)
    assert (got, buf) == (k + 5, signed[5]) and not ring
    assert shell.bad.counts == {("t/hot", "tag"): 60, ("t/hot", "future"): 1}
    assert [m.payload.to_bytes() for m in shell._waiting] == [tick]
    # a gap past the window (the ring lost 30 steps): only where the plant's clock allows it
    for allowed, want in ((lambda _k: False, k + 2), (lambda j: j < k + 100, k + 33)):
        shell, ring = shell_with([signed[1], signed[2], signed[33]], allowed)
        assert VehicleShell._on_to_newest(shell, signed[0], k, run)[1] == want
    shell, ring = shell_with([unsigned] * 300)
    VehicleShell._on_to_newest(shell, signed[0], k, run)
    assert len(ring) == 300 - transport.INBOX_CAPACITY   # a bounded look: at most the ring's depth


def test_a_plausible_far_sample_with_a_value_out_of_range_is_not_the_one_answered():
    """Session 23: `_on_to_newest` took a signed sample past the window that the plant's clock
    allows without its values checked (`step_sync` checks the values only of a step inside the
    window), so a key holder's SAMPLE with a NaN became the newest, and the vehicle stepped its
    controller on it. It is refused (counted); the newest good sample is the one answered."""
    from autopilot.shells.fc_shell import FcShell

    run, k = 0x5EED, 5000
    key = mac.BusKey(os.urandom(16))
    bad = np.zeros(wire.N_SENSOR)
    bad[3] = math.nan
    ring = collections.deque(types.SimpleNamespace(payload=types.SimpleNamespace(to_bytes=lambda b=b: b)) for b in (
        key.sign(wire.encode_sample(run, k + 1, np.zeros(wire.N_SENSOR))),
        key.sign(wire.encode_sample(run, k + 40, bad))))
    shell = _routing_shell()
    shell.key, shell._waiting, shell._future_plausible, shell.stale = key, collections.deque(), lambda j: j < k + 100, 0
    shell.inbox.try_recv = lambda: ring.popleft() if ring else None
    first = key.sign(wire.encode_sample(run, k, np.zeros(wire.N_SENSOR)))
    assert FcShell._on_to_newest(shell, first, k, run)[1] == k + 1
    assert sum(shell.bad.counts.values()) == 1


def test_status_freshness_rule():
    """Item 8's rule (`step_sync.status_fresh`): not older than the newest taken, within the window."""
    w = step_sync.STATUS_WINDOW
    assert step_sync.status_fresh(0, 0, -1)  # the first handshake
    assert step_sync.status_fresh(500, 480, 0)
    assert step_sync.status_fresh(500, 480, 500)  # the same step again (a repeated offer)
    assert not step_sync.status_fresh(499, 480, 500)  # older than the newest taken: a replay
    assert not step_sync.status_fresh(1000, 1000 + w + 1, 0)  # 48 s old: far outside the window
    assert step_sync.status_fresh(1000, 1000 + w, 0)
    assert not step_sync.status_fresh(1000 + w + 1, 1000, 0)  # from the future


def test_secure_files_hold_one_dictionary_per_role(tmp_path):
    """Item 11: the observer's files name no file holding the plant's or the autopilot's
    password; each role's dictionary holds exactly the users that log in to it."""
    confs = transport.make_secure_files(str(tmp_path / "secure"))
    directory = tmp_path / "secure"
    passwords = {}
    for user, conf in confs.items():
        text = open(conf).read()
        passwords[user] = re.search(r'password: "([^"]+)"', text).group(1)
    for user, conf in confs.items():
        text = open(conf).read()
        named = [p for p in re.findall(r'"(/[^"]+)"', text) if os.path.isfile(p)]
        assert named, text
        readable = "".join(open(p).read() for p in named) + text
        others = [u for u in passwords if u != user and passwords[u] in readable]
        assert sorted(others) == sorted(transport.SECURE_LOGINS[user]), (user, others)
        dictionary = re.search(r'dictionary_file: "([^"]+)"', text).group(1)
        users = [line.split(":")[0] for line in open(dictionary).read().splitlines() if line]
        assert users == list(transport.SECURE_LOGINS[user])
        assert os.stat(dictionary).st_mode & 0o077 == 0
    assert transport.SECURE_LOGINS["observer"] == ()
    assert not (directory / "dictionary.txt").exists()  # the one file with every password is gone


# --------------------------------------------------------------------------- real processes

def _lockstep_flight(spawn, tmp_path, seconds: float, *extra):
    port = free_port_pair()
    vehicle = f"f{port}"
    log = str(tmp_path / "f.npz")
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--scenario", "surveillance", "--controller", "lmi",
                "--speed", "1", "--duration", str(seconds), "--await-truth", "--port", str(port),
                "--vehicle", vehicle, "--log", log, *extra])
    return up, port, vehicle, log


def _wait_run(session, keys, timeout: float):
    run_k = [0, 0]

    def on_sample(s):
        b = s.payload.to_bytes()
        if len(b) == wire.SAMPLE_SIZE:
            run_k[:] = wire.HEADER_RUN_K.unpack_from(b, wire.OFF_RUN)
    sub = session.declare_subscriber(keys.sample, on_sample)
    end = time.monotonic() + timeout
    while not run_k[0] and time.monotonic() < end:
        time.sleep(0.01)
    assert run_k[0], "no sample on the bus"
    return sub, run_k


def _flood(session, keys, run: int, k: int, n: int) -> float:
    """n unsigned messages as fast as they go, on every key the processes listen to; returns /s."""
    msgs = [(keys.sample, wire.encode_sample(run, k + 5, np.zeros(wire.N_SENSOR))),
            (keys.command, wire.encode_command(run, k + 5, np.zeros(wire.N_COMMAND))),
            (keys.fault, wire.encode_fault(wire.FaultCommand(immediate=True, d_thrust=-5.0), run, 7)),
            (keys.plant_status, wire.encode_status(wire.Status(Source.PLANT, State.THRUST_CUT, run, k, text="x"))),
            (keys.fc_status, wire.encode_status(wire.Status(Source.FC, State.DONE, run, k, text="x")))]
    puts = [(session.declare_publisher(key).put, msg) for key, msg in msgs]
    t0 = time.monotonic()
    for i in range(n):
        put, msg = puts[i % len(puts)]
        put(msg)
    return n / (time.monotonic() - t0)


def test_a_200k_unsigned_flood_leaves_a_lockstep_flight_bit_identical(spawn, tmp_path):
    """Item 1 with real processes: 200,000 unsigned messages from a third session on the open
    bus during a 4 s lockstep flight paced at real time. Both processes keep answering (the
    flight ends on time, neither freezes), every flood message is refused by its tag (counted,
    reported once per key), and the trajectory is the in-process one to the bit."""
    up, port, vehicle, log = _lockstep_flight(spawn, tmp_path, 4)
    keys = wire.Keys(vehicle)
    with transport.open_session(transport.make_config(transport.observer_endpoints(port))) as s:
        truth = s.declare_subscriber(keys.truth, lambda _s: None)
        sub, run_k = _wait_run(s, keys, START_TIMEOUT)
        time.sleep(0.3)
        rate = _flood(s, keys, run_k[0], run_k[1], 200_000)
        print(f"flood: 200,000 unsigned messages at {rate:,.0f}/s")
        assert up.wait(60) == 0, up.output[-3000:]
        sub.undeclare()
        truth.undeclare()
    assert_bit_identical(reference("surveillance", "lmi", 4000), np.load(log))
    out = up.output
    assert f"[autopilot] dropped a bad message on {keys.sample} (tag" in out
    assert f"[plant] dropped a bad message on {keys.command} (tag" in out
    assert "[plant] fault:" not in out and "FAILSAFE" not in out
    bad = int(re.search(r"\[plant\] .*bad messages (\d+)", out).group(1))
    print(f"flood: the plant counted {bad} bad messages")
    assert bad > 1000


_PUBLISHER = """
import sys, time
sys.path.insert(0, {root!r})
from quadwire import transport
transport.use_one_zenoh_thread()  # as the shells: Zenoh on one thread
conf = transport.make_config(transport.Endpoints(listen=("tcp/127.0.0.1:{port}",)))
with transport.{opener}(conf{who}) as s:
    pub = transport.data_publisher(s, "t/linger/x")
    payload = bytes(4000)
    print("publishing", flush=True)
    t0, k = time.perf_counter(), 0
    while time.perf_counter() - t0 < {seconds}:
        k += 1
        pub.put(payload)
        time.sleep(max(0.0, t0 + k * 1e-3 - time.perf_counter()))
"""

_READER = """
import sys, zenoh
sys.path.insert(0, {root!r})
from quadwire import transport
s = transport.open_session(transport.make_config(transport.Endpoints(connect=("tcp/127.0.0.1:{port}",))))
sub = s.declare_subscriber("t/linger/**", zenoh.handlers.FifoChannel(16))
print("reading", flush=True)
while True:
    sub.recv()
"""


def _gap_while_a_reader_sleeps_past_its_lease(opener: str, stopped_s: float = 15.0) -> float:
    """A one-thread Zenoh process publishes 4 kB at 1 kHz to this test's session and to a reader
    process, which is SIGSTOPped for `stopped_s` (past the 10 s lease, after which the publisher
    closes its link); returns the longest gap [s] in what this session received meanwhile."""
    port = free_port_pair()
    pub = subprocess.Popen([PY, "-c", _PUBLISHER.format(root=ROOT, port=port, seconds=stopped_s + 6, opener=opener,
                                                        who=', "pub"' if opener == "shell_session" else "")],
                           stdout=subprocess.PIPE, text=True)
    reader = None
    arrivals = []
    try:
        assert pub.stdout.readline().strip() == "publishing"
        conf = transport.make_config(transport.Endpoints(connect=(f"tcp/127.0.0.1:{port}",)))
        with transport.open_session(conf) as s:
            sub = s.declare_subscriber("t/linger/x", lambda _m: arrivals.append(time.perf_counter()))
            reader = subprocess.Popen([PY, "-c", _READER.format(root=ROOT, port=port)], stdout=subprocess.PIPE,
                                      text=True)
            assert reader.stdout.readline().strip() == "reading"
            time.sleep(1.0)
            os.kill(reader.pid, signal.SIGSTOP)
            t_stop = time.perf_counter()
            time.sleep(stopped_s)
            t_cont = time.perf_counter()
            os.kill(reader.pid, signal.SIGCONT)
            time.sleep(0.5)
            sub.undeclare()
    finally:
        for p in (reader, pub):
            if p is not None:
                p.kill()
                p.wait()
    during = [t for t in arrivals if t_stop <= t <= t_cont]
    assert len(during) > 100, "the publisher's messages did not come"
    return max(np.diff([t_stop, *during, t_cont]))


@pytest.mark.slow
def test_a_reader_stopped_past_its_lease_does_not_stall_a_shell_session():
    """Item 2, past the lease: a subscriber process SIGSTOPped for 15 s. 10 s in, the lease
    closes its link, and Zenoh's close() of a TCP link (SO_LINGER 10 s, set by zenoh-link-tcp)
    blocked the one Zenoh thread until the reader ran again: nothing reached any other session
    from then on (3.5 s of the 15 here, up to the 10 s linger; strace: close() = 0 <4.566051>),
    and a real-time hover fell. A shell session (`transport.shell_session`: its `LingerGuard`
    turns SO_LINGER off) keeps sending (15-17 ms)."""
    gap = _gap_while_a_reader_sleeps_past_its_lease("shell_session")
    print(f"a reader SIGSTOPped 15 s: the longest gap at another session {gap * 1e3:.0f} ms")
    assert gap < 1.0


# slow (secure): the same stopped reader under --secure; the observer login is what differs, and
# test_hardening_zenoh_auth / _acl fly the secure logins in the default suite (~20 s a case).
@pytest.mark.parametrize("secure", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["open", "secure"])
@pytest.mark.slow
def test_a_subscriber_that_stops_reading_does_not_stop_lockstep(spawn, tmp_path, secure):
    """Item 2 with real processes: a process subscribed to every key of the vehicle (the observer
    login under --secure) is SIGSTOPped 1 s into a 4 s lockstep flight paced at real time, so
    its socket fills. The flight still ends in about 4 s of wall time (before: frozen 5-22 s),
    bit-identical to the in-process run."""
    up, port, vehicle, log = _lockstep_flight(spawn, tmp_path, 4, *(["--secure"] if secure else []))
    conf = None
    if secure:
        _, m = up.wait_line(r"\[sitl\] secure: .* observers use (\S+observer\.json5)", 60)
        conf = m.group(1)
        connect = (f"tls/127.0.0.1:{port}", f"tls/127.0.0.1:{port + 1}")
    else:
        connect = transport.observer_endpoints(port).connect
    code = (f"import sys, zenoh\nsys.path.insert(0, {ROOT!r})\nfrom quadwire import transport, wire\n"
            f"conf = transport.make_config(transport.Endpoints(connect={connect!r}), {conf!r})\n"
            f"s = transport.open_session(conf)\n"
            f"sub = s.declare_subscriber(wire.Keys({vehicle!r}).everything, zenoh.handlers.FifoChannel(16))\n"
            f"print('reading', flush=True)\nwhile True:\n    sub.recv()\n")
    reader = subprocess.Popen([PY, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert reader.stdout.readline().strip() == "reading"
        up.wait_line(r"\[plant\] autopilot ready after", START_TIMEOUT)
        time.sleep(1.0)
        os.kill(reader.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        assert up.wait(30) == 0, up.output[-3000:]
        took = time.monotonic() - t_stop
    finally:
        reader.kill()
        reader.wait()
    wall = float(re.search(r"\[plant\] lockstep at 1x: 4000 steps \(4\.000 s simulated\) in ([\d.]+) s wall",
                           up.output).group(1))
    print(f"slow reader ({'secure' if secure else 'open'}): flight of 4 s simulated in {wall:.2f} s wall; "
          f"done {took:.2f} s after the reader stopped")
    assert wall < 5.5, up.output[-2000:]
    assert_bit_identical(reference("surveillance", "lmi", 4000), np.load(log))


def _realtime_scenario(spawn, seconds: float):
    port = free_port_pair()
    vehicle = f"r{port}"
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--scenario", "surveillance", "--controller", "lmi",
                "--duration", str(seconds), "--port", str(port), "--vehicle", vehicle])
    return up, port, vehicle


def _realtime_vehicle_on_the_ground(spawn):
    """`sitl up --realtime`, the vehicle disarmed on the ground: a thrust cut costs it nothing."""
    from sitl_process import free_port
    from test_hardening_split import sitl_up_realtime

    port = free_port_pair()
    up = spawn(sitl_up_realtime(free_port(), free_port(), port))
    return up, port, f"v{port}"


@pytest.mark.slow
def test_a_replayed_thrust_cut_status_is_refused(spawn):
    """Item 8: a real THRUST_CUT status (signed by the plant: the autopilot SIGSTOPped past the
    hold time) recorded by a third session and replayed 6 s later, when the autopilot's step is
    ~6000 past it, is refused as stale (counted, reported once); the autopilot does not believe
    a second thrust cut.

    On a vehicle disarmed on the ground, not the paper's surveillance flight: that plant has no
    ground and no rotor limits, and this SIGSTOP sat at the edge of what the paper's LMI cascade
    recovers from (in process, a stall at t = 0.9, 1.0 or 1.1 s, 0.1 s held then cut: 0.28 s
    recovers at all three, 0.30 s diverges at two, 0.35 s at all; split, a 0.6 s stall diverged
    0.45 s after it). A loaded machine stretches the 0.3 s stall, the flight diverged and the
    plant stopped it (exit 4, `EXIT_DIVERGED`) before the replay: the clean-clone failure."""
    up, port, vehicle = _realtime_vehicle_on_the_ground(spawn)
    keys = wire.Keys(vehicle)
    recorded = []
    with transport.open_session(transport.make_config(transport.observer_endpoints(port))) as s:
        def on_status(m):
            b = m.payload.to_bytes()
            try:
                if wire.decode_status(b).state == State.THRUST_CUT:
                    recorded.append(b)
            except wire.WireError:
                pass
        sub = s.declare_subscriber(keys.plant_status, on_status)
        pub = s.declare_publisher(keys.plant_status)
        up.wait_line(r"\[plant\] autopilot ready after", START_TIMEOUT)
        time.sleep(1.0)
        fc = up.child_pids()["autopilot"]
        os.kill(fc, signal.SIGSTOP)
        time.sleep(0.3)
        os.kill(fc, signal.SIGCONT)
        up.wait_line(r"\[autopilot\] FAILSAFE: the plant cut the thrust", 5)
        end = time.monotonic() + 2
        while not recorded and time.monotonic() < end:
            time.sleep(0.01)
        assert recorded, "no THRUST_CUT status heard"
        time.sleep(6.0)
        for _ in range(5):
            pub.put(recorded[0])
            time.sleep(0.05)
        up.wait_line(rf"\[autopilot\] dropped a bad message on {keys.plant_status} \(stale: STATUS THRUST_CUT", 5)
        time.sleep(0.5)
        sub.undeclare()
    assert up.output.count("FAILSAFE: the plant cut the thrust") == 1, up.output[-3000:]
    up.proc.send_signal(signal.SIGINT)
    up.wait(30)


# slow (SIGKILL): the token or the silence tells, as in the SIGSTOP case where only the silence can;
# a SIGKILLed plant is also test_split's failsafe-within-0.5-s test in the default suite.
@pytest.mark.parametrize("sig", [signal.SIGSTOP, pytest.param(signal.SIGKILL, marks=pytest.mark.slow)],
                         ids=["SIGSTOP", "SIGKILL"])
@pytest.mark.slow
def test_an_outsider_liveliness_token_does_not_hide_a_lost_plant(spawn, sig):
    """Item 10: a third session holds a liveliness token on alive/sitl; the plant stops in a
    real-time flight. SIGSTOP keeps even the plant's own token (its link stays up until the
    10 s lease): the autopilot declares the plant lost from the absence of its samples alone
    (PLANT_LOST_S of silence) and exits 3. SIGKILL: lost within as long (whichever of the
    token or the silence tells first)."""
    from autopilot.shells.fc_shell import PLANT_LOST_S

    up, port, vehicle = _realtime_scenario(spawn, 30)
    keys = wire.Keys(vehicle)
    with transport.open_session(transport.make_config(transport.observer_endpoints(port))) as s:
        token = s.liveliness().declare_token(keys.plant_alive)
        up.wait_line(r"\[plant\] autopilot ready after", START_TIMEOUT)
        time.sleep(1.0)
        plant = up.child_pids()["plant"]
        os.kill(plant, sig)
        t_stop = time.monotonic()
        try:
            why = r"no sensor sample for 1\.\d s" if sig == signal.SIGSTOP else r"[^)]+"
            t_lost, m = up.wait_line(rf"\[autopilot\] FAILSAFE: plant lost \(({why})\)", PLANT_LOST_S + 3)
            assert up.wait(20) in (1, 3)
        finally:
            if sig == signal.SIGSTOP:
                with contextlib.suppress(ProcessLookupError):  # the launcher may have stopped it
                    os.kill(plant, signal.SIGCONT)
        token.undeclare()
    print(f"{sig.name}: plant lost ({m.group(1)}) {t_lost - t_stop:.2f} s after the stop")
    assert t_lost - t_stop < PLANT_LOST_S + 1.0, up.output[-2000:]
    assert "autopilot exited with status 3" in up.output or "autopilot then exited with status 3" in up.output


@pytest.mark.slow
def test_a_200k_unsigned_flood_does_not_stop_a_real_time_hover(spawn):
    """Item 1 as filed: 200,000 unsigned messages from a third session on the open bus while a
    real-time vehicle hovers at 10 m: the altitude stays within 0.5 m, both processes run, the
    GCS still gets answers (before: attitude failure 1.9 s after the flood started, 4 of 4)."""
    from sitl_process import GroundStation, M, free_port
    from test_hardening_split import altitudes_during, hover, sitl_up_realtime

    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn(sitl_up_realtime(gcs_port, api_port, port))
    keys = wire.Keys(f"v{port}")
    try:
        alt0 = hover(gcs)
        with transport.open_session(transport.make_config(transport.observer_endpoints(port))) as s:
            sub, run_k = _wait_run(s, keys, 10)
            rates = []
            alts = altitudes_during(gcs, 4.0, lambda: rates.append(_flood(s, keys, run_k[0], run_k[1], 200_000)))
            sub.undeclare()
        err = max(abs(a - alt0) for a in alts)
        print(f"real-time flood: 200,000 at {rates[0]:,.0f}/s, altitude error {err:.3f} m")
        assert err < 0.5, (min(alts), max(alts))
        assert up.proc.poll() is None
        assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, 148).result == M.MAV_RESULT_ACCEPTED
        assert "thrust cut" not in up.output and not math.isnan(err)
    finally:
        gcs.close()
