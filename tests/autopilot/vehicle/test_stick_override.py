"""PX4's stick override (issue 20: COM_RC_OVERRIDE, COM_RC_STICK_OV) and the GCS-loss hold that
does not interrupt a landing, in the lockstep vehicle (simulation time).

The sticks move when a stick's rate of change, low-passed with 0.1 s (PX4's MovingDiff), exceeds
COM_RC_STICK_OV % of full travel per second: a ramp at r per second sampled every dt reaches
r (1 - (1 - alpha)^n) after n samples, alpha = dt / (dt + 0.1). At 20 Hz (alpha 1/3) a 0.4 /s
ramp passes 0.3 /s at its 4th step (0.281 after 3, 0.321 after 4); a 0.29 /s ramp never does.
"""
import math

import pytest
from mavlink_helpers import Driver, M, hover, item_int, upload

from autopilot.mavlink.dialect import Mode
from autopilot.vehicle.stick_override import TAKEOVER_TEXT, StickMotion

DT = 0.05   # MANUAL_CONTROL at 20 Hz (QGC's virtual joystick)


def _stick(d, x=0, z=500):
    d.send(M.MAVLink_manual_control_message(1, x, 0, z, 0, 0))


def _centred(d, seconds):
    for _ in range(int(round(seconds / DT))):
        _stick(d)
        d.run(DT)


def _ramp(d, rate, steps, x0=0.0):
    """x from x0 at `rate` [full travel / s] for `steps` messages; returns the last x [-1, 1]."""
    x = x0
    for _ in range(steps):
        x += rate * DT
        _stick(d, x=int(round(1000 * x)))
        d.run(DT)
    return x


def _in_mission(params=None):
    """Fly a mission towards a waypoint 80 m north at 10 m; the stick link is alive (centred)."""
    d = Driver(params)
    d.run(0.5)
    o = d.vehicle.origin
    items = [item_int(i, *o.to_global(0.0, n, 0.0)[:2], 10.0) for i, n in enumerate((0.0, 80.0))]
    upload(d, items)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.command(M.MAV_CMD_MISSION_START, 0, 0)
    d.run_until(lambda: d.vehicle.position[2] > 9.0, 30)
    _centred(d, 1.0)
    assert d.vehicle.mode == Mode.MISSION
    d.out.clear()
    return d


def test_the_rate_filter_in_closed_form():
    motion = StickMotion()
    alpha = DT / (DT + 0.1)
    for n in range(8):
        motion.update((0.4 * DT * n, 0.0, 0.0, 0.0), DT * n)
        assert motion.rates[0] == pytest.approx(0.4 * (1 - (1 - alpha) ** n), rel=1e-12)
    motion.update((1.0, 0.0, 0.0, 0.0), DT * 7)    # the same time again: ignored
    assert motion.rates[0] == pytest.approx(0.4 * (1 - (1 - alpha) ** 7), rel=1e-12)
    assert not motion.moving(0.4) and motion.moving(0.3)


def test_sticks_take_over_a_mission_within_one_boundary_of_the_threshold():
    d = _in_mission()
    x = _ramp(d, 0.29, 40)                      # below the threshold for 2 s: the mission flies on
    assert d.vehicle.mode == Mode.MISSION and x == pytest.approx(0.58)
    _centred_at = int(round(1000 * x))
    for _ in range(20):                         # held off centre: a deflection is no movement
        _stick(d, x=_centred_at)
        d.run(DT)
    assert d.vehicle.mode == Mode.MISSION and TAKEOVER_TEXT not in d.texts()
    x = _ramp(d, 0.4, 3, x0=x)                  # 0.281 /s
    assert d.vehicle.mode == Mode.MISSION
    x += 0.4 * DT                               # the 4th step: 0.321 /s
    _stick(d, x=int(round(1000 * x)))
    d.run(0.01)                                 # one boundary
    assert d.vehicle.mode == Mode.POSCTL and d.texts().count(TAKEOVER_TEXT) == 1
    t0, east0 = d.t, d.vehicle.position[0]
    for _ in range(20):                         # POSCTL flies the sticks (x forward: north here)
        _stick(d, x=int(round(1000 * x)))
        d.run(DT)
    assert d.vehicle.mode == Mode.POSCTL and d.t - t0 == pytest.approx(1.0)
    assert abs(d.vehicle.position[0] - east0) < 0.5


