"""Log download: LOG_REQUEST_LIST / LOG_ENTRY / LOG_REQUEST_DATA / LOG_DATA / LOG_REQUEST_END /
LOG_ERASE (pure), as PX4's mavlink_log_handler answers them.

The machine never reads a file: it serves a *log store* the shell injects, any object with

* ``entries() -> [LogEntry]`` (id, name, size [bytes], time_utc [s since 1970, 0 unknown]),
  ids 0, 1, ... in order (PX4 numbers its logs from 0);
* ``read(id, offset, n) -> bytes`` (at most n bytes; fewer at the end of the file);
* ``erase() -> None`` (optional: without it LOG_ERASE does nothing).

`autopilot.logs.log_store.DirectoryLogStore` is the shell's store over a directory.

Behaviour (PX4's):

* LOG_REQUEST_LIST(start, end): LOG_ENTRY for ids start..min(end, last) with num_logs and
  last_log_num; with no logs one LOG_ENTRY with id 0, num_logs 0 (so a client stops waiting).
  Entries are sent from `poll`, :data:`ENTRIES_PER_POLL` at a time.
* LOG_REQUEST_DATA(id, ofs, count): LOG_DATA of up to 90 bytes from ofs, `count` bytes in all
  (0xFFFFFFFF: to the end), :data:`DATA_PER_POLL` packets per poll (at every 10 ms of
  simulation time: ~180 kB/s of simulation time); a request at or past the end gets one
  LOG_DATA with count 0. A request replaces the one in progress (a client re-asking for a
  gap). An unknown id is ignored, as PX4 does.
* LOG_REQUEST_END stops sending; LOG_ERASE erases through the store and stops.

The messages go to the link the request came from (``(link, msg)`` pairs from `poll`).
"""
from __future__ import annotations

from dataclasses import dataclass

from autopilot.mavlink.dialect import mavlink2 as M

__all__ = ["LogEntry", "LogTransfer", "LOG_DATA_LEN", "ENTRIES_PER_POLL", "DATA_PER_POLL"]

LOG_DATA_LEN = 90
ENTRIES_PER_POLL = 10
DATA_PER_POLL = 20


@dataclass(frozen=True)
class LogEntry:
    """One log: id (0, 1, ...), file name, size [bytes], time_utc [s since 1970, 0 unknown]."""

    id: int
    name: str
    size: int
    time_utc: int = 0


class LogTransfer:
    """The log protocol over an injected store (see the module docstring).

    Parameters
    ----------
    store : object with entries(), read(id, offset, n) and optionally erase()
    sysid : int
        Requests for another system are ignored.
    """

    def __init__(self, store, sysid: int):
        self.store = store
        self.sysid = sysid
        self._listing: list | None = None   # [link, next id, last id, entries]
        self._sending: list | None = None   # [link, id, offset, remaining, size]

    def handle(self, msg, link: int) -> list:
        """Immediate replies (none: everything streams from `poll`)."""
        if getattr(msg, "target_system", 0) not in (0, self.sysid):
            return []
        t = msg.get_type()
        if t == "LOG_REQUEST_LIST":
            entries = list(self.store.entries())
            self._sending = None
            if not entries:
                return [M.MAVLink_log_entry_message(0, 0, 0, 0, 0)]
            last = min(int(msg.end), len(entries) - 1)
            start = min(int(msg.start), last)
            self._listing = [link, start, last, entries]
        elif t == "LOG_REQUEST_DATA":
            entries = {e.id: e for e in self.store.entries()}
            e = entries.get(int(msg.id))
            if e is None:
                return []
            self._listing = None
            ofs = int(msg.ofs)
            remaining = max(0, min(int(msg.count), e.size - ofs))
            self._sending = [link, e.id, ofs, remaining, e.size]
        elif t == "LOG_REQUEST_END":
            self._listing = self._sending = None
        elif t == "LOG_ERASE":
            self._listing = self._sending = None
            erase = getattr(self.store, "erase", None)
            if erase is not None:
                erase()
        return []

    @property
    def busy(self) -> bool:
        return self._listing is not None or self._sending is not None

    def poll(self) -> list:
        """[(link, LOG_ENTRY or LOG_DATA)] due now."""
        out = []
        if self._listing is not None:
            link, nxt, last, entries = self._listing
            for _ in range(ENTRIES_PER_POLL):
                e = entries[nxt]
                out.append((link, M.MAVLink_log_entry_message(e.id, len(entries), entries[-1].id,
                                                              int(e.time_utc), int(e.size))))
                if nxt >= last:
                    self._listing = None
                    break
                nxt += 1
            if self._listing is not None:
                self._listing[1] = nxt
        if self._sending is not None:
            link, log_id, ofs, remaining, size = self._sending
            for _ in range(DATA_PER_POLL):
                n = min(LOG_DATA_LEN, remaining)
                data = bytes(self.store.read(log_id, ofs, n)) if n > 0 else b""
                out.append((link, M.MAVLink_log_data_message(log_id, ofs, len(data),
                                                             list(data.ljust(LOG_DATA_LEN, b"\0")))))
                ofs += len(data)
                remaining -= len(data)
                if len(data) < LOG_DATA_LEN or remaining <= 0:
                    self._sending = None
                    break
            if self._sending is not None:
                self._sending[2], self._sending[3] = ofs, remaining
        return out
