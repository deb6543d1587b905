"""MAVLink FTP (FILE_TRANSFER_PROTOCOL, id 110) over a virtual file tree (pure).

The protocol machine of https://mavlink.io/en/services/ftp.html: each request is the 251-byte
payload ``seq u16, session u8, opcode u8, size u8, req_opcode u8, burst_complete u8, pad u8,
offset u32, data[239]``; each reply carries ``seq + 1``, the request's opcode in req_opcode,
ACK (128) or NAK (129), and for a NAK the error code in data[0] (and errno in data[1] for
FailErrno).

Served: ListDirectory (3), OpenFileRO (4), ReadFile (5), BurstReadFile (15),
TerminateSession (1), ResetSessions (2), CalcFileCRC32 (14), and for the tree's *writable*
files only (``@PARAM/param.pck``: a parameter upload, never a disk) CreateFile (6) / OpenFileWO
(11), WriteFile (7) and the TerminateSession that completes the upload. Every other write
(CreateFile or OpenFileWO of another path, RemoveFile, CreateDirectory, RemoveDirectory,
TruncateFile, Rename) is NAKed FileProtected; any other opcode (ListDirectoryWithTime too)
UnknownCommand. A provider's refusal (a ValueError: a malformed pack, a refused parameter, a
bad query) is NAK FailErrno with errno EINVAL, as PX4, its reason a STATUSTEXT to the sender.
Every NAK is counted by error code (`FtpServer.nak_counts`).

Uploads: a writer (``open_write() -> write(offset, data), finish()``) takes WriteFile data in
order (a retry of bytes it has is absorbed) and is finished by TerminateSession: ACK when the
writer accepts the whole file, NAK FailErrno EINVAL when not; the session closes either way.
A retried TerminateSession (its reply lost) gets the same reply again. ResetSessions drops an
unfinished upload (nothing of it is applied). ReadFile / BurstReadFile on an upload session:
NAK FailErrno EIO (PX4); WriteFile on a read session: FileProtected.

Sessions: the reply echoes the request's session id, and OpenFileRO opens the session the
client named. PX4 hands out session 0 and MAVSDK and QGC use whatever the ACK says, so they
work either way; MAVProxy (1.8.7x) picks its own session ids and routes replies by them, so
echoing is what lets it work at all. Up to :data:`MAX_SESSIONS` sessions are open at once
(more: NoSessionsAvailable). Re-opening an open session id replaces it (a client that
restarted), the same path again is answered as the first open (a retry).

Idle sessions (PX4's ``MavlinkFTP::send``): when no request has come for
:data:`SESSION_TIMEOUT_S` (30 s) every open session is closed, an unfinished upload dropped
(nothing of it applied: a STATUSTEXT says so), its burst cancelled, counted
(`FtpServer.sessions_timed_out`); a later WriteFile or ReadFile on it is NAKed InvalidSession. As every link to
the outside, the peer counts as gone only when the timeout passed on both the simulation and
the wall clock (`handle` and `poll` take both; PX4 runs it on its one clock). Like PX4 the
activity is the server's, not a session's: any request keeps every session open.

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

import errno
import struct
import zlib
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from autopilot.mavlink.component_metadata import metadata_files
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.mavlink.dialect import statustext
from autopilot.mavlink.param_ftp import ParamUpload, registry_pack

__all__ = ["FtpServer", "VirtualFile", "VirtualTree", "Header", "parse_payload", "build_payload",
           "OP", "ERR", "MAX_DATA", "MAX_SESSIONS", "BURST_PACKETS", "vehicle_tree", "BYTES_PER_POLL",
           "PACKETS_PER_POLL", "MAX_JOBS", "SESSION_TIMEOUT_S"]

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
MAX_NOTICES = 8
"""STATUSTEXTs of refusals kept for the next `handle` (older ones dropped)."""
MAX_TERMINATED = 8
"""Replies to upload TerminateSessions kept for retries."""
SESSION_TIMEOUT_S = 30.0
"""Time without a request after which the open sessions are closed [s, of simulation time and of
wall-clock time both] (PX4's 30 s in MavlinkFTP::send)."""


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
        self._writers: dict[str, Callable] = {}

    def add_writable(self, path: str, open_write: Callable) -> None:
        """Let `path` (a file added with `add_file`, or not) be uploaded: ``open_write()`` returns
        a writer with ``write(offset, data)`` and ``finish()`` (both raise ValueError to refuse)."""
        self._writers[self.normalise(path)[0]] = open_write

    def open_write(self, path: str):
        """A new writer for `path` (the query is ignored), or None if it is not writable."""
        make = self._writers.get(self.normalise(path)[0])
        return None if make is None else make()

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
    file: VirtualFile | None
    writer: object = None
    """The upload's writer (None: a read session)."""
    refused: bool = False
    """The writer refused a write (its reason was sent then)."""
    owner: tuple | None = None
    """An upload's sender (system, component): only it may write and terminate."""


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
        self.nak_counts: Counter = Counter()
        """NAKs sent, by error code (ERR)."""
        self.uploads_done = 0
        self.uploads_refused = 0
        self.notices: list[str] = []
        """Reasons of refusals not yet sent as STATUSTEXT (`handle` sends and clears them)."""
        self._terminated: dict[tuple, Header] = {}
        self.sessions_timed_out = 0
        """Sessions closed for want of a request (SESSION_TIMEOUT_S)."""
        self._last_request: tuple[float, float] | None = None
        """(simulation, wall-clock) time [s] of the latest request."""

    def handle(self, msg, link: int = 0, t_sim: float | None = None, t_wall: float | None = None) -> list:
        """Immediate replies (FILE_TRANSFER_PROTOCOL messages to the sender) to one request;
        a CRC or a burst is queued and answered from `poll`, on `link`. `t_sim`, `t_wall` [s]:
        when it came (the idle sessions' timeout; without them, sessions never time out)."""
        if msg.target_system not in (0, self.sysid):
            return []
        if t_sim is not None and t_wall is not None:
            self._last_request = (t_sim, t_wall)
        req = parse_payload(msg.payload)
        to = (msg.get_srcSystem(), msg.get_srcComponent())
        out = [_message(to, h) for h in self._answer(req, link, to)]
        out.extend(statustext(M.MAV_SEVERITY_WARNING, text) for text in self.notices)
        self.notices.clear()
        return out

    @property
    def busy(self) -> bool:
        """Jobs to advance or sessions open (`poll` has work)."""
        return bool(self.jobs or self.sessions)

    def poll(self, t_sim: float | None = None, t_wall: float | None = None) -> list:
        """[(link, FILE_TRANSFER_PROTOCOL)] of the jobs, advanced by at most BYTES_PER_POLL bytes
        read and PACKETS_PER_POLL burst packets; at `t_sim`, `t_wall` [s], the idle sessions
        closed first (a dropped upload: a STATUSTEXT, link None: to every link)."""
        out = []
        if self._idle(t_sim, t_wall):
            n = len(self.sessions)
            uploads = sum(s.writer is not None for s in self.sessions.values())
            self.sessions.clear()
            self.jobs = [j for j in self.jobs if j.req.opcode != OP.BURST_READ_FILE]
            self.sessions_timed_out += n
            if uploads:   # what the user lost (an idle read session is closed silently, as PX4's)
                what = "upload" if uploads == 1 else f"{uploads} uploads"
                out.append((None, statustext(M.MAV_SEVERITY_WARNING,
                                             f"FTP: idle {SESSION_TIMEOUT_S:.0f} s, {what} dropped, nothing set")))
        out.extend((job.link, _message(job.to, h)) for job, h in self._advance(BYTES_PER_POLL, PACKETS_PER_POLL))
        return out

    def _idle(self, t_sim: float | None, t_wall: float | None) -> bool:
        """Sessions open and no request for SESSION_TIMEOUT_S on both clocks."""
        if not self.sessions or self._last_request is None or t_sim is None or t_wall is None:
            return False
        sim0, wall0 = self._last_request
        return t_sim - sim0 > SESSION_TIMEOUT_S and t_wall - wall0 > SESSION_TIMEOUT_S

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
                return [self._terminate(req, to)]
            if op in (OP.CREATE_FILE, OP.OPEN_FILE_WO):
                return [self._open_write(req, to)]
            if op == OP.WRITE_FILE:
                return [self._write(req, to)]
            if op == OP.RESET_SESSIONS:
                self.sessions.clear()
                self.jobs = [j for j in self.jobs if j.req.opcode != OP.BURST_READ_FILE]
                return [self._ack(req)]
            if op == OP.CALC_FILE_CRC32:
                return self._queue_crc(req, link, to)
            if op in WRITE_OPS:  # those of paths on disk: there are none here
                return [self._nak(req, ERR.FILE_PROTECTED)]
            return [self._nak(req, ERR.UNKNOWN_COMMAND)]
        except ValueError as e:  # a provider's refusal, with its reason
            self._notice(str(e))
            return [self._nak_errno(req, errno.EINVAL)]
        except Exception:  # noqa: BLE001 - a provider's failure is a NAK, never a dead vehicle
            return [self._nak(req, ERR.FAIL)]

    # -- uploads ------------------------------------------------------------------------------
    def _notice(self, text: str) -> None:
        self.notices = (self.notices + [text])[-MAX_NOTICES:]

    def _open_write(self, req: Header, to) -> Header:
        path = self._path(req)
        s = self.sessions.get(req.session)
        if s is not None and s.writer is not None and s.path == path and s.writer.empty and s.owner == to:
            return self._ack(req, struct.pack("<I", 0), offset=0)   # a retried open
        if s is None and len(self.sessions) >= MAX_SESSIONS:
            return self._nak(req, ERR.NO_SESSIONS_AVAILABLE)
        writer = self.tree.open_write(path)
        if writer is None:
            return self._nak(req, ERR.FILE_PROTECTED)
        self._cancel(req.session)
        self.sessions[req.session] = _Session(path, None, writer, owner=to)
        return self._ack(req, struct.pack("<I", 0), offset=0)

    def _write(self, req: Header, to) -> Header:
        s = self.sessions.get(req.session)
        if s is None or (s.writer is not None and s.owner != to):   # an upload is its sender's
            return self._nak(req, ERR.INVALID_SESSION)
        if s.writer is None:
            return self._nak(req, ERR.FILE_PROTECTED)
        try:
            s.writer.write(req.offset, req.data)
        except ValueError as e:
            if not s.refused:
                self._notice(f"{s.path} upload refused, nothing set: {e}")
            s.refused = True
            return self._nak_errno(req, errno.EINVAL)
        return self._ack(req, struct.pack("<I", len(req.data)))

    def _terminate(self, req: Header, to) -> Header:
        s = self.sessions.get(req.session)
        if s is not None and s.writer is not None and s.owner != to:
            s = None                                  # another client's upload: left alone
        else:
            self._cancel(req.session)
            self.sessions.pop(req.session, None)
        if s is None:
            done = self._terminated.get((to, req.session))
            if done is not None and done.seq == (req.seq + 1) & 0xFFFF:
                return done                                  # the reply was lost: say it again
            return self._nak(req, ERR.INVALID_SESSION)
        if s.writer is None:
            return self._ack(req)
        try:
            s.writer.finish()
            reply = self._ack(req)
            self.uploads_done += 1
        except ValueError as e:
            if not s.refused:
                self._notice(f"{s.path} upload refused, nothing set: {e}")
            reply = self._nak_errno(req, errno.EINVAL)
            self.uploads_refused += 1
        self._terminated[(to, req.session)] = reply
        while len(self._terminated) > MAX_TERMINATED:
            del self._terminated[next(iter(self._terminated))]
        return reply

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
        if s.writer is not None:
            return [self._nak_errno(req, errno.EIO)]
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

    def _reply(self, req: Header, opcode: int, data: bytes = b"", offset: int | None = None, seq_add: int = 1,
               burst_complete: int = 0) -> Header:
        if opcode == OP.NAK:
            self.nak_counts[data[0]] += 1
        return Header((req.seq + seq_add) & 0xFFFF, req.session, opcode, len(data), req.opcode, burst_complete,
                      req.offset if offset is None else offset, data)

    def _ack(self, req: Header, data: bytes = b"", **kw) -> Header:
        return self._reply(req, OP.ACK, data, **kw)

    def _nak(self, req: Header, err: int, **kw) -> Header:
        return self._reply(req, OP.NAK, bytes((err,)), **kw)

    def _nak_errno(self, req: Header, code: int) -> Header:
        return self._reply(req, OP.NAK, bytes((ERR.FAIL_ERRNO, code)))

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
        if s is not None and s.writer is None and s.path == path:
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
        if s.writer is not None:
            return self._nak_errno(req, errno.EIO)
        if req.offset >= s.file.size:
            return self._nak(req, ERR.EOF)
        n = req.size if 0 < req.size <= MAX_DATA else MAX_DATA
        return self._ack(req, bytes(s.file.read(req.offset, min(n, s.file.size - req.offset))))


def vehicle_tree(registry, logs=None, announce=None) -> VirtualTree:
    """The vehicle's FTP tree: ``@PARAM/param.pck`` (`autopilot.mavlink.param_ftp`: downloads
    with PX4's ``?withdefaults=1&start=N&count=N``, uploads that set parameters; `announce(names)`
    hears what an upload changed) and, with a log store (`autopilot.mavlink.log_transfer`),
    ``log/`` with its files; ``etc/extras/`` holds the component metadata files a ground station
    decodes events with (`autopilot.mavlink.component_metadata`)."""
    tree = VirtualTree()
    for path, data in metadata_files().items():
        tree.add_file(path, lambda query, data=data: data)
    packs: dict = {}

    def pack(query):  # rebuilt only when a value changed (an open or a listing costs no pack)
        key = (query, tuple(registry.get(n) for n in registry.names))
        if key not in packs:
            packs.clear()
            packs[key] = registry_pack(registry, query)
        return packs[key]
    tree.add_file("@PARAM/param.pck", pack)
    tree.add_writable("@PARAM/param.pck", lambda: ParamUpload(registry, announce))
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
