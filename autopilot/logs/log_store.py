"""The shell's side of log download: a directory's log files as the store that
`autopilot.mavlink.log_transfer.LogTransfer` (and the FTP ``log/`` directory) serve.

This module reads the disk, so the pure vehicle never imports it: a shell (the standalone
server, the flight-controller process) builds a :class:`DirectoryLogStore` and hands it to
``Vehicle.attach_shell(log_store=...)``.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

from autopilot.logs.logger import FlightLogger
from autopilot.mavlink.log_transfer import LogEntry

__all__ = ["DirectoryLogStore", "LOG_SUFFIXES", "DatedLogFiles", "attach_flight_logs"]

LOG_SUFFIXES = (".ulg", ".tlog", ".bin", ".log")
"""Files listed as logs."""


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
        files = []
        if self.root.is_dir():
            for dirpath, _dirs, names in os.walk(self.root):
                for n in names:
                    p = Path(dirpath) / n
                    if p.suffix.lower() in LOG_SUFFIXES and p.is_file():
                        files.append(p)
        stats = {}
        for p in files:
            try:
                stats[p] = p.stat()
            except OSError:  # removed meanwhile
                pass
        files = sorted(stats, key=lambda p: (stats[p].st_mtime, str(p)))
        self._paths = files
        return [LogEntry(i, p.name, stats[p].st_size, int(stats[p].st_mtime)) for i, p in enumerate(files)]

    def read(self, log_id: int, offset: int, n: int) -> bytes:
        if not self._paths:
            self.entries()
        if not 0 <= log_id < len(self._paths):
            return b""
        path = self._paths[log_id]
        if self._open is None or self._open[0] != path:
            self._close()
            self._open = (path, open(path, "rb"))
        f = self._open[1]
        f.seek(offset)
        return f.read(n)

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
    """

    def __init__(self, root, clock=time.time):
        self.root = Path(root)
        self.clock = clock
        self.pairs: list[tuple[Path, Path]] = []
        """(ulg, tlog) paths of every log opened, oldest first."""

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
        files = (open(ulg, "xb"), open(tlog, "xb"))
        self.pairs.append((ulg, tlog))
        return files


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
    logger.files = files
    endpoint.tap = logger.tap
    return logger
