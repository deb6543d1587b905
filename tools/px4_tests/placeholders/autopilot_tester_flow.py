# quadpilot reconstruction: a placeholder, not PX4's autopilot_tester_flow.py.
"""conftest.py imports every tester to make its fixture. The tests that use this one
(the optical flow tests: a flow vehicle without GNSS) are not in this folder: quadpilot has no such airframe or sensor,
so only the class is needed.
"""

from autopilot_tester import AutopilotTester


class AutopilotTesterFlow(AutopilotTester):
    """Placeholder: the methods of PX4's AutopilotTesterFlow are not here."""
