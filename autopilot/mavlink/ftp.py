"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, id 110) over a virtual, read-only file tree (pure).

The protocol machine of https://mavlink.io/en/services/ftp.html: each request is the 251-byte
payload ``seq u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, pad u8,
offset u32, data[239]``; each reply carries ``seq + 1``, the request's opcode in req_opcode,
ACK (128) or NAK (129), and for a NAK the error code in data[0] (and errno in data[1] for
FailErrno).

Served: ListDirectory (3), OpenFileRO (4), ReadFile (5), BurstReadFile (15),
TerminateSession (1), ResetSessions (2), CalcFileCRC32 (14). The tree is read-only: the write
opcodes (CreateFile, WriteFile, RemoveFile, CreateDirectory, RemoveDirectory, OpenFileWO,
TruncateFile, Rename) are NAKed FileProtected; any other opcode (ListDirectoryWithTime too)
UnknownCommand.

Sessions: the reply echoes the request's session id, and OpenFileRO opens the session the
client named. PX4 hands out session 0 and MAVSDK and QGC use whatever the ACK says, so they
work either way; MAVProxy (1.8.7x) picks its own session ids and routes replies by them, so
echoing is what lets it work at all. Up to :data:`MAX_SESSIONS` sessions are open at once
(more: NoSessionsAvailable). Re-opening an open session id replaces it (a client that
restarted), the same path again is answered as the first open (a retry).

Burst reads send up to :data:`BURST_PACKETS` data packets for one request (the last with
burst_complete = 1; the client asks for the next burst from where it ended), and a NAK EndOfFile
when the file ends on a packet boundary, as PX4 does.

Work per step boundary is bounded (issue 24): what grows with a file is sliced across
boundaries. CalcFileCRC32 and BurstReadFile are *jobs*: `handle` queues them (at most
:data:`MAX_JOBS`; more: NAK Fail; a retry of a queued request is absorbed) and `poll`, called
once a boundary, advances them by at most :data:`BYTES_PER_POLL` bytes read and
:data:`PACKETS_PER_POLL` replies, so one request, or a burst of 16 on a 28 MB log, costs a
boundary what a 256 kB read costs, never the whole file. The other requests read at most one
payload (239 bytes) or one directory listing and are answered at once.

