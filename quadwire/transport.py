"""Zenoh for the process shells: the one config builder, publishers, and the inbox.

Only the shells (`sitl.plant_process`, `autopilot.shells.fc_process`, the bench and the tests'
observers) import this module; the core never sees zenoh.

Configuration (`make_config`): peer mode, multicast scouting off, explicit listen/connect
endpoints, on this host by default, so two processes find each other with nothing else
installed and tests on different ports cannot hear each other. By default the plant listens
on a unix socket named after <port> (`plant_socket`: `unixsock-stream`, in a private 0700
directory of this user) and on tcp/127.0.0.1:<port>, the controller listens on
tcp/127.0.0.1:<port>+1 and connects to the plant's socket: the link of the lockstep round trip
is the unix socket (issue 23: 0.86-0.90 of TCP's bare round trip, `bench/lockstep.py
--transports`; 0.92-0.94 of the split flight's step time, `bench/ab_split.py`, sitl/README.md);
an observer (logger, test) connects to both TCP ports. `--listen/--connect` put the two
processes on different machines (`tcp/...`, exactly as before); `--zenoh-config FILE` uses a
user's own Zenoh configuration (e.g. to go through a router they run): the file is
authoritative and only endpoints given explicitly are added to it.

Nothing the 1 kHz loops touch blocks them (issue 24): every Zenoh input is a bounded
ring that drops the oldest on overflow, every output drops rather than waits.

* Inputs (`Inbox`): the hot key (samples for the controller, commands for the plant) is a
  Zenoh `RingChannel` the main thread blocks on; the other keys it listens to (status,
  faults, truth) and the other process's liveliness each get a ring of their own, which the
  shell drains, a bounded number of messages at a time, at its ticks (`Inbox.drain`) or, for
  faults, at each step (`Inbox.forward` returns the taker). No Python callback runs on
  Zenoh's thread and no channel can fill up and stop it: a flood costs the CPU its messages
  take to refuse, never a wait. What is refused is counted (`Inbox.refused`, the shells'
  `wire.BadMessages`); what a ring dropped before anyone saw it shows where it matters, as
  steps missing (real time) or a retransmit (lockstep).
* Outputs: every publisher has drop congestion control (`CongestionControl.DROP`): a put
  that finds its link's queue full waits at most `wait_before_drop` (1 ms) once, then the
  link counts as congested and its droppable messages are dropped at once until its queue
  drains (DROP_CONFIG). Zenoh
  applies a put's congestion control to every subscriber of its key, and anyone on the bus
  may subscribe to any of ours (an observer login does under --secure): with BLOCK, one
  reader that stops reading (a SIGSTOPped logger, a socket never read) would stop the
  sender for `wait_before_close` (5 s), then its link is closed. No key needs BLOCK: the
  only loss that matters is between the lockstep partners, and the lockstep protocol already
  recovers it (an unanswered sample is sent again after `--retransmit`, a repeat is answered
  with the same command: `quadwire.step_sync`), so a dropped message costs a retransmit
  period, never a step. Real time holds the last command (`--hold-time`) and counts the
  missing ones.
* No close lingers: Zenoh sets SO_LINGER 10 s on its TCP and TLS links, so closing the link
  of a peer that stopped reading (its lease expired) blocked Zenoh's one thread for up to
  10 s; every shell session turns it off (`LingerGuard`, `clear_socket_linger`).
* Not Zenoh's low-latency transport: it writes each message straight to the socket in the
  caller's thread and has no queue, so it ignores congestion control and a reader that stops
  reading blocks the writer's put until the link's lease expires (measured: forever, with a
  FIFO subscriber that is never read). The default (queued) unicast transport with express
  publishers (no batching delay) is what every quadpilot session uses, with QoS on: with QoS
  off, zenoh 1.10 marks a link congested under one priority and clears another on refill
  (`pipeline.rs`: the producer uses Priority::DEFAULT, the single queue's consumer index 0),
  so the first drop toward a link drops everything after it for good (measured on a loaded
  machine: a real-time run's samples stopped for good after 0.1-1.5 s in 11 of 15 runs with
  QoS off, in 1 of 9 with QoS on, that one not understood yet). Both
  ends of a link must agree on these settings, so the observers and tools use this builder
  too, and `quadwire/zenoh/secure.json5` carries the same.

Threads: each shell runs all of Zenoh's runtimes on one worker thread
(`use_one_zenoh_thread`) and, pinned, is a SCHED_BATCH process (`pin_to_cpu`); both cut the
context switches of a lockstep round trip (their docstrings give the counts).

The inbox: a shell's main thread blocks in `Inbox.recv()` on one ring (the key it lives on:
samples for the controller, commands for the plant); a periodic tick is put into that same
ring as a session-local message, so the shell is one single-threaded loop with receive
timeouts, and the hot path pays nothing for the rest (a Python callback per message costs
about 20 % of the round-trip rate, and an indirect one queues in a blocking FIFO of Zenoh's).
"""
from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import random
import re
import signal
import socket
import stat
import struct
import sys
import tempfile
import threading
import time
from dataclasses import dataclass

import zenoh

from quadwire import cli

