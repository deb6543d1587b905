# quadpilot reconstruction: a placeholder, not PX4's autopilot_tester_pusher_failure.py.
"""conftest.py imports every tester to make its fixture. The tests that use this one
(test_vtol_pusher_failure.py: a VTOL) are not in this folder: quadpilot has no such airframe or sensor,
so only the class is needed.
"""

from autopilot_tester import AutopilotTester


class AutopilotTesterPusherFailure(AutopilotTester):
    """Placeholder: the methods of PX4's AutopilotTesterPusherFailure are not here."""
