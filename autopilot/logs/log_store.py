"""The shell's side of the flight logs on disk: the files the logger writes (:class:`LogFile`,
:class:`DatedLogFiles`) and a directory's log files as the store that
`autopilot.mavlink.log_transfer.LogTransfer` (and the FTP ``log/`` directory) serve.

This module touches the disk, so the pure vehicle never imports it: a shell (the standalone
server, the flight-controller process) builds a :class:`DirectoryLogStore` and hands it to
``Vehicle.attach_shell(log_store=...)``, and `attach_flight_logs` gives the logger its files.

Why a writer thread: the loop must never wait on the disk nor die of it. A :class:`LogFile`
takes the logger's bytes into a bounded queue (``write`` and ``flush`` never block, never
raise) and its own thread hands them to the operating system. A write error (ENOSPC, EFBIG,
EIO) leaves the file :attr:`LogFile.error` set and the bytes pending (retried every
RETRY_S; past MAX_PENDING_BYTES new bytes are dropped and counted), so the logger reports it
once (STATUSTEXT and the SYS_STATUS logging bit) and the vehicle flies on. A log file
removed under the vehicle (its folder deleted) is noticed within CHECK_S and restored from the
still-open descriptor, so nothing is lost.
"""
from __future__ import annotations

import atexit
import calendar
import errno
import os
import threading
import time
import weakref
from collections import deque
from pathlib import Path

from autopilot.logs.logger import FlightLogger
from autopilot.mavlink.log_transfer import LogEntry

__all__ = ["DirectoryLogStore", "opened_utc", "LOG_SUFFIXES", "LogFile", "DatedLogFiles", "attach_flight_logs"]

MAX_PENDING_BYTES = 16 << 20
"""Most bytes a log file holds in memory while its disk does not take them [bytes] (about a
minute of a QP_LOG_FULL = 0 flight)."""
CHECK_S = 0.1
"""Wall time between checks that a log file is still where it was opened [s]."""
RETRY_S = 1.0
"""Wall time between retries of a write that failed [s]."""
_OPEN_FLAGS = os.O_RDWR | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)

LOG_SUFFIXES = (".ulg", ".tlog", ".bin", ".log")
"""Files listed as logs."""


def opened_utc(path: Path, mtime: float) -> int:
    """When the log at `path` opened [s since 1970, UTC]: from PX4's ``YYYY-MM-DD/HH_MM_SS``
    name (`DatedLogFiles`), as PX4's LOG_ENTRY time_utc; other files: `mtime`, their
    modification time [s]."""
    stem = path.stem.split("_")
    try:
        stamp = time.strptime(f"{path.parent.name} {'_'.join(stem[:3])}", "%Y-%m-%d %H_%M_%S")
    except ValueError:
        return int(mtime)
    return calendar.timegm(stamp)


class DirectoryLogStore:
    """Log files of one directory (and its sub-directories, as PX4's log/<date>/ layout), oldest
    first, ids 0, 1, ...; the listing is re-read when it is older than `max_age_s` so new logs
    appear (a flood of LOG_REQUEST_DATA or FTP opens walks the folder at most once per
    `max_age_s`, not once per request). Reads keep the last file open (a download's 20 reads a
    boundary cost no open each).

    Parameters
    ----------
    root : path
    erasable : bool
        LOG_ERASE deletes the files (off by default: a simulation's logs are worth keeping).
    max_age_s : float
        Wall seconds a listing is reused.
    clock : callable
        Monotonic wall time [s].
    """

    def __init__(self, root, erasable: bool = False, max_age_s: float = 0.5, clock=time.monotonic):
        self.root = Path(root)
        self.erasable = erasable
        self.max_age_s = max_age_s
        self.clock = clock
        self._paths: list[Path] = []
        self._listed: list[LogEntry] | None = None
        self._listed_at = -float("inf")
        self._open: tuple | None = None  # (path, file object)

    def entries(self) -> list[LogEntry]:
        now = self.clock()
        if self._listed is None or now - self._listed_at >= self.max_age_s:
            self._listed, self._listed_at = self._walk(), now
        return list(self._listed)

    def _walk(self) -> list[LogEntry]:
        found = []
        if self.root.is_dir():
            for dirpath, _dirs, names in os.walk(self.root):
                for n in names:
                    p = Path(dirpath) / n
                    if p.suffix.lower() not in LOG_SUFFIXES:
                        continue
                    try:  # a file removed while listed is not listed
                        st = p.stat()
                    except OSError:
                        continue
                    found.append((opened_utc(p, st.st_mtime), str(p), p, st.st_size))
        found.sort(key=lambda f: f[:2])
        self._paths = [f[2] for f in found]
        return [LogEntry(i, p.name, size, opened) for i, (opened, _s, p, size) in enumerate(found)]

    def read(self, log_id: int, offset: int, n: int) -> bytes:
        if not self._paths:
            self.entries()
        if not 0 <= log_id < len(self._paths):
            return b""
        path = self._paths[log_id]
        try:
            if self._open is None or self._open[0] != path:
                self._close()
                self._open = (path, open(path, "rb"))
            f = self._open[1]
            f.seek(offset)
            return f.read(n)
        except OSError:  # removed meanwhile: an empty read ends the transfer
            self._close()
            return b""

    def _close(self) -> None:
        if self._open is not None:
            self._open[1].close()
            self._open = None

    def erase(self) -> None:
        if not self.erasable:
            return
        self._close()
        for p in self._paths:
            p.unlink(missing_ok=True)
        self._paths = []
        self._listed = None