# `quadwire.wire` (numpy) is imported where the bus's messages are made: `sitl up`'s launcher uses this
# module's ports, sockets and options only, and imports no numpy before it starts the processes (issue 23).

DEFAULT_PORT = 7450
"""Base port: the plant listens on TCP loopback here and on the unix socket named after it
(`plant_socket`), the controller on DEFAULT_PORT + 1 (TCP loopback)."""
DEFAULT_HOST = "127.0.0.1"
INBOX_CAPACITY = 128
"""Ring depth of an inbox's hot key: a few more than the one or two messages in flight
(lockstep) or the commands of a 100 ms hold (real time). A full ring drops its oldest
message; it never blocks Zenoh's thread. Under a flood it bounds what a real message waits
behind: 128 refusals of ~2 us each."""
FORWARD_CAPACITY = 64
"""Ring depth of each other key an inbox listens to (status, faults, liveliness)."""
TRUTH_CAPACITY = 512
"""Ring depth of the ground-truth key (logging autopilot): a lockstep plant as fast as possible
sends ~300 blocks/s, drained every 50 ms."""
FORWARD_BUDGET = 32
"""Most messages one `Inbox.drain` takes from each ring: the work of a tick is bounded too."""
DROP_CONFIG = {
    "transport/unicast/lowlatency": "false",
    "transport/unicast/qos/enabled": "true",
    "transport/link/tx/queue/size/data": "8",
    "transport/link/tx/queue/congestion_control/drop/wait_before_drop": "1000",
}
"""Transport settings of every quadpilot session (and of `quadwire/zenoh/secure.json5`): the
queued unicast transport (congestion control applies), QoS on (see the module docstring), 8
batches of queue per link for our messages' priority (a burst of truth blocks fits), a put
that finds the queue full waits at most 1 ms, once per congestion of that link."""


@dataclass(frozen=True)
class Endpoints:
    """Where a process listens and what it connects to (Zenoh locators, e.g. tcp/host:port)."""

    listen: tuple = ()
    connect: tuple = ()


UNIX_SOCKETS = hasattr(socket, "AF_UNIX")
"""Whether this host has unix sockets (Zenoh builds its `unixsock-stream` link on unix systems
only); without them the defaults are TCP loopback, as before issue 23."""


def plant_endpoints(port: int = DEFAULT_PORT, host: str = DEFAULT_HOST) -> Endpoints:
    """The plant's default: its unix socket (the autopilot's link) and TCP `port` (observers)."""
    tcp = f"tcp/{host}:{port}"
    return Endpoints(listen=(plant_socket_locator(port), tcp) if UNIX_SOCKETS else (tcp,))


def fc_endpoints(port: int = DEFAULT_PORT, host: str = DEFAULT_HOST) -> Endpoints:
    """The autopilot's default: TCP `port`+1 (observers), connected to the plant's unix socket."""
    plant = plant_socket_locator(port) if UNIX_SOCKETS else f"tcp/{host}:{port}"
    return Endpoints(listen=(f"tcp/{host}:{port + 1}",), connect=(plant,))


def observer_endpoints(port: int = DEFAULT_PORT, host: str = DEFAULT_HOST) -> Endpoints:
    """An observer (logger, test) connects to both processes and listens on nothing."""
    return Endpoints(connect=(f"tcp/{host}:{port}", f"tcp/{host}:{port + 1}"))


# --------------------------------------------------------------------------- the plant's socket

UNIXSOCK = "unixsock-stream"
"""Zenoh's unix-socket link (in eclipse-zenoh's default build, Linux and macOS)."""
SOCKET_DIR_NAME = "quadpilot"


def _socket_dirs() -> list[str]:
    """Where this user's plant sockets may live, best first: $XDG_RUNTIME_DIR/quadpilot (the
    per-user runtime directory, emptied at logout), else quadpilot-<uid> in the temporary
    directory, else in /tmp (when $TMPDIR is too long for a socket path)."""
    dirs = []
    runtime = os.environ.get("XDG_RUNTIME_DIR", "")
    if os.path.isabs(runtime) and os.path.isdir(runtime):
        dirs.append(os.path.join(runtime, SOCKET_DIR_NAME))
    uid = os.getuid() if hasattr(os, "getuid") else 0
    dirs += [os.path.join(tempfile.gettempdir(), f"{SOCKET_DIR_NAME}-{uid}"), f"/tmp/{SOCKET_DIR_NAME}-{uid}"]
    return dirs


def plant_socket(port: int = DEFAULT_PORT) -> str:
    """The path of the plant's default unix socket for base port `port` (one per instance: two
    `sitl up` on one host have different ports): ``<socket dir>/plant-<port>.sock``, in the
    first of `_socket_dirs` whose path fits a unix socket address (`cli.SOCKET_PATH_MAX`).
    Only the path: `private_socket_dir` makes the directory."""
    name = f"plant-{int(port)}.sock"
    for d in _socket_dirs():
        path = os.path.join(d, name)
        if len(path.encode()) <= cli.SOCKET_PATH_MAX:
            return path
    return path  # /tmp/quadpilot-<uid>/plant-<port>.sock always fits


