"""The shells report, the failsafe room decides (issue 19 item 4): the events a process shell
reports (`Vehicle.report`) and what the vehicle does about them, in the socket-free simulation;
the one-process SITL's guard against a non-finite controller output."""

import numpy as np
import pytest
from mavlink_helpers import Driver, M, hover

from autopilot.mavlink.dialect import Mode
from autopilot.vehicle.failsafes import SHELL_EVENTS


def _hover(d, alt=3.0):
    hover(d, alt)
    assert d.vehicle.mode == Mode.LOITER


def test_output_invalid_in_the_air_lands_and_on_the_ground_only_tells():
    d = Driver()
    d.run(0.5)
    line = d.vehicle.report("output_invalid", d.t, d.t_wall)
    assert line == f"Failsafe: controller output invalid at t = {d.t:.3f} s, landing"
    assert d.vehicle.mode != Mode.LAND  # on the ground: no mode change
    _hover(d)
    d.vehicle.report("output_invalid", d.t, d.t_wall)
    assert d.vehicle.mode == Mode.LAND
    d.run(0.1)
    assert "Failsafe: controller output invalid at t = " in " ".join(d.texts())


def test_thrust_cut_lands_once_and_says_the_stall():
    d = Driver()
    _hover(d)
    assert d.vehicle.report("thrust_cut", d.t, d.t_wall) == "Autopilot stalled: plant cut thrust"
    assert d.vehicle.mode == Mode.LAND
    d.run(0.1)
    assert d.texts().count("Autopilot stalled: plant cut thrust") == 1


def test_plant_lost_is_sensor_loss_an_emergency_and_not_armable():
    d = Driver()
    d.run(0.5)
    assert d.vehicle.commander.armable
    assert d.vehicle.report("plant_lost", d.t, d.t_wall) == ""
    assert d.vehicle.sensor_lost and not d.vehicle.commander.armable
    assert d.vehicle.commander.heartbeat().system_status == M.MAV_STATE_EMERGENCY


def test_unknown_event_is_refused():
    assert SHELL_EVENTS == ("plant_lost", "thrust_cut", "output_invalid")
    with pytest.raises(ValueError, match="unknown shell event 'fire'"):
        Driver().vehicle.report("fire", 0.0, 0.0)


def test_standalone_holds_the_last_finite_command_and_reports_a_nan_output():
    d = Driver()
    _hover(d)
    fc = d.vehicle.controller.fc
    good = fc.step

    def broken(sample):
        good(sample)
        return np.full(4, np.nan)
    fc.step = broken  # the controller answers NaN from now on
    d.run(0.05)
    state = d.sim.plant.state
    assert np.all(np.isfinite(state))  # the plant never flew the NaN
    assert d.sim.invalid_commands == 50
    assert d.vehicle.mode == Mode.LAND
    assert any(t.startswith("Failsafe: controller output invalid") for t in d.texts())
    assert d.vehicle.commander.heartbeat().system_status == M.MAV_STATE_CRITICAL
    del fc.step
    d.run(6.0 * d.speed)  # past SHELL_ALERT_S of wall time: the alert clears
    assert not d.vehicle.commander.shell_alert
    assert d.texts().count(next(t for t in d.texts() if t.startswith("Failsafe: controller output"))) == 1
