# quadpilot reconstruction: a placeholder, not PX4's autopilot_tester_loiter.py.
"""conftest.py imports every tester to make its fixture. The tests that use this one
(the fixed-wing loiter tests) are not in this folder: quadpilot has no such airframe or sensor,
so only the class is needed.

The geofence folder has PX4's autopilot_tester_loiter.py instead (the geofence tester
derives from it).
"""

from autopilot_tester import AutopilotTester


class AutopilotTesterLoiter(AutopilotTester):
    """Placeholder: the methods of PX4's AutopilotTesterLoiter are not here."""
