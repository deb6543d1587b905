"""COM_FAIL_ACT_T, PX4's failsafe action delay (issue 20): a failsafe that returns or lands holds
first, so a user can take over; the hold's length, the action after it and the cases without
one, in simulation time.

- the class alone (`FailsafeDelay`): the start delay's bookkeeping in closed form, the worse of
  two actions, the cases that act at once;
- in the lockstep vehicle: the manual-control loss lands after the hold (the vehicle holds its
  position meanwhile), a geofence breach's landing is taken over by a go-to during the hold,
  COM_FAIL_ACT_T 0 returns at once. The GCS loss's hold is in test_vehicle.py, the geofence
  return's in test_geofence.py.
"""
import math

import pytest
from mavlink_helpers import Driver, M, hover
from test_geofence import _fly_at_fence, _goto
from test_manual_control import _sticks

from autopilot import frames
from autopilot.mavlink.dialect import Mode
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.failsafe_delay import FailsafeDelay
from autopilot.vehicle.vehicle_status import VehicleStatus

HOLD = "Failsafe activated: entering Hold for {} seconds"


def _texts(status):
    return [m.text for _link, m in status.take_outbox() if m.get_type() == "STATUSTEXT"]


def _delay(hold_available=True, **params):
    """A FailsafeDelay on a real registry and status, armed in MISSION; entering a mode sets it."""
    st = VehicleStatus(frames.GeodeticOrigin(47.397742, 8.545594, 488.0))
    st.armed, st.mode = True, Mode.MISSION
    reg = ParameterRegistry(overrides=params)
    entered = []

    def enter(mode, t):
        st.mode = mode
        entered.append((t, mode))
    return FailsafeDelay(reg, st, enter, lambda: hold_available), st, reg, entered


def _run(fd, t0, t1, dt=0.5):
    t = t0
    while t < t1 - 1e-9:
        t += dt
        fd.update(t)
    return t


def test_the_default_is_px4s_and_the_hold_precedes_the_action():
    fd, st, reg, entered = _delay()
    assert reg["COM_FAIL_ACT_T"] == 5.0                      # PX4's default
    fd.update(0.0)
    fd.act(Mode.RTL, 0.0)
    assert entered == [(0.0, Mode.LOITER)] and (fd.pending, fd.t_action) == (Mode.RTL, 5.0)
    assert _texts(st) == [HOLD.format(5)]
    fd.act(Mode.LAND, 1.0)                                   # a second failsafe: the worse action, same delay
    _run(fd, 0.0, 4.5)
    assert st.mode == Mode.LOITER and fd.pending == Mode.LAND
    _run(fd, 4.5, 5.0)
    assert entered[-1] == (5.0, Mode.LAND) and fd.active == Mode.LAND and _texts(st) == ["Failsafe activated"]
    fd.act(Mode.RTL, 6.0)                                    # landing already: nothing
    assert entered[-1] == (5.0, Mode.LAND) and fd.pending is None


def test_a_condition_that_comes_and_goes_gets_shorter_holds():
    """The start delay shrinks by the time held and grows back at a quarter of the time outside
    a hold (PX4's updateStartDelay): 5 s, taken over at 2 s -> the next hold 3 s, which runs out
    (0 s left) -> 4 s later 1 s."""
    fd, st, _reg, entered = _delay()
    fd.update(0.0)
    fd.act(Mode.RTL, 0.0)
    _run(fd, 0.0, 2.0)
    fd.on_user_mode()                                        # the user takes over
    st.mode = Mode.MISSION
    fd.act(Mode.RTL, 2.0)
    assert fd.t_action == pytest.approx(5.0) and _texts(st)[-1] == HOLD.format(3)
    _run(fd, 2.0, 5.0)
    assert entered[-1] == (5.0, Mode.RTL)
    _run(fd, 5.0, 9.0)
    fd.on_user_mode()
    st.mode = Mode.MISSION
    fd.act(Mode.LAND, 9.0)
    assert fd.t_action == pytest.approx(10.0) and _texts(st)[-1] == HOLD.format(1)
    _run(fd, 9.0, 40.0)                                       # 30 s outside a hold: back to COM_FAIL_ACT_T
    fd.on_user_mode()
    st.mode = Mode.MISSION
    fd.act(Mode.RTL, 40.0)
    assert fd.t_action == pytest.approx(45.0)


