"""The kill/fault matrix (issue 24): what a ground station sees, and how much flight log is lost,
when a process of a flying `sitl up` is killed, stopped or terminated, the log disk fills or
the log folder is removed.

    python bench/fault_matrix.py                  # every cell, one run each
    python bench/fault_matrix.py --cells plant:KILL disk:full --runs 2

Each cell starts `sitl up` (lockstep paced to 1x, the vehicle mode's default; ``--realtime``:
free-running; EKF-LQR, a GCS link to this script's pymavlink connection, flight logs on),
takes off to 5 m, hovers 3 s, then applies the fault and watches FAULT_WATCH_S seconds:

    plant / autopilot / launcher x KILL (kill -9) / STOP (SIGSTOP, SIGCONT after STOP_S) / TERM
    disk:full       the log folder is a 64 MB tmpfs (root), filled at the fault and freed STOP_S later
    disk:removed    the log folder is deleted in flight

Printed per cell: the first STATUSTEXT after the fault and its delay, the heartbeat's
system_status after the fault (or when heartbeats stopped), SYS_STATUS's logging bit, whether
the vehicle kept flying (altitude at the end), and the log lost: the simulation time the GCS
last saw before the fault (ATTITUDE time_boot_ms) minus the latest row of the .ulg, any topic
(<= 0: everything the GCS saw is in the log). Goal: every failure reported within 1 s,
<= 100 ms of log lost.
"""
from __future__ import annotations

import argparse
import contextlib
import glob
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

from pymavlink import mavutil

from quadwire.transport import free_port_pair

M = mavutil.mavlink
PY = sys.executable
REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TARGETS = ("plant", "autopilot", "launcher")
SIGNALS = ("KILL", "STOP", "TERM")
CELLS = [f"{w}:{s}" for w in TARGETS for s in SIGNALS] + ["disk:full", "disk:removed"]
FAULT_WATCH_S = 6.0
STOP_S = 3.0
STATES = {getattr(M, n): n.removeprefix("MAV_STATE_") for n in dir(M) if n.startswith("MAV_STATE_")}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Launch:
    """`sitl up` with its output collected."""

    def __init__(self, argv):
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     cwd=REPO, start_new_session=True, errors="replace")
        self.lines: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self):
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def pids(self, timeout: float = 90) -> dict[str, int]:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for line in list(self.lines):
                m = re.search(r"\[sitl\] plant pid (\d+), autopilot pid (\d+)", line)
                if m:
                    return {"plant": int(m.group(1)), "autopilot": int(m.group(2)), "launcher": self.proc.pid}
            time.sleep(0.05)
        raise RuntimeError("sitl up did not start:\n" + "\n".join(self.lines[-20:]))

    def kill_all(self, pids) -> None:
        for pid in pids.values():
            for sig in (signal.SIGCONT, signal.SIGKILL):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(10)


class Gcs:
    """A pymavlink GCS recording (wall time, message) of everything the vehicle sends."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190,
                                               dialect="common")
        self.log: list[tuple[float, object]] = []
        self._beat = 0.0

    def pump(self, seconds: float, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            now = time.monotonic()
            if now - self._beat >= 1.0:
                self._beat = now
                with contextlib.suppress(OSError):
                    self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = self.conn.recv_match(blocking=True, timeout=0.05)
            if m is None or m.get_srcComponent() != 1:
                continue
            self.log.append((time.monotonic(), m))
            if until is not None and until(m):
                return m
        return None

    def wait(self, kind: str, cond=lambda m: True, timeout: float = 30.0):
        m = self.pump(timeout, lambda m: m.get_type() == kind and cond(m))
        if m is None:
            raise RuntimeError(f"no {kind} within {timeout} s")
        return m

    def command(self, cmd, *p, frame=None):
        p = list(p) + [0.0] * (7 - len(p))
        if frame is None:
            self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
        else:
            self.conn.mav.command_int_send(1, 1, frame, cmd, 0, 0, *p[:4], int(p[4]), int(p[5]), p[6])
        return self.wait("COMMAND_ACK", lambda m: m.command == cmd, 10)


def _tmpfs(path: str, size: str) -> bool:
    os.makedirs(path, exist_ok=True)
    return subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", path],
                          capture_output=True).returncode == 0


def _fill(path: str) -> None:
    """Write `path` until its disk is full (ENOSPC)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT)
    block = b"\0" * (1 << 20)
    with contextlib.suppress(OSError):
        while True:
            os.write(fd, block)
    with contextlib.suppress(OSError):
        while True:
            os.write(fd, block[:4096])
    os.close(fd)


def _last_log_time(log_dir: str) -> float | None:
    """The latest row time [s] in the newest .ulg under log_dir (every topic's last row)."""
    from pyulog import ULog
    ulgs = sorted(glob.glob(os.path.join(log_dir, "*", "*.ulg")), key=os.path.getmtime)
    if not ulgs:
        return None
    try:
        u = ULog(ulgs[-1])
        return max(float(d.data["timestamp"][-1]) for d in u.data_list if len(d.data["timestamp"])) * 1e-6
    except Exception:  # noqa: BLE001 - an unreadable log is reported as such
        return None


