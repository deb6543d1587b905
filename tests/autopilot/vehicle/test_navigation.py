"""The vehicle on its navigation EKF (one process, `make_simulation`): the outer loops fly the
estimate (QP_NAV_SRC 1, the default) or the exact state (0, the paper's measurement, and always
without raw sensors);
EstimateValidity, ESTIMATOR_STATUS, SYS_STATUS and LOCAL_POSITION_NED say what the estimate is
good for; arming is refused while it is not valid (PX4's estimator pre-arm checks)."""
from __future__ import annotations

import numpy as np
import pytest
from mavlink_helpers import Driver, hover

from autopilot.mavlink.dialect import mavlink2 as M
from autopilot.vehicle.estimate_validity import PERFECT

GPS = M.MAV_SYS_STATUS_SENSOR_GPS
POS_FLAGS = M.ESTIMATOR_POS_HORIZ_ABS | M.ESTIMATOR_POS_HORIZ_REL | M.ESTIMATOR_VELOCITY_HORIZ
ENABLED = {"SYS_FAILURE_EN": 1, "QP_NAV_SRC": 1}


def _estimate_error(d):
    s, x = d.vehicle.status.sample, d.sim.plant.state
    return np.hypot(s[4] - x[0], s[5] - x[1]), abs(s[6] - x[2])


@pytest.fixture(scope="module")
def hovering():
    d = Driver(params=ENABLED)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 1e5)
    hover(d, 5.0)
    errors = []
    for _ in range(200):
        d.run(0.01)
        errors.append(_estimate_error(d))
    return d, np.array(errors)


def test_the_outer_loops_fly_the_estimate_within_centimetres(hovering):
    d, errors = hovering
    assert d.vehicle.navigation.active
    assert errors[:, 0].max() > 0.0          # not the plant's exact position ...
    assert errors[:, 0].max() < 0.15 and errors[:, 1].max() < 0.15   # ... its estimate (measured ~5 cm)
    assert d.vehicle.status.estimate_validity == PERFECT  # every flag valid, nothing rejected
    lp = d.of_type("LOCAL_POSITION_NED")[-1]
    s = d.vehicle.status.sample
    assert (lp.x, lp.y, lp.z) == pytest.approx((s[5], s[4], -s[6]), abs=1e-4)  # NED of the sample flown on


def test_estimator_status_reports_the_ekf(hovering):
    d, _ = hovering
    m = d.of_type("ESTIMATOR_STATUS")[-1]
    assert m.flags & POS_FLAGS == POS_FLAGS and m.flags & M.ESTIMATOR_POS_VERT_ABS
    assert not m.flags & M.ESTIMATOR_GPS_GLITCH
    assert 0.0 < m.pos_horiz_ratio < 1.0 and 0.0 < m.vel_ratio < 1.0
    assert 0.0 < m.pos_horiz_accuracy < 0.5 and 0.0 < m.pos_vert_accuracy < 1.0


def test_gps_off_in_flight_dead_reckons_then_the_position_is_invalid(hovering):
    """GNSS off: rejected (timed out) after 1 s in SYS_STATUS's health; position valid while
    dead reckoning up to EKF2_NOAID_TOUT (5 s), invalid after; LOCAL_POSITION_NED stops."""
    d, _ = hovering
    d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0)
    t0 = d.t
    d.run(1.5)
    v = d.vehicle.status.estimate_validity
    assert v.rejected_sensors & GPS and v.xy_valid
    d.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS)
    assert not d.of_type("SYS_STATUS")[-1].onboard_control_sensors_health & GPS
    d.run_until(lambda: not d.vehicle.status.estimate_validity.xy_valid, 10.0)
    assert 4.9 < d.t - t0 < 5.2
    v = d.vehicle.status.estimate_validity
    assert not v.v_xy_valid and v.z_valid and v.heading_valid  # baro height and mag heading go on
    n = len(d.of_type("LOCAL_POSITION_NED"))
    d.run(0.5)
    assert len(d.of_type("LOCAL_POSITION_NED")) == n
    assert not d.of_type("ESTIMATOR_STATUS")[-1].flags & M.ESTIMATOR_POS_HORIZ_ABS
    d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OK, 0)
    d.run_until(lambda: d.vehicle.status.estimate_validity.xy_valid, 2.0)   # reset to the fix (EKF2)
    assert _estimate_error(d)[0] < 0.2


def test_arming_is_refused_until_gnss_is_fused():
    d = Driver(params=ENABLED)
    d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OFF, 0)
    d.run(1.0)
    ack = d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0]
    assert ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(0.1)
    assert "Preflight Fail: no position estimate (no GNSS)" in d.texts()
    assert not d.vehicle.armed
    d.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_TYPE_OK, 0)
    # The commander takes a regained position after COM_POS_FS_DELAY (1 s) valid, as PX4's
    # position-loss hysteresis (autopilot.vehicle.estimate_failsafe): 0.5 s is too early.
    d.run(0.5)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    d.run(1.0)
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("params, sensors", [({"QP_NAV_SRC": 0}, True), ({}, False)])
def test_without_the_ekf_the_vehicle_flies_the_exact_state(params, sensors):
    """QP_NAV_SRC 0 (the paper's measurement), or a plant without raw sensors (the default 1
    then has no EKF to fly on): the samples are the plant's
    exact position and velocity (the paper's measurement), the validity PERFECT and
    ESTIMATOR_STATUS all good; with sensors the EKF still runs beside (for the log)."""
    d = Driver(params=params, sensors=sensors)
    d.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ESTIMATOR_STATUS, 1e5)
    hover(d, 3.0)
    assert not d.vehicle.navigation.active
    assert max(_estimate_error(d)) < 1e-4   # the exact state of the step (the plant moved on one step since)
    assert d.vehicle.status.estimate_validity == PERFECT
    assert d.of_type("ESTIMATOR_STATUS")[-1].pos_horiz_accuracy == pytest.approx(0.8)
    if sensors:
        assert d.vehicle.navigation.ekf.initialised and d.vehicle.navigation.ekf.sigma_horizontal() < 0.5


def test_the_default_vehicle_flies_on_the_ekf_and_says_armable_only_once_gnss_is_fused():
    """QP_NAV_SRC defaults to 1 (issue 21): the vehicle flies its EKF; SYS_STATUS's pre-arm bit
    (MAVSDK's is_armable) and GPS bit stay unhealthy until the EKF has fused a GNSS fix, as PX4's
    estimator checks; a user waiting for that health (MAVSDK's health_all_ok) waits ~1 s here."""
    from mavlink_helpers import HEALTH_BITS, wait_for_health

    from autopilot import parameters as P
    from autopilot.parameters import ParameterRegistry
    assert ParameterRegistry()[P.QP_NAV_SRC] == 1
    d = Driver()
    d.run(0.01)
    first = d.of_type("SYS_STATUS")[0]
    assert first.onboard_control_sensors_health & HEALTH_BITS == 0          # no GNSS fused at t = 0
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_TEMPORARILY_REJECTED
    waited = wait_for_health(d)
    assert waited <= 1.1 and d.vehicle.status.estimate_validity.xy_valid
    assert d.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == M.MAV_RESULT_ACCEPTED
    d.run(0.1)
    assert d.vehicle.navigation.active and d.vehicle.navigation.flies_on_ekf