def plant_socket_locator(port: int = DEFAULT_PORT) -> str:
    return f"{UNIXSOCK}/{plant_socket(port)}"


def private_socket_dir(directory: str) -> str:
    """Make `directory` (one level) mode 0700, or check it is: a real directory (not a link),
    this user's, closed to others (made so if it is ours and was not). Anyone who can reach
    a socket can join the bus as a peer, as anyone on this host can on a loopback TCP port;
    in a private directory only this user can.

    Raises
    ------
    SessionError
        It cannot be made, or it is not ours (one line for the user)."""
    try:
        os.mkdir(directory, 0o700)
    except FileExistsError:
        pass
    except OSError as e:
        raise SessionError(f"cannot make the socket directory {directory}: {e.strerror}") from None
    st = os.lstat(directory)
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        raise SessionError(f"{directory} is not a directory of this user; remove it or use --listen/--connect")
    if st.st_mode & 0o077:
        os.chmod(directory, 0o700)
    return directory


def prepare_listen(endpoints: Endpoints) -> None:
    """Before a session listens: the private directory of each default plant socket among
    `endpoints.listen` (a socket path of the user's own is theirs to provide). A stale socket
    of a killed run is no obstacle: Zenoh's listener takes the socket over when the lock file
    beside it (``<path>.lock``, held by a live listener) is free, and removes both on close."""
    default_dirs = set(_socket_dirs())
    for loc in endpoints.listen:
        if loc.startswith(UNIXSOCK + "/"):
            directory = os.path.dirname(loc[len(UNIXSOCK) + 1:].split("?", 1)[0].split("#", 1)[0])
            if directory in default_dirs:
                private_socket_dir(directory)


@contextlib.contextmanager
def _free_socket_lock(path: str):
    """The lock file of a Zenoh unix-socket listener on `path` (``<path>.lock``, held by a live
    listener): yields None if there is none, False if a live listener holds it, True if it was
    free (then held here until the block ends)."""
    import fcntl

    try:
        fd = os.open(path + ".lock", os.O_RDWR | getattr(os, "O_CLOEXEC", 0))
    except OSError:
        yield None
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            yield False
            return
        yield True
    finally:
        os.close(fd)  # releases the lock if this took it


def socket_in_use(path: str) -> bool:
    """Whether a live Zenoh listener holds the unix socket `path` (its lock file is locked)."""
    with _free_socket_lock(path) as free:
        return free is False


def remove_stale_socket(path: str) -> bool:
    """Remove the socket `path` and its lock file if no live listener holds them (a plant
    that was killed leaves both); returns whether anything was removed."""
    with _free_socket_lock(path) as free:
        if not free:
            return False
        for p in (path, path + ".lock"):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)
        return True


STALE_SOCKET_AGE = 60.0
"""Wall seconds a free lock file must be old before `remove_stale_sockets` removes it: a plant
that is starting makes its lock file and locks it a moment later; never in that moment."""


def remove_stale_sockets(port: int = DEFAULT_PORT) -> int:
    """Remove the plant sockets that killed runs left in this user's socket directory (the
    one of `plant_socket(port)`): each whose lock file is free and older than STALE_SOCKET_AGE.
    `sitl up` calls it at start, so SIGKILLed launchers (no cleanup of their own) do not pile
    up files. Returns how many."""
    directory = os.path.dirname(plant_socket(port))
    try:
        names = os.listdir(directory)
    except OSError:
        return 0
    now, n = time.time(), 0
    for name in names:
        lock = os.path.join(directory, name)
        if not (name.startswith("plant-") and name.endswith(".sock.lock")):
            continue
        try:
            if now - os.lstat(lock).st_mtime < STALE_SOCKET_AGE:
                continue
        except OSError:
            continue
        n += remove_stale_socket(lock[:-len(".lock")])
    return n


def make_config(endpoints: Endpoints = Endpoints(), config_file: str | None = None) -> zenoh.Config:
    """The Zenoh configuration of every quadpilot session.

    Parameters
    ----------
    endpoints : Endpoints
        Listen and connect locators. With a config file, only non-empty ones are set.
    config_file : str, optional
        A user's Zenoh config (JSON5); it decides mode, scouting and transport (it must agree
        with DROP_CONFIG to talk to our processes).
    """
    if config_file:
        conf = zenoh.Config.from_file(config_file)
        if endpoints.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(endpoints.listen)))
        if endpoints.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
        return conf
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(endpoints.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(endpoints.connect)))
    # Retry a refused connection soon (the other process is starting): the default first
    # retry after 1 s, then 2, 4, ... would add seconds to every start.
    conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 1.5}')
    for path, value in DROP_CONFIG.items():
        conf.insert_json5(path, value)
    return conf


class SessionError(RuntimeError):
    """A Zenoh session that could not open (a port in use, an address not of this machine, a
    config Zenoh refuses): one line for the user, no traceback."""


