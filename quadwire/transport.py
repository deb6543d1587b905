"""Zenoh for the process shells: the one config builder, publishers, and the inbox.

Only the shells (`sitl.plant_process`, `autopilot.shells.fc_process`, the bench and the tests'
observers) import this module; the core never sees zenoh.

Configuration (`make_config`): peer mode, multicast scouting off, explicit listen/connect
endpoints, loopback by default, so two processes find each other with nothing else
installed and tests on different ports cannot hear each other. By default the plant listens
on tcp/127.0.0.1:<port> and the controller on <port>+1 and connects to the plant; an
observer (logger, test) connects to both. `--listen/--connect` put the two processes on
different machines; `--zenoh-config FILE` uses a user's own Zenoh configuration (e.g. to go
through a router they run): the file is authoritative and only endpoints given explicitly are
added to it.

Low latency: unless a user's file is given, the unicast transport runs in Zenoh's
low-latency mode (no batching, QoS off; both ends must agree, so the processes and the
observers all use this builder), control publishers are `express` with blocking congestion
control, and the hot-path subscribers use FIFO channels the main thread blocks on.

Threads: each shell runs all of Zenoh's runtimes on one worker thread
(`use_one_zenoh_thread`) and, pinned, is a SCHED_BATCH process (`pin_to_cpu`); both cut the
context switches of a lockstep round trip (their docstrings give the counts).

The inbox: a shell's main thread blocks in `Inbox.recv()` on one FIFO channel (the key it
lives on: samples for the controller, commands for the plant). Its other inputs (status,
faults, liveliness of the other process) and a periodic tick are put into that same channel
as session-local messages, so the shell is one single-threaded loop with receive timeouts,
and the hot path pays nothing for them (a Python callback per message costs about 20 % of the
round-trip rate; a FIFO channel does not).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import sys
import threading
import time
from dataclasses import dataclass

import zenoh

from quadwire import cli, wire

DEFAULT_PORT = 7450
"""Plant listens here, the controller on DEFAULT_PORT + 1 (loopback)."""
DEFAULT_HOST = "127.0.0.1"
INBOX_CAPACITY = 1024
"""FIFO depth of an inbox. A full FIFO blocks Zenoh's receive thread, so it is far deeper
than the one or two messages in flight in lockstep."""


@dataclass(frozen=True)
class Endpoints:
    """Where a process listens and what it connects to (Zenoh locators, e.g. tcp/host:port)."""

    listen: tuple = ()
    connect: tuple = ()


def plant_endpoints(port: int = DEFAULT_PORT, host: str = DEFAULT_HOST) -> Endpoints:
    return Endpoints(listen=(f"tcp/{host}:{port}",))


def fc_endpoints(port: int = DEFAULT_PORT, host: str = DEFAULT_HOST) -> Endpoints:
    return Endpoints(listen=(f"tcp/{host}:{port + 1}",), connect=(f"tcp/{host}:{port}",))


def observer_endpoints(port: int = DEFAULT_PORT, host: str = DEFAULT_HOST) -> Endpoints:
    """An observer (logger, test) connects to both processes and listens on nothing."""
    return Endpoints(connect=(f"tcp/{host}:{port}", f"tcp/{host}:{port + 1}"))


def make_config(endpoints: Endpoints = Endpoints(), config_file: str | None = None,
                low_latency: bool = True) -> zenoh.Config:
    """The Zenoh configuration of every quadpilot session.

    Parameters
    ----------
    endpoints : Endpoints
        Listen and connect locators. With a config file, only non-empty ones are set.
    config_file : str, optional
        A user's Zenoh config (JSON5); it decides mode, scouting and transport.
    low_latency : bool
        Zenoh's low-latency unicast transport (QoS off); ignored with a config file.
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
    if low_latency:
        conf.insert_json5("transport/unicast/lowlatency", "true")
        conf.insert_json5("transport/unicast/qos/enabled", "false")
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


def control_publisher(session: zenoh.Session, key: str, block: bool = True) -> zenoh.Publisher:
    """Publisher for the 1 kHz path: express (no batching), reliable; blocking congestion
    control in lockstep (nothing may be lost), dropping in real time (a stalled peer must
    not stall the sender)."""
    cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
    return session.declare_publisher(key, express=True, congestion_control=cc,
                                     reliability=zenoh.Reliability.RELIABLE)


def data_publisher(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """Publisher for status and ground truth: reliable, blocking, batched."""
    return session.declare_publisher(key, congestion_control=zenoh.CongestionControl.BLOCK,
                                     reliability=zenoh.Reliability.RELIABLE)


def fifo_subscriber(session: zenoh.Session, key: str, capacity: int = INBOX_CAPACITY):
    return session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))


