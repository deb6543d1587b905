"""MAVLink telemetry logs (.tlog) in pymavlink's own format (pure: times are the caller's).

A .tlog is the raw MAVLink frames of a link, each behind an 8-byte big-endian timestamp in
microseconds; the two lowest bits of the timestamp carry the link number (0..3). That is what
pymavlink writes when a connection logs (``mavutil.mavfile.recv_msg``: ``usec = int(time.time()
* 1.0e6) & ~3``, then ``struct.pack('>Q', usec) + msg.get_msgbuf()``) and what
``mavutil.mavlogfile``, ``mavlogdump.py``, MAVProxy, MAVExplorer and QGroundControl read (the
low bits come back as ``msg._link``).

Why not pymavlink's writer itself: its only timestamped path is inside ``recv_msg``, stamping a
*received* message with the wall clock; the vehicle needs both directions and simulation time
(or a wall-clock epoch it chooses). So :class:`TlogWriter` writes exactly that record, from the
frame's bytes, with the time it is given; the tests read the files back with pymavlink's reader
and ``mavlogdump.py``.

Flushing: like :class:`autopilot.logs.ulog.ULogWriter`, records collect in memory and go to the file
(and its ``flush()``) when the log time has advanced ``flush_interval_us`` (100 ms) since the
last flush, so a SIGKILL loses less than 100 ms of traffic.
"""
from __future__ import annotations

import math
import struct
from typing import BinaryIO

__all__ = ["TlogWriter", "tlog_record"]

_STAMP = struct.Struct(">Q")


def tlog_record(frame: bytes, time_us: int, link: int = 0) -> bytes:
    """One .tlog record: the timestamp [us] with `link` in its two low bits, then the frame."""
    if not 0 <= link <= 3:
        raise ValueError(f"link {link}: a .tlog carries links 0..3 in the timestamp's low bits")
    return _STAMP.pack((int(time_us) & ~3) | link) + bytes(frame)


class TlogWriter:
    """Streams MAVLink frames of up to four links, both directions, into one .tlog file object.

    Parameters
    ----------
    file : binary file object
        Written with ``write`` and ``flush``; not closed here.
    epoch_us : int
        Added to every time given [us]: 0 keeps simulation time; the Unix time of boot gives
        dated records as a ground station writes them.
    flush_interval_us : int
        Flush when the log time has advanced this much since the last flush [us].
    """

    def __init__(self, file: BinaryIO, epoch_us: int = 0, flush_interval_us: int = 100_000):
        self.file = file
        self.epoch_us = int(epoch_us)
        self.flush_interval_us = int(flush_interval_us)
        self._buf = bytearray()
        self._flushed_at_us = -math.inf
        self._last_us = 0
        self.frames = 0
        """Frames written so far."""

    def write(self, frame: bytes, time_us: int, link: int = 0) -> None:
        """One raw MAVLink frame (v1 or v2, as it went over the wire) at `time_us` [us]."""
        t = self.epoch_us + int(time_us)
        if not 0 <= link <= 3:
            raise ValueError(f"link {link}: a .tlog carries links 0..3 in the timestamp's low bits")
        buf = self._buf
        buf += _STAMP.pack((t & ~3) | link)
        buf += frame
        self.frames += 1
        if t > self._last_us:
            self._last_us = t
        if t - self._flushed_at_us >= self.flush_interval_us:
            self.flush()

    def write_message(self, msg, time_us: int, link: int = 0) -> None:
        """A pymavlink message that was packed (sent or received): its ``get_msgbuf()``."""
        self.write(msg.get_msgbuf(), time_us, link)

    def flush(self) -> None:
        """Hand the pending records to the file and flush it."""
        if self._buf:
            self.file.write(self._buf)
            self._buf = bytearray()
        self.file.flush()
        self._flushed_at_us = self._last_us

    def close(self) -> None:
        """Flush; the file object stays open."""
        self.flush()

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
