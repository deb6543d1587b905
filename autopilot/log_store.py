"""The shell's side of log download: a directory's log files as the store that
`autopilot.mavlink.log_transfer.LogTransfer` (and the FTP ``log/`` directory) serve.

This module reads the disk, so the pure vehicle never imports it: a shell (the standalone
server, the flight-controller process) builds a :class:`DirectoryLogStore` and hands it to
``Vehicle.attach_shell(log_store=...)``.
"""
from __future__ import annotations

import os
from pathlib import Path

from autopilot.mavlink.log_transfer import LogEntry

__all__ = ["DirectoryLogStore", "LOG_SUFFIXES"]

LOG_SUFFIXES = (".ulg", ".tlog", ".bin", ".log")
"""Files listed as logs."""


class DirectoryLogStore:
    """Log files of one directory (and its sub-directories, as PX4's log/<date>/ layout), oldest
    first, ids 0, 1, ...; the listing is re-read on each entries() call so new logs appear.

    Parameters
    ----------
    root : path
    erasable : bool
        LOG_ERASE deletes the files (off by default: a simulation's logs are worth keeping).
    """

    def __init__(self, root, erasable: bool = False):
        self.root = Path(root)
        self.erasable = erasable
        self._paths: list[Path] = []

    def entries(self) -> list[LogEntry]:
        files = []
        if self.root.is_dir():
            for dirpath, _dirs, names in os.walk(self.root):
                for n in names:
                    p = Path(dirpath) / n
                    if p.suffix.lower() in LOG_SUFFIXES and p.is_file():
                        files.append(p)
        files.sort(key=lambda p: (p.stat().st_mtime, str(p)))
        self._paths = files
        return [LogEntry(i, p.name, p.stat().st_size, int(p.stat().st_mtime)) for i, p in enumerate(files)]

    def read(self, log_id: int, offset: int, n: int) -> bytes:
        if not self._paths:
            self.entries()
        if not 0 <= log_id < len(self._paths):
            return b""
        with open(self._paths[log_id], "rb") as f:
            f.seek(offset)
            return f.read(n)

    def erase(self) -> None:
        if not self.erasable:
            return
        for p in self._paths:
            p.unlink(missing_ok=True)
        self._paths = []
