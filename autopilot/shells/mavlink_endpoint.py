"""The MAVLink endpoint: UDP (and optionally TCP) links like PX4 SITL's, a thin shell.

Links
-----
* GCS link: UDP, sends to 127.0.0.1:14550, where QGroundControl or
  ``mavproxy.py --master udpin:127.0.0.1:14550`` listens, and receives their answers on the
  same socket (so the GCS answers to the address our packets came from, as with PX4).
  Everything goes to the configured remote (where the user said a GCS listens) and to the
  link's peers: every other address that sent a valid frame, up to `MAX_UDP_PEERS`, as
  pymavlink's ``udpin`` (and so MAVProxy's outputs) serves its clients (a script that speaks
  before the GCS's first heartbeat no longer takes its stream, nor its parameter list, for
  that second). PX4 keeps one partner, the first sender, for good; a
  user with two ground stations, or a GCS and a script, on other ports expects both answered,
  and a single partner that changes hands answers one of them to the other's port (a request
  sent while the link belonged to a peer that had just left went unanswered). A new address
  takes a free slot; with every slot taken, the slot of the peer silent longest if it sent
  no valid frame for `UDP_PEER_TIMEOUT_S` on the wall and the simulation clock, else it is
  handled but not served (`Stats.udp_peers_refused`): a flood from other sockets shares the
  stream at most and never takes a live GCS's (the latest sender did: its parameter list
  went to the flood). A peer's MAVLink version is the link's.
* API link: UDP, sends to 127.0.0.1:14540, where MAVSDK listens (``udpin://0.0.0.0:14540``).
* TCP server (optional): accepts any number of clients on a port; each gets everything.
* Payload link (optional, ``--payload PORT``): UDP bound to PORT (PX4 SITL's 14280, where a
  smart battery, a gimbal or a companion's component sends), sending to PORT - 250 (PX4's
  14030). It forwards (PX4's ``-f``): a frame that arrives on it and is not addressed to this
  autopilot alone (target system 0 or another, or target component another; no target
  fields: a broadcast such as BATTERY_STATUS) is sent on as it came (the sender's ids and
  sequence, its bytes) on every other link, and such a frame from the other links goes to it;
  the vehicle handles it too. The GCS and API links do not forward to each other (PX4's do:
  a GCS on 14550 then sees MAVSDK's heartbeats).

Everything binds to loopback unless told otherwise. Bad CRCs and garbage are counted
(:attr:`MavlinkEndpoint.stats`) and dropped, never raised. :meth:`MavlinkEndpoint.poll` never
blocks and does bounded work (at most `max_datagrams` datagrams or reads and `max_messages`
messages a call; the rest waits in the socket, UDP's buffer drops what overflows), so a flood
cannot hold up the process loop that calls it at step boundaries.

MAVLink versions (as PX4): a peer (a UDP link's remote, a TCP client) that sends MAVLink 1 is
answered in MAVLink 1 until it sends MAVLink 2 (QGroundControl starts that way); from then on
its link is MAVLink 2 only, and MAVLink 1 frames are counted and dropped. Messages that MAVLink 1
cannot carry (id > 255) are not sent to a MAVLink 1 peer.

Signing (MAVLink 2, https://mavlink.io/en/guide/message_signing.html, as PX4): with a secret key
(`signing_key`, e.g. from ``--signing-key FILE``) every frame sent is signed and every frame
received must carry a valid signature with a fresh timestamp: unsigned and badly signed frames are
refused and counted (`Stats.unsigned_refused`, `Stats.bad_signature`).

* Per link, as the spec's C library keeps a ``mavlink_signing_t`` per channel: its own link id
  in what it signs and its own send timestamp. One stream table for all links (PX4's global
  ``signing_streams``): the last timestamp of each stream (link id, sysid, compid) of the
  *sender*, so a signed frame replayed on another link (UDP -> API, a fresh TCP connection)
  is as old there as on the link it was captured from, and refused.
* The signature is checked before its timestamp moves the stream on (pymavlink moves it first:
  one forged frame with a far-future timestamp would lock the real GCS out).
* SETUP_SIGNING only over a secure channel (PX4: USB only): it is accepted when it arrives signed
  with the current key (a GCS that holds the key rotates it, or turns signing off with the
  all-zero key), or on a link configured ``secure`` (`LinkConfig.secure`, ``--signing-setup-link``:
  a channel only the owner can reach). Anything else is refused, counted
  (`Stats.setup_signing_refused`) and answered with a STATUSTEXT: an unsigned sender on the
  network links can neither set a key nor turn signing off.
* The key is never logged: the `tap` (the .tlog) gets SETUP_SIGNING with its key zeroed
  (`redact_setup_signing`).

TCP: at most `MAX_TCP_CLIENTS` clients per server; one more is accepted only by closing the
client idle longest if it has been idle `TCP_EVICT_IDLE_S`, else it is closed at once (counted).
A client silent for `TCP_IDLE_TIMEOUT_S` on both the wall and the simulation clock (`poll`'s
``t_sim``) is closed. `poll` accepts at most `MAX_ACCEPTS_PER_POLL` connections, so a connect
flood costs a bounded number of file descriptors and of work per boundary.
"""
from __future__ import annotations