_OPEN_FILES: weakref.WeakSet = weakref.WeakSet()


@atexit.register
def _finish_open_files(timeout: float = 5.0) -> None:
    """At interpreter exit: every log file closed and its bytes handed to the OS (at most
    `timeout` [s] in all; the writers are daemon threads, so a hung disk cannot hold the exit)."""
    end = time.monotonic() + timeout
    for f in list(_OPEN_FILES):
        f.close()
        f.wait(max(0.0, end - time.monotonic()))


class LogFile:
    """One log file written by its own thread: :meth:`write` and :meth:`flush` queue and return.

    Parameters
    ----------
    path : path
        Created (it must not exist); its folder must exist.
    max_pending : int
        Most bytes waiting for the disk [bytes]; what comes past it is dropped and counted.

    The logger reads :attr:`error` (the failing write's reason, None while the disk takes the
    bytes), :attr:`restored` (times the file was put back after being removed) and
    :attr:`dropped_bytes`.
    """

    def __init__(self, path, max_pending: int = MAX_PENDING_BYTES):
        self.path = Path(path)
        self.max_pending = int(max_pending)
        self._fd = os.open(self.path, _OPEN_FLAGS, 0o644)
        self._identity = _identity(os.fstat(self._fd))
        self._chunks: deque[bytes] = deque()
        self._pending = 0
        self._wake = threading.Condition()
        self._flush_asked = self._closing = False
        self.write_error: str | None = None
        """Why the last write failed (None: the disk takes the bytes)."""
        self.place_error: str | None = None
        """Why a removed file could not be put back (None: it is in place)."""
        self.restored = 0
        self.dropped_bytes = 0
        self.written_bytes = 0
        self._thread = threading.Thread(target=self._run, name=f"log writer {self.path.name}", daemon=True)
        self._thread.start()
        _OPEN_FILES.add(self)

    # -- the logger's side (never blocks on the disk, never raises) --------------------------
    def write(self, data) -> int:
        n = len(data)
        with self._wake:
            if self._closing or self._pending + n > self.max_pending:
                self.dropped_bytes += n
                return n
            self._chunks.append(bytes(data))
            self._pending += n
        return n

    def flush(self) -> None:
        with self._wake:
            self._flush_asked = True
            self._wake.notify()

    def close(self) -> None:
        """The pending bytes are written and the file closed by the thread (returns at once)."""
        with self._wake:
            self._closing = True
            self._wake.notify()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait for a closed file's thread to finish; True if it did."""
        self._thread.join(timeout)
        return not self._thread.is_alive()

    @property
    def error(self) -> str | None:
        """What keeps this file from holding the log (None: healthy)."""
        return self.write_error or self.place_error

    @property
    def pending(self) -> int:
        """Bytes not yet handed to the operating system [bytes]."""
        return self._pending

    # -- the writer thread --------------------------------------------------------------------
    def _run(self) -> None:
        next_check = time.monotonic() + CHECK_S
        failed_at = -RETRY_S
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._flush_asked or self._closing, timeout=CHECK_S)
                self._flush_asked = False
                closing = self._closing
            now = time.monotonic()
            if now >= next_check:
                next_check = now + CHECK_S
                self._check_in_place()
            if self.write_error is None or now - failed_at >= RETRY_S or closing:
                if not self._drain():
                    failed_at = now
            if closing:
                break
        try:
            os.close(self._fd)
        except OSError:
            pass

    def _drain(self) -> bool:
        """Hand the queued chunks to the OS; False on a write error (the rest stays queued)."""
        while self._chunks:
            chunk = memoryview(self._chunks[0])
            try:
                while len(chunk):
                    n = os.write(self._fd, chunk)
                    chunk = chunk[n:]
                    self.written_bytes += n
                    with self._wake:
                        self._pending -= n
            except OSError as e:
                self._chunks[0] = bytes(chunk)  # the unwritten tail, at the head of the queue
                self.write_error = os.strerror(e.errno) if e.errno else str(e)
                return False
            with self._wake:
                self._chunks.popleft()
        self.write_error = None
        return True

    def _check_in_place(self) -> None:
        """A file no longer at its path (its folder removed) is put back from the open descriptor."""
        try:
            here = _identity(os.stat(self.path))
        except OSError:
            here = None
        if here == self._identity:
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, _OPEN_FLAGS, 0o644)
        except OSError as e:
            self.place_error = f"log file removed, cannot restore it ({os.strerror(e.errno or errno.EIO)})"
            return
        offset, size = 0, os.fstat(self._fd).st_size
        try:
            while offset < size:
                block = os.pread(self._fd, min(1 << 20, size - offset), offset)
                if not block:
                    break
                offset += os.write(fd, block)
        except OSError as e:  # the old descriptor stays: tried again at the next check
            self.place_error = f"log file removed, restoring it failed ({os.strerror(e.errno or errno.EIO)})"
            os.close(fd)
            self.path.unlink(missing_ok=True)
            return
        self.place_error = None
        os.close(self._fd)
        self._fd = fd
        self._identity = _identity(os.fstat(fd))
        self.restored += 1


