"""Start the in-process SITL server as a real process on free loopback ports, and a pymavlink
ground station that talks to it over real UDP sockets."""
from __future__ import annotations

import contextlib
import os
import struct
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink.mavutil is imported: MAVLink 2 only

from pymavlink import mavutil  # noqa: E402

from quadwire.transport import free_port  # noqa: E402,F401  (re-exported for the tests)

REPO = Path(__file__).resolve().parents[2]
M = mavutil.mavlink
# [s] of wall clock for a started vehicle's first HEARTBEAT: a cold one compiles (numba) on a
# fresh clone, 17 s at load 3.5 and past 30 s at load 7; a waiting test costs nothing more on a
# quiet host. Not a behaviour under test (those keep their own timeouts).
START_TIMEOUT = 120.0
# [s] of wall clock for a COMMAND_ACK the test expects: a 2x-5x vehicle on a host at load 7
# answered past 5 s. A test that expects no answer passes its own, short timeout.
ACK_TIMEOUT = 15.0


class MavlinkReceiver:
    """A bound UDP socket on 127.0.0.1:`port` and a robust MAVLink 2 parser: `poll()` waits up to
    `timeout` s for one datagram and keeps every message parsed from it in `got`."""

    def __init__(self, port: int, timeout: float):
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(timeout)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.got: list = []

    def poll(self) -> None:
        with contextlib.suppress(TimeoutError):
            self.got.extend(self.parser.parse_buffer(self.sock.recv(65536)) or [])

    def close(self) -> None:
        self.sock.close()


def stop(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """SIGTERM, `grace` seconds to exit, then SIGKILL: no child outlives its test."""
    proc.terminate()
    try:
        proc.wait(grace)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


@contextlib.contextmanager
def standalone(*extra, speed: float = 5.0, gcs_port: int | None = None, api_port: int | None = None,
               controller: str = "ekf_lqr"):
    """Run `python -m gcs_tools.standalone`; yields (process, gcs_port, api_port). Always killed.
    No flight logs unless `extra` has a ``--log-dir`` (it comes later and wins)."""
    gcs_port = gcs_port or free_port()
    api_port = api_port or free_port()
    cmd = [sys.executable, "-m", "gcs_tools.standalone", "--speed", str(speed), "--controller", controller,
           "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}", "--no-log", *extra]
    log = open(REPO / ".pytest_cache" / f"standalone_{gcs_port}.log", "w") if (REPO / ".pytest_cache").exists() \
        else subprocess.DEVNULL
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
    try:
        yield proc, gcs_port, api_port
    finally:
        stop(proc, 5)
        if log is not subprocess.DEVNULL:
            log.close()


class GroundStation:
    """A pymavlink GCS on udpin:127.0.0.1:port that heartbeats at 1 Hz while it waits."""

    def __init__(self, port: int, sysid: int = 255, compid: int = 190):
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                               source_component=compid, dialect="common")
        self.mav = self.conn.mav
        self._last_hb = 0.0
        self.heartbeat = True
        self.log = []   # every message received, in order

    def close(self):
        self.conn.close()

    def drain(self) -> None:
        """Drop what waits unread in the socket: after seconds spent elsewhere (a MAVSDK session)
        the queued telemetry of a 2x vehicle parses slower than a command's ack timeout."""
        with contextlib.suppress(BlockingIOError, OSError):
            while True:
                self.conn.port.recv(65535)   # pymavlink's udpin socket is non-blocking

    def _beat(self):
        now = time.monotonic()
        if self.heartbeat and now - self._last_hb >= 1.0 and self.conn.mav is not None:
            self._last_hb = now
            with contextlib.suppress(OSError):
                self.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def recv(self, types=None, condition=None, timeout: float = 10.0):
        """Next message of `types` satisfying `condition`; raises TimeoutError (never None)."""
        if isinstance(types, str):
            types = [types]
        deadline = time.monotonic() + timeout
        while True:
            self._beat()
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no {types} within {timeout} s")
            m = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            if m is None:
                continue
            self.log.append(m)
            if types is not None and m.get_type() not in types:
                continue
            if condition is not None and not condition(m):
                continue
            return m

    def connect(self, timeout: float = START_TIMEOUT, booting: bool = False):
        """The vehicle's first HEARTBEAT, targeted; a split vehicle's BOOT ones (heartbeats while
        the autopilot builds it, `autopilot.shells.fc_process.BootHeartbeat`) only with `booting`."""
        hb = self.recv("HEARTBEAT", lambda m: m.get_srcComponent() == 1
                       and (booting or m.system_status != M.MAV_STATE_BOOT), timeout)
        self.conn.target_system, self.conn.target_component = hb.get_srcSystem(), 1
        return hb

    def command(self, cmd, *params, timeout: float = ACK_TIMEOUT):
        """COMMAND_LONG and its COMMAND_ACK (raises TimeoutError if none)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.mav.command_long_send(self.conn.target_system, 1, cmd, 0, *p)
        return self.recv("COMMAND_ACK", lambda m: m.command == cmd, timeout)

    def command_int(self, cmd, frame, p1, p2, p3, p4, x, y, z, timeout: float = ACK_TIMEOUT):
        self.mav.command_int_send(self.conn.target_system, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z)
        return self.recv("COMMAND_ACK", lambda m: m.command == cmd, timeout)

    def set_mode(self, main, sub=0):
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def enable_failure_injection(self, timeout: float = 5.0):
        """SYS_FAILURE_EN 1 (PX4 SITL's default; a test may start with 0), as PX4's tests set it; its PARAM_VALUE."""
        one = struct.unpack("<f", struct.pack("<i", 1))[0]  # INT32, bytewise
        self.mav.param_set_send(self.conn.target_system, 1, b"SYS_FAILURE_EN", one, M.MAV_PARAM_TYPE_INT32)
        m = self.recv("PARAM_VALUE", lambda m: m.param_id == "SYS_FAILURE_EN", timeout)
        assert struct.unpack("<i", struct.pack("<f", m.param_value))[0] == 1
        return m

    def upload(self, items, timeout: float = 10.0):
        """Mission upload; returns the MISSION_ACK."""
        self.mav.mission_count_send(self.conn.target_system, 1, len(items), 0)
        while True:
            m = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], timeout=timeout)
            if m.get_type() == "MISSION_ACK":
                return m
            it = items[m.seq]
            self.mav.send(it)

    def armed(self, hb) -> bool:
        return bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
