"""The command table and the small parts of the vehicle, without a flight."""
import math

import numpy as np
import pytest
from mavlink_helpers import Gcs, M

from autopilot import parameters as P
from autopilot.parameters import ParameterRegistry
from autopilot.vehicle.commands import COMMANDS, command_params, handle_command
from autopilot.vehicle.land_detector import LandDetector
from autopilot.vehicle.offboard import swap_xy_mask
from autopilot.vehicle.vehicle import Vehicle
from quadwire.airframe import TABLE2


def test_the_table_holds_every_command_ground_stations_send():
    wanted = {M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
              M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_REPOSITION,
              M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
              M.MAV_CMD_INJECT_FAILURE, 31010}
    assert wanted <= set(COMMANDS)


def test_unknown_command_is_unsupported_at_once_without_text():
    v = Vehicle(capabilities=("additive",))
    msg = Gcs().wire(M.MAVLink_command_long_message(1, 1, 12345, 0, 1, 2, 3, 0, 0, 0, 0))
    replies = handle_command(v, msg, 0.0, 0.0)
    assert [m.get_type() for m in replies] == ["COMMAND_ACK"]
    assert replies[0].result == M.MAV_RESULT_UNSUPPORTED and replies[0].target_system == 255
    assert replies[0].target_component == 190


def test_command_int_global_xy_in_degrees_and_unset_as_nan():
    msg = M.MAVLink_command_int_message(1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                                        -1, 1, 0, math.nan, 473977420, 2**31 - 1, 3.5)
    p, frame = command_params(msg)
    assert frame == M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert abs(p[4] - 47.397742) < 1e-9 and math.isnan(p[5]) and p[6] == 3.5


def test_land_detector_passes_px4s_three_states_a_third_of_lndmc_trig_time_apart():
    params = ParameterRegistry()
    d = LandDetector(params)
    hover = TABLE2.m * TABLE2.g
    third = params[P.LNDMC_TRIG_TIME] / 3.0
    still = (0.0, 0.0, 0.0)

    def at(t, thrust=0.5 * hover, z=0.1, v=still, descending=True):
        return d.update(t, z, v, thrust, hover, descending)
    assert at(0.0) == ""
    assert at(third) == "ground_contact"
    assert at(2 * third) == "maybe_landed"
    assert at(3 * third - 0.01) == "maybe_landed"
    assert at(3 * third) == "landed"
    assert at(3 * third + 0.01, thrust=hover) == ""  # thrust back: every state drops at once
    # no descent commanded (a climb not yet lifted off): no ground contact, however long
    assert all(at(2.0 + 0.1 * k, descending=False) == "" for k in range(30))
    # moving vertically or horizontally, or high: no ground contact
    assert all(at(6.0 + 0.1 * k, v=(0.0, 0.0, -0.3)) == "" for k in range(20))
    assert all(at(9.0 + 0.1 * k, v=(1.6, 0.0, 0.0)) == "" for k in range(20))
    assert all(at(12.0 + 0.1 * k, z=0.5) == "" for k in range(20))
    # once maybe landed, a descent is no longer needed and v_z may reach 2.5 LNDMC_Z_VEL_MAX
    at(20.0), at(20.0 + third), at(20.0 + 2 * third)
    assert at(20.0 + 3 * third, v=(0.0, 0.0, 0.5), descending=False) == "landed"


def test_land_detector_asks_a_callable_descent_only_when_it_decides():
    """`descending` as a callable (the vehicle's evaluates the trajectory): the same states as
    the bool, asked only below GROUND_HEIGHT at low thrust and still, before maybe landed."""
    params = ParameterRegistry()
    hover = TABLE2.m * TABLE2.g
    third = params[P.LNDMC_TRIG_TIME] / 3.0
    rng = np.random.default_rng(5)
    asked = []
    plain, lazy = LandDetector(params), LandDetector(params)
    for k in range(600):
        t = k * third / 4
        z, thrust = (0.1, 0.5 * hover) if k % 97 < 60 else (rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.5) * hover)
        v = (0.0, 0.0, 0.0) if k % 13 else (0.0, 0.0, -0.5)
        desc = bool(k % 150 < 110)
        answer = lazy.update(t, z, v, thrust, hover, lambda desc=desc, k=k: asked.append(k) or desc)
        assert answer == plain.update(t, z, v, thrust, hover, desc)
    # asked only when it decides: never in maybe landed or landed, never above or at high thrust
    assert 0 < len(asked) < 400
    far = LandDetector(params)
    far.update(0.0, 0.5, (0.0, 0.0, 0.0), 0.5 * hover, hover, lambda: pytest.fail("asked high"))
    far.update(0.0, 0.1, (0.0, 0.0, 0.0), hover, hover, lambda: pytest.fail("asked at hover thrust"))


def test_type_mask_bits_follow_the_components():
    # NED's x ignored (North) is the core's y ignored; z and the other bits unchanged.
    assert swap_xy_mask(0b001) == 0b010
    assert swap_xy_mask(0b100_001_000) == 0b100_010_000
    assert swap_xy_mask(0b1_1100_0000_0000) == 0b1_1100_0000_0000


def test_nav_land_says_landing_at_current_position_also_when_landing_already():
    """PX4's commander answers every accepted NAV_LAND with "Landing at current position"
    (INFO), also one sent in LAND, where the landing goes on where it is (no new descent)."""
    from mavlink_helpers import Driver, hover

    d = Driver()
    hover(d, 5.0)
    first = d.command(M.MAV_CMD_NAV_LAND)
    d.run(1.0)
    z_before = d.vehicle.position[2]
    again = d.command(M.MAV_CMD_NAV_LAND)
    d.run(0.5)
    for replies in (first, again):
        assert replies[0].get_type() == "COMMAND_ACK" and replies[0].result == M.MAV_RESULT_ACCEPTED
        texts = [(m.severity, m.text) for m in replies[1:] if m.get_type() == "STATUSTEXT"]
        assert texts == [(M.MAV_SEVERITY_INFO, "Landing at current position")], texts
    assert d.vehicle.position[2] < z_before                      # still descending
    d.run_until(lambda: not d.vehicle.armed, 30)                 # and lands, disarms
