"""What the flight logs cost: per step in one process, and the lockstep split's rate, on and off.

    python bench/log_cost.py                     # both parts
    python bench/log_cost.py --rounds 8 --window 1.0

Measured on the 2-core VM (2026-12-21, load 1.5-2.5): in process +5.7 us a step (median 9.9 ->
15.6 us; the recorder alone 1.5 us a row, 1.8 with QP_LOG_FULL 1); lockstep split median ratio
on/off 0.936-0.952 over five runs (0.949 the last; rounds 0.92-0.98). Vehicle-mode lockstep runs
~5x real time here (the step boundaries' MAVLink work), not the ~30x of scenario mode.

(Not ``bench/logging.py``: a script's folder is first on sys.path, so that name would shadow
the standard library's logging for every other script in bench/.)

1. In-process (`gcs_tools.standalone.Simulation`, the one-process SITL's loop with its step
   boundaries every 10 ms): two vehicles armed and hovering at 5 m, one with an open log
   (`autopilot.logs.logger.FlightLogger` into a temporary folder), one without, stepped in turns
   of 2,000 steps so the host's swings hit both alike; printed: the 10th percentile and the
   median per-step time of each and their difference (the logging cost per step), and the
   cost of the recorder alone (`FlightRecorder.step` and its blocks) with PX4's topics at
   PX4's logger intervals (the default) and at every step (QP_LOG_FULL 1).
2. Lockstep split: two `sitl up --lockstep` vehicles (plant + autopilot each), one logging
   (``--log-dir``), one not (``--no-log``), all four processes pinned to one CPU, armed and
   hovering at 5 m, taking turns of `--slice-ms` (SIGSTOP/SIGCONT, `bench/lockstep.py`'s
   Group); each one's simulation time (``time_boot_ms`` of its telemetry) per second it ran,
   over windows of `--window` wall seconds; printed: the median rate of each and the median
   of the per-window ratios on/off (1.0: logging costs nothing; the issue's budget is 0.95).
"""
from __future__ import annotations

import argparse
import io
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import lockstep  # noqa: E402  (Group, launcher_module)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from quadwire.transport import default_cpu, free_port, free_port_pair  # noqa: E402

M = mavutil.mavlink
CHUNK = 2000


# --------------------------------------------------------------------------- in process

def _command(vehicle_sim, cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    msg = M.MAVLink_command_long_message(1, 1, cmd, 0, *p)
    return vehicle_sim.handle(msg, time.monotonic())


def _hovering_sim(log_dir: str | None):
    from autopilot.logs.log_store import attach_flight_logs
    from gcs_tools.standalone import make_simulation

    sim = make_simulation()
    if log_dir:
        sim.logger = attach_flight_logs(sim.vehicle, _NoEndpoint(), log_dir, time.time())
    _boundaries(sim, 100)
    _command(sim, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    _command(sim, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 5.0)  # AMSL
    _boundaries(sim, 1500)  # 15 s: up and holding
    assert sim.vehicle.armed and sim.vehicle.in_air and (sim.logger is None or sim.logger.active)
    return sim


class _NoEndpoint:
    tap = None


def _boundaries(sim, n: int) -> None:
    """n step boundaries of 10 steps, as `StandaloneServer.run` (no sockets)."""
    log = sim.logger
    for _ in range(n):
        sim.run_steps(10)
        now = time.monotonic()
        if log is not None:
            log.t_s = sim.t
        sim.poll(now)
        if log is not None:
            log.observe(sim.t, sim.vehicle)


def in_process(rounds: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        sims = {"off": _hovering_sim(None), "on": _hovering_sim(tmp)}
        per = {k: [] for k in sims}
        for r in range(rounds * 4):
            for k in (("off", "on") if r % 2 == 0 else ("on", "off")):
                t0 = time.perf_counter()
                _boundaries(sims[k], CHUNK // 10)
                per[k].append((time.perf_counter() - t0) / CHUNK)
        for s in sims.values():
            if s.logger is not None:
                s.logger.close()
    q = {k: np.percentile(v, (10, 50)) * 1e6 for k, v in per.items()}
    for k in ("off", "on"):
        print(f"in-process step (vehicle + plant + boundaries), logging {k:3}: p10 {q[k][0]:.2f} us, "
              f"median {q[k][1]:.2f} us")
    print(f"in-process logging cost per step: p10 {q['on'][0] - q['off'][0]:+.2f} us, "
          f"median {q['on'][1] - q['off'][1]:+.2f} us")
    recorder_alone()


def recorder_alone(n: int = 20_000) -> None:
    from autopilot.logs.ulog import FlightRecorder

    rng = np.random.default_rng(0)
    s, x, c, sp, om = rng.normal(size=10), rng.normal(size=12), rng.normal(size=4), rng.normal(size=9), np.ones(4)
    for label, iv in (("PX4 logger intervals (default)", None), ("every step (QP_LOG_FULL 1)", {})):
        times = []
        for _ in range(5):
            rec = FlightRecorder(io.BytesIO(), intervals_ms=iv)
            t0 = time.perf_counter()
            for k in range(n):
                rec.step(k * 1e-3, s, x, c, c, sp, om)
            rec.close()
            times.append((time.perf_counter() - t0) / n)
        print(f"FlightRecorder alone, PX4 topics at {label}: {min(times) * 1e6:.2f} us a row (best of 5)")


# --------------------------------------------------------------------------- lockstep split

class SplitVehicle:
    """`sitl up --lockstep` in vehicle mode on `cpu`, and a pymavlink GCS for it."""

    def __init__(self, cpu: int, log_args: list[str]):
        self.gcs_port, api_port = free_port(), free_port()
        port = free_port_pair()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.gcs_port}", source_system=255,
                                               source_component=190, dialect="common")
        argv = [sys.executable, "-m", lockstep.launcher_module(), "up", "--lockstep", "--controller", "ekf-lqr",
                "--port", str(port), "--vehicle", f"blog{port}", "--cpu", str(cpu),
                "--gcs", f"127.0.0.1:{self.gcs_port}", "--api", f"127.0.0.1:{api_port}", *log_args]
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
        self.lines: list[str] = []
        pids = None
        for line in self.proc.stdout:
            self.lines.append(line)
            m = re.search(r"plant pid (\d+), autopilot pid (\d+)", line)
            if m:
                pids = int(m.group(1)), int(m.group(2))
                break
        if pids is None:
            raise RuntimeError("sitl up did not start:\n" + "".join(self.lines))
        self.group = lockstep.Group(pids, running=True)
        threading.Thread(target=lambda: self.lines.extend(self.proc.stdout), daemon=True).start()
        self.t_sim = 0.0
        self.z = 0.0
        self.armed = False

    def drain(self) -> None:
        while (m := self.conn.recv_match(blocking=False)) is not None:
            if hasattr(m, "time_boot_ms") and m.get_srcComponent() == 1:
                self.t_sim = max(self.t_sim, m.time_boot_ms * 1e-3)
            if m.get_type() == "LOCAL_POSITION_NED":
                self.z = m.z
            elif m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def command(self, cmd, *params) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, cmd, 0, *p)

    def close(self) -> None:
        self.group.cont()
        self.proc.send_signal(2)
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, 9)
        self.conn.close()


