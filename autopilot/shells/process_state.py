"""Whether a process is stopped by a signal (Linux /proc; stdlib only, so the launcher's light
start-up can import it)."""
from __future__ import annotations

__all__ = ["process_stopped"]


def process_stopped(pid: int) -> bool:
    """Process `pid` is stopped by a signal (SIGSTOP, SIGTSTP: state T in /proc/<pid>/stat) or
    traced (t); False where /proc cannot tell (not Linux, the process gone)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return False
    return stat[stat.rfind(b")") + 2:][:1] in (b"T", b"t")
