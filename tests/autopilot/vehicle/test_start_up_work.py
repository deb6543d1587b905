"""Work a real-time vehicle must not do inside its first step boundaries (the split vehicle's
start-up stall): the controller for the plant's rotor limits is built when the host says the
limit, not at the first arming, and the warm-up twin loads what arming, take-off, logging and
landing first use before the real flight."""
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot import parameters as P
from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.parameters import ParameterRegistry
from autopilot.shells.vehicle_warm_up import WARM_UP_STEPS, warm_up_vehicle
from autopilot.vehicle.vehicle import Vehicle


def test_the_plant_s_rotor_limit_builds_the_controller_at_once_and_arming_builds_nothing():
    v = Vehicle(ParameterRegistry(overrides={P.QP_CTRL: 1}))
    before = v.controller.fc
    v.rotor_limit = 1000.0
    fc = v.controller.fc
    assert fc is not None and fc is not before and v.controller.error == ""
    assert v.commander.arm(0.0, force=True)[0] == M.MAV_RESULT_ACCEPTED
    assert v.controller.fc is fc  # nothing designed in the arming boundary
    v.rotor_limit = 1000.0  # the same limit again: no rebuild
    assert v.controller.fc is fc


def test_the_warm_up_twin_flies_and_leaves_the_vehicle_s_parameters_alone():
    params = ParameterRegistry(overrides={P.QP_CTRL: 1})
    seen = []
    params.on_change(lambda name, value: seen.append(name))
    t0 = time.perf_counter()
    assert warm_up_vehicle(params) == WARM_UP_STEPS
    first = time.perf_counter() - t0
    assert seen == []
    t0 = time.perf_counter()
    warm_up_vehicle(params)
    print(f"warm-up twin: first {first:.2f} s, again {time.perf_counter() - t0:.2f} s")


_FIRST_FLIGHT = """
import json, math, sys
sys.path.insert(0, {helpers!r})
from numba.core import dispatcher
from autopilot.parameters import ParameterRegistry
from autopilot.shells.vehicle_warm_up import warm_up_vehicle
from mavlink_helpers import M, Driver, hover
d = Driver()
if {warm}:
    warm_up_vehicle(d.vehicle.params)
compiled = []
compile_ = dispatcher.Dispatcher.compile
def spy(self, sig):
    compiled.append(self.py_func.__module__ + "." + self.py_func.__qualname__)
    return compile_(self, sig)
dispatcher.Dispatcher.compile = spy
hover(d, 5.0)
d.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
d.run(1.0)
print(json.dumps(sorted({{c for c in compiled if c.startswith("autopilot.")}})))
"""


@pytest.mark.parametrize("warm", [False, True])
@pytest.mark.slow
def test_after_the_warm_up_a_first_flight_loads_no_compiled_kernel_of_the_autopilot(warm):
    """A fresh process: without the warm-up, the first arming, take-off and landing load the
    autopilot's kernels in flight (the stall); after it, none (numba's loads counted)."""
    helpers = str(Path(__file__).resolve().parents[2] / "helpers")
    out = subprocess.run([sys.executable, "-c", _FIRST_FLIGHT.format(helpers=helpers, warm=warm)],
                         capture_output=True, text=True, check=True).stdout
    loaded = json.loads(out.strip().splitlines()[-1])
    if warm:
        assert loaded == []
    else:
        # what the warm-up is for: the rotor-authority check's kernel, loaded once airborne (the
        # inner loop's is loaded when the controller is built, since it runs its kernel once then)
        assert "autopilot.vehicle.authority_monitor._realised" in loaded, loaded
