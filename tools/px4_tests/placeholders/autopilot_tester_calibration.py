# quadpilot reconstruction: a placeholder, not PX4's autopilot_tester_calibration.py.
"""conftest.py imports every tester to make its fixture. The tests that use this one
(test_calibration.py: SIH sensor calibration) are not in this folder: quadpilot has no such airframe or sensor,
so only the class is needed.
"""

from autopilot_tester import AutopilotTester


class AutopilotTesterCalibration(AutopilotTester):
    """Placeholder: the methods of PX4's AutopilotTesterCalibration are not here."""
