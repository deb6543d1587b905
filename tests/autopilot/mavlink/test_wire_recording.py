"""Same bytes on the wire as before the cheap boundary (issue 23 item 2): a recorded session.

A lockstep MAVLink session of the embedded backend (plant and vehicle in this process, no
sockets, no clock) is recorded as a .tlog: every frame both ways with its simulation time.
Its sha256 is compared with the digest recorded by the code before the boundary work
(`REFERENCE_SHA256`, made on main at 333bc9c, 2026-12-23). The session streams everything
the vehicle streams: the ground station turns no stream off, asks for the ground truth
(HIL_STATE_QUATERNION), SCALED_IMU and ACTUATOR_OUTPUT_STATUS too, and a second link has
PX4's onboard profile (the API link of `sitl up`), so per-link streams, GLOBAL_POSITION_INT
and the other geodetic fields all go out while the vehicle takes off, flies a leg and lands.
(Both links' frames reach the one ground station: the recording is what the vehicle sent.)

The digest changes whenever what the vehicle sends changes on purpose (a new field, a new
stream, other dynamics). Then check that the change is the intended one, and regenerate:

    PYTHONPATH=$PWD python tests/autopilot/mavlink/test_wire_recording.py

prints the digest of this tree; paste it into `REFERENCE_SHA256` with a line saying why it
moved. A change that should not touch the wire (a faster scheduler, a cheaper conversion)
must keep the digest.
"""
import sys

from gcs_tools.scenario_tests import engine
from gcs_tools.scenario_tests.embedded import EmbeddedBackend
from gcs_tools.scenario_tests.ground import GroundStation, M
from gcs_tools.scenario_tests.schema import parse_text

REFERENCE_SHA256 = "fb001cd7b3346d161654e2c6a2a8949e844be1c448893dcb53300c30f37d3f59"
"""sha256 of the session's .tlog. Made on main at 333bc9c before the boundary work (d2fb9fa6...),
which kept it; moved on purpose after the boundary merge by the estimator and its failsafes
(ESTIMATOR_STATUS, SYS_STATUS's estimate bits, the IMU windows in SENSORS), the geofence
(SYS_STATUS's fence bit, new parameters) and SYS_FAILURE_EN 1 (session 8 merges); moved again
in session 9 by the vehicle flying its EKF (QP_NAV_SRC 1: other dynamics), the new
parameters (PWM_MAIN_*, FLW_TGT_*, MPC_XY_P / MPC_Z_P ...), MPC_TILTMAX_AIR 45 and the
actuator outputs in SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS; moved in session 10 by the
EKF's IMU noise metrics (the vehicle's EKF predicts with the gyro noise it measures, so the
default vehicle's flight differs; found by bisecting the session's merges: only the imu merge
moves it); moved in session 13 by POSITION_TARGET_GLOBAL_INT, which now carries the navigator's
target (PX4's position set-point: the take-off altitude, the leg's end) instead of the reference
moving along the leg (the contfence merge; decoded before and after, it is the only message that
differs: 282 of them, from the take-off on); moved in session 14 by the events protocol's
CURRENT_EVENT_SEQUENCE every 3 s (decoded before and after: 9 of them added, sequence 65535 with
the RESET flag, as the session raises no event; the 10,765 other messages are the same); moved
in session 14 by the health and arming check report (decoded before and after: 11 EVENTs added,
the boot report (7 events: the estimate not yet converged, no mission, offboard, follow-target)
and the one after the estimate converged (4 events); the 9 CURRENT_EVENT_SEQUENCE now name
those events instead of the RESET flag; the 10,765 other messages are the same); moved in
session 18 by the landing's hold from touchdown (issue 22: the loops held on the ground from
the land detector's ground-contact condition, not its verdict 0.33 s later; decoded before and
after: the frames to touchdown at 21.11 s are the same, 1,553 of the 10,785 differ from it to
the end, ATTITUDE's rates 0 on the ground; "Landing detected" at 22.13 s in both); moved in
session 20 by the default vehicle becoming TUNING_3 (issue 22: QP_TUNING 3 on the filtered
angles, QP_ATT_SRC 1, MPC_Z_P 5: other dynamics from the take-off on, the parameters' defaults
in PARAM_VALUE; the same STATUSTEXTs, "Landing detected" and "Mission finished" at 21.98 s
instead of 22.13, the auto-disarm at 23.98 instead of 24.13); moved in session 23 by the hold
before lift-off (issue 23: the inner loop's fault estimate and the PI integral zeroed each
boundary from the take-off until 0.05 m up; decoded before and after: the same 10,563 frames in
count and kind, the same bytes to the take-off at 1.1 s, 7,431 differ from the first ATTITUDE
after it (1.12 s) on: other dynamics; the same STATUSTEXTs at the same times, "Landing detected"
at 21.98 s, the auto-disarm at 23.98; true tilt below 0.5 m 1.15 deg instead of 1.23)."""

SESSION = ("name: wire_recording\nduration: 40\n"
           "mission: {items: [{takeoff: {alt: 5}}, {waypoint: {north: 8, east: 3, alt: 6}}, land]}\n"
           "timeline: [{at: 1.0, do: arm}, {at: 1.1, do: mission}]\n")
"""Take off to 5 m, one leg, land (ends 1 s after the disarm, at 25.5 s)."""


class EveryStreamStation(GroundStation):
    """A ground station that turns nothing off and asks for the streams that are off by default."""

    STREAMS_HZ = {**GroundStation.STREAMS_HZ, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: 25.0,
                  M.MAVLINK_MSG_ID_SCALED_IMU: 5.0, M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 2.0,
                  M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 20.0}
    STREAMS_OFF = ()


class TwoLinkBackend(EmbeddedBackend):
    """The embedded backend with the links of `sitl up`: 0 the GCS link, 1 the API link (onboard profile)."""

    def __init__(self, sc, ulog_path=None):
        super().__init__(sc, ulog_path)
        self.sim.vehicle.attach_shell(links=[0, 1], onboard_links=[1])


def record():
    """The RunResult of the session (its `digest`: the sha256 of the .tlog)."""
    saved = engine.GroundStation
    engine.GroundStation = EveryStreamStation
    try:
        res = engine.run_scenario(parse_text(SESSION), TwoLinkBackend)
    finally:
        engine.GroundStation = saved
    return res


def test_the_session_sends_the_recorded_bytes():
    res = record()
    assert not res.error, res.error
    assert res.digest == REFERENCE_SHA256, (
        "the bytes on the wire changed; if on purpose, regenerate (see the module's docstring)")


if __name__ == "__main__":
    r = record()
    print(r.digest, "error:", r.error or "none", "t_end", r.t_end)
    sys.exit(0)
