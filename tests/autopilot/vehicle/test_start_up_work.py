"""Work a real-time vehicle must not do inside its first step boundaries (the split vehicle's
start-up stall): the controller for the plant's rotor limits is built when the host says the
limit, not at the first arming, and the warm-up twin loads what arming, take-off, logging and
landing first use before the real flight."""
import time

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
