# quadpilot reconstruction: a placeholder, not PX4's autopilot_tester_vision_target.py.
"""conftest.py imports every tester to make its fixture. The tests that use this one
(test_vision_target.py: a landing target sensor) are not in this folder: quadpilot has no such airframe or sensor,
so only the class is needed.
"""

from autopilot_tester import AutopilotTester


class AutopilotTesterVisionTarget(AutopilotTester):
    """Placeholder: the methods of PX4's AutopilotTesterVisionTarget are not here."""
