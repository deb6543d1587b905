"""The MAVLink endpoint: UDP (and optionally TCP) links like PX4 SITL's, a thin shell.

Links
-----
* GCS link: UDP, sends to 127.0.0.1:14550, where QGroundControl or
  ``mavproxy.py --master udpin:127.0.0.1:14550`` listens, and receives their answers on the
  same socket (so the GCS answers to the address our packets came from, as with PX4).
* API link: UDP, sends to 127.0.0.1:14540, where MAVSDK listens (``udpin://0.0.0.0:14540``).
* TCP server (optional): accepts any number of clients on a port; each gets everything.

Everything binds to loopback unless told otherwise. Bad CRCs and garbage are counted
(:attr:`MavlinkEndpoint.stats`) and dropped, never raised. :meth:`MavlinkEndpoint.poll` never
blocks and does bounded work (at most `max_datagrams` datagrams or reads and `max_messages`
messages a call; the rest waits in the socket, UDP's buffer drops what overflows), so a flood
cannot hold up the process loop that calls it at step boundaries.

MAVLink versions (as PX4): a peer (a UDP link's remote, a TCP client) that sends MAVLink 1 is
answered in MAVLink 1 until it sends MAVLink 2 (QGroundControl starts that way); from then on
its link is MAVLink 2 only, and MAVLink 1 frames are counted and dropped. Messages that MAVLink 1
cannot carry (id > 255) are not sent to a MAVLink 1 peer.

Signing (MAVLink 2, as PX4/ArduPilot): with a secret key (`signing_key`, e.g. from
``--signing-key FILE``, or set over the link by SETUP_SIGNING) every frame sent is signed and
every frame received must carry a valid signature with a fresh timestamp: unsigned and badly
signed frames are refused and counted (`Stats.unsigned_refused`, `Stats.bad_signature`). A
SETUP_SIGNING is accepted while signing is off, or when it is itself validly signed; an
all-zero key turns signing off. The key is never logged.
"""
from __future__ import annotations

import errno
import hashlib
import socket
import time
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from quadwire import cli

__all__ = ["LinkConfig", "MavlinkEndpoint", "parse_udp_target", "read_signing_key"]

MAX_DATAGRAM = 65535
MAX_DATAGRAMS_PER_POLL = 64
"""Datagrams (or TCP reads) one `poll` takes in at most, over all links."""
MAX_MESSAGES_PER_POLL = 64
"""Messages one `poll` returns at most; the rest stay in the sockets for the next one."""
_SIGNING_EPOCH = 1420070400
"""MAVLink signing timestamps count 10 us units from 2015-01-01 00:00:00 UTC."""


def _refuse_unsigned(_mav, _msg_id) -> bool:
    return False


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