import errno
import hashlib
import hmac
import socket
import struct
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink.dialect import statustext
from autopilot.shells.fc_args import add_link_arguments, parse_udp_target  # noqa: F401  (re-exported)

__all__ = ["LinkConfig", "MavlinkEndpoint", "parse_udp_target", "read_signing_key", "redact_setup_signing",
           "MESSAGES_PER_BOUNDARY", "MAX_TCP_CLIENTS", "MAX_UDP_PEERS", "TCP_IDLE_TIMEOUT_S", "UDP_PEER_TIMEOUT_S"]

MAX_DATAGRAM = 65535
PAYLOAD_REMOTE_OFFSET = 250
"""The payload link sends to its port less this (PX4 SITL: 14280 -> 14030)."""
MAX_DATAGRAMS_PER_POLL = 64
"""Datagrams (or TCP reads) one `poll` takes in at most, over all links."""
MAX_MESSAGES_PER_POLL = 64
"""Messages one `poll` returns at most; the rest stay in the sockets for the next one."""
MESSAGES_PER_BOUNDARY = 16
"""Most MAVLink datagrams (and messages) a vehicle shell takes in at one step boundary (every
10 ms of simulation time: 1,600/s); a flood waits in the socket, whose buffer drops the excess."""
_SIGNING_EPOCH = 1420070400
"""MAVLink signing timestamps count 10 us units from 2015-01-01 00:00:00 UTC."""
_NEW_STREAM_AGE = 6000 * 1000
"""A new signing stream is accepted if its timestamp is at most one minute (10 us units) behind ours."""
MAX_STREAMS = 256
"""Signing streams remembered (only a key holder can add one: the signature is checked first)."""
MAX_TCP_CLIENTS = 8
"""TCP clients served at once per TCP link."""
TCP_IDLE_TIMEOUT_S = 10.0
"""A TCP client that sent no valid frame for this long (wall and simulation time) is closed."""
MAX_UDP_PEERS = 4
"""Addresses a UDP link sends to at once (each gets everything)."""
UDP_PEER_TIMEOUT_S = 3.0
"""A UDP peer that sent no valid frame for this long (wall and simulation time) gives its slot
to a new sender when every slot is taken (a GCS heartbeats at 1 Hz)."""
TCP_EVICT_IDLE_S = 2.0
"""With every TCP slot taken, a new client takes the slot of the one idle longest if that one
has been idle at least this long [s, wall]."""
MAX_ACCEPTS_PER_POLL = 8
"""TCP connections one `poll` accepts at most (the rest wait in the listen backlog)."""
_KEY_OFFSET = 10
"""Byte offset of secret_key in SETUP_SIGNING's payload (after initial_timestamp u64, target
system and component u8)."""


def _refuse_unsigned(_mav, _msg_id) -> bool:
    return False


