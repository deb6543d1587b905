"""The limits the paper omits (`FlightController.set_limits`, `outer_loop.outer_step`): tilt
set-point, thrust, set-point rate, clamping anti-windup of the PI integral. Without limits (the
default) the outer step is the paper's to the bit."""
import math

import numpy as np
import pytest

from autopilot.control.controllers import make_inner_loop
from autopilot.control.flight_controller import FlightController
from autopilot.control.outer_loop import PAPER_GAINS
from quadwire.airframe import TABLE2
from quadwire.signals import SENSOR_FIELDS


def _fc(**limits):
    fc = FlightController(make_inner_loop("ekf_lqr", prefilter=True), PAPER_GAINS["lmi_surveillance"])
    if limits:
        fc.set_limits(**limits)
    return fc


def _fly(fc, target, n=400, seed=0):
    """Steps with a sample at rest at the origin (the plant left out: only the outer loop's
    answer matters here); returns the set-points and thrust every outer step."""
    rng = np.random.default_rng(seed)
    fc.hold(target)
    sample = np.zeros(len(SENSOR_FIELDS))
    rows = []
    for k in range(n):
        sample[0] = k * 1e-3
        sample[1:4] = 1e-3 * rng.standard_normal(3)
        fc.step(sample)
        if k % 10 == 0:
            rows.append([fc.setpoints[0], fc.setpoints[1], fc.command[0], *fc._pi[:3], fc.saturated])
    return np.array(rows)


def test_no_limits_is_the_papers_outer_loop_to_the_bit():
    a = _fly(_fc(), (3.0, -2.0, 1.0))
    b = _fly(_fc(tilt_max=math.inf, thrust_max=math.inf, angle_rate_max=math.inf), (3.0, -2.0, 1.0))
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    assert not a[:, 6].any()


def test_tilt_thrust_and_rate_limits_hold_and_the_integral_is_clamped():
    tilt, thrust, rate = math.radians(30.0), 3.0 * TABLE2.m * TABLE2.g, 20.0
    free = _fly(_fc(), (50.0, 50.0, 30.0))
    lim = _fly(_fc(tilt_max=tilt, thrust_max=thrust, angle_rate_max=rate), (50.0, 50.0, 30.0))
    assert np.max(np.hypot(free[:, 0], free[:, 1])) > 2.0 and free[:, 2].max() > 10 * thrust  # unlimited
    assert np.max(np.hypot(lim[:, 0], lim[:, 1])) <= tilt * (1 + 1e-12)
    assert lim[:, 2].max() == pytest.approx(thrust)
    assert np.max(np.abs(np.diff(lim[:, :2], axis=0))) <= rate * 0.01 * (1 + 1e-12)
    # Saturated all along: the integral of x, y and z stays at its first value (clamping).
    assert np.all(lim[1:, 6] == 3.0)
    assert np.abs(lim[-1, 3:6]).max() <= np.abs(lim[0, 3:6]).max() + 1e-12
    assert np.abs(free[-1, 3:6]).min() > 10 * np.abs(lim[-1, 3:6]).max()