Files are :class:`VirtualFile` objects (size and ``read(offset, n)``): the shell or the
vehicle supplies them (`@PARAM/param.pck` from the parameter registry, log files through an
injected reader); nothing here touches a disk.
"""
from __future__ import annotations

import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import INT32

__all__ = ["FtpServer", "VirtualFile", "VirtualTree", "param_pack", "Header", "parse_payload", "build_payload",
           "OP", "ERR", "MAX_DATA", "MAX_SESSIONS", "BURST_PACKETS", "vehicle_tree", "BYTES_PER_POLL",
           "PACKETS_PER_POLL", "MAX_JOBS"]

MAX_DATA = 239
"""Data bytes in one payload."""
MAX_SESSIONS = 4
BURST_PACKETS = 64
"""Data packets sent for one BurstReadFile request (~15 kB)."""
HEADER = struct.Struct("<HBBBBBBI")
BYTES_PER_POLL = 256 * 1024
"""File bytes the jobs read per `FtpServer.poll` (a boundary every 10 ms: 25 MB/s; zlib's CRC
and a page-cache read of this take ~0.2 ms)."""
CRC_CHUNK = 64 * 1024
"""Bytes one read of a CRC job asks for."""
PACKETS_PER_POLL = 16
"""Burst data packets sent per `FtpServer.poll` over all jobs (1,600/s, ~380 kB/s)."""
MAX_JOBS = 4
"""CRC and burst jobs queued at once."""


class OP:
    """Opcodes."""

    NONE, TERMINATE_SESSION, RESET_SESSIONS, LIST_DIRECTORY, OPEN_FILE_RO, READ_FILE = 0, 1, 2, 3, 4, 5
    CREATE_FILE, WRITE_FILE, REMOVE_FILE, CREATE_DIRECTORY, REMOVE_DIRECTORY = 6, 7, 8, 9, 10
    OPEN_FILE_WO, TRUNCATE_FILE, RENAME, CALC_FILE_CRC32, BURST_READ_FILE = 11, 12, 13, 14, 15
    ACK, NAK = 128, 129


WRITE_OPS = frozenset((OP.CREATE_FILE, OP.WRITE_FILE, OP.REMOVE_FILE, OP.CREATE_DIRECTORY, OP.REMOVE_DIRECTORY,
                       OP.OPEN_FILE_WO, OP.TRUNCATE_FILE, OP.RENAME))


class ERR:
    """NAK error codes (data[0])."""

    NONE, FAIL, FAIL_ERRNO, INVALID_DATA_SIZE, INVALID_SESSION, NO_SESSIONS_AVAILABLE = 0, 1, 2, 3, 4, 5
    EOF, UNKNOWN_COMMAND, FILE_EXISTS, FILE_PROTECTED, FILE_NOT_FOUND = 6, 7, 8, 9, 10


@dataclass
class Header:
    """One FTP payload, decoded; `data` holds the first `size` data bytes."""

    seq: int = 0
    session: int = 0
    opcode: int = 0
    size: int = 0
    req_opcode: int = 0
    burst_complete: int = 0
    offset: int = 0
    data: bytes = b""


def parse_payload(payload) -> Header:
    """Header of a 251-byte payload (shorter ones are zero-padded, as MAVLink 2 trims them).

    `size` is kept as sent; `data` is cut to at most min(size, 239) bytes."""
    raw = bytes(payload)[:12 + MAX_DATA].ljust(12, b"\0")
    seq, session, opcode, size, req_opcode, burst, _pad, offset = HEADER.unpack_from(raw)
    return Header(seq, session, opcode, size, req_opcode, burst, offset, raw[12:12 + min(size, MAX_DATA)])


def build_payload(h: Header) -> list[int]:
    """The 251-byte payload of `h` (as the list pymavlink's message wants)."""
    data = bytes(h.data)[:MAX_DATA]
    raw = HEADER.pack(h.seq & 0xFFFF, h.session, h.opcode, h.size, h.req_opcode, h.burst_complete, 0,
                      h.offset & 0xFFFFFFFF) + data
    return list(raw.ljust(12 + MAX_DATA, b"\0"))


@dataclass
class VirtualFile:
    """A readable file: its size [bytes] and ``read(offset, n) -> bytes``."""

    size: int
    read: Callable[[int, int], bytes]

    @classmethod
    def of_bytes(cls, data: bytes) -> VirtualFile:
        data = bytes(data)
        return cls(len(data), lambda off, n: data[off:off + n])


class VirtualTree:
    """Paths -> files, made when opened.

    ``add_file(path, make)``: ``make(query) -> VirtualFile | bytes | None`` (query: the text
    after "?", e.g. "withdefaults=1"). ``add_dir(path, list_files)``: ``list_files() ->
    [(name, size)]``, files inside made by ``open_file(name) -> VirtualFile | None``.
    Paths are relative to the root ("@PARAM/param.pck"); a leading "/" is ignored.
    """

    def __init__(self):
        self._files: dict[str, Callable] = {}
        self._dirs: dict[str, tuple[Callable, Callable]] = {}

    @staticmethod
    def normalise(path: str) -> tuple[str, str]:
        """(path without leading / trailing "/", query)."""
        path, _, query = path.partition("?")
        return path.strip("/"), query

    def add_file(self, path: str, make: Callable) -> None:
        self._files[self.normalise(path)[0]] = make

    def add_dir(self, path: str, list_files: Callable, open_file: Callable) -> None:
        self._dirs[self.normalise(path)[0]] = (list_files, open_file)

    def _subdirs(self, path: str) -> list[str]:
        """Names of the directories directly under `path` (those with files or listers)."""
        prefix = path + "/" if path else ""
        names = set()
        for p in self._files:
            if p.startswith(prefix) and "/" in p[len(prefix):]:
                names.add(p[len(prefix):].split("/", 1)[0])
        for p in self._dirs:
            if p.startswith(prefix) and p != path:
                names.add(p[len(prefix):].split("/", 1)[0])
        return sorted(names)

    def listdir(self, path: str):
        """[(kind "F"/"D", name, size)] of a directory, or None if there is none."""
        path = self.normalise(path)[0]
        entries = [("D", n, 0) for n in self._subdirs(path)]
        for p, make in self._files.items():
            parent, _, name = p.rpartition("/")
            if parent == path:
                f = _as_file(make(""))
                entries.append(("F", name, f.size if f else 0))
        if path in self._dirs:
            entries.extend(("F", name, size) for name, size in self._dirs[path][0]())
        if not entries and path not in self._dirs and path != "":
            return None
        return entries

    def open(self, path: str) -> VirtualFile | None:
        path, query = self.normalise(path)
        make = self._files.get(path)
        if make is not None:
            return _as_file(make(query))
        parent, _, name = path.rpartition("/")
        if parent in self._dirs:
            return _as_file(self._dirs[parent][1](name))
        return None


def _as_file(x) -> VirtualFile | None:
    if x is None or isinstance(x, VirtualFile):
        return x
    return VirtualFile.of_bytes(x)


def _message(to, h: Header):
    return M.MAVLink_file_transfer_protocol_message(0, to[0], to[1], build_payload(h))


@dataclass
class _Session:
    path: str
    file: VirtualFile


@dataclass
class _Job:
    """A request whose work grows with a file, advanced by `FtpServer.poll`."""

    req: Header
    link: int
    to: tuple
    file: VirtualFile
    offset: int
    crc: int = 0
    sent: int = 0
    """Burst packets sent so far."""


class FtpServer:
    """FILE_TRANSFER_PROTOCOL requests -> replies, over a :class:`VirtualTree`.

    Parameters
    ----------
    tree : VirtualTree
    sysid : int
        Requests for another system are ignored (target_system 0 is accepted).
    """

    def __init__(self, tree: VirtualTree, sysid: int):
        self.tree = tree
        self.sysid = sysid
        self.sessions: dict[int, _Session] = {}
        self.jobs: list[_Job] = []
        """CRC and burst jobs in progress, oldest first."""
        self.bytes_read = 0
        """File bytes the jobs read at the last `poll` (what the budget bounds)."""

    def handle(self, msg, link: int = 0) -> list:
        """Immediate replies (FILE_TRANSFER_PROTOCOL messages to the sender) to one request;
        a CRC or a burst is queued and answered from `poll`, on `link`."""
        if msg.target_system not in (0, self.sysid):
            return []
        req = parse_payload(msg.payload)
        to = (msg.get_srcSystem(), msg.get_srcComponent())
        return [_message(to, h) for h in self._answer(req, link, to)]

    @property
    def busy(self) -> bool:
        return bool(self.jobs)

    def poll(self) -> list:
        """[(link, FILE_TRANSFER_PROTOCOL)] of the jobs, advanced by at most BYTES_PER_POLL bytes
        read and PACKETS_PER_POLL burst packets."""
        return [(job.link, _message(job.to, h)) for job, h in self._advance(BYTES_PER_POLL, PACKETS_PER_POLL)]

    # -- the protocol machine on decoded headers (what the tests drive) ----------------------
    def respond(self, req: Header) -> list[Header]:
        """Every reply header to one request, its job (if any) run to its end (for tests and
        tools; the vehicle answers through `handle` and `poll`)."""
        out = self._answer(req, -1, None)
        while any(j.link == -1 for j in self.jobs):
            out.extend(h for job, h in self._advance(1 << 62, 1 << 30) if job.link == -1)
        return out

    def _answer(self, req: Header, link: int, to) -> list[Header]:
        if req.size > MAX_DATA:
            return [self._nak(req, ERR.INVALID_DATA_SIZE)]
        op = req.opcode
        try:
            if op == OP.LIST_DIRECTORY:
                return [self._list(req)]
            if op == OP.OPEN_FILE_RO:
                return [self._open(req)]
            if op == OP.READ_FILE:
                return [self._read(req)]
            if op == OP.BURST_READ_FILE:
                return self._queue_burst(req, link, to)
            if op == OP.TERMINATE_SESSION:
                self._cancel(req.session)
                if self.sessions.pop(req.session, None) is None:
                    return [self._nak(req, ERR.INVALID_SESSION)]
                return [self._ack(req)]
            if op == OP.RESET_SESSIONS:
                self.sessions.clear()
                self.jobs = [j for j in self.jobs if j.req.opcode != OP.BURST_READ_FILE]
                return [self._ack(req)]
            if op == OP.CALC_FILE_CRC32:
                return self._queue_crc(req, link, to)
            if op in WRITE_OPS:
                return [self._nak(req, ERR.FILE_PROTECTED)]
            return [self._nak(req, ERR.UNKNOWN_COMMAND)]
        except Exception:  # noqa: BLE001 - a provider's failure is a NAK, never a dead vehicle
            return [self._nak(req, ERR.FAIL)]

    # -- jobs ---------------------------------------------------------------------------------
    def _cancel(self, session: int) -> None:
        self.jobs = [j for j in self.jobs if not (j.req.opcode == OP.BURST_READ_FILE and j.req.session == session)]

    def _queued(self, req: Header, link: int, to) -> bool:
        """A retry of a queued request (same sender, seq, opcode, session): absorbed."""
        return any(j.link == link and j.to == to and j.req.seq == req.seq and j.req.opcode == req.opcode
                   and j.req.session == req.session for j in self.jobs)

    def _queue(self, job: _Job) -> list[Header]:
        if len(self.jobs) >= MAX_JOBS:
            return [self._nak(job.req, ERR.FAIL)]
        self.jobs.append(job)
        return []

    def _queue_crc(self, req: Header, link: int, to) -> list[Header]:
        if self._queued(req, link, to):
            return []
        f = self.tree.open(self._path(req))
        if f is None:
            return [self._nak(req, ERR.FILE_NOT_FOUND)]
        return self._queue(_Job(req, link, to, f, 0))

    def _queue_burst(self, req: Header, link: int, to) -> list[Header]:
        s = self.sessions.get(req.session)
        if s is None:
            return [self._nak(req, ERR.INVALID_SESSION)]
        if req.offset >= s.file.size:
            return [self._nak(req, ERR.EOF, burst_complete=1)]
        if self._queued(req, link, to):
            return []
        self._cancel(req.session)  # a new burst on a session replaces the one in progress
        return self._queue(_Job(req, link, to, s.file, req.offset))

    def _advance(self, byte_budget: int, packet_budget: int) -> list[tuple[_Job, Header]]:
        """Run the jobs, oldest first, within the budgets; finished jobs leave the queue."""
        out: list[tuple[_Job, Header]] = []
        spent = 0
        for job in list(self.jobs):
            if spent >= byte_budget or packet_budget <= 0:
                break
            try:
                if job.req.opcode == OP.CALC_FILE_CRC32:
                    done, n, replies = self._crc_step(job, byte_budget - spent)
                else:
                    done, n, replies = self._burst_step(job, packet_budget)
                    packet_budget -= len(replies)
            except Exception:  # noqa: BLE001 - a provider's failure is a NAK
                done, n, replies = True, 0, [self._nak(job.req, ERR.FAIL)]
            spent += n
            out.extend((job, h) for h in replies)
            if done:
                self.jobs.remove(job)
        self.bytes_read = spent
        return out

    def _crc_step(self, job: _Job, budget: int) -> tuple[bool, int, list[Header]]:
        f, n = job.file, 0
        while job.offset < f.size and n < budget:
            chunk = bytes(f.read(job.offset, min(CRC_CHUNK, budget - n, f.size - job.offset)))
            if not chunk:
                break
            job.crc = zlib.crc32(chunk, job.crc)
            job.offset += len(chunk)
            n += len(chunk)
        if job.offset < f.size and n > 0:
            return False, n, []
        return True, n, [self._ack(job.req, struct.pack("<I", job.crc & 0xFFFFFFFF))]

    def _burst_step(self, job: _Job, budget: int) -> tuple[bool, int, list[Header]]:
        """Up to `budget` packets of the burst (BURST_PACKETS in all), as PX4 sends them: the
        last with burst_complete = 1, a NAK EndOfFile after a file that ends on a packet boundary."""
        req, size = job.req, job.file.size
        n = req.size if 0 < req.size <= MAX_DATA else MAX_DATA
        out, nbytes = [], 0
        while len(out) < budget:
            off = job.offset
            chunk = bytes(job.file.read(off, min(n, size - off)))
            job.sent += 1
            nbytes += len(chunk)
            job.offset += len(chunk)
            end = job.offset >= size or not chunk
            last = job.sent >= BURST_PACKETS or end
            if end and len(chunk) == n:  # ends on a packet boundary: say EOF after it
                out.append(self._ack(req, chunk, offset=off, seq_add=job.sent))
                out.append(self._nak(req, ERR.EOF, offset=job.offset, seq_add=job.sent + 1, burst_complete=1))
                return True, nbytes, out
            out.append(self._ack(req, chunk, offset=off, seq_add=job.sent, burst_complete=int(last)))
            if last:
                return True, nbytes, out
        return False, nbytes, out

    @staticmethod
    def _path(req: Header) -> str:
        return req.data.split(b"\0", 1)[0].decode("ascii", "replace")

    @staticmethod
    def _reply(req: Header, opcode: int, data: bytes = b"", offset: int | None = None, seq_add: int = 1,
               burst_complete: int = 0) -> Header:
        return Header((req.seq + seq_add) & 0xFFFF, req.session, opcode, len(data), req.opcode, burst_complete,
                      req.offset if offset is None else offset, data)

    def _ack(self, req: Header, data: bytes = b"", **kw) -> Header:
        return self._reply(req, OP.ACK, data, **kw)

    def _nak(self, req: Header, err: int, **kw) -> Header:
        return self._reply(req, OP.NAK, bytes((err,)), **kw)

    def _list(self, req: Header) -> Header:
        entries = self.tree.listdir(self._path(req))
        if entries is None:
            return self._nak(req, ERR.FILE_NOT_FOUND)
        out = b""
        for kind, name, size in entries[req.offset:]:
            text = (f"F{name}\t{size}" if kind == "F" else f"D{name}").encode("ascii", "replace") + b"\0"
            if len(out) + len(text) > MAX_DATA:
                break
            out += text
        if not out:
            return self._nak(req, ERR.EOF)
        return self._ack(req, out)

    def _open(self, req: Header) -> Header:
        path = self._path(req)
        s = self.sessions.get(req.session)
        if s is not None and s.path == path:
            return self._ack(req, struct.pack("<I", s.file.size), offset=0)   # a retried open
        if s is None and len(self.sessions) >= MAX_SESSIONS:
            return self._nak(req, ERR.NO_SESSIONS_AVAILABLE)
        f = self.tree.open(path)
        if f is None:
            return self._nak(req, ERR.FILE_NOT_FOUND)
        self.sessions[req.session] = _Session(path, f)
        return self._ack(req, struct.pack("<I", f.size), offset=0)

    def _read(self, req: Header) -> Header:
        s = self.sessions.get(req.session)
        if s is None:
            return self._nak(req, ERR.INVALID_SESSION)
        if req.offset >= s.file.size:
            return self._nak(req, ERR.EOF)
        n = req.size if 0 < req.size <= MAX_DATA else MAX_DATA
        return self._ack(req, bytes(s.file.read(req.offset, min(n, s.file.size - req.offset))))


# -- @PARAM/param.pck ------------------------------------------------------------------------------
PARAM_PACK_MAGIC, PARAM_PACK_MAGIC_DEFAULTS = 0x671B, 0x671C
_PACK_INT32, _PACK_FLOAT = 3, 4


def param_pack(registry, with_defaults: bool = False) -> bytes:
    """The parameter pack ArduPilot serves as ``@PARAM/param.pck`` (and MAVProxy's ``param ftp``
    and QGC read): a header ``magic u16, count u16, count u16`` (magic 0x671b, or 0x671c with
    defaults), then per parameter in index order ``type|flags u8``, ``name_len-1 << 4 | common
    u8`` (common: characters shared with the previous name, at most 15), the rest of the name,
    the value (INT32 as int32 type 3, REAL32 as float type 4, little-endian) and, with defaults
    and when the value differs from its default (flag 1), the default."""
    names = registry.names
    out = bytearray(struct.pack("<HHH", PARAM_PACK_MAGIC_DEFAULTS if with_defaults else PARAM_PACK_MAGIC,
                                len(names), len(names)))
    last = ""
    for name in names:
        spec = registry.spec(name)
        value = registry.get(name)
        is_int = spec.type == INT32
        ptype, fmt = (_PACK_INT32, "<i") if is_int else (_PACK_FLOAT, "<f")
        common = 0
        while common < min(len(last), len(name) - 1, 15) and last[common] == name[common]:
            common += 1
        rest = name[common:].encode("ascii")
        differs = with_defaults and value != spec.default
        out += bytes((ptype | (0x10 if differs else 0), ((len(rest) - 1) << 4) | common)) + rest
        out += struct.pack(fmt, int(value) if is_int else value)
        if differs:
            out += struct.pack(fmt, int(spec.default) if is_int else spec.default)
        last = name
    return bytes(out)


def vehicle_tree(registry, logs=None) -> VirtualTree:
    """The vehicle's FTP tree: ``@PARAM/param.pck`` (``?withdefaults=1`` for the defaults
    form) and, with a log store (`autopilot.mavlink.log_transfer`), ``log/`` with its files."""
    tree = VirtualTree()
    packs: dict = {}

    def pack(query):  # rebuilt only when a value changed (an open or a listing costs no pack)
        key = ("withdefaults=1" in query, tuple(registry.get(n) for n in registry.names))
        if key not in packs:
            packs.clear()
            packs[key] = param_pack(registry, key[0])
        return packs[key]
    tree.add_file("@PARAM/param.pck", pack)
    if logs is not None:
        def list_logs():
            return [(e.name, e.size) for e in logs.entries()]

        def open_log(name):
            for e in logs.entries():
                if e.name == name:
                    return VirtualFile(e.size, lambda off, n, i=e.id: logs.read(i, off, n))
            return None
        tree.add_dir("log", list_logs, open_log)
    return tree