def zenoh_error_text(err) -> str:
    """Zenoh's error text on one line, without the Rust source locations it appends."""
    return " ".join(re.sub(r"\s+at /\S+\.rs:\d+\.?", "", str(err)).split())


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """Open a session; use it as a context manager (`with open_session(conf) as session:`).

    Raises
    ------
    SessionError
        Zenoh refused to open it (the reason on one line)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        raise SessionError(f"cannot open the Zenoh session: {zenoh_error_text(e)}") from None


def zenoh_config_file(text: str) -> str:
    """argparse type of ``--zenoh-config``: a readable file Zenoh parses as a configuration
    (an empty or malformed one is a usage error here, not a traceback when the session opens)."""
    cli.existing_file(text)
    try:
        zenoh.Config.from_file(text)
    except zenoh.ZError as e:
        raise argparse.ArgumentTypeError(f"{text!r} is not a Zenoh configuration: {zenoh_error_text(e)}") from None
    return text


@contextlib.contextmanager
def shell_session(conf: zenoh.Config, who: str):
    """A shell's session (`with shell_session(conf, "plant") as session:`), with a
    `LingerGuard` for as long as it is open: no socket close blocks Zenoh's thread. Closing it
    when a peer has stopped reading cannot flush that link and may time out; that is said on
    stderr, not raised, so the shell still exits with the flight's status. One that cannot
    open raises `SessionError` (`open_session`), which the shells report as a usage error."""
    session = open_session(conf)
    guard = LingerGuard()
    try:
        yield session
    finally:
        guard.stop()
        try:
            session.close()
        except zenoh.ZError as e:
            print(f"{who}: warning: the Zenoh session did not close cleanly ({e}); a peer had stopped "
                  f"reading", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- lingering sockets

LINGER_GUARD_PERIOD = 0.5
"""Wall seconds between two `clear_socket_linger` passes of a `LingerGuard` [s]."""
_LINGER_OFF = struct.pack("ii", 0, 0)
_libc = ctypes.CDLL(None, use_errno=True)


def clear_socket_linger() -> int:
    """Turn SO_LINGER off on every socket of this process that has it on; returns how many.

    Zenoh (1.10, `zenoh-link-tcp` and `-tls`) sets SO_LINGER to 10 s on every link it opens
    or accepts, so close() of a link whose peer stopped reading blocks the calling thread
    until that peer reads again, up to 10 s. The close runs on Zenoh's runtime thread (our
    shells run one, `use_one_zenoh_thread`) when the lease of a silent peer expires: a
    subscriber SIGSTOPped for 10 s stopped every message of the process for 5-10 s, and a
    real-time hover fell (strace: ``close(12) = 0 <4.566051>``, 10.0 s after the reader
    stopped, until it was continued). Without SO_LINGER, close() returns at once and the
    kernel still sends what is queued (the system default). Works on file descriptors
    (ctypes), never wraps one in a Python socket that could close it."""
    n = 0
    value = ctypes.create_string_buffer(8)
    size = ctypes.c_uint32(8)
    for name in os.listdir("/proc/self/fd"):
        fd = int(name)
        try:
            if not stat.S_ISSOCK(os.fstat(fd).st_mode):
                continue
        except OSError:  # closed meanwhile (or the listing's own descriptor)
            continue
        size.value = 8
        if _libc.getsockopt(fd, socket.SOL_SOCKET, socket.SO_LINGER, value, ctypes.byref(size)) != 0:
            continue
        if struct.unpack("ii", value.raw)[0] and \
                _libc.setsockopt(fd, socket.SOL_SOCKET, socket.SO_LINGER, _LINGER_OFF, 8) == 0:
            n += 1
    return n


class LingerGuard:
    """A daemon thread that runs `clear_socket_linger` every `period` seconds while a shell's
    session is open: a link gets its SO_LINGER at most `period` after Zenoh opened it, long
    before a silent peer's lease (10 s) can close it. ~0.1 ms a pass (Linux; elsewhere off)."""

    def __init__(self, period: float = LINGER_GUARD_PERIOD):
        self.cleared = 0
        """Sockets whose SO_LINGER this guard turned off."""
        self._stop = threading.Event()
        self._thread = None
        if os.path.isdir("/proc/self/fd"):
            self.cleared = clear_socket_linger()
            self._thread = threading.Thread(target=self._run, args=(period,), name="linger-guard", daemon=True)
            self._thread.start()

    def _run(self, period: float) -> None:
        while not self._stop.wait(period):
            self.cleared += clear_socket_linger()

    def stop(self) -> None:
        """Stop the thread, after one last pass (the session's close then never lingers)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            self.cleared += clear_socket_linger()


def control_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for the 1 kHz path (samples, commands, faults): express (no batching),
    reliable, drop congestion control (the module docstring says why no key blocks)."""
    return session.declare_publisher(key, express=True, congestion_control=zenoh.CongestionControl.DROP,
                                     reliability=zenoh.Reliability.RELIABLE)