def test_com_rc_override_0_leaves_the_mission_alone():
    d = _in_mission({"COM_RC_OVERRIDE": 0})
    _stick(d, x=800)
    d.run(DT)
    _centred(d, 1.0)
    assert d.vehicle.mode == Mode.MISSION and TAKEOVER_TEXT not in d.texts()


def test_sticks_take_over_a_return():
    d = Driver()
    hover(d, 6.0)
    _centred(d, 0.5)
    assert d.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)[0].result == M.MAV_RESULT_ACCEPTED
    d.run(1.0)
    assert d.vehicle.mode == Mode.RTL
    _stick(d, z=500)
    d.run(DT)
    _stick(d, z=800)                            # throttle up: 0.6 of its travel in 50 ms
    d.run(0.01)
    assert d.vehicle.mode == Mode.POSCTL and TAKEOVER_TEXT in d.texts()
    z0 = d.vehicle.position[2]
    for _ in range(20):
        _stick(d, z=800)
        d.run(DT)
    assert d.vehicle.position[2] > z0 + 0.5     # climbing on the throttle, not returning


@pytest.mark.parametrize("bits", [1, 3])
def test_offboard_is_taken_over_only_with_bit_1(bits):
    d = Driver({"COM_RC_OVERRIDE": bits})
    hover(d, 4.0)
    target = M.MAVLink_set_position_target_local_ned_message(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                             0.0, 0.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0)
    for _ in range(5):
        d.send(target)
        _stick(d)
        d.run(0.1)
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 6, 0)[0].result == M.MAV_RESULT_ACCEPTED
    for i in range(10):
        d.send(target)
        _stick(d, x=0 if i < 5 else 600)
        d.run(0.1)
    assert d.vehicle.mode == (Mode.POSCTL if bits & 2 else Mode.OFFBOARD)
    assert (TAKEOVER_TEXT in d.texts()) == bool(bits & 2)


@pytest.mark.parametrize("delay", [5.0, 0.0])
def test_a_failsafe_return_is_taken_over_after_its_hold(delay):
    """NAV_DLL_ACT 2: during COM_FAIL_ACT_T's hold the sticks do not take over (PX4 lets a mode
    switch only); the return after it is taken over. With COM_FAIL_ACT_T 0 PX4 allows the
    takeover of the failsafe by a mode switch only: the return goes on."""
    d = Driver({"COM_DL_LOSS_T": 5.0, "NAV_DLL_ACT": 2, "COM_FAIL_ACT_T": delay})
    hover(d, 6.0)
    d.run(0.5)
    d.wall_offset += 30.0
    d.run_until(lambda: d.vehicle.gcs_lost, 10, heartbeat=False)
    if delay:
        assert d.vehicle.mode == Mode.LOITER
        _stick(d)
        d.run(DT, heartbeat=False)
        _stick(d, x=700)
        d.run(DT, heartbeat=False)
        assert d.vehicle.mode == Mode.LOITER
        d.run_until(lambda: d.vehicle.mode == Mode.RTL, delay + 0.5, heartbeat=False)
    assert d.vehicle.mode == Mode.RTL and "Failsafe activated" in d.texts()
    d.run(1.0, heartbeat=False)
    _stick(d)
    d.run(DT, heartbeat=False)
    _stick(d, x=-700)
    d.run(0.01, heartbeat=False)
    assert d.vehicle.mode == (Mode.POSCTL if delay else Mode.RTL)
    assert (TAKEOVER_TEXT in d.texts()) == bool(delay)
    if delay:
        assert d.vehicle.commander.failsafes.delay.active is None
        assert d.vehicle.commander.override.takeovers[-1][1:] == (Mode.RTL, Mode.POSCTL)