def run_cell(cell: str, work: str, clock: tuple = ()) -> dict:
    who, what = cell.split(":")
    port, gcs_port = free_port_pair(), free_udp_port()
    log_dir = os.path.join(work, f"logs_{who}_{what}_{port}")
    mounted = who == "disk" and what == "full" and _tmpfs(log_dir, "64m")
    if who == "disk" and what == "full" and not mounted:
        return {"cell": cell, "skipped": "cannot mount a tmpfs (not root?)"}
    up = Launch([PY, "-m", "gcs_tools.launcher", "up", *clock, "--controller", "ekf-lqr", "--port", str(port),
                 "--vehicle", f"m{port}", "--gcs", f"127.0.0.1:{gcs_port}", "--api", "", "--log-dir", log_dir,
                 "--grace", "1"])
    gcs = Gcs(gcs_port)
    pids = {}
    out = {"cell": cell}
    try:
        pids = up.pids()
        gcs.wait("HEARTBEAT", timeout=90)
        gcs.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 60)
        if gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result != M.MAV_RESULT_ACCEPTED:
            raise RuntimeError("arming refused")
        gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0x7FFFFFFF, 0x7FFFFFFF, 5.0,
                    frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
        gcs.wait("LOCAL_POSITION_NED", lambda m: m.z < -4.5, 40)
        gcs.pump(3.0)
        t_seen = max((m.time_boot_ms for _, m in gcs.log if m.get_type() == "ATTITUDE"), default=0) * 1e-3
        n0 = len(gcs.log)
        t0 = time.monotonic()
        filler = os.path.join(log_dir, "filler")
        if who == "disk":
            if what == "removed":
                shutil.rmtree(log_dir)
            else:
                _fill(filler)
                t0 = time.monotonic()  # the disk is full when the filler's last write failed
        else:
            os.kill(pids[who], getattr(signal, f"SIG{what}"))
        if what in ("STOP", "full"):
            gcs.pump(STOP_S)
            if what == "STOP":
                os.kill(pids[who], signal.SIGCONT)
            else:
                os.unlink(filler)
            gcs.pump(FAULT_WATCH_S - STOP_S)
        else:
            gcs.pump(FAULT_WATCH_S)
        after = gcs.log[n0:]
        texts = [(t - t0, m.text) for t, m in after if m.get_type() == "STATUSTEXT"]
        out["all_texts"] = texts
        beats = [(t - t0, m) for t, m in after if m.get_type() == "HEARTBEAT"]
        sys_st = [m for _, m in after if m.get_type() == "SYS_STATUS"]
        alts = [-m.z for _, m in after if m.get_type() == "LOCAL_POSITION_NED"]
        gaps = [b - a for (a, _), (b, _) in zip([(0.0, None)] + beats, beats)]
        out.update(
            first_text=(f"{texts[0][1]!r} at {texts[0][0]:.2f} s" if texts else "none"),
            texts=len(texts),
            heartbeat=(f"{STATES.get(beats[-1][1].system_status, '?')} (last at {beats[-1][0]:.1f} s, "
                       f"longest gap {max(gaps):.1f} s)" if beats else "stopped at once"),
            logging_bit=("unhealthy" if sys_st and not sys_st[-1].onboard_control_sensors_health
                         & M.MAV_SYS_STATUS_LOGGING else "healthy" if sys_st else "-"),
            alt_end=(f"{alts[-1]:.2f} m" if alts else "-"),
            t_seen=t_seen)
    except Exception as e:  # noqa: BLE001 - a cell that could not run is reported, not fatal
        out["error"] = f"{type(e).__name__}: {e}"
    finally:
        up.kill_all(pids) if pids else up.proc.kill()
        time.sleep(0.5)
        gcs.conn.close()
    last = _last_log_time(log_dir)
    if "t_seen" in out:
        out["log_lost_ms"] = "no log" if last is None else f"{max(0.0, out['t_seen'] - last) * 1e3:.0f}"
    if mounted:
        subprocess.run(["umount", "-l", log_dir], capture_output=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cells", nargs="*", default=CELLS, choices=CELLS)
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--realtime", action="store_true", help="free-running real time (default lockstep at 1x)")
    args = ap.parse_args(argv)
    work = tempfile.mkdtemp(prefix="fault-matrix-")
    os.environ["PYTHONPATH"] = REPO + os.pathsep + os.environ.get("PYTHONPATH", "")
    print(f"load average {os.getloadavg()[0]:.1f}; {'real time' if args.realtime else 'lockstep at 1x'}; "
          f"logs in {work}", flush=True)
    head = f"{'cell':<16} {'first STATUSTEXT after the fault':<56} {'heartbeat after':<40} {'log bit':<9} " \
           f"{'alt end':<8} {'log lost ms'}"
    print(head, flush=True)
    for cell in args.cells:
        for _ in range(args.runs):
            r = run_cell(cell, work, ("--realtime",) if args.realtime else ())
            if "skipped" in r or "error" in r:
                print(f"{cell:<16} {r.get('skipped') or r.get('error')}", flush=True)
                continue
            print(f"{cell:<16} {r['first_text'][:56]:<56} {r['heartbeat'][:40]:<40} {r['logging_bit']:<9} "
                  f"{r['alt_end']:<8} {r['log_lost_ms']}", flush=True)
            for t, text in r["all_texts"][1:4]:
                print(f"{'':<16}   then {text!r} at {t:.2f} s", flush=True)
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
