"""The command table and the small parts of the vehicle, without a flight."""
import math

from mavlink_helpers import Gcs, M

from autopilot.vehicle.commands import COMMANDS, command_params, handle_command
from autopilot.vehicle.land_detector import LAND_DETECT_TIME, LandDetector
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


def test_land_detector_needs_the_ground_for_a_while():
    d = LandDetector()
    hover = TABLE2.m * TABLE2.g
    assert d.update(0.0, 0.1, 0.0, 0.5 * hover, TABLE2) == "maybe"
    assert d.update(LAND_DETECT_TIME / 2, 0.1, 0.0, 0.5 * hover, TABLE2) == "maybe"
    assert d.update(LAND_DETECT_TIME / 2, 0.1, 0.0, hover, TABLE2) == ""  # thrust back: not landed
    assert d.update(1.0, 0.1, 0.0, 0.5 * hover, TABLE2) == "maybe"
    assert d.update(1.0 + LAND_DETECT_TIME, 0.1, 0.0, 0.5 * hover, TABLE2) == "landed"


def test_type_mask_bits_follow_the_components():
    # NED's x ignored (North) is the core's y ignored; z and the other bits unchanged.
    assert swap_xy_mask(0b001) == 0b010
    assert swap_xy_mask(0b100_001_000) == 0b100_010_000
    assert swap_xy_mask(0b1_1100_0000_0000) == 0b1_1100_0000_0000