@pytest.mark.parametrize("case", ["param_0.1", "hold_unavailable", "in_a_failsafe_action", "rtl_in_land"])
def test_the_cases_that_act_at_once(case):
    fd, st, _reg, entered = _delay(hold_available=case != "hold_unavailable",
                                   COM_FAIL_ACT_T=0.1 if case == "param_0.1" else 5.0)
    fd.update(0.0)
    if case == "in_a_failsafe_action":
        fd.active = Mode.RTL                                 # a failsafe's return is flown
        st.mode = Mode.RTL
    if case == "rtl_in_land":
        st.mode = Mode.LAND
        fd.act(Mode.RTL, 0.0)
        assert entered == [] and fd.pending is None
        return
    fd.act(Mode.LAND, 0.0)
    assert entered == [(0.0, Mode.LAND)] and fd.pending is None and _texts(st) == ["Failsafe activated"]


def test_disarming_ends_a_hold():
    fd, st, _reg, entered = _delay()
    fd.update(0.0)
    fd.act(Mode.RTL, 0.0)
    st.armed = False
    _run(fd, 0.0, 10.0)
    assert fd.pending is None and entered == [(0.0, Mode.LOITER)]


# -- in the lockstep vehicle --------------------------------------------------------------------
def test_manual_control_loss_lands_after_the_hold():
    """POSCTL at 2 m/s, NAV_RCL_ACT 3: the sticks stop; after COM_RC_LOSS_T the vehicle brakes and
    holds for COM_FAIL_ACT_T (5 s), then lands where it stopped."""
    d = Driver({"COM_RC_LOSS_T": 0.5, "NAV_RCL_ACT": 3}, speed=1.0)
    hover(d, 4.0)
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 3, 0)[0].result == M.MAV_RESULT_ACCEPTED
    _sticks(d, 3.0, x=400)
    d.out.clear()
    d.run_until(lambda: d.vehicle.commander.manual_lost, 2.0)
    assert d.vehicle.mode == Mode.LOITER and HOLD.format(5) in d.texts()
    t_hold, t_action, action = d.vehicle.commander.failsafes.delay.holds[-1]
    assert (t_action - t_hold, action) == (pytest.approx(5.0), Mode.LAND)
    d.run(t_action - 1.0 - d.t)
    stopped = d.vehicle.position
    while d.vehicle.mode == Mode.LOITER:
        d.run(0.01)
    assert d.vehicle.mode == Mode.LAND and d.t == pytest.approx(t_action, abs=0.011)
    assert math.dist(stopped[:2], d.vehicle.position[:2]) < 0.1      # held its position the last second
    d.run_until(lambda: not d.vehicle.armed, 30)
    assert math.dist(stopped[:2], d.true_position[:2]) < 0.5          # landed where it held


def test_a_go_to_during_the_hold_takes_over():
    """GF_ACTION 5 (land): the breach holds; a go-to back inside during the hold is the user's
    takeover, and the vehicle flies there instead of landing."""
    d = _fly_at_fence(5)
    d.run_until(lambda: d.vehicle.navigator.geofence.breaches == 1, 30)
    assert d.vehicle.mode == Mode.LOITER and HOLD.format(5) in d.texts()
    d.run(2.0)
    assert _goto(d, 5.0) == M.MAV_RESULT_ACCEPTED
    d.run(20.0)
    assert d.vehicle.mode == Mode.LOITER and d.vehicle.in_air and "Failsafe activated" not in d.texts()
    assert abs(d.vehicle.position[1] - 5.0) < 0.5


def test_no_delay_returns_at_once():
    d = Driver({"COM_DL_LOSS_T": 5.0, "NAV_DLL_ACT": 2, "COM_FAIL_ACT_T": 0.0}, speed=10.0)
    hover(d, 3.0)
    d.out.clear()
    d.wall_offset += 30.0
    d.run_until(lambda: d.vehicle.commander.gcs_lost, 10.0, heartbeat=False)
    assert d.vehicle.mode == Mode.RTL and "Failsafe activated" in d.texts()
    assert not any(t.startswith("Failsafe activated: entering Hold") for t in d.texts())


def test_a_hold_action_has_no_delay():
    """GF_ACTION 2 (hold) holds at once: no hold of COM_FAIL_ACT_T, no delay text."""
    d = _fly_at_fence(2)
    d.run_until(lambda: d.vehicle.navigator.geofence.breaches == 1, 30)
    assert d.vehicle.mode == Mode.LOITER and not any("entering Hold" in t for t in d.texts())
    assert d.vehicle.commander.failsafes.delay.holds == []