class _Parser(mavlink2.MAVLink):
    """pymavlink's parser with the spec's signature check: the signature first, then the
    timestamp against the endpoint's shared stream table (`streams`: (link id, sysid, compid)
    -> last timestamp), which only a valid frame moves on."""

    streams: dict = None

    def check_signature(self, msgbuf, srcSystem, srcComponent) -> bool:
        sg = self.signing
        digest = hashlib.sha256(sg.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            return False
        tlow, thigh = struct.unpack("<IH", bytes(msgbuf[-12:-6]))
        timestamp = tlow + (thigh << 32)
        key = (msgbuf[-13], srcSystem, srcComponent)
        streams = self.streams
        last = streams.get(key)
        if last is not None:
            if timestamp <= last:
                return False  # replayed or reordered
        elif timestamp + _NEW_STREAM_AGE < sg.timestamp:
            return False  # a new stream more than a minute old
        elif len(streams) >= MAX_STREAMS:
            del streams[min(streams, key=streams.get)]  # the stream silent longest
        streams[key] = timestamp
        sg.timestamp = max(sg.timestamp, timestamp)
        return True


def redact_setup_signing(frame: bytes) -> bytes:
    """`frame` with the secret key of a SETUP_SIGNING (v2, any other frame is returned as it is)
    zeroed and its CRC recomputed, so a log never holds a key (the signature, if any, no longer
    verifies; log readers do not check it)."""
    if len(frame) < 12 or frame[0] != mavlink2.PROTOCOL_MARKER_V2:
        return frame
    if int.from_bytes(frame[7:10], "little") != mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING:
        return frame
    n = frame[1]
    out = bytearray(frame)
    payload = 10
    key_end = payload + min(n, _KEY_OFFSET + 32)  # MAVLink 2 trims trailing zeros
    out[payload + _KEY_OFFSET:key_end] = bytes(max(0, key_end - payload - _KEY_OFFSET))
    crc = mavlink2.x25crc(out[1:payload + n])
    crc.accumulate(bytes((mavlink2.MAVLink_setup_signing_message.crc_extra,)))
    out[payload + n:payload + n + 2] = struct.pack("<H", crc.crc)
    return bytes(out)


def read_signing_key(path: str) -> bytes:
    """The 32-byte signing key in a file: 64 hex digits, else its text as a passphrase hashed
    with SHA-256 (as MAVProxy's ``signing setup PASSPHRASE``)."""
    text = open(path, "rb").read().strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
        if len(key) == 32:
            return key
    except (UnicodeDecodeError, ValueError):
        pass
    if not text:
        raise ValueError(f"{path}: empty signing key file")
    return hashlib.sha256(text).digest()


@dataclass
class LinkConfig:
    """One link.

    Attributes
    ----------
    name : str
    kind : {"udp", "tcp"}
    remote : (host, port)
        UDP: where to send. Unused for TCP.
    local : (host, port)
        UDP: where to bind (port 0: any free port). TCP: where to listen.
    secure : bool
        A channel only the vehicle's owner can reach (PX4: USB): SETUP_SIGNING is accepted on it
        unsigned. Network links are not (the default).
    forward : bool
        Forward what arrives on it to the other links and what arrives on those to it (PX4's
        ``mavlink start -f``), as the payload link: `MavlinkEndpoint.poll`.
    """

    name: str
    kind: str = "udp"
    remote: tuple = ("127.0.0.1", 14550)
    local: tuple = ("127.0.0.1", 0)
    secure: bool = False
    forward: bool = False


@dataclass
class Stats:
    received: int = 0
    sent: int = 0
    bad_packets: int = 0
    mavlink1_dropped: int = 0
    mavlink1_received: int = 0
    send_errors: int = 0
    unsigned_refused: int = 0
    bad_signature: int = 0
    deferred_polls: int = 0
    """Polls that stopped at their budget with data left in the sockets."""
    setup_signing_refused: int = 0
    """SETUP_SIGNING refused: unsigned, on a link that is not secure."""
    tcp_refused: int = 0
    """TCP connections closed at once: every slot taken by clients active recently."""
    tcp_idle_closed: int = 0
    """TCP clients closed for idling (`TCP_IDLE_TIMEOUT_S`) or evicted for a new client."""
    udp_peers_refused: int = 0
    """Valid UDP frames from a new address not served: every peer slot held by a live peer."""
    forwarded: int = 0
    """Frames forwarded to another link (`LinkConfig.forward`), counted once a link."""


@dataclass
class _Peer:
    """One byte stream or datagram source with its own parser state."""

    parser: object
    sock: socket.socket | None = None  # TCP client socket
    buf: bytearray = field(default_factory=bytearray)
    version: int = 0
    """MAVLink version the peer speaks: 0 not heard yet (we send 2), 1, or 2 (final)."""
    heard_wall: float = 0.0
    heard_sim: float | None = None
    """When its last valid frame came [s, wall monotonic; simulation time or None]."""


class MavlinkEndpoint:
    """Non-blocking MAVLink 2 links.

    Parameters
    ----------
    links : list of LinkConfig
    sysid, compid : int
        Our system and component id in every packet sent.
    signing_key : bytes, optional
        32 bytes: sign and require signatures from the start.
    tcp_idle_timeout_s : float
        A TCP client silent this long [s, wall and simulation time] is closed.
    wall_clock : callable
        The wall clock of the link timeouts [s] (``time.monotonic``; tests step their own).
    """

    def __init__(self, links: list[LinkConfig], sysid: int = 1, compid: int = 1, signing_key: bytes | None = None,
                 tcp_idle_timeout_s: float = TCP_IDLE_TIMEOUT_S, wall_clock=time.monotonic):
        self.configs = list(links)
        self._wall_clock = wall_clock
        self.tcp_idle_timeout_s = tcp_idle_timeout_s
        self.sysid, self.compid = sysid, compid
        self.stats = Stats()
        self.tap = None
        """``tap(link, msg, frame_bytes, incoming)`` for every frame accepted and sent (a logger), or
        None; SETUP_SIGNING comes with its key zeroed."""
        self.signing_key = None
        self.streams: dict = {}
        """The signing streams of every link: (sender link id, sysid, compid) -> last timestamp."""
        self._signing_clock_at = -1e9
        """When `_signing_clock` last moved the signing timestamps up [s, time.time()]."""
        self._refusal_said = -1e9
        self._udp_version: dict[int, int] = {}
        self._udp_remote: dict[int, tuple] = {}
        """link -> its configured remote: its UDP packets always go there."""
        self.udp_peers: dict[int, dict[tuple, tuple]] = {}
        """link -> {address: (wall, simulation) time of its latest valid frame}: the other
        addresses its UDP packets go to (at most MAX_UDP_PEERS, `_udp_peer`)."""
        self._next_link = 0
        self._udp: dict[int, socket.socket] = {}
        self._tcp_listen: dict[int, socket.socket] = {}
        self._tcp_peers: dict[int, list[_Peer]] = {}
        self._udp_parsers: dict[int, object] = {}
        self._packers: dict[int, object] = {}
        for i, cfg in enumerate(self.configs):
            self._packers[i] = self._new_mav(i)
            if cfg.kind == "udp":
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setblocking(False)
                s.bind(cfg.local)
                self._udp[i] = s
                self._udp_parsers[i] = self._new_mav(i)
                self._udp_version[i] = 0
                self._udp_remote[i] = tuple(cfg.remote)
                self.udp_peers[i] = {}
            elif cfg.kind == "tcp":
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(cfg.local)
                s.listen(MAX_TCP_CLIENTS)
                s.setblocking(False)
                self._tcp_listen[i] = s
                self._tcp_peers[i] = []
            else:
                raise ValueError(f"link {cfg.name}: kind must be udp or tcp")
        if signing_key is not None:
            self.set_signing_key(signing_key)

    def _new_mav(self, link_id: int = 0):
        """A parser (and packer) for link `link_id`, with that link's signing state and the
        endpoint's shared stream table."""
        mav = _Parser(None, srcSystem=self.sysid, srcComponent=self.compid)
        mav.robust_parsing = True  # bad bytes come back as BAD_DATA, never as exceptions
        mav.streams = self.streams
        if getattr(self, "signing_key", None) is not None:
            self._sign(mav, link_id)
        return mav

    # -- signing ------------------------------------------------------------------------------
    def _sign(self, mav, link_id: int) -> None:
        sg = mav.signing
        sg.secret_key = self.signing_key
        sg.link_id = link_id & 0xFF
        sg.sign_outgoing = self.signing_key is not None
        sg.allow_unsigned_callback = _refuse_unsigned  # nothing unsigned passes (and pymavlink counts it)
        sg.timestamp = max(sg.timestamp, int((time.time() - _SIGNING_EPOCH) * 1e5))

    def _signing_clock(self) -> None:
        """Signing on: every link's timestamp moved up to the wall clock (10 us since 2015, the
        spec's source, as PX4's), at most once a second. pymavlink only counts it up by one a
        frame sent, which falls behind the clock: a minute later a GCS opening a new stream
        refused every frame as older than a minute, and the vehicle new streams as newer."""
        now = time.time()
        if getattr(self, "signing_key", None) is None or now < self._signing_clock_at + 1.0:
            return
        self._signing_clock_at = now
        timestamp = int((now - _SIGNING_EPOCH) * 1e5)
        for _i, mav in self._all_mavs():
            mav.signing.timestamp = max(mav.signing.timestamp, timestamp)

    def _all_mavs(self):
        yield from self._packers.items()
        yield from self._udp_parsers.items()
        for i, peers in self._tcp_peers.items():
            for p in peers:
                yield i, p.parser

    def set_signing_key(self, key: bytes | None) -> None:
        """Sign and require signatures with `key` (32 bytes) on every link; None or all zero: off.
        The shell's own call (a key file); over MAVLink only through `_setup_signing`'s rules."""
        if key is not None and (len(key) != 32 or not any(key)):
            key = None
        self.signing_key = key
        for i, mav in self._all_mavs():
            if key is None:
                mav.signing.secret_key = None
                mav.signing.sign_outgoing = False
            else:
                self._sign(mav, i)

    @property
    def signing(self) -> bool:
        return self.signing_key is not None

    def _count_signing(self, parser, before: tuple) -> None:
        sg = parser.signing
        self.stats.bad_signature += sg.badsig_count - before[0]
        self.stats.unsigned_refused += sg.reject_count - before[1] - (sg.badsig_count - before[0])

    def _setup_signing(self, msg, link: int) -> None:
        """A SETUP_SIGNING received on `link`: applied if signed with the current key (signing
        on: nothing unsigned gets this far) or on a secure link; refused and told otherwise."""
        if msg.target_system not in (0, self.sysid):
            return
        key = bytes(msg.secret_key)
        if self.signing and msg.get_signed():
            self.set_signing_key(key)  # rotation, or the all-zero key: off (PX4: signed only)
            return
        if self.configs[link].secure:
            if any(key):
                self.set_signing_key(key)
            return
        self.stats.setup_signing_refused += 1
        now = time.monotonic()
        if now - self._refusal_said >= 1.0:  # told at most once a second (a flood costs nothing)
            self._refusal_said = now
            self.send(link, statustext(mavlink2.MAV_SEVERITY_WARNING,
                                       "SETUP_SIGNING refused: not over a secure channel"))

    def local_address(self, link: int) -> tuple:
        sock = self._udp.get(link) or self._tcp_listen.get(link)
        return sock.getsockname()

    # -- receive ------------------------------------------------------------------------------
    @staticmethod
    def _reset(parser) -> None:
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _parse(self, parser, data: bytes, datagram: bool = False, peer=None, link: int = 0) -> list:
        """Messages in `data`; with `datagram`, bytes left over at the end (a truncated packet,
        or garbage that looked like a packet start) are dropped, since a MAVLink packet never
        spans UDP datagrams: the next datagram then parses from a clean state. `peer`: the
        _Peer (TCP) whose MAVLink version is tracked, else the UDP link's."""
        out = []
        sg = parser.signing
        before = (sg.badsig_count, sg.reject_count)
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # a parser bug on hostile input must not stop the vehicle
            self.stats.bad_packets += 1
            self._reset(parser)
            return out
        finally:
            if sg.secret_key is not None:
                self._count_signing(parser, before)
        if datagram and parser.buf_len() > 0:
            self.stats.bad_packets += 1
            self._reset(parser)
        for m in msgs:
            if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN_"):
                if m.get_type() == "BAD_DATA" and "signature" in str(getattr(m, "reason", "")):
                    continue  # counted by _count_signing
                self.stats.bad_packets += 1
                continue
            raw = m.get_msgbuf()
            version = self._udp_version.get(link, 0) if peer is None else peer.version
            if raw and raw[0] != mavlink2.PROTOCOL_MARKER_V2:
                if version == 2 or self.signing:  # the peer speaks MAVLink 2 (or must sign)
                    self.stats.mavlink1_dropped += 1
                    continue
                version = 1
                self.stats.mavlink1_received += 1
            else:
                version = 2
            if peer is None:
                self._udp_version[link] = version
            else:
                peer.version = version
            self.stats.received += 1
            if peer is not None:
                peer.heard_wall, peer.heard_sim = self._now_wall, self._now_sim
            if m.id == mavlink2.MAVLINK_MSG_ID_SETUP_SIGNING:
                if self.tap is not None:
                    self.tap(link, m, redact_setup_signing(raw), True)
                self._setup_signing(m, link)
                continue  # the endpoint's business: the vehicle never sees a key
            if self.tap is not None:
                self.tap(link, m, raw, True)
            out.append(m)
        return out

    def peer_version(self, link: int) -> int:
        """MAVLink version a UDP link's peer speaks (0: not heard yet)."""
        return self._udp_version.get(link, 0)

    def poll(self, max_messages: int = MAX_MESSAGES_PER_POLL,
             max_datagrams: int = MAX_DATAGRAMS_PER_POLL, t_sim: float | None = None) -> list[tuple[int, object]]:
        """Messages that arrived since the last call, [(link index, message)]: at most
        `max_datagrams` datagrams (or TCP reads) taken in and about `max_messages` messages
        (a datagram's messages are returned together); the rest waits for the next call.
        The links take turns being read first. `t_sim`: the simulation time [s] (TCP idle
        timeouts need it to have passed on both clocks; None: the wall clock alone)."""
        self._now_wall, self._now_sim = self._wall_clock(), t_sim
        self._signing_clock()
        out = []
        budget = max_datagrams
        udp = list(self._udp.items())
        if udp:
            start = self._next_link % len(udp)
            self._next_link += 1
            udp = udp[start:] + udp[:start]
        for i, s in udp:
            while budget > 0 and len(out) < max_messages:
                try:
                    data, addr = s.recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable reported on a later recv
                    break
                budget -= 1
                msgs = self._parse(self._udp_parsers[i], data, datagram=True, link=i)
                if msgs:  # only a valid (and, when signing, signed) frame makes a peer
                    self._udp_peer(i, addr[:2])
                    self._forward(i, msgs)
                out.extend((i, m) for m in msgs)
            if budget <= 0 or len(out) >= max_messages:
                self.stats.deferred_polls += 1
                return out
        for i, listen in self._tcp_listen.items():
            self._accept(i, listen)
            peers = self._tcp_peers[i]
            for peer in list(peers):
                while budget > 0 and len(out) < max_messages:
                    budget -= 1
                    try:
                        data = peer.sock.recv(MAX_DATAGRAM)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        data = b""
                    if not data:
                        self._drop_peer(i, peer)
                        break
                    msgs = self._parse(peer.parser, data, peer=peer, link=i)
                    self._forward(i, msgs)
                    out.extend((i, m) for m in msgs)
            for peer in [p for p in peers if self._idle(p, self.tcp_idle_timeout_s)]:
                self.stats.tcp_idle_closed += 1
                self._drop_peer(i, peer)
        return out

    # -- UDP partners and TCP clients ---------------------------------------------------------
    _now_wall, _now_sim = 0.0, None

    def _udp_peer(self, link: int, addr: tuple) -> None:
        """A valid frame from `addr` on UDP `link`: a peer's refreshes it; a new address takes a
        free slot, else the slot of the peer silent longest if that one was silent
        UDP_PEER_TIMEOUT_S on both clocks (the Time rule), else it is not served (counted)."""
        peers = self.udp_peers[link]
        now = (self._now_wall, self._now_sim)
        if addr == self._udp_remote[link]:
            return  # served always
        if addr not in peers and len(peers) >= MAX_UDP_PEERS:
            oldest = min(peers, key=lambda a: peers[a][0])
            wall, sim = peers[oldest]
            if (self._now_wall - wall < UDP_PEER_TIMEOUT_S or
                    (self._now_sim is not None and sim is not None and self._now_sim - sim < UDP_PEER_TIMEOUT_S)):
                self.stats.udp_peers_refused += 1
                return
            del peers[oldest]
        peers[addr] = now

    def _idle(self, peer: _Peer, limit: float) -> bool:
        """Whether `peer` has sent no valid frame for `limit` seconds on the wall clock and, when
        the shell gives it, on the simulation clock too (the Time rule)."""
        if self._now_wall - peer.heard_wall < limit:
            return False
        return self._now_sim is None or peer.heard_sim is None or self._now_sim - peer.heard_sim >= limit

    def _accept(self, link: int, listen: socket.socket) -> None:
        """At most MAX_ACCEPTS_PER_POLL new connections; beyond MAX_TCP_CLIENTS the client idle
        longest gives its slot if idle TCP_EVICT_IDLE_S, else the newcomer is closed at once."""
        peers = self._tcp_peers[link]
        for _ in range(MAX_ACCEPTS_PER_POLL):
            try:
                conn, _addr = listen.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # EMFILE and the like: try again at the next poll
                return
            if len(peers) >= MAX_TCP_CLIENTS:
                oldest = min(peers, key=lambda p: p.heard_wall)
                if self._idle(oldest, TCP_EVICT_IDLE_S):
                    self.stats.tcp_idle_closed += 1
                    self._drop_peer(link, oldest)
                else:
                    self.stats.tcp_refused += 1
                    conn.close()
                    continue
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            peers.append(_Peer(self._new_mav(link), conn, heard_wall=self._now_wall, heard_sim=self._now_sim))

    def _drop_peer(self, link: int, peer: _Peer) -> None:
        peer.sock.close()
        if peer in self._tcp_peers[link]:
            self._tcp_peers[link].remove(peer)

    def tcp_clients(self, link: int) -> int:
        """TCP clients connected now on `link`."""
        return len(self._tcp_peers.get(link, ()))

    # -- forwarding (PX4's -f) -------------------------------------------------------------
    def _forward(self, link: int, msgs) -> None:
        """Send on the frames of `msgs`, which came on `link`, that are not for us alone: from
        a forwarding link to every other link, from another link to the forwarding ones."""
        if not msgs or not any(c.forward for c in self.configs):
            return
        src_forwards = self.configs[link].forward
        to = [k for k, c in enumerate(self.configs) if k != link and (src_forwards or c.forward)]
        for m in msgs:
            if not self._for_others(m):
                continue
            raw = m.get_msgbuf()
            for k in to:
                self.stats.forwarded += 1
                self._send_raw(k, bytes(raw), m)

    def _for_others(self, m) -> bool:
        """Whether a frame is for someone besides this autopilot (PX4's forward rule)."""
        if m.get_srcSystem() == self.sysid and m.get_srcComponent() == self.compid:
            return False   # our own, looped back
        target_sys = getattr(m, "target_system", None)
        if target_sys is None:
            return True    # a broadcast message
        if target_sys not in (0, self.sysid):
            return True
        target_comp = getattr(m, "target_component", 0)
        return target_sys == 0 or target_comp not in (0, self.compid)

    def _send_raw(self, link: int, buf: bytes, msg) -> None:
        """A frame as it came (another sender's) on `link`; a MAVLink 1 peer gets no MAVLink 2
        frame."""
        if self.tap is not None:
            self.tap(link, msg, buf, False)
        if link in self._udp:
            if self._udp_version[link] == 1 and buf[:1] == bytes([mavlink2.PROTOCOL_MARKER_V2]):
                return
            for addr in (self._udp_remote[link], *self.udp_peers[link]):
                try:
                    self._udp[link].sendto(buf, addr)
                    self.stats.sent += 1
                except OSError as err:
                    if err.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                        self.stats.send_errors += 1
            return
        for peer in list(self._tcp_peers.get(link, ())):
            if peer.version == 1 and buf[:1] == bytes([mavlink2.PROTOCOL_MARKER_V2]):
                continue
            try:
                peer.sock.sendall(buf)
                self.stats.sent += 1
            except BlockingIOError:
                self.stats.send_errors += 1
            except OSError:
                self._drop_peer(link, peer)

    # -- send ---------------------------------------------------------------------------------
    def send(self, link: int | None, msg) -> None:
        """Send one message on `link` (None: on every link)."""
        links = self.configs and (range(len(self.configs)) if link is None else (link,))
        for i in links:
            mav = self._packers[i]
            if i in self._udp:
                v1 = self._udp_version[i] == 1
                if v1 and msg.id > 255:
                    continue  # MAVLink 1 cannot carry it
                try:
                    buf = msg.pack(mav, force_mavlink1=v1)
                except Exception:
                    self.stats.send_errors += 1
                    continue
                mav.seq = (mav.seq + 1) % 256
                if self.tap is not None:
                    self.tap(i, msg, buf, False)
                sock = self._udp[i]
                for addr in (self._udp_remote[i], *self.udp_peers[i]):
                    try:
                        sock.sendto(buf, addr)
                        self.stats.sent += 1
                    except OSError as err:
                        # Nobody listening (ECONNREFUSED) or a full buffer: drop, as UDP does.
                        if err.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                            self.stats.send_errors += 1
            else:
                packed = {}
                for peer in list(self._tcp_peers[i]):
                    v1 = peer.version == 1
                    if v1 and msg.id > 255:
                        continue
                    if v1 not in packed:
                        try:
                            packed[v1] = msg.pack(mav, force_mavlink1=v1)
                        except Exception:
                            self.stats.send_errors += 1
                            break
                        mav.seq = (mav.seq + 1) % 256
                        if self.tap is not None:
                            self.tap(i, msg, packed[v1], False)
                    buf = packed[v1]
                    try:
                        peer.sock.sendall(buf)
                        self.stats.sent += 1
                    except BlockingIOError:  # a slow reader: drop this packet, keep the client
                        self.stats.send_errors += 1
                    except OSError:
                        self._drop_peer(i, peer)

    def send_all(self, pairs) -> None:
        """Send [(link or None, msg)]."""
        for link, msg in pairs:
            self.send(link, msg)

    def close(self) -> None:
        for s in list(self._udp.values()) + list(self._tcp_listen.values()):
            s.close()
        for peers in self._tcp_peers.values():
            for p in peers:
                p.sock.close()


def links_from_args(args) -> list:
    """The LinkConfigs that the options of `add_link_arguments` ask for."""
    links = []
    secure = getattr(args, "signing_setup_link", None)
    if args.gcs:
        links.append(LinkConfig("gcs", "udp", parse_udp_target(args.gcs), (args.bind, 0), secure == "gcs"))
    if args.api:
        links.append(LinkConfig("api", "udp", parse_udp_target(args.api), (args.bind, 0), secure == "api"))
    if args.tcp is not None:
        links.append(LinkConfig("tcp", "tcp", local=(args.bind, args.tcp), secure=secure == "tcp"))
    if getattr(args, "payload", None) is not None:
        remote = (args.bind if args.bind != "0.0.0.0" else "127.0.0.1", max(1, args.payload - PAYLOAD_REMOTE_OFFSET))
        links.append(LinkConfig("payload", "udp", remote, (args.bind, args.payload), forward=True))
    return links