def data_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for status and ground truth: reliable, express, drop congestion control."""
    return session.declare_publisher(key, express=True, congestion_control=zenoh.CongestionControl.DROP,
                                     reliability=zenoh.Reliability.RELIABLE)


def first_of_type(try_recv, msg_type: int | None, budget: int, header_size: int,
                  type_offset: int) -> tuple[bytes | None, int]:
    """The first waiting message of type `msg_type` (any type if None; the type byte at
    `type_offset` of a `header_size`-byte header), reading at most `budget` messages: (its bytes
    or None, the messages of other types refused on the way). The budget (the ring's depth) keeps
    a flood faster than the reader from holding the caller, the 1 kHz loop among them; what is
    left waits for the next call. One too short for a header is returned: the caller's decoder
    says why it is refused."""
    refused = 0
    for _ in range(budget):
        m = try_recv()
        if m is None:
            break
        payload = m.payload.to_bytes()
        if msg_type is None or len(payload) < header_size or payload[type_offset] == msg_type:
            return payload, refused
        refused += 1
    return None, refused


def ring_subscriber(session: zenoh.Session, key: str, capacity: int = INBOX_CAPACITY):
    """A subscriber whose messages wait in a bounded ring (the oldest dropped when full)."""
    return session.declare_subscriber(key, zenoh.handlers.RingChannel(capacity))


class Inbox:
    """The ring a shell's main thread blocks on (its hot key, plus the session-local ticks),
    and the rings of everything else it listens to, drained by the shell (`drain`).

    Parameters
    ----------
    session : zenoh.Session
    key : str
        The hot key (received straight from the ring, no Python in between).
    capacity : int
        Depth of the hot key's ring.
    """

    def __init__(self, session: zenoh.Session, key: str, capacity: int = INBOX_CAPACITY):
        from quadwire import wire

        self.session = session
        self.key = key
        self._sub = ring_subscriber(session, key, capacity)
        self._local = session.declare_publisher(key, allowed_destination=zenoh.Locality.SESSION_LOCAL,
                                                congestion_control=zenoh.CongestionControl.DROP)
        self._rings = []
        """(key, subscriber, message type or None, wakes) of each other input; `wakes`: a
        liveliness subscriber, whose PUT / DELETE become WAKE(PEER_ALIVE / PEER_LOST)."""
        self._secret = os.urandom(16)
        """Attached to every session-local put (the ticks): what lets `is_local` tell them from
        a message a remote session published on the hot key (session-local puts never leave
        the session, so no one else can know it)."""
        self.refused = 0
        self._refused_said = False
        """Messages on another key that were not of that key's type (dropped in `drain`)."""
        self.drained = 0
        """Messages taken from the other keys' rings."""
        self.left_waiting = 0
        """Drains that hit FORWARD_BUDGET on a ring (more was waiting: a burst or a flood)."""
        self._stop = threading.Event()
        self._ticker = None
        self.tick_period = None
        """Wall seconds between ticks; may be changed while the ticker runs."""
        self.recv = self._sub.recv
        """Block until the next message; returns a zenoh.Sample (payload, key_expr)."""
        self.try_recv = self._sub.try_recv
        """The next message if one is waiting, else None."""
        self._wakes = (wire.encode_wake(wire.WAKE_PEER_ALIVE), wire.encode_wake(wire.WAKE_PEER_LOST),
                       wire.OFF_TYPE, wire.HEADER_SIZE)
        """`drain`'s WAKE(PEER_ALIVE), WAKE(PEER_LOST), the type byte's offset and the header's size."""

    def forward(self, key: str, msg_type: int | None = None, capacity: int = FORWARD_CAPACITY):
        """Also listen to `key`, in a ring of its own (`drain` empties it); with `msg_type`,
        only messages of that type (by their type byte; others are counted in `refused` and
        dropped): a SAMPLE published on a status key never reaches the hot loop.

        Returns
        -------
        callable
            ``take()``: the next message's bytes of this key if one is waiting (of the type),
            else None, without blocking: for a shell that takes a key at every step (faults).
            It reads at most `capacity` messages a call (`first_of_type`).
        """
        from quadwire import wire

        sub = ring_subscriber(self.session, key, capacity)
        self._rings.append((key, sub, msg_type, False))
        try_recv, header, offset = sub.try_recv, wire.HEADER_SIZE, wire.OFF_TYPE

        def take():
            payload, refused = first_of_type(try_recv, msg_type, capacity, header, offset)
            if refused:
                self.refused += refused
            return payload

        return take

    def watch_liveliness(self, key: str) -> None:
        """Also deliver (through `drain`) WAKE(PEER_ALIVE / PEER_LOST) when the token `key`
        appears / disappears. A hint only: a token says a session holds it, not which one (an
        outsider may hold one on the same key), so no shell takes its presence as the peer's
        life; what proves a peer alive is its signed messages."""
        sub = self.session.liveliness().declare_subscriber(key, zenoh.handlers.RingChannel(FORWARD_CAPACITY),
                                                            history=True)
        self._rings.append((key, sub, None, True))

    def drain(self, budget: int = FORWARD_BUDGET) -> list[tuple[str, bytes]]:
        """What waits in the other keys' rings, at most `budget` messages of each: (key, bytes)
        pairs, in key order; liveliness changes as WAKE messages. Never blocks."""
        out = []
        alive, lost, offset, header = self._wakes
        for key, sub, msg_type, wakes in self._rings:
            try_recv = sub.try_recv
            for _ in range(budget):
                m = try_recv()
                if m is None:
                    break
                if wakes:
                    out.append((key, alive if m.kind == zenoh.SampleKind.PUT else lost))
                    continue
                payload = m.payload.to_bytes()
                if msg_type is not None and len(payload) >= header and payload[offset] != msg_type:
                    self.refused += 1
                    continue
                out.append((key, payload))
            else:
                self.left_waiting += 1
        self.drained += len(out)
        return out

    def start_ticker(self, period: float) -> None:
        """Deliver WAKE(TICK) every `period` seconds of wall time (receive timeouts)."""
        from quadwire import wire

        tick = wire.encode_wake(wire.WAKE_TICK)
        local = self._local
        secret = self._secret
        self.tick_period = period

        def run():
            while not self._stop.wait(self.tick_period):
                try:
                    local.put(tick, attachment=secret)
                except zenoh.ZError:  # the session is closing
                    return

        self._ticker = threading.Thread(target=run, name="inbox-ticker", daemon=True)
        self._ticker.start()

    def report_refused(self) -> str | None:
        """The line to say the first time messages were refused in `drain`, else None."""
        if self.refused and not self._refused_said:
            self._refused_said = True
            return (f"dropped {self.refused} message(s) of the wrong type on a forwarded key; "
                    f"further ones are counted, not reported")
        return None

    def is_local(self, sample) -> bool:
        """Whether a message from the hot ring was put by this session (a tick), not published
        by someone on the hot key."""
        att = sample.attachment
        return att is not None and att.to_bytes().startswith(self._secret)

    def origin(self, sample) -> str:
        """The key a message received from the hot ring was published on."""
        return str(sample.key_expr)

    def wake(self, what: int = 0) -> None:
        """Deliver WAKE(`what`) to this inbox (0: `wire.WAKE_TICK`)."""
        from quadwire import wire

        self._local.put(wire.encode_wake(what), attachment=self._secret)

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=1.0)
        for _key, sub, _t, _w in self._rings:
            sub.undeclare()
        self._rings.clear()