def _identity(st) -> tuple[int, int]:
    return st.st_dev, st.st_ino


class DatedLogFiles:
    """Opens the files of one flight log in PX4's layout: ``ROOT/YYYY-MM-DD/HH_MM_SS.ulg`` and
    ``.tlog``, named from the wall clock (UTC) at the moment the log opens (a name taken adds
    ``_1``, ``_2``, ...). The `autopilot.logs.logger.FlightLogger` ``open_pair``.

    Parameters
    ----------
    root : path
        Created when the first log opens.
    clock : callable
        Unix time [s] (time.time).

    Opening raises OSError (the folder cannot be made, the disk is full): the logger reports it.
    """

    def __init__(self, root, clock=time.time):
        self.root = Path(root)
        self.clock = clock
        self.pairs: list[tuple[Path, Path]] = []
        """(ulg, tlog) paths of every log opened, oldest first."""
        self.files: list[LogFile] = []
        """The log files not yet waited for (`wait`)."""

    def __call__(self, _t_s: float = 0.0):
        stamp = time.gmtime(self.clock())
        folder = self.root / time.strftime("%Y-%m-%d", stamp)
        folder.mkdir(parents=True, exist_ok=True)
        stem = time.strftime("%H_%M_%S", stamp)
        name, i = stem, 0
        while (folder / f"{name}.ulg").exists() or (folder / f"{name}.tlog").exists():
            i += 1
            name = f"{stem}_{i}"
        ulg, tlog = folder / f"{name}.ulg", folder / f"{name}.tlog"
        first = LogFile(ulg)
        try:
            second = LogFile(tlog)
        except OSError:
            first.close()
            raise
        self.files.extend((first, second))
        self.pairs.append((ulg, tlog))
        return first, second

    def wait(self, timeout: float = 5.0) -> bool:
        """Wait (at most `timeout` [s] in all) for the closed files' bytes to reach the OS, as a
        shell does before it exits (the writers are daemon threads); True if all did."""
        end = time.monotonic() + timeout
        done = all(f.wait(max(0.0, end - time.monotonic())) for f in self.files if f._closing)
        self.files = [f for f in self.files if not f._closing]
        return done


def attach_flight_logs(vehicle, endpoint, root, boot_unix_s: float, truth_in_rows: bool = True) -> FlightLogger:
    """A `FlightLogger` writing the vehicle's logs into `root` (`DatedLogFiles`, as its
    ``files``), tapping the endpoint's frames. The shell also serves `root` as the vehicle's
    log store (``Vehicle.attach_shell(log_store=DirectoryLogStore(root))``: LOG_ENTRY, FTP
    ``log/``), so the logs appear in the LOG_ENTRY list as PX4's do.

    Parameters
    ----------
    vehicle : autopilot.vehicle.vehicle.Vehicle
    endpoint : autopilot.shells.mavlink_endpoint.MavlinkEndpoint
    root : path
    boot_unix_s : float
        Unix time at simulation time 0 [s] (the tlog's dates).
    truth_in_rows : bool
        False for the split vehicle (ground truth from `FlightLogger.truth`).
    """
    files = DatedLogFiles(root)
    o = vehicle.origin
    logger = FlightLogger(files, vehicle.params, boot_unix_us=int(boot_unix_s * 1e6),
                          origin=(o.lat_deg, o.lon_deg, o.alt_m), info={"sys_uuid": f"quadpilot-{vehicle.sysid}"},
                          truth_in_rows=truth_in_rows)
    if vehicle.world is not None:  # the one-process SITL knows its plant's world now; the split shell at the handshake
        logger.info["sim_world"] = vehicle.world.to_json()
    logger.files = files
    endpoint.tap = logger.tap
    vehicle.commander.logging_healthy = logger.healthy  # SYS_STATUS's logging bit from the first message
    return logger
