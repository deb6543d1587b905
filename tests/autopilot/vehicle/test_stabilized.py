"""STABILIZED and PX4's manual-takeover check (COM_MAN_THR_MIN), socket-free: PX4's throttle
curve in closed form; in the air a switch to STABILIZED below the throttle minimum (or without
a live stick) is TEMPORARILY_REJECTED with PX4's text at most once a second, a switch at or
above it accepted; the check is off at -1 and on the ground; in STABILIZED the sticks tilt and
the centred throttle carries the vehicle; the sticks' loss is a failsafe (NAV_RCL_ACT)."""
import math

import pytest
from mavlink_helpers import Driver, M, hover

from autopilot.mavlink.dialect import Mode
from autopilot.vehicle.stabilized import TAKEOVER_REJECTED, throttle_curve

STAB = (M.MAV_CMD_DO_SET_MODE, 1, 7, 0)


def _sticks(d, seconds, x=0, y=0, z=500, r=0):
    """MANUAL_CONTROL at 20 Hz for `seconds` (z 500: centred throttle)."""
    for _ in range(int(round(seconds / 0.05))):
        d.send(M.MAVLink_manual_control_message(1, x, y, z, r, 0))
        d.run(0.05)


def test_throttle_curve_is_px4s_rescale_to_hover():
    hover_thr, lo = 0.5, 0.08
    assert throttle_curve(-1.0, hover_thr, lo) == pytest.approx(lo)
    assert throttle_curve(0.0, hover_thr, lo) == pytest.approx(hover_thr)
    assert throttle_curve(1.0, hover_thr, lo) == pytest.approx(1.0)
    assert throttle_curve(-0.5, hover_thr, lo) == pytest.approx((lo + hover_thr) / 2)
    assert throttle_curve(0.5, 0.4, lo) == pytest.approx(0.7)
    assert throttle_curve(3.0, hover_thr, lo) == pytest.approx(1.0)   # clipped to the stick's range