class Inbox:
    """One FIFO channel a shell's main thread blocks on, fed by its hot key and by
    session-local copies of everything else it listens to.

    Parameters
    ----------
    session : zenoh.Session
    key : str
        The hot key (received straight from the FIFO, no Python in between).
    """

    def __init__(self, session: zenoh.Session, key: str, capacity: int = INBOX_CAPACITY):
        self.session = session
        self.key = key
        self._sub = fifo_subscriber(session, key, capacity)
        self._local = session.declare_publisher(key, allowed_destination=zenoh.Locality.SESSION_LOCAL,
                                                congestion_control=zenoh.CongestionControl.BLOCK)
        self._extra = []
        self._secret = os.urandom(16)
        """Attached to every session-local put (forwarded messages, wakes): what lets `is_local`
        tell them from a message a remote session published on the hot key (session-local
        puts never leave the session, so no one else can know it)."""
        self.refused = 0
        self._refused_said = False
        """Messages on a forwarded key that were not of that key's type (dropped in the callback)."""
        self._stop = threading.Event()
        self._ticker = None
        self.tick_period = None
        """Wall seconds between ticks; may be changed while the ticker runs."""
        self.recv = self._sub.recv
        """Block until the next message; returns a zenoh.Sample (payload, key_expr)."""
        self.try_recv = self._sub.try_recv
        """The next message if one is waiting, else None."""

    def forward(self, key: str, msg_type: int | None = None) -> None:
        """Also deliver the messages of `key` (re-put locally on the inbox key, with the
        origin key as attachment: see `origin`); with `msg_type`, only messages of that type
        (by their type byte; others are counted in `refused` and dropped): a SAMPLE published
        on a status key never reaches the hot loop."""
        local = self._local
        origin = self._secret + key.encode()

        def on_sample(sample):
            if not self._stop.is_set():
                payload = sample.payload.to_bytes()
                if msg_type is not None and len(payload) >= wire.HEADER_SIZE and payload[wire.OFF_TYPE] != msg_type:
                    self.refused += 1
                    return
                try:
                    local.put(payload, attachment=origin)
                except zenoh.ZError:  # the session is closing
                    pass

        self._extra.append(self.session.declare_subscriber(key, on_sample))

    def watch_liveliness(self, key: str) -> None:
        """Deliver WAKE(PEER_ALIVE / PEER_LOST) when the token `key` appears / disappears."""
        local = self._local
        alive, lost = wire.encode_wake(wire.WAKE_PEER_ALIVE), wire.encode_wake(wire.WAKE_PEER_LOST)
        secret = self._secret

        def on_change(sample):
            if not self._stop.is_set():
                try:
                    local.put(alive if sample.kind == zenoh.SampleKind.PUT else lost, attachment=secret)
                except zenoh.ZError:
                    pass

        self._extra.append(self.session.liveliness().declare_subscriber(key, on_change, history=True))

    def start_ticker(self, period: float) -> None:
        """Deliver WAKE(TICK) every `period` seconds of wall time (receive timeouts)."""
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
        """The line to say the first time messages were refused in `forward`, else None."""
        if self.refused and not self._refused_said:
            self._refused_said = True
            return (f"dropped {self.refused} message(s) of the wrong type on a forwarded key; "
                    f"further ones are counted, not reported")
        return None

    def is_local(self, sample) -> bool:
        """Whether a message from the inbox was put by this session (a forwarded message or
        a wake), not published by someone on the hot key."""
        att = sample.attachment
        return att is not None and att.to_bytes().startswith(self._secret)

    def origin(self, sample) -> str:
        """The key a message received from the inbox was published on."""
        att = sample.attachment
        if att is not None:
            b = att.to_bytes()
            if b.startswith(self._secret):
                return b[len(self._secret):].decode() or str(sample.key_expr)
        return str(sample.key_expr)

    def wake(self, what: int = wire.WAKE_TICK) -> None:
        self._local.put(wire.encode_wake(what), attachment=self._secret)

    def close(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join(timeout=1.0)
        for sub in self._extra:
            sub.undeclare()
        self._extra.clear()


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
                   help=f"loopback base port: plant listens on it, the autopilot on port+1 (default {default_port})")
    g.add_argument("--listen", action="append", default=None, metavar="LOCATOR", type=cli.locator,
                   help="listen on this Zenoh locator instead of the loopback default (repeatable), "
                        "e.g. tcp/0.0.0.0:7450")
    g.add_argument("--connect", action="append", default=None, metavar="LOCATOR", type=cli.locator,
                   help="connect to this Zenoh locator instead of the loopback default (repeatable), "
                        "e.g. tcp/10.0.0.2:7450")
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


def make_secure_files(directory: str, host: str = "127.0.0.1") -> dict[str, str]:
    """Credentials and per-user Zenoh configs for a secure run, written into `directory`
    (created 0700): random passwords in a dictionary file, a CA and a certificate for `host`
    made with the `openssl` command, and one rendering of SECURE_TEMPLATE per user of
    SECURE_USERS. Returns user -> config path. Raises OSError if openssl fails.

    Anyone who can read the directory can join the bus; it is the launcher's to delete."""
    import secrets
    import subprocess

    os.makedirs(directory, mode=0o700, exist_ok=True)
    os.chmod(directory, 0o700)

    def path(name: str) -> str:
        return os.path.join(directory, name)

    passwords = {u: secrets.token_urlsafe(24) for u in SECURE_USERS}
    with open(os.open(path("dictionary.txt"), os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w") as f:
        f.write("".join(f"{u}:{p}\n" for u, p in passwords.items()))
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
        for field, value in (("USER", user), ("PASSWORD", pw), ("DICTIONARY", path("dictionary.txt")),
                             ("CA", path("ca.pem")), ("KEY", path("key.pem")), ("CERT", path("cert.pem"))):
            text = text.replace("${" + field + "}", value)
        conf = path(f"{user}.json5")
        with open(os.open(conf, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600), "w") as f:
            f.write(text)
        out[user] = conf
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


def free_port_pair(host: str = "127.0.0.1") -> int:
    """A port p with p and p+1 free on `host`: the plant listens on p, the autopilot on p+1."""
    for _ in range(200):
        with socket.socket() as s:
            s.bind((host, 0))
            p = s.getsockname()[1]
        if p >= 65000:
            continue
        with socket.socket() as s2:
            try:
                s2.bind((host, p + 1))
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
