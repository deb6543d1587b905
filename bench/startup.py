"""Start-up: `gcs --help`, `sitl up --help` and `sitl up` to its first HEARTBEAT, wall seconds.

    python bench/startup.py                      # this tree, 5 rounds, medians
    python bench/startup.py --against /work/main # and another tree, side by side, in turns

Each figure is a fresh interpreter (``python -m ...``, PYTHONPATH the tree), so it includes
Python's own start-up (~0.05 s), the imports and whatever runs before the first output. The
HEARTBEAT figure starts `sitl up` (vehicle mode, lockstep at 1x, no logs, free ports) and
times the first MAVLink 2 HEARTBEAT on its GCS link (a UDP socket bound where it sends), then
stops it with SIGINT. With ``--against`` the trees run in turns, so a swing of the host's load
hits both alike. Goals (issue 23): `gcs --help` <= 0.5 s, first HEARTBEAT <= 2 s.

Next to each wall time the CPU seconds spent on its path (user + system; for the HEARTBEAT
the launcher's and the autopilot's, read from /proc when it arrives: the plant starts beside
them): on a loaded host the wall time grows with the load, the CPU time much less, so it says
what a quiet host would show.
"""
from __future__ import annotations

import argparse
import os
import resource
import signal
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

from quadwire.transport import free_port_pair

HERE = Path(__file__).resolve().parent.parent


def _env(tree: Path) -> dict:
    return dict(os.environ, PYTHONPATH=str(tree), PYTHONUNBUFFERED="1")


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def time_help(tree: Path, module: str, *argv: str) -> tuple[float, float]:
    """(wall, CPU) seconds of ``python -m module argv --help``."""
    c0, t0 = _children_cpu(), time.perf_counter()
    subprocess.run([sys.executable, "-m", module, *argv, "--help"], env=_env(tree), cwd=tree,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0, _children_cpu() - c0


_TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")


def _path_cpu(pid: int) -> float:
    """User + system CPU seconds now of the launcher `pid` and of its descendants but the plant
    (/proc): the HEARTBEAT's path (launcher, then the autopilot; the plant starts beside it)."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            if b"plant_process" in Path(f"/proc/{p}/cmdline").read_bytes():
                continue
            stat = Path(f"/proc/{p}/stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            total += (int(fields[11]) + int(fields[12])) * _TICK_S   # utime, stime
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError):
            continue
    return total


def _free_udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def time_first_heartbeat(tree: Path, timeout_s: float = 60.0) -> tuple[float, float]:
    """(wall, CPU) seconds from starting `sitl up` to its first HEARTBEAT datagram on the GCS link."""
    sock = _free_udp()
    port = sock.getsockname()[1]
    argv = [sys.executable, "-m", "gcs_tools.launcher", "up", "--gcs", f"127.0.0.1:{port}", "--api", "",
            "--no-log", "--port", str(free_port_pair())]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, env=_env(tree), cwd=tree, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        while True:
            left = timeout_s - (time.perf_counter() - t0)
            if left <= 0:
                raise RuntimeError(f"no HEARTBEAT from sitl up ({tree}) in {timeout_s} s")
            sock.settimeout(left)
            data = sock.recv(2048)
            # MAVLink 2: 0xFD, len, incompat, compat, seq, sysid, compid, msgid (3 bytes LE)
            if len(data) >= 10 and data[0] == 0xFD and data[7:10] == b"\0\0\0":
                return time.perf_counter() - t0, _path_cpu(proc.pid)
    finally:
        sock.close()
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


FIGURES = (("gcs --help", lambda t: time_help(t, "gcs_tools.cli")),
           ("sitl up --help", lambda t: time_help(t, "gcs_tools.launcher", "up")),
           ("sitl up -> HEARTBEAT", time_first_heartbeat))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--against", type=Path, default=None, help="another tree to measure in turns (e.g. main)")
    args = ap.parse_args(argv)
    trees = [HERE] + ([args.against.resolve()] if args.against else [])
    times = {(name, t): [] for name, _ in FIGURES for t in trees}
    for _ in range(args.rounds):
        for name, fn in FIGURES:
            for t in trees:
                times[name, t].append(fn(t))
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; medians of {args.rounds} rounds, "
          "wall [s] (CPU [s])")
    print(f"{'':24s}" + "".join(f"{str(t):>26s}" for t in trees) + ("   other/this" if len(trees) > 1 else ""))
    for name, _ in FIGURES:
        wall = [statistics.median(w for w, _ in times[name, t]) for t in trees]
        cpu = [statistics.median(c for _, c in times[name, t]) for t in trees]
        ratio = f"   {wall[1] / wall[0]:5.1f}x" if len(wall) > 1 else ""
        print(f"{name:24s}" + "".join(f"{w:17.2f} ({c:5.2f})" for w, c in zip(wall, cpu)) + ratio)
    print("goals (issue 23): gcs --help <= 0.5 s, sitl up -> HEARTBEAT <= 2 s (wall, quiet host)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