def test_gcs_loss_hold_does_not_interrupt_a_landing():
    """NAV_DLL_ACT 1 (hold): PX4 ignores the GCS loss in LAND (failsafe.cpp,
    gcs_connection_loss_ignored); the landing goes on to touchdown."""
    d = Driver({"COM_DL_LOSS_T": 5.0, "NAV_DLL_ACT": 1})
    hover(d, 10.0)
    d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    d.run(0.5)
    assert d.vehicle.mode == Mode.LAND
    d.wall_offset += 30.0
    d.run_until(lambda: d.vehicle.gcs_lost, 10, heartbeat=False)
    assert d.vehicle.in_air and d.vehicle.mode == Mode.LAND
    d.run(0.5, heartbeat=False)
    assert d.vehicle.mode == Mode.LAND
    d.run_until(lambda: not d.vehicle.armed, 30, heartbeat=False)
    assert abs(d.true_position[2]) < 0.05


def test_gcs_loss_hold_does_not_interrupt_a_failsafe_return():
    """A manual-control loss returns (NAV_RCL_ACT 2, at once with COM_FAIL_ACT_T 0); the GCS loss
    after it asks for a hold (NAV_DLL_ACT 1): PX4 flies the worse action, the return goes on."""
    d = Driver({"COM_RC_LOSS_T": 0.5, "NAV_RCL_ACT": 2, "COM_FAIL_ACT_T": 0.0, "COM_DL_LOSS_T": 5.0,
                "NAV_DLL_ACT": 1}, speed=1.0)
    hover(d, 4.0)
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 3, 0)[0].result == M.MAV_RESULT_ACCEPTED
    for _ in range(60):                           # 3 s forward at 0.6 stick: 10 m from home
        _stick(d, x=600)
        d.run(DT)
    d.run_until(lambda: d.vehicle.mode == Mode.RTL, 2.0)
    assert d.vehicle.commander.manual_lost
    d.wall_offset += 30.0
    d.run_until(lambda: d.vehicle.gcs_lost, 10, heartbeat=False)
    assert d.vehicle.in_air and d.vehicle.mode == Mode.RTL


def test_sticks_moved_while_disarmed_are_not_a_takeover_after_arming():
    """Each message's movement is looked at once, on the boundary after it, by an armed vehicle:
    a movement from before arming is not one of the armed vehicle's (the override looked at the
    last disarmed message on the first boundary after arming and left the mission at once)."""
    d = Driver()
    d.run(0.5)
    o = d.vehicle.origin
    upload(d, [item_int(i, *o.to_global(0.0, n, 0.0)[:2], 10.0) for i, n in enumerate((0.0, 80.0))])
    _ramp(d, 2.0, 5)                       # fast, well past COM_RC_STICK_OV, while disarmed
    assert d.vehicle.commander.override.manual.motion.moving(0.3)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.command(M.MAV_CMD_MISSION_START, 0, 0)
    d.run(0.2)
    assert d.vehicle.mode == Mode.MISSION and TAKEOVER_TEXT not in d.texts()


def test_a_geofence_hold_does_not_interrupt_a_failsafe_return():
    """A GCS loss returns (NAV_DLL_ACT 2, at once with COM_FAIL_ACT_T 0); the return climbs to
    RTL_RETURN_ALT 10 m through the fence's GF_MAX_VER_DIST 8 m, whose GF_ACTION 2 asks for a
    hold: PX4 flies the worse action, the return goes on (as for the GCS loss's own hold)."""
    d = Driver({"COM_DL_LOSS_T": 5.0, "NAV_DLL_ACT": 2, "COM_FAIL_ACT_T": 0.0, "GF_ACTION": 2,
                "GF_MAX_VER_DIST": 8.0, "RTL_RETURN_ALT": 10.0})
    hover(d, 4.0)
    d.wall_offset += 30.0
    d.run_until(lambda: d.vehicle.gcs_lost, 10, heartbeat=False)
    assert d.vehicle.mode == Mode.RTL
    d.run_until(lambda: d.vehicle.commander.navigator.geofence.breached, 20, heartbeat=False)
    d.run(1.0, heartbeat=False)
    assert d.vehicle.mode == Mode.RTL and d.vehicle.in_air
