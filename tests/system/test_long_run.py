"""Issue 13: memory stays flat over a long flight (slow: 1-8 minutes of wall time).

`sitl up` in lockstep as fast as it goes (~25x real time on a quiet machine, ~4x with both
cores busy), streaming the plant's log, the vehicle hovering at 10 m with a GCS attached and
asking for the parameter list every 10 s: 30 minutes of simulated flight after the warm-up
(at least 10 if the machine is too busy to fly 30 in 8 minutes). The resident set of both children is read from
/proc/<pid>/status; after the first 20 s of wall time (numba, Zenoh, first telemetry) it may
grow by at most 8 MB (a leak of one object per step would be hundreds of MB an hour).
"""
from __future__ import annotations

import math
import sys
import time

import pytest
from sitl_process import GroundStation, M, free_port
from test_split import spawn  # noqa: F401  (the fixture: launched processes, always killed)

from quadwire.transport import free_port_pair

PY = sys.executable
SIM_S = 1800.0
WALL_LIMIT_S = 480.0
WARM_S = 20.0
GROWTH_LIMIT_MB = 8.0


def rss_mb(pid: int) -> float:
    """Resident set size of `pid` [MB] (VmRSS of /proc/<pid>/status)."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise AssertionError(f"no VmRSS for {pid}")


@pytest.mark.slow
def test_memory_is_flat_over_half_an_hour_of_simulated_hover(spawn, tmp_path):
    gcs_port, api_port, port = free_port(), free_port(), free_port_pair()
    gcs = GroundStation(gcs_port)
    up = spawn([PY, "-m", "gcs_tools.launcher", "up", "--speed", "1000", "--controller", "lmi", "--port", str(port),
                "--vehicle", f"m{port}", "--gcs", f"127.0.0.1:{gcs_port}", "--api", f"127.0.0.1:{api_port}",
                "--log", str(tmp_path / "flight.npz")])
    try:
        pids = up.child_pids()
        gcs.connect()
        gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK, 30)
        assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
        ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 10.0)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        start = time.monotonic()
        base, last, t_sim0 = None, None, None
        next_params = start
        t_sim = 0.0
        while time.monotonic() - start < WALL_LIMIT_S and (t_sim0 is None or t_sim - t_sim0 < SIM_S):
            m = gcs.recv("LOCAL_POSITION_NED", timeout=5)
            now = time.monotonic()
            if now >= next_params:
                next_params = now + 10.0
                gcs.mav.param_request_list_send(gcs.conn.target_system, 1)
            if base is None and now - start >= WARM_S:
                base = {who: rss_mb(pid) for who, pid in pids.items()}
                t_sim0 = m.time_boot_ms / 1e3
            last = {who: rss_mb(pid) for who, pid in pids.items()}
            t_sim = m.time_boot_ms / 1e3
        assert abs(-m.z - 10.0) < 0.5, f"not hovering at the end: {-m.z:.2f} m"
        growth = {who: last[who] - base[who] for who in pids}
        print(f"{t_sim - t_sim0:.0f} s simulated after warm-up; RSS {base} -> {last} MB")
        assert t_sim - t_sim0 > 600.0, "too slow to be a long run"
        assert all(g < GROWTH_LIMIT_MB for g in growth.values()), growth
    finally:
        gcs.close()
