"""The MAVLink endpoint: UDP (and optionally TCP) links like PX4 SITL's, a thin shell.

Links
-----
* GCS link: UDP, sends to 127.0.0.1:14550, where QGroundControl or
  ``mavproxy.py --master udpin:127.0.0.1:14550`` listens, and receives their answers on the
  same socket (so the GCS answers to the address our packets came from, as with PX4).
* API link: UDP, sends to 127.0.0.1:14540, where MAVSDK listens (``udpin://0.0.0.0:14540``).
* TCP server (optional): accepts any number of clients on a port; each gets everything.

Everything binds to loopback unless told otherwise. MAVLink 2 only: MAVLink 1 packets, bad
CRCs and garbage are counted (:attr:`MavlinkEndpoint.stats`) and dropped, never raised.
:meth:`MavlinkEndpoint.poll` never blocks; the process loop calls it at step boundaries.
"""
from __future__ import annotations

import errno
import socket
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from quadwire import cli

__all__ = ["LinkConfig", "MavlinkEndpoint", "parse_udp_target"]

MAX_DATAGRAM = 65535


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
    send_errors: int = 0


@dataclass
class _Peer:
    """One byte stream or datagram source with its own parser state."""

    parser: object
    sock: socket.socket | None = None  # TCP client socket
    buf: bytearray = field(default_factory=bytearray)


class MavlinkEndpoint:
    """Non-blocking MAVLink 2 links.

    Parameters
    ----------
    links : list of LinkConfig
    sysid, compid : int
        Our system and component id in every packet sent.
    """

    def __init__(self, links: list[LinkConfig], sysid: int = 1, compid: int = 1):
        self.configs = list(links)
        self.sysid, self.compid = sysid, compid
        self.stats = Stats()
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

    def _new_mav(self):
        mav = mavlink2.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        mav.robust_parsing = True  # bad bytes come back as BAD_DATA, never as exceptions
        return mav

    def local_address(self, link: int) -> tuple:
        sock = self._udp.get(link) or self._tcp_listen.get(link)
        return sock.getsockname()

    # -- receive ------------------------------------------------------------------------------
    @staticmethod
    def _reset(parser) -> None:
        parser.buf = bytearray()
        parser.buf_index = 0
        parser.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _parse(self, parser, data: bytes, datagram: bool = False) -> list:
        """Messages in `data`; with `datagram`, bytes left over at the end (a truncated packet,
        or garbage that looked like a packet start) are dropped, since a MAVLink packet never
        spans UDP datagrams: the next datagram then parses from a clean state."""
        out = []
        try:
            msgs = parser.parse_buffer(data) or []
        except Exception:  # a parser bug on hostile input must not stop the vehicle
            self.stats.bad_packets += 1
            self._reset(parser)
            return out
        if datagram and parser.buf_len() > 0:
            self.stats.bad_packets += 1
            self._reset(parser)
        for m in msgs:
            if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN_"):
                self.stats.bad_packets += 1
                continue
            raw = m.get_msgbuf()
            if raw and raw[0] != mavlink2.PROTOCOL_MARKER_V2:
                self.stats.mavlink1_dropped += 1
                continue
            self.stats.received += 1
            out.append(m)
        return out

    def poll(self) -> list[tuple[int, object]]:
        """Every message that arrived since the last call: [(link index, message)]."""
        out = []
        for i, s in self._udp.items():
            while True:
                try:
                    data, _addr = s.recvfrom(MAX_DATAGRAM)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:  # e.g. ICMP port unreachable reported on a later recv
                    break
                out.extend((i, m) for m in self._parse(self._udp_parsers[i], data, datagram=True))
        for i, listen in self._tcp_listen.items():
            while True:
                try:
                    conn, _addr = listen.accept()
                except (BlockingIOError, InterruptedError):
                    break
                conn.setblocking(False)
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._tcp_peers[i].append(_Peer(self._new_mav(), conn))
            for peer in list(self._tcp_peers[i]):
                while True:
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
                    out.extend((i, m) for m in self._parse(peer.parser, data))
        return out

    # -- send ---------------------------------------------------------------------------------
    def send(self, link: int | None, msg) -> None:
        """Send one message on `link` (None: on every link)."""
        links = self.configs and (range(len(self.configs)) if link is None else (link,))
        for i in links:
            mav = self._packers[i]
            try:
                buf = msg.pack(mav)
            except Exception:
                self.stats.send_errors += 1
                continue
            mav.seq = (mav.seq + 1) % 256
            if i in self._udp:
                try:
                    self._udp[i].sendto(buf, self.configs[i].remote)
                    self.stats.sent += 1
                except OSError as err:
                    # Nobody listening yet (ECONNREFUSED) or a full buffer: drop, as UDP does.
                    if err.errno not in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                        self.stats.send_errors += 1
            else:
                for peer in list(self._tcp_peers[i]):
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
    group.add_argument("--bind", default="127.0.0.1", type=cli.ip_address,
                       help="local address of the links (default 127.0.0.1)")
    group.add_argument("--tcp", type=cli.port, default=None, metavar="PORT",
                       help="also serve MAVLink over TCP on this port")
    group.add_argument("--params", default=None, metavar="FILE", type=cli.existing_file,
                       help="parameter file to load (MAVProxy or QGC format)")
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