# --------------------------------------------------------------------------- CPU pinning

def allowed_cpus() -> list[int]:
    return sorted(os.sched_getaffinity(0))


def _cpu_idle_ticks() -> dict[int, int]:
    ticks = {}
    with open("/proc/stat") as f:
        for line in f:
            name, *fields = line.split()
            if name.startswith("cpu") and name != "cpu":
                ticks[int(name[3:])] = int(fields[3]) + int(fields[4])  # idle + iowait
    return ticks


def default_cpu(sample_s: float = 0.1) -> int:
    """The CPU both processes share when pinned: the idlest one this process may run on over
    `sample_s` seconds (on a shared machine the others' load decides), else the last one."""
    cpus = allowed_cpus()
    try:
        a = _cpu_idle_ticks()
        time.sleep(sample_s)
        b = _cpu_idle_ticks()
        idle = {c: b[c] - a[c] for c in cpus if c in a and c in b}
    except (OSError, ValueError, IndexError):
        idle = {}
    if not idle:
        return cpus[-1]
    best = max(idle.values())
    return max(c for c, v in idle.items() if v == best)


def pin_to_cpu(cpu: int) -> None:
    """Run this process (and the threads it starts later, Zenoh's included) on one CPU, as a
    SCHED_BATCH process.

    Call before opening the session, so that Zenoh's runtime threads inherit both.

    Why batch: on one shared CPU a lockstep message wakes a thread on it. With wake-up
    preemption (the default policy) the woken thread preempts the waker before the waker
    has finished and blocked, so each message costs a preemption and a second switch back;
    measured on the bare ping-pong, 1.2-1.6 involuntary switches a round trip per process
    and round trips of 40-65 us, changing from run to run with the order the threads first
    happened to run in. SCHED_BATCH (no wake-up preemption, the same share of the CPU) lets
    the waker run on until it blocks: 0 involuntary switches, the same count every run.
    """
    os.sched_setaffinity(0, {int(cpu)})
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except (OSError, AttributeError):  # not Linux: pinning alone
        pass


ZENOH_ONE_THREAD = "(rx: (handover: app), tx: (handover: app), net: (handover: app), acc: (handover: app))"
"""`ZENOH_RUNTIME` value that hands Zenoh's five runtimes over to its application runtime
(one worker thread)."""


def use_one_zenoh_thread() -> bool:
    """Run all of this process's Zenoh runtimes on one worker thread (the shells and the bench).

    By default a received message passes three threads before it reaches the FIFO: the
    socket's readiness arrives on the runtime that accepted or opened the link (`acc` in the
    plant, `net` in the controller), which wakes a worker of the `rx` runtime (two workers,
    which hand the task between them). Each thread wakes and sleeps once a message: four
    voluntary context switches per round trip and process. On one runtime the thread that
    sees the socket ready also reads it: two switches (its own and the main thread's), and the
    bare ping-pong goes from ~45 to ~31 us a round trip on one CPU.

    Zenoh reads `ZENOH_RUNTIME` once, when its first session opens: call this before that.
    A `ZENOH_RUNTIME` already in the environment (the user's own) is left alone.

    Returns
    -------
    bool
        Whether this call set it.
    """
    if "ZENOH_RUNTIME" in os.environ:
        return False
    os.environ["ZENOH_RUNTIME"] = ZENOH_ONE_THREAD
    return True