def _take_off(v: SplitVehicle, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not (v.armed and v.z < -4.5):
        v.conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if not v.armed and v.t_sim > 2.0:
            v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        elif v.armed and v.z > -0.5:
            v.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 5.0)  # AMSL
        time.sleep(0.2)
        v.drain()
    if not (v.armed and v.z < -4.5):
        raise RuntimeError("the split vehicle did not take off:\n" + "".join(v.lines[-20:]))


def lockstep_split(rounds: int, window_s: float, slice_s: float, cpu: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        vs = {"on": SplitVehicle(cpu, ["--log-dir", tmp]), "off": SplitVehicle(cpu, ["--no-log"])}
        try:
            for v in vs.values():
                _take_off(v)
            ratios, rates = [], {"on": [], "off": []}
            for r in range(rounds):
                w = {}
                for k, v in vs.items():
                    v.drain()
                    w[k] = (v.t_sim, time.perf_counter())
                order = ("on", "off") if r % 2 == 0 else ("off", "on")
                vs[order[1]].group.stop()
                turn, other = vs[order[0]], vs[order[1]]
                end = time.perf_counter() + 2 * window_s
                while time.perf_counter() < end:
                    time.sleep(slice_s)
                    turn.group.stop()
                    other.group.cont()
                    turn, other = other, turn
                    turn.drain()
                    other.drain()
                turn.group.stop()
                for v in vs.values():
                    v.drain()
                rate = {k: (vs[k].t_sim - w[k][0]) / vs[k].group.running(w[k][1], time.perf_counter()) for k in vs}
                for v in vs.values():
                    v.group.cont()
                for k in rate:
                    rates[k].append(rate[k])
                ratios.append(rate["on"] / rate["off"])
                print(f"round {r + 1}: lockstep x real time, logging on {rate['on']:.1f}, off {rate['off']:.1f}, "
                      f"ratio {ratios[-1]:.3f}", flush=True)
            assert any(os.scandir(tmp)), "the logging vehicle wrote no log"
        finally:
            for v in vs.values():
                v.close()
    print(f"lockstep split (vehicle mode, hovering, pinned to CPU {cpu}): median x real time, logging on "
          f"{statistics.median(rates['on']):.1f}, off {statistics.median(rates['off']):.1f}; "
          f"median ratio on/off {statistics.median(ratios):.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--window", type=float, default=1.0, help="wall seconds each vehicle runs per round")
    ap.add_argument("--slice-ms", type=float, default=10.0)
    ap.add_argument("--cpu", type=int, default=None)
    ap.add_argument("--skip-split", action="store_true")
    ap.add_argument("--skip-in-process", action="store_true")
    args = ap.parse_args()
    if not args.skip_in_process:
        in_process(args.rounds)
    if not args.skip_split:
        lockstep_split(args.rounds, args.window, args.slice_ms * 1e-3,
                       args.cpu if args.cpu is not None else default_cpu())


if __name__ == "__main__":
    main()
