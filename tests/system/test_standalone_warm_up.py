"""The one-process SITL warms its vehicle up before it serves MAVLink, as the split autopilot
does (`autopilot.shells.vehicle_warm_up`): the first arming and take-off of a fresh process load
numba's kernels and first-use paths (trajectories, the authority monitor, the recorder), and
without the warm-up they did so inside the boundary that answers the command. Found in a clean
clone's suite: that boundary took 2.84 s, MAVSDK's take-off (three tries of 0.5 s) timed out."""
import math
import re

from sitl_process import REPO, GroundStation, standalone

from autopilot.mavlink.dialect import mavlink2 as M

WORST_BOUNDARY_S = 0.5
"""Far above a boundary's cost (~1 ms at 5x), far below the stall (1-3 s)."""


def test_the_first_take_off_does_not_stall_the_one_process_sitl():
    with standalone(speed=5.0) as (_proc, gcs_port, _api_port):
        gcs = GroundStation(gcs_port)
        try:
            gcs.connect()
            gcs.recv("SYS_STATUS", lambda m: m.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK,
                     timeout=30)
            assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
            ack = gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 3.0)
            assert ack.result == M.MAV_RESULT_ACCEPTED
            gcs.recv("EXTENDED_SYS_STATE", lambda m: m.landed_state == M.MAV_LANDED_STATE_IN_AIR, timeout=20)
        finally:
            gcs.close()
    text = (REPO / ".pytest_cache" / f"standalone_{gcs_port}.log").read_text()
    worst_ms = float(re.search(r"worst boundary ([0-9.]+) ms", text).group(1))
    print(f"worst boundary {worst_ms:.1f} ms")
    assert worst_ms < WORST_BOUNDARY_S * 1e3, text[-500:]