def add_zenoh_arguments(parser, default_port: int = DEFAULT_PORT) -> None:
    """The Zenoh options shared by the `sitl` and `autopilot` commands."""
    g = parser.add_argument_group("zenoh")
    g.add_argument("--vehicle", default="quad0", type=cli.vehicle_name,
                   help="vehicle name: keys live under quadpilot/<vehicle>/ (default quad0)")
    g.add_argument("--port", type=cli.integer(1, 65534), default=default_port,
                   help="base port: the plant listens on a unix socket named after it and on TCP loopback "
                        f"port, the autopilot on TCP port+1 and connects to the socket (default {default_port})")
    g.add_argument("--listen", action="append", default=None, metavar="LOCATOR", type=cli.locator,
                   help="listen on this Zenoh locator instead of the same-host default (repeatable), "
                        "e.g. tcp/0.0.0.0:7450")
    g.add_argument("--connect", action="append", default=None, metavar="LOCATOR", type=cli.locator,
                   help="connect to this Zenoh locator instead of the same-host default (repeatable), "
                        "e.g. tcp/10.0.0.2:7450 (the plant's --listen)")
    g.add_argument("--zenoh-config", default=None, metavar="FILE", type=zenoh_config_file,
                   help="a Zenoh JSON5 config file of your own (e.g. to use your router); it decides mode, "
                        "scouting and transport, --listen/--connect are added to it")
    g.add_argument("--bus-key", default=None, metavar="FILE", type=cli.existing_file,
                   help="the run's message authentication key (a 0600 file of 32 hex digits; `sitl up` "
                        "makes one per run and prints its path): every message is signed and checked "
                        "with it. Without it the bus is unauthenticated")


def endpoints_from_args(args, defaults: Endpoints) -> Endpoints:
    """The endpoints a command line asks for; with a config file, none unless explicit."""
    if args.zenoh_config:
        return Endpoints(tuple(args.listen or ()), tuple(args.connect or ()))
    return Endpoints(tuple(args.listen) if args.listen is not None else defaults.listen,
                     tuple(args.connect) if args.connect is not None else defaults.connect)


class Interrupted(Exception):
    """SIGINT or SIGTERM: the shell stops, says so and writes its log."""


_interrupted = []


def _raise_interrupted(signum, _frame):
    """The first SIGINT/SIGTERM stops the flight; later ones are ignored, so that the
    shutdown (status, log) completes (a launcher escalates to SIGKILL if it must)."""
    if not _interrupted:
        _interrupted.append(signum)
        raise Interrupted(signal.Signals(signum).name)


def raise_on_interrupt() -> None:
    """Turn SIGINT and SIGTERM into one `Interrupted` in the main thread (both shells)."""
    signal.signal(signal.SIGINT, _raise_interrupted)
    signal.signal(signal.SIGTERM, _raise_interrupted)


# --------------------------------------------------------------------------- authentication, TLS

SECURE_TEMPLATE = os.path.join(os.path.dirname(__file__), "zenoh", "secure.json5")
"""Our Zenoh config with user/password authentication and TLS (`quadwire/zenoh/secure.json5`)."""
SECURE_USERS = ("plant", "autopilot", "observer")


SECURE_LOGINS = {"plant": ("autopilot", "observer"), "autopilot": ("observer",), "observer": ()}
"""Who may log in to each role's session: the autopilot connects to the plant, observers to
both, nobody to an observer (it listens on nothing)."""


