"""The split backend: the same scenario against ``sitl up --lockstep`` over real Zenoh and real UDP.

It starts ``sitl up`` (plant and autopilot as two processes over Zenoh, on a private vehicle
name and private loopback ports) with the scenario's seed, plant options and parameters, its GCS
link pointed at a UDP socket of ours; the ground station of `ground` speaks to it with the
same bytes as in the embedded backend. Simulation time is what the vehicle says it is
(``time_boot_ms`` of ATTITUDE / LOCAL_POSITION_NED), so the timeline and the checks run on the
same clock; a command lands on whichever step boundary the vehicle reaches when the datagram
arrives, so the trajectory may differ from the embedded one by that, not the verdicts.

Clocks: the vehicle counts a link to the outside (GCS heartbeat) as lost only when its timeout
passed on both the simulation and the wall clock (PX4's rule, README "Time"). As fast as
possible (``--lockstep``, ~30x) a link cut would wait 30 times longer in simulation time, so a
scenario with a ``link: cut`` event is paced to real time (``--speed 1``), where both clocks
agree; everything else runs ``--lockstep``.
"""
from __future__ import annotations

import hashlib
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from quadwire.transport import free_port, free_port_pair

__all__ = ["SplitBackend"]

STARTUP_TIMEOUT_S = 90.0
"""Wall seconds to wait for the vehicle's first HEARTBEAT (both processes warm up numba)."""
SILENCE_TIMEOUT_S = 30.0
"""Wall seconds without a datagram from a running vehicle before the run fails."""


class SplitBackend:
    name = "split"

    def __init__(self, sc, speed: float | None = None, ulog_path: Path | None = None):
        paced = any(ev.do.kind == "link" for ev in sc.timeline)
        self.speed = speed if speed is not None else (1.0 if paced else None)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        gcs_port = self.sock.getsockname()[1]
        api_port = free_port()
        zport = free_port_pair()
        argv = [sys.executable, "-m", "gcs_tools.launcher", "up",
                "--vehicle", f"scen{os.getpid()}x{gcs_port}", "--port", str(zport),
                "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}", "--seed", str(sc.seed)]
        argv += ["--speed", f"{self.speed:g}"] if self.speed else ["--lockstep"]
        # Both processes of a lockstep run share one CPU (the launcher's rule); parallel runs spread
        # over the CPUs by pid, so two runs do not starve each other's Zenoh threads on one core.
        # A run paced to real time has slack and is left to the scheduler.
        cpus = sorted(os.sched_getaffinity(0))
        argv += ["--no-pin"] if self.speed or len(cpus) < 2 else ["--cpu", str(cpus[os.getpid() % len(cpus)])]
        # The plant's one configuration, as the embedded backend flies it (`Scenario.plant_config`).
        argv += ["--plant-config", sc.plant_config().to_json()]
        if not sc.plant.sensors:
            argv.append("--no-sensors")
        for name, value in sc.parameters().items():
            argv += ["--param", f"{name}={value!r}"]
        # The vehicle's own flight logs (a .ulg + .tlog pair per arming, ground truth from the
        # plant): in NAME.split.logs/YYYY-MM-DD/ beside the run's .tlog, or none.
        argv += ["--log-dir", str(Path(ulog_path).with_suffix(".logs").resolve())] if ulog_path else ["--no-log"]
        self.argv = argv
        self.output = []
        self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     start_new_session=True)
        os.set_blocking(self.proc.stdout.fileno(), False)
        self.peer = None
        self.t = 0.0
        self.diverged = ""
        self._hash = hashlib.sha256()
        self._log = bytearray()
        self._last_rx = time.monotonic()
        self._started = time.monotonic()

    def _drain_output(self) -> None:
        chunks = []
        while True:
            try:
                chunk = os.read(self.proc.stdout.fileno(), 65536)
            except (BlockingIOError, OSError, ValueError):
                break
            if not chunk:
                break
            chunks.append(chunk)
        if chunks:
            self.output.extend(b"".join(chunks).decode(errors="replace").splitlines())
            del self.output[:-200]

    def _fail(self, why: str) -> None:
        self._drain_output()
        tail = "\n".join(self.output[-15:])
        raise RuntimeError(f"split backend: {why}\n{tail}")

    def boundary(self, gs, hook) -> float:
        """Wait for the vehicle's next datagrams, hand them to the station, run the timeline at
        the vehicle's time, send the station's bytes."""
        ready, _, _ = select.select([self.sock], [], [], 0.05)
        now = time.monotonic()
        got = False
        if ready:
            while True:
                try:
                    data, addr = self.sock.recvfrom(65536)
                except BlockingIOError:
                    break
                got = True
                self.peer = addr
                self._log += data
                gs.receive(data, self.t)
                times = [r[-1][0] for r in (gs.record.attitude, gs.record.position) if r]
                if times:
                    self.t = max(self.t, max(times))
        if got:
            self._last_rx = now
        elif self.proc.poll() is not None:
            self._fail(f"`sitl up` exited ({self.proc.returncode}) at t = {self.t:.2f} s")
        elif self.peer is None and now - self._started > STARTUP_TIMEOUT_S:
            self._fail(f"no HEARTBEAT from `sitl up` within {STARTUP_TIMEOUT_S:g} s")
        elif self.peer is not None and now - self._last_rx > SILENCE_TIMEOUT_S:
            self._fail(f"the vehicle went silent for {SILENCE_TIMEOUT_S:g} s at t = {self.t:.2f} s")
        if self.peer is None or self.t <= 0.0:
            # Nothing to the vehicle before its simulation runs: the autopilot's shell refuses
            # commands while the plant has not started (and says so at CRITICAL), so the
            # station's setup waits for the first ATTITUDE / LOCAL_POSITION_NED with a time.
            return self.t
        gs.tick(self.t)
        hook(self.t)
        up = gs.take_output()
        if up:
            try:
                self.sock.sendto(up, self.peer)
            except OSError:
                pass
        self._drain_output()
        return self.t

    def digest(self) -> str:
        return hashlib.sha256(self._log).hexdigest()

    def save_log(self, path: Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(bytes(self._log))
        return path

    def close(self) -> None:
        """Stop `sitl up` (SIGINT to the launcher, which stops its two children), then SIGTERM/SIGKILL."""
        p = self.proc
        for sig, wait in ((signal.SIGINT, 15.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if p.poll() is not None:
                break
            try:
                os.killpg(p.pid, sig) if sig == signal.SIGKILL else p.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                p.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        self._drain_output()
        try:
            p.stdout.close()
        except OSError:
            pass
        self.sock.close()