def parse_udp_target(text: str) -> tuple[str, int]:
    """"host:port" -> (host, port)."""
    host, _, port = text.rpartition(":")
    return (host or "127.0.0.1"), int(port)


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
    """

    name: str
    kind: str = "udp"
    remote: tuple = ("127.0.0.1", 14550)
    local: tuple = ("127.0.0.1", 0)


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


@dataclass
class _Peer:
    """One byte stream or datagram source with its own parser state."""

    parser: object
    sock: socket.socket | None = None  # TCP client socket
    buf: bytearray = field(default_factory=bytearray)
    version: int = 0
    """MAVLink version the peer speaks: 0 not heard yet (we send 2), 1, or 2 (final)."""


class MavlinkEndpoint:
    """Non-blocking MAVLink 2 links.

    Parameters
    ----------
    links : list of LinkConfig
    sysid, compid : int
        Our system and component id in every packet sent.
    """

    def __init__(self, links: list[LinkConfig], sysid: int = 1, compid: int = 1, signing_key: bytes | None = None):
        self.configs = list(links)
        self.sysid, self.compid = sysid, compid
        self.stats = Stats()
        self.tap = None
        """``tap(link, msg, frame_bytes, incoming)`` for every frame accepted and sent (a logger), or None."""
        self.signing_key = None
        self._udp_version: dict[int, int] = {}
        self._next_link = 0
        self._udp: dict[int, socket.socket] = {}
        self._tcp_listen: dict[int, socket.socket] = {}
        self._tcp_peers: dict[int, list[_Peer]] = {}
        self._udp_parsers: dict[int, object] = {}
        self._packers: dict[int, object] = {}
        for i, cfg in enumerate(self.configs):
            self._packers[i] = self._new_mav()
            if cfg.kind == "udp":
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                s.setblocking(False)
                s.bind(cfg.local)
                self._udp[i] = s
                self._udp_parsers[i] = self._new_mav()
                self._udp_version[i] = 0
            elif cfg.kind == "tcp":
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(cfg.local)
                s.listen(4)
                s.setblocking(False)
                self._tcp_listen[i] = s
                self._tcp_peers[i] = []
            else:
                raise ValueError(f"link {cfg.name}: kind must be udp or tcp")
        if signing_key is not None:
            self.set_signing_key(signing_key)

    def _new_mav(self, link_id: int = 0):
        mav = mavlink2.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        mav.robust_parsing = True  # bad bytes come back as BAD_DATA, never as exceptions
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
        if sg.timestamp <= 1:
            sg.timestamp = int((time.time() - _SIGNING_EPOCH) * 1e5)

    def _all_mavs(self):
        yield from self._packers.items()
        yield from self._udp_parsers.items()
        for i, peers in self._tcp_peers.items():
            for p in peers:
                yield i, p.parser

    def set_signing_key(self, key: bytes | None) -> None:
        """Sign and require signatures with `key` (32 bytes) on every link; None or all zero: off."""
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

    def _setup_signing(self, msg) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        self.set_signing_key(bytes(msg.secret_key))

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
            if self.tap is not None:
                self.tap(link, m, raw, True)
            if m.get_type() == "SETUP_SIGNING":
                self._setup_signing(m)
            out.append(m)
        return out

    def peer_version(self, link: int) -> int:
        """MAVLink version a UDP link's peer speaks (0: not heard yet)."""
        return self._udp_version.get(link, 0)

    def poll(self, max_messages: int = MAX_MESSAGES_PER_POLL,
             max_datagrams: int = MAX_DATAGRAMS_PER_POLL) -> list[tuple[int, object]]:
        """Messages that arrived since the last call, [(link index, message)]: at most
        `max_datagrams` datagrams (or TCP reads) taken in and about `max_messages` messages
        (a datagram's messages are returned together); the rest waits for the next call.
        The links take turns being read first."""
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
                    data, _addr = s.recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable reported on a later recv
                    break
                budget -= 1
                out.extend((i, m) for m in self._parse(self._udp_parsers[i], data, datagram=True, link=i))
            if budget <= 0 or len(out) >= max_messages:
                self.stats.deferred_polls += 1
                return out
        for i, listen in self._tcp_listen.items():
            while True:
                try:
                    conn, _addr = listen.accept()
                except (BlockingIOError, InterruptedError):
                    break
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._tcp_peers[i].append(_Peer(self._new_mav(i), conn))
            for peer in list(self._tcp_peers[i]):
                while budget > 0 and len(out) < max_messages:
                    budget -= 1
                    try:
                        data = peer.sock.recv(MAX_DATAGRAM)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        data = b""
                    if not data:
                        peer.sock.close()
                        self._tcp_peers[i].remove(peer)
                        break
                    out.extend((i, m) for m in self._parse(peer.parser, data, peer=peer, link=i))
        return out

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
                try:
                    self._udp[i].sendto(buf, self.configs[i].remote)
                    self.stats.sent += 1
                except OSError as err:
                    # Nobody listening yet (ECONNREFUSED) or a full buffer: drop, as UDP does.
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
                        peer.sock.close()
                        self._tcp_peers[i].remove(peer)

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


def add_link_arguments(group) -> None:
    """The MAVLink link and parameter options of every vehicle shell (`autopilot`, standalone)."""
    group.add_argument("--gcs", default="127.0.0.1:14550", metavar="HOST:PORT", type=cli.host_port,
                       help="GCS link target ('' to disable; default 127.0.0.1:14550)")
    group.add_argument("--api", default="127.0.0.1:14540", metavar="HOST:PORT", type=cli.host_port,
                       help="API (MAVSDK) link target ('' to disable; default 127.0.0.1:14540)")
    group.add_argument("--bind", default="127.0.0.1", type=cli.local_address,
                       help="local address of the links (default 127.0.0.1)")
    group.add_argument("--tcp", type=cli.port, default=None, metavar="PORT",
                       help="also serve MAVLink over TCP on this port")
    group.add_argument("--params", default=None, metavar="FILE", type=cli.existing_file,
                       help="parameter file to load (MAVProxy or QGC format)")
    group.add_argument("--signing-key", default=None, metavar="FILE", type=cli.existing_file,
                       help="MAVLink 2 signing: the 32-byte key (64 hex digits, or a passphrase hashed with SHA-256); "
                            "unsigned and badly signed frames are then refused")
    group.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", type=cli.param_assignment,
                       help="set a parameter (repeatable)")


def links_from_args(args) -> list:
    """The LinkConfigs that the options of `add_link_arguments` ask for."""
    links = []
    if args.gcs:
        links.append(LinkConfig("gcs", "udp", parse_udp_target(args.gcs), (args.bind, 0)))
    if args.api:
        links.append(LinkConfig("api", "udp", parse_udp_target(args.api), (args.bind, 0)))
    if args.tcp is not None:
        links.append(LinkConfig("tcp", "tcp", local=(args.bind, args.tcp)))
    return links