def make_secure_files(directory: str, host: str = "127.0.0.1") -> dict[str, str]:
    """Credentials and per-user Zenoh configs for a secure run, written into `directory`
    (created 0700): random passwords, one dictionary file per role with only the users that
    may log in to it (SECURE_LOGINS: `<user>.dictionary.txt`), a CA and a certificate for
    `host` made with the `openssl` command, and one rendering of SECURE_TEMPLATE per user of
    SECURE_USERS. Returns user -> config path. Raises OSError if openssl fails.

    A role's files name only its own password and those it checks: the observer's config and
    dictionary hold no password of the plant or the autopilot, so an observer login cannot
    become theirs. Anyone who can read the directory can join the bus; it is the launcher's
    to delete."""
    import secrets
    import subprocess

    os.makedirs(directory, mode=0o700, exist_ok=True)
    os.chmod(directory, 0o700)

    def path(name: str) -> str:
        return os.path.join(directory, name)

    def private(name: str, text: str) -> str:
        with open(os.open(path(name), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w") as f:
            f.write(text)
        return path(name)

    passwords = {u: secrets.token_urlsafe(24) for u in SECURE_USERS}
    dictionaries = {u: private(f"{u}.dictionary.txt", "".join(f"{v}:{passwords[v]}\n" for v in SECURE_LOGINS[u]))
                    for u in SECURE_USERS}
    ext = path("ext.cnf")
    with open(ext, "w") as f:
        f.write(f"subjectAltName=DNS:localhost,IP:{host}\n" if host[0].isdigit() else f"subjectAltName=DNS:{host}\n")
    run = [
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", path("ca.key"), "-out",
         path("ca.pem"), "-days", "7", "-subj", "/CN=quadpilot-ca"],
        ["openssl", "req", "-newkey", "rsa:2048", "-nodes", "-keyout", path("key.pem"), "-out", path("req.csr"),
         "-subj", "/CN=localhost"],
        ["openssl", "x509", "-req", "-in", path("req.csr"), "-CA", path("ca.pem"), "-CAkey", path("ca.key"),
         "-CAcreateserial", "-out", path("cert.pem"), "-days", "7", "-extfile", ext],
    ]
    for argv in run:
        r = subprocess.run(argv, capture_output=True, text=True)
        if r.returncode != 0:
            raise OSError(f"{' '.join(argv[:2])} failed: {r.stderr.strip()[-200:]}")
    template = open(SECURE_TEMPLATE).read()
    out = {}
    for user, pw in passwords.items():
        text = template
        for field, value in (("USER", user), ("PASSWORD", pw), ("DICTIONARY", dictionaries[user]),
                             ("CA", path("ca.pem")), ("KEY", path("key.pem")), ("CERT", path("cert.pem"))):
            text = text.replace("${" + field + "}", value)
        out[user] = private(f"{user}.json5", text)
    return out


def say_line(line: str) -> None:
    """Print a shell's report line; a closed stdout (the launcher died) is not an error: the
    shell must still stop cleanly and write its log."""
    try:
        print(line, flush=True)
    except (BrokenPipeError, OSError):
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass


def free_port(host: str = "127.0.0.1", kind: int = socket.SOCK_DGRAM) -> int:
    """A port nobody is bound to right now on `host` (UDP by default; `socket.SOCK_STREAM`
    for TCP), for tests, the demo and the bench to keep off the default ports."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def ephemeral_port_range() -> tuple[int, int]:
    """The ports this host gives to bind(0) and to outgoing connections (Linux's
    ip_local_port_range; IANA's 49152-65535 where it cannot be read)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            low, high = (int(v) for v in f.read().split())
        return low, high
    except (OSError, ValueError):
        return 49152, 65535


def free_port_pair(host: str = "127.0.0.1") -> int:
    """A port p with p and p+1 free on `host`: the plant listens on p, the autopilot on p+1.

    Drawn below the ephemeral range: a pair inside it could lose p+1 to another process's
    outgoing connection (its local port) between this check and the bind of `sitl up`."""
    low = ephemeral_port_range()[0]
    rng = random.SystemRandom()
    for _ in range(200):
        p = rng.randrange(max(1024, low - 20000), low - 1)
        try:
            for q in (p, p + 1):
                with socket.socket() as s:
                    s.bind((host, q))
        except OSError:
            continue
        return p
    raise RuntimeError("no free port pair")


# --------------------------------------------------------------------------- the run key

BUS_KEY_FILE = "bus.key"
"""Name of the run key's file in a run directory (`write_bus_key`)."""


def fault_nonce() -> int:
    """A fresh FAULT nonce (`wire.encode_fault`): 63 random bits, never 0."""
    return (int.from_bytes(os.urandom(8), "little") >> 1) or 1


def write_bus_key(directory: str) -> tuple[bytes, str]:
    """A new random 128-bit run key, written as 32 hex digits into `directory`/bus.key (the
    directory made 0700, the file 0600, created exclusively). Returns (key, path).

    The launcher hands the path (not the key) to both processes (`--bus-key`) and prints it
    for tools; anyone who can read the file can sign messages: it is the launcher's to delete."""
    os.makedirs(directory, mode=0o700, exist_ok=True)
    os.chmod(directory, 0o700)
    key = os.urandom(16)
    path = os.path.join(directory, BUS_KEY_FILE)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with open(fd, "w") as f:
        f.write(key.hex() + "\n")
    return key, path


def read_bus_key(path: str) -> bytes:
    """The run key of a key file (32 hex digits); ValueError if it is not one, or if others than
    its owner may read or write it."""
    st = os.stat(path)
    if st.st_mode & 0o077:
        raise ValueError(f"{path}: a bus key file must be private (mode 0600), not {st.st_mode & 0o777:04o}")
    with open(path) as f:
        text = f.read().strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 16:
        raise ValueError(f"{path}: not a bus key (32 hex digits)")
    return key


def bus_key_from_args(args, who: str):
    """The `mac.BusKey` of a shell's command line (`--bus-key FILE`); without one, an
    unauthenticated key, said once on stderr. Raises SystemExit(2) on an unreadable file."""
    from quadwire.mac import BusKey

    path = getattr(args, "bus_key", None)
    if not path:
        print(f"{who}: warning: no --bus-key: the bus is unauthenticated (messages are neither signed "
              f"nor checked; any local process can command this one)", file=sys.stderr, flush=True)
        return BusKey(None)
    try:
        return BusKey(read_bus_key(path))
    except (OSError, ValueError) as e:
        print(f"{who}: error: --bus-key: {e}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