def test_low_throttle_takeover_is_rejected_in_the_air_and_a_centred_one_accepted():
    d = Driver({"COM_MAN_THR_MIN": 0.0}, speed=2.0)
    d.run(0.5)
    assert d.command(*STAB)[0].result == M.MAV_RESULT_ACCEPTED         # on the ground: no check
    assert d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)[0].result == M.MAV_RESULT_ACCEPTED
    hover(d, 6.0)
    n_texts = len(d.texts())
    assert d.command(*STAB)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED   # no stick at all
    _sticks(d, 0.2, z=0)                                                # zero throttle: -1 < 0
    r = d.command(*STAB)
    assert r[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED and d.vehicle.mode == Mode.LOITER
    d.run(0.1)
    assert d.texts()[n_texts:].count(TAKEOVER_REJECTED) == 1            # at most once a second
    _sticks(d, 1.0, z=0)
    d.command(*STAB)
    d.run(0.1)
    assert d.texts()[n_texts:].count(TAKEOVER_REJECTED) == 2
    assert [m for m in d.of_type("STATUSTEXT") if m.text == TAKEOVER_REJECTED][-1].severity == M.MAV_SEVERITY_INFO
    _sticks(d, 0.2, z=500)                                              # centred: 0 >= 0
    assert d.command(*STAB)[0].result == M.MAV_RESULT_ACCEPTED and d.vehicle.mode == Mode.STABILIZED
    assert d.command(*STAB)[0].result == M.MAV_RESULT_ACCEPTED          # STABILIZED to itself: no check
    # Off (-1): the same low stick is taken over.
    d.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
    d.vehicle.params.set("COM_MAN_THR_MIN", -1.0)
    _sticks(d, 0.2, z=0)
    assert d.command(*STAB)[0].result == M.MAV_RESULT_ACCEPTED


def test_stabilized_flies_the_sticks_as_attitude_and_thrust_and_their_loss_holds():
    d = Driver({"COM_RC_LOSS_T": 0.5}, speed=2.0)
    hover(d, 8.0)
    d.command(M.MAV_CMD_CONDITION_YAW, 0, 0, 0, 0)                      # face north
    d.run(3.0)
    _sticks(d, 0.2)
    assert d.command(*STAB)[0].result == M.MAV_RESULT_ACCEPTED
    fc = d.vehicle.controller.fc
    _sticks(d, 2.0)
    phi, theta, thrust = fc.attitude_target
    quad = d.vehicle.quad
    assert (phi, theta) == (0.0, 0.0) and thrust == pytest.approx(quad.m * quad.g)   # MPC_THR_HOVER: m g
    z0 = d.vehicle.position[2]
    _sticks(d, 2.0)
    assert abs(d.vehicle.position[2] - z0) < 0.5                        # centred: about level flight
    x0, y0, _ = d.vehicle.position
    _sticks(d, 1.5, x=1000)                                             # full forward: nose down 35 deg
    phi, theta, _ = fc.attitude_target
    assert theta == pytest.approx(math.radians(35.0)) and phi == pytest.approx(0.0)  # MPC_MAN_TILT_MAX (< 45)
    north = d.vehicle.position[1] - y0
    _sticks(d, 0.1, y=500)                                              # half right: roll right
    phi, theta, _ = fc.attitude_target
    assert phi == pytest.approx(math.radians(17.5)) and theta == pytest.approx(0.0)
    _sticks(d, 0.1, z=1000)
    assert fc.attitude_target[2] == pytest.approx(2.0 * quad.m * quad.g)  # full throttle: 1 / MPC_THR_HOVER
    _sticks(d, 0.1, z=0)
    assert fc.attitude_target[2] == pytest.approx(0.16 * quad.m * quad.g)  # MPC_MANTHR_MIN / MPC_THR_HOVER
    _sticks(d, 1.0)
    d.run(1.2)                                                          # no sticks: lost on both clocks
    assert d.vehicle.commander.manual_lost and d.vehicle.mode == Mode.LOITER
    assert any("manual control lost" in t for t in d.texts())
    print(f"STABILIZED: full forward stick flew {north:.2f} m north in 1.5 s")
    assert north > 1.0 and abs(d.vehicle.position[0] - x0) < 0.5 * north


def _climb_and_leave(d: Driver, speed: float, mode_cmd) -> tuple[float, float, float]:
    """Full throttle in STABILIZED until climbing at `speed` [m/s], then `mode_cmd`: the climb
    speed and altitude at the switch and the highest altitude after it [m]."""
    hover(d, 8.0)
    _sticks(d, 0.2)
    assert d.command(*STAB)[0].result == M.MAV_RESULT_ACCEPTED
    while d.vehicle.velocity[2] < speed:
        _sticks(d, 0.05, z=1000)
    v, z0 = d.vehicle.velocity[2], d.vehicle.position[2]
    assert d.command(*mode_cmd)[0].result == M.MAV_RESULT_ACCEPTED
    top, t_top = z0, d.t
    while d.t - t_top < 3.0:          # until 3 s without a new top
        _sticks(d, 0.05)
        if d.vehicle.position[2] > top:
            top, t_top = d.vehicle.position[2], d.t
    return v, z0, top


@pytest.mark.parametrize("name, mode_cmd", [
    ("POSCTL", (M.MAV_CMD_DO_SET_MODE, 1, 3, 0)),
    ("ALTCTL", (M.MAV_CMD_DO_SET_MODE, 1, 2, 0)),
    ("HOLD", (M.MAV_CMD_DO_SET_MODE, 1, 4, 3))])
def test_leaving_stabilized_fast_brakes_within_the_limits(name, mode_cmd):
    """Leaving STABILIZED climbing at 8 m/s (past MPC_Z_VEL_MAX_UP, 3 m/s): the position
    controller brakes as PX4's, from the measured velocity within the MPC limits, the reference
    at rest after v^2 / (2 a) + v a / (2 j) (a = min(MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX) = 1.5
    m/s^2, j = MPC_JERK_AUTO = 4 m/s^3: 23.6 m at 8.1 m/s), the vehicle within QP_REPLAN_ERR
    (2 m: the tracking error the navigator still calls tracking) of it. Before, one smooth
    segment to rest flew 46.5 m (about twice v^2 / (2 a))."""
    # COM_RC_OVERRIDE 0: the throttle back to centre after the switch is a stick movement, which
    # in HOLD would take over to POSCTL (PX4's stick override); the brake is the subject here.
    d = Driver({"COM_RC_LOSS_T": 0.5, "COM_RC_OVERRIDE": 0}, speed=2.0)
    v, z0, top = _climb_and_leave(d, 8.0, mode_cmd)
    p = d.vehicle.params
    a, j = min(p["MPC_ACC_UP_MAX"], p["MPC_ACC_DOWN_MAX"]), p["MPC_JERK_AUTO"]
    brake = v * v / (2 * a) + v * a / (2 * j)
    rest = d.vehicle.navigator.hold_point[2]
    print(f"{name}: left at {v:.2f} m/s, reference at rest {rest - z0:.2f} m higher "
          f"(v^2/2a + va/2j = {brake:.2f} m), vehicle topped {top - z0:.2f} m higher")
    assert v > 8.0 and d.vehicle.mode.name == {"HOLD": "LOITER"}.get(name, name)
    assert rest - z0 == pytest.approx(brake, abs=0.05)   # the measured v at the switch: to 0.05 m
    assert top - z0 <= brake + p["QP_REPLAN_ERR"]
    assert abs(d.vehicle.position[2] - rest) < 0.5 and abs(d.vehicle.velocity[2]) < 0.2
